"""sim.world and sim.grasp_cycle: pinch, hold through a 1 m lift, slip, release and settle on a small grid."""

import json

import numpy as np
import pytest

from sim.cloth import ClothSpec
from sim.grasp_cycle import GraspCycle
from sim.scenes import make_scene
from sim.world import World, WorldParams

SPEC = ClothSpec("test", 0.20, 0.20, 7, 7, mass_kg=0.05)


def flat_world(params=WorldParams(max_settle_s=3.0), n=1):
    """Seed-1 bin with ``n`` (1 or 2) small cloths side by side on its floor, each with a 2.5 cm tent
    fold along its middle column (the pinch rule of sim.grasp needs a fold or an edge between the
    pads); no crumpling, no settling before the grasp: fast."""
    scene = make_scene("bin", 1)
    w = World(scene, [SPEC] * n, params)
    T = scene.T_world_object
    for i in range(n):
        dx = 0.0 if n == 1 else (i - 0.5) * 0.22
        local = w.flat_cloth(i)
        local[:, 2] += 0.025 * np.clip(1.0 - np.abs(local[:, 0]) / SPEC.spacing_m[0], 0.0, 1.0)
        flat = (local + [dx, 0, 0]) @ T[:3, :3].T + T[:3, 3] + [0, 0, SPEC.radius_m + 0.002]
        w.place_from_sample(i, flat)
    return w


def down_at(p):
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])   # approach (z) down
    T[:3, 3] = p
    return T


def fold_grasp(w, cloth=0):
    """Fingertips at the fold's crest in the middle, x along the fold, approach down."""
    v = w.vertices(cloth)
    top = v[v[:, 2] > v[:, 2].min() + 0.02]
    c = top[np.argmin(np.linalg.norm(top - top.mean(axis=0), axis=1))]
    X = w.scene.T_world_object[:3, 1]
    Z = np.array([0.0, 0.0, -1.0])
    T = np.eye(4)
    T[:3, :3] = np.column_stack([X, np.cross(Z, X), Z])
    T[:3, 3] = c
    return T


def lift(cycle, T, height_m=1.0, duration_s=2.0, steps=25):
    for k in range(1, steps + 1):
        s = 0.5 - 0.5 * np.cos(np.pi * k / steps)
        Ti = T.copy()
        Ti[2, 3] += s * height_m
        cycle.move(Ti, duration_s / steps)


def test_pinch_hold_release_settles_back_in_the_bin():
    w = flat_world()
    T = fold_grasp(w)
    c = GraspCycle(w, 1)
    pinch = c.close(T)
    assert pinch.reason == "ok" and len(pinch.vertex_ids) >= 1 and pinch.clothes == [0]
    lift(c, T)
    assert w.attached, "a light cloth held at its centre stays attached through the lift"
    assert w.vertices(0)[:, 2].min() > w.scene.support_z_m + 0.3   # hanging free, well above the bin
    rec = c.open(return_outside=True, rng=np.random.default_rng(0))
    assert rec.outcome == "held" and rec.lift_m >= 0.99 and rec.attached_at_top >= 1
    assert not w.attached
    assert w.vertices(0)[:, 2].max() < w.scene.drop_center_world[2] + 0.05   # fell back down into the bin
    assert w.bin_fraction(0) > 0.5 and rec.in_bin == 1
    json.loads(rec.to_json())


def test_off_cloth_is_missed_and_moves_nothing():
    w = flat_world()
    before = w.vertices().copy()
    corner = w.scene.T_world_object[:3, 3] + w.scene.T_world_object[:3, :3] @ np.array([0.18, 0.13, 0.02])
    c = GraspCycle(w, 1, touch_misses=False)
    assert c.close(down_at(corner)).reason == "off_cloth"
    lift(c, down_at(corner))
    rec = c.open(return_outside=True, rng=np.random.default_rng(0))
    assert rec.outcome == "missed" and rec.pinched_vertices == 0 and not rec.touched
    np.testing.assert_allclose(w.vertices(), before, atol=1e-9)


def flat_miss(w):
    """Approach down onto the flat part of the tent-folded cloth, 6 cm beside the fold, sliding along it:
    nothing rises between the pads (``no_fold_between_fingers``)."""
    T = fold_grasp(w)
    T[:3, 3] += 0.06 * w.scene.T_world_object[:3, 0]
    T[2, 3] = w.vertices(0)[:, 2].min()
    return T


def test_a_miss_touches_the_cloth_with_the_fingers_and_moves_it():
    """The gripper's collision body: the fingers come down where the pinch rule stopped them and close on
    the flat cloth, then leave; the cloth is pushed and dragged (a real miss changes the scene). Without
    it the same miss leaves the cloth as it was."""
    moved = {}
    for touch in (False, True):
        w = flat_world()
        T = flat_miss(w)
        w.settle()                             # so that what moves is the touch's doing
        T[2, 3] = w.vertices(0)[:, 2].min()
        before = w.vertices().copy()
        c = GraspCycle(w, 1, touch_misses=touch)
        assert c.close(T).reason == "no_fold_between_fingers"
        assert w.touching == touch
        lift(c, T, height_m=0.3)
        assert not w.touching                  # clear of the cloth: the collision body is off again
        rec = c.open(return_outside=True, rng=np.random.default_rng(0))
        assert rec.outcome == "missed" and rec.touched == touch
        near = np.linalg.norm(before - T[:3, 3], axis=1) <= 0.05
        moved[touch] = float(np.linalg.norm(w.vertices() - before, axis=1)[near].max())
        assert rec.moved_m == (pytest.approx(moved[touch], abs=1e-4) if touch else 0.0)
    assert moved[False] == 0.0
    assert moved[True] > 3e-4, moved           # flat on the floor, little to drag: 0.7 mm measured


def test_a_held_grasp_is_not_touched_by_the_fingers():
    """A pinch holds the squeezed fabric by its welds; the fingers' collision body stays off."""
    w = flat_world()
    c = GraspCycle(w, 1)
    assert c.close(fold_grasp(w)).reason == "ok"
    assert not w.touching and all(w.model.geom_contype[g] == 0 for g in w.finger_geoms)
    lift(c, fold_grasp(w))
    rec = c.open(return_outside=True, rng=np.random.default_rng(0))
    assert rec.outcome == "held" and not rec.touched


def test_weak_pinch_slips_and_is_dropped():
    w = flat_world(WorldParams(grip_force_n=0.05, max_settle_s=2.0))   # holds 0.04 N: less than the cloth weighs
    T = fold_grasp(w)
    c = GraspCycle(w, 1)
    assert len(c.close(T).vertex_ids) >= 1
    lift(c, T)
    rec = c.open(return_outside=True, rng=np.random.default_rng(0))
    assert rec.outcome == "dropped" and rec.slipped >= 1 and rec.lift_m < 0.5


def test_released_outside_the_bin_is_removed_and_not_rendered():
    from sim.camera import PROFILES, sample_camera_pose

    w = flat_world(n=2)
    T = fold_grasp(w, 1)
    c = GraspCycle(w, 1)
    assert c.close(T).clothes == [1]
    lift(c, T, height_m=0.6, duration_s=1.5)
    away = T.copy()
    away[:3, 3] += [0.0, 0.0, 0.6]
    away[1, 3] += 0.7   # beside the bin
    c.move(away, 1.5)
    rec = c.open(return_outside=False, rng=np.random.default_rng(0))
    assert rec.removed == [1] and rec.in_bin == 1 and list(w.in_bin) == [True, False]
    verts, faces, gids = w.mesh()
    assert set(w.cloth_of[gids]) == {0} and faces.max() < len(verts)
    prof = PROFILES["picoflexx"]
    depth = w.render(prof, sample_camera_pose(w.scene, prof, np.random.default_rng(0)), np.random.default_rng(1))
    assert depth.shape == (prof.height, prof.width) and np.isfinite(depth).mean() > 0.5

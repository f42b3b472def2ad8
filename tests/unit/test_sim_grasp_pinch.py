"""The physics pinch rule (sim.grasp): flat cloth fails, a ridge holds along its axis and not across it,
a hem / corner holds, fingers blocked by a wall fail; geometry only except one lift per case."""

from dataclasses import asdict

import numpy as np
import pytest

from geometry.raycast import RayCaster
from sim.cloth import cloth_spec, corner_vertex_ids
from sim.grasp import GraspCheckParams, check_grasp, pinch_analysis, pinch_vertices, static_raycaster
from sim.physics import ClothSim
from sim.scenes import make_scene

GRID = (12, 20)            # 2.7 x 2.6 cm spacing on the hand towel
RIDGE_HEIGHT_M, RIDGE_SIGMA_M = 0.04, 0.025


def _down(p, yaw_rad=0.0):
    """Approach straight down at ``p``, sliding axis x at ``yaw_rad`` from world x."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = [c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]
    T[:3, 3] = p
    return T


def _ridge(y, height_m, sigma_m):
    """Ridge profile along world x: positions (y', z) of material coordinates ``y`` keeping arc length."""
    t = np.linspace(-0.5, 0.5, 20001)
    z = height_m * np.exp(-t**2 / (2 * sigma_m**2))
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(t), np.diff(z)))])
    arc -= np.interp(0.0, t, arc)
    y2 = np.interp(y, arc, t)
    return y2, height_m * np.exp(-y2**2 / (2 * sigma_m**2))


@pytest.fixture(scope="module")
def towels():
    return make_towels()


def make_towels():
    """Flat and ridged hand towels lying on a table (world-aligned, long side along y)."""
    scene = make_scene("table", 4)
    spec = cloth_spec("hand_towel", GRID)
    sim = ClothSim(scene, spec)
    centre = np.r_[scene.drop_center_world[:2], scene.support_z_m + spec.radius_m]
    sim.place_flat(centre, 0.0)
    flat = sim.vertices()
    ridged = flat.copy()
    # ridge along world x across the towel's middle (the towel's 0.5 m side is along y)
    if np.ptp(flat[:, 0]) > np.ptp(flat[:, 1]):
        raise AssertionError("expected the long side along y")
    y2, dz = _ridge(flat[:, 1] - centre[1], RIDGE_HEIGHT_M, RIDGE_SIGMA_M)
    ridged[:, 1], ridged[:, 2] = centre[1] + y2, flat[:, 2] + dz
    meta = {"scene": "table", "seed": 4, "cloth": asdict(spec)}
    mk = lambda v: ({"mesh_vertices": v, "mesh_faces": sim.faces, "plastic": sim.plastic_state()}, meta)
    return {"flat": mk(flat), "ridged": mk(ridged), "centre": centre, "spec": spec,
            "static": static_raycaster(scene), "scene": scene}


def _analyse(towels, key, T):
    arrays, _ = towels[key]
    return pinch_analysis(T, arrays["mesh_vertices"], arrays["mesh_faces"], GraspCheckParams(), towels["static"])


def test_flat_cloth_centre_from_above_fails(towels):
    for yaw in (0.0, 0.7, np.pi / 2):
        a = _analyse(towels, "flat", _down(towels["centre"], yaw))
        assert a.reason == "no_fold_between_fingers" and len(a.vertex_ids) == 0, a
        assert a.fold_height_m < 0.005 and a.stopped_by == "static"
    out = check_grasp(towels["flat"], _down(towels["centre"]))
    assert not out.lifted and not out.fabric_held and out.reason == "no_fold_between_fingers"


def test_ridge_along_axis_holds_across_fails(towels):
    top = towels["centre"] + [0.0, 0.0, RIDGE_HEIGHT_M]
    along = _analyse(towels, "ridged", _down(top, 0.0))
    assert along.reason == "ok" and along.fold_height_m >= 0.01 and not along.edge_caught, along
    for yaw in (np.pi / 2, np.pi / 2 + 0.3):
        across = _analyse(towels, "ridged", _down(top, yaw))
        assert across.reason == "no_fold_between_fingers", across
        assert across.fold_height_m < along.fold_height_m / 2
    # pinching the flat part beside the ridge fails too
    beside = _analyse(towels, "ridged", _down(towels["centre"] + [0.0, 0.15, 0.0], 0.0))
    assert beside.reason == "no_fold_between_fingers"
    out = check_grasp(towels["ridged"], _down(top, 0.0))
    assert out.lifted and out.fabric_held, out.held_fraction


def test_hem_and_corner_hold(towels):
    arrays, _ = towels["flat"]
    v, spec = arrays["mesh_vertices"], towels["spec"]
    corner = v[corner_vertex_ids(spec)[0]]
    a = _analyse(towels, "flat", _down(corner))
    assert a.reason == "ok" and a.edge_caught, a
    # a hem: the middle of the long (y) edge, sliding axis along the hem, jaws across it
    edge_x = v[:, 0].min()
    hem = np.array([edge_x, towels["centre"][1], corner[2]])
    along = _analyse(towels, "flat", _down(hem, np.pi / 2))
    assert along.reason == "ok" and along.edge_caught
    # jaws closing along the hem do not catch it
    parallel = _analyse(towels, "flat", _down(hem + [0.01, 0, 0], 0.0))
    assert parallel.reason == "no_fold_between_fingers"
    out = check_grasp(towels["flat"], _down(hem, np.pi / 2))
    assert out.lifted and out.fabric_held, out.held_fraction


def test_fingers_blocked_by_static_geometry_and_api(towels):
    arrays, _ = towels["ridged"]
    top = towels["centre"] + [0.0, 0.0, RIDGE_HEIGHT_M]
    # a block standing 3 cm above the crest under one pad stops the gripper above the fabric
    import open3d as o3d
    box = o3d.t.geometry.TriangleMesh.create_box(0.05, 0.02, 0.1)
    box.translate(o3d.core.Tensor(np.r_[top[0] - 0.025, top[1] + 0.021, top[2] - 0.07].astype(np.float32)))
    rs = RayCaster([(box.vertex.positions.numpy(), box.triangle.indices.numpy())])
    a = pinch_analysis(_down(top), arrays["mesh_vertices"], arrays["mesh_faces"], GraspCheckParams(), rs)
    assert a.reason == "fingers_blocked" and a.stopped_by == "static", a
    # the plain API: (ids, reason); without static geometry the cloth alone stops the fingers
    ids, reason = pinch_vertices(_down(top), arrays["mesh_vertices"], arrays["mesh_faces"], GraspCheckParams())
    assert reason == "ok" and len(ids) > 0
    ids, reason = pinch_vertices(_down(top + [0, 0, 0.05]), arrays["mesh_vertices"], arrays["mesh_faces"],
                                 GraspCheckParams())
    assert reason == "off_cloth" and len(ids) == 0

"""The simulated world of the closed loop: a bin with one or more MuJoCo flex cloths, one mocap gripper
that follows the robot's end effector, and the depth camera over the bin: the physics core.

Core (no Zenoh): ``World`` owns the physics (``world_xml``: the scene's convex parts, ``n`` flex cloths,
one mocap gripper with ``PINCH_SLOTS`` re-targetable ``connect`` constraints, as in ``sim.physics``) and
does what the robot does to the cloth:

* ``close(T)``: the pinch rule ``sim.grasp.pinch_vertices`` at the fingertip pose ``T`` (sim world) over
  the mesh of every cloth still in the bin (so one grasp may pick two clothes); the pinched vertices are
  welded to the gripper where they are.
* ``follow(T, dt)``: the gripper moves to ``T`` over ``dt`` (physics stepped). Slip (a choice; the paper
  does not model it, and the welds alone would never let go): Coulomb friction at the two pads, the
  cloth slips out when the net force the pinched vertices pull on the gripper with exceeds
  ``2 pad_friction grip_force_n`` (0.4 x 20 N x 2 = 16 N; what a parallel gripper holds by friction,
  independent of how much fabric is between the pads, which the pinch rule judges). A hand towel
  (1 N) lifted out of a settled pile pulls 1.3-2.6 N, so it slips only if snagged (under other clothes, a
  wall); the outcome is still the physics': ``held`` = still attached after the lift. An earlier model
  (capacity proportional to the pinched fabric area) made the figures depend on the cloth grid: with one
  vertex standing for 7 cm^2 (12x20) every pinch held, with 2.6 cm^2 (20x32) every one slipped.
* ``open()``: release, the cloth falls and the world settles (``sim.physics`` settle test, windows of
  0.5 s, 99th percentile of displacement < 8 mm, mean < 2 mm, at most ``max_settle_s``).
* ``render(rng)``: a noisy depth frame (``sim.dataset.render_frame``) of the static scene plus every
  cloth still in the bin, from a fixed camera pose over the bin. The paper's camera is on the wrist
  (eye-in-hand); ours stays where ``sim.camera.sample_camera_pose`` put it for the scene, looking into the
  bin from above, which is where the wrist camera is when the robot perceives.

Clothes that end fully outside the bin's inner footprint (released over a destination outside the
bin, or fallen over a wall) are parked: moved out of the camera's view onto the floor behind the robot
and no longer pinched or rendered (``removed``). In bin-picking mode (``return_outside``) a cloth
that lands more than half outside the bin is dropped back in, as a person keeping the experiment going
would do.

Washer (``build_washer_world``): the front-loader of ``sim.scenes.make_scene("washer", seed)`` with one
cloth hanging out of its door (``sim.crumple``'s hang on that same machine, cloth seeds ``seed + 1000 k``,
cached), the camera in front of the door (``sim.camera.sample_camera_pose``). The door region is the
drum behind the front face within the drum's radius (``door_fraction``); the basket is a 0.45 x 0.35 m
footprint on the floor beside the machine (``washer_frames``; no walls: the released cloth lands on the
floor there, ``basket_fraction`` says how much of it lies inside). After a release, a cloth that no
longer hangs out of the door (taken out, or fallen wholly in or out: ``sim.crumple``'s
``not_hanging_out``, or less than 5 % of it in front of the door) is taken away and ``refill`` hangs the next configuration in, as a person keeping
the experiment going would do; one still hanging out stays as it is for the next grasp, unless
``rehang_every_grasp`` (paper 001 sec. VI-A: "after each grasp, the cloth is rearranged manually in a new
configuration along the drum door"): then every grasp, held or missed, is followed by the next
configuration. ``rehang()`` does the same on request (a configuration the robot gave up).

Replaying a robot's grasp on a ``World`` (close, follow the end effector, open, the measured
outcome): ``sim.grasp_cycle``; the Zenoh operator around both: ``sim.world_node:SimWorld``.
"""

from __future__ import annotations

import importlib
import time
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from geometry.gripper import ParallelGripper

from .cache import cached_sample
from .cloth import ClothSpec, cloth_spec, flexcomp_xml, material_uv
from .geometry import merge_convex_parts, quat_wxyz, rot_z
from .physics import PINCH_SLOTS, SimParams, pin_xml, scene_mjcf, simulation_ok
from .scenes import Scene

PARK_X_M = -1.0   # parked clothes lie flat on the floor here (sim world), behind the robot
FINGER_LENGTH_M = 0.06    # the fingers' collision boxes: the pads (geometry.gripper) and the finger above them
FINGER_FRICTION = 0.8     # fabric on the pads (as on the bin: sim.physics' static parts)
FINGER_BIT = 2            # contype / conaffinity bit of the fingers; the cloths' conaffinity gets it too
BASKET_HALF_SIZE_M = (0.225, 0.175)   # the basket's footprint beside the washer (half sizes, basket frame)
# a cloth with less than this share of its vertices in front of the door no longer hangs out (the washer
# node sees no misplaced cloth: measured once after a pull cut short, then 350 frames of no_misplaced_cloth)
MIN_OUTSIDE_FRACTION = 0.05


def washer_frames(scene: Scene, basket_m=(0.40, -0.35)) -> tuple[np.ndarray, np.ndarray]:
    """(T_world_door, T_world_basket) of a washer scene, its world frame: the door frame has its origin at
    the door's centre, x out of the front face (the drum axis is -x), y to the machine's left, z up; the
    basket frame (same axes) is on the floor at ``basket_m`` = (x in front of the face, y) of the washer
    frame (default: 0.40 m in front and 0.35 m to the machine's right, the robot's left when it faces the
    door)."""
    T = scene.T_world_object
    D = T.copy()
    D[:3, 3] = T[:3, :3] @ [0.0, 0.0, scene.params["washer"]["door_center_height_m"]] + T[:3, 3]
    B = T.copy()
    B[:3, 3] = T[:3, :3] @ [float(basket_m[0]), float(basket_m[1]), 0.0] + T[:3, 3]
    return D, B


@dataclass
class WorldParams:
    """``grip_force_n``, ``pad_friction``: the pinch holds ``2 pad_friction grip_force_n`` by friction
    (choices: a moderate parallel-gripper force, fabric on rubber pads; see the module docstring).
    ``min_lift_m``: a grasp counts as held if the cloth was still attached after the gripper rose this
    far above the close pose (the paper lifts 1 m; 0.8 m leaves room for the controller's tolerance)."""

    grip_force_n: float = 20.0
    pad_friction: float = 0.4
    min_lift_m: float = 0.8
    follow_substep_s: float = 0.02
    settle_window_s: float = 0.5
    settle_max_disp_m: float = 0.008
    settle_mean_disp_m: float = 0.002
    max_settle_s: float = 6.0
    drop_lower_speed_m_s: float = 0.5
    drop_release_height_m: tuple[float, float] = (0.0, 0.15)   # gripper above the rim when dropping in


@dataclass
class PinchResult:
    vertex_ids: np.ndarray       # global vertex ids attached (nearest first)
    clothes: list                # cloth indices touched
    reason: str                  # "ok" or the pinch rule's failure
    fold_height_m: float = 0.0   # highest fabric between the pads above the fingertips (the rule needs 1 cm)
    tip_depth_m: float = float("nan")   # where the fingertips stopped along the approach (nan: off the cloth)


def world_xml(scene: Scene, specs: list[ClothSpec], params: SimParams = SimParams()) -> str:
    """MJCF of the scene with ``len(specs)`` cloths (``cloth``, ``cloth1``, ...) and one mocap gripper."""
    cloths = []
    for i, spec in enumerate(specs):
        x = flexcomp_xml(spec, np.array([0.0, 0.0, 0.5 + 0.1 * i]), np.array([1.0, 0, 0, 0]))
        cloths.append(x.replace('name="cloth"', f'name="{_cloth_name(i)}"', 1))
    eqs = "\n".join(pin_xml(f"pin{k}", "grip") for k in range(PINCH_SLOTS))
    g = ParallelGripper()
    half = (g.pad_width_m / 2, g.finger_thickness_m / 2, FINGER_LENGTH_M / 2)
    # compiled colliding (the broadphase filters by each body's compiled contype / conaffinity);
    # World turns the geoms' collision off (and parks them) until a miss turns it on (World.touch)
    fingers = "".join(
        f'<body name="finger{k}" mocap="true" pos="{2 * k} 0 -2"><geom name="finger{k}" type="box" '
        f'size="{half[0]:.4f} {half[1]:.4f} {half[2]:.4f}" contype="{FINGER_BIT}" conaffinity="{FINGER_BIT}" condim="3" '
        f'friction="{FINGER_FRICTION}" rgba=".2 .2 .2 1"/></body>\n' for k in range(2))
    bodies = '<body name="grip" mocap="true" pos="0 0 3"/>\n' + fingers + "".join(cloths)
    return scene_mjcf(f"laundry_world_{scene.kind}", scene, bodies, eqs, params)


def _cloth_name(i: int) -> str:
    return "cloth" if i == 0 else f"cloth{i}"


class World:
    """Bin scene + cloths + one gripper (see module docstring)."""

    def __init__(self, scene: Scene, specs: list[ClothSpec], params: WorldParams = WorldParams(),
                 sim_params: SimParams = SimParams()):
        self.scene, self.specs, self.params = scene, list(specs), params
        self.model = mujoco.MjModel.from_xml_string(world_xml(scene, self.specs, sim_params))
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.vert_body, self.faces, self.cloth_of, self.ranges = [], [], [], []
        start = 0
        for i in range(len(self.specs)):
            vb = m.flex_vertbodyid[m.flex_vertadr[i]: m.flex_vertadr[i] + m.flex_vertnum[i]]
            f = m.flex_elem[m.flex_elemdataadr[i]: m.flex_elemdataadr[i] + 3 * m.flex_elemnum[i]].reshape(-1, 3)
            self.vert_body.append(vb)
            self.faces.append(f + start)
            self.cloth_of.append(np.full(len(vb), i))
            self.ranges.append((start, start + len(vb)))
            start += len(vb)
        self.vert_body = np.concatenate(self.vert_body)
        self.faces_all = np.concatenate(self.faces)
        self.cloth_of = np.concatenate(self.cloth_of)
        self.vert_qadr = m.jnt_qposadr[m.body_jntadr[self.vert_body]]
        self.body0 = m.body_pos[self.vert_body].copy()
        self.grip_mocap = m.body_mocapid[m.body("grip").id]
        self.finger_mocap = [m.body_mocapid[m.body(f"finger{k}").id] for k in range(2)]
        self.finger_geoms = [m.geom(f"finger{k}").id for k in range(2)]
        m.flex_conaffinity[:] |= FINGER_BIT       # cloth meets the fingers when they collide (World.touch)
        self.gripper_geometry = ParallelGripper()
        self.touching = False        # the fingers' collision body is on (a miss, until they are clear)
        self._finger_tip_m = 0.0     # fingertips along the approach from the gripper pose while touching
        self.finger_gap_m = self.gripper_geometry.opening_m
        self._fingers_collide(False)
        self.eq_ids = np.array([m.equality(f"pin{k}").id for k in range(PINCH_SLOTS)])
        self.attached: list[int] = []          # global vertex id per active slot (slot k -> attached[k])
        self.in_bin = np.ones(len(self.specs), bool)
        self.sim_time_s = 0.0
        self.wall_time_s = 0.0
        self.slipped = 0
        self.peak_pull_n = 0.0
        sv, sf = merge_convex_parts(scene.parts)
        self.static_mesh = (sv, sf)
        self._static_rs = None
        self.hangs = None          # washer: iterator of the next (vertices, plastic) hanging out of the door
        self.refill_pending: list[int] = []   # washer: clothes taken away, the next one not yet hung in
        self.rehang_every_grasp = False    # washer: a new configuration after every grasp, held or not (paper 001 sec. VI-A)
        self.T_world_basket = None  # washer: the basket frame (sim world)
        for i in range(len(self.specs)):   # start every cloth parked until placed
            self.park(i)

    # --- state -------------------------------------------------------------------------------------
    def vertices(self, cloth: int | None = None) -> np.ndarray:
        v = self.data.qpos[self.vert_qadr[:, None] + np.arange(3)] + self.body0
        if cloth is None:
            return v
        a, b = self.ranges[cloth]
        return v[a:b]

    def set_cloth_vertices(self, cloth: int, xyz: np.ndarray, plastic: np.ndarray | None = None) -> None:
        a, b = self.ranges[cloth]
        d = self.data
        d.qpos[self.vert_qadr[a:b, None] + np.arange(3)] = np.asarray(xyz) - self.body0[a:b]
        d.qvel[self.model.jnt_dofadr[self.model.body_jntadr[self.vert_body[a:b]]][:, None] + np.arange(3)] = 0
        if plastic is not None and len(self.specs) == 1 and self.model.nplastic and len(plastic) == len(d.plastic):
            d.plastic[:] = plastic
        mujoco.mj_forward(self.model, d)

    def flat_cloth(self, cloth: int) -> np.ndarray:
        """(V, 3) the cloth's flat rest grid centred at the origin."""
        a, b = self.ranges[cloth]
        local = self.body0[a:b]
        return local - local.mean(axis=0)

    def park(self, cloth: int) -> None:
        """Flat on the floor behind the robot, out of the camera's view; out of the bin."""
        y = (cloth - (len(self.specs) - 1) / 2) * 1.0
        self.set_cloth_vertices(cloth, self.flat_cloth(cloth) + [PARK_X_M, y, 0.01])
        self.in_bin[cloth] = False

    def bin_fraction(self, cloth: int) -> float:
        """Fraction of the cloth's vertices over the bin's inner footprint."""
        T = self.scene.T_world_object
        local = (self.vertices(cloth) - T[:3, 3]) @ T[:3, :3]
        hx, hy = np.asarray(self.scene.params["inner_size_m"][:2]) / 2
        return float(np.mean((np.abs(local[:, 0]) <= hx) & (np.abs(local[:, 1]) <= hy)))

    def door_fraction(self, cloth: int = 0) -> float:
        """Washer: fraction of the cloth's vertices in the door region (behind the front face, within the
        drum's radius of its axis)."""
        w = self.scene.params["washer"]
        T = self.scene.T_world_object
        local = (self.vertices(cloth) - T[:3, 3]) @ T[:3, :3]
        r = np.hypot(local[:, 1], local[:, 2] - w["door_center_height_m"])
        return float(np.mean((local[:, 0] < 0.0) & (r < w["drum_radius_m"] + w["wall_m"])))

    def outside_fraction(self, cloth: int = 0) -> float:
        """Washer: fraction of the cloth's vertices more than 2 cm in front of the front face."""
        T = self.scene.T_world_object
        local = (self.vertices(cloth) - T[:3, 3]) @ T[:3, :3]
        return float(np.mean(local[:, 0] > 0.02))

    def basket_fraction(self, cloth: int = 0) -> float:
        """Washer: fraction of the cloth's vertices over the basket's footprint (0 without a basket)."""
        if self.T_world_basket is None:
            return 0.0
        B = self.T_world_basket
        local = (self.vertices(cloth) - B[:3, 3]) @ B[:3, :3]
        hx, hy = BASKET_HALF_SIZE_M
        return float(np.mean((np.abs(local[:, 0]) <= hx) & (np.abs(local[:, 1]) <= hy)))

    def mesh(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(vertices, faces, global ids) of the clothes in the bin, as one mesh (faces index it)."""
        ids = np.nonzero(self.in_bin[self.cloth_of])[0]
        remap = np.full(len(self.cloth_of), -1)
        remap[ids] = np.arange(len(ids))
        faces = np.concatenate([self.faces[i] for i in range(len(self.specs)) if self.in_bin[i]] or
                               [np.zeros((0, 3), int)])
        return self.vertices()[ids], remap[faces], ids

    def ok(self) -> bool:
        return simulation_ok(self.data)

    # --- gripper ---------------------------------------------------------------------------------
    def gripper_pose(self) -> np.ndarray:
        T = np.eye(4)
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, self.data.mocap_quat[self.grip_mocap])
        T[:3, :3] = R.reshape(3, 3)
        T[:3, 3] = self.data.mocap_pos[self.grip_mocap]
        return T

    def set_gripper(self, T: np.ndarray) -> None:
        self.data.mocap_pos[self.grip_mocap] = T[:3, 3]
        self.data.mocap_quat[self.grip_mocap] = quat_wxyz(T[:3, :3])
        if self.touching:
            self._place_fingers(T)

    def _place_fingers(self, T: np.ndarray) -> None:
        """The finger boxes at gripper pose ``T``: inner faces ``finger_gap_m`` apart across y, tips
        ``_finger_tip_m`` along z from ``T``'s origin, each reaching ``FINGER_LENGTH_M`` back."""
        g = self.gripper_geometry
        q = quat_wxyz(T[:3, :3])
        for k, side in enumerate((-1.0, 1.0)):
            c = [0.0, side * (self.finger_gap_m / 2 + g.finger_thickness_m / 2), self._finger_tip_m - FINGER_LENGTH_M / 2]
            self.data.mocap_pos[self.finger_mocap[k]] = T[:3, :3] @ c + T[:3, 3]
            self.data.mocap_quat[self.finger_mocap[k]] = q

    def _fingers_collide(self, on: bool) -> None:
        for gid in self.finger_geoms:
            self.model.geom_contype[gid] = FINGER_BIT if on else 0
            self.model.geom_conaffinity[gid] = FINGER_BIT if on else 0
        self.touching = on
        if not on:     # parked out of the way
            for k in range(2):
                self.data.mocap_pos[self.finger_mocap[k]] = [2.0 * k, 0.0, -2.0]

    def touch(self, T: np.ndarray, tip_m: float, descend_m: float = 0.03, descend_s: float = 0.15,
              close_s: float = 0.3, closed_gap_m: float = 0.002) -> None:
        """A grasp that pinched nothing still touches the cloth (the gripper's collision body, ours: a
        real miss moves the cloth, a simulated one without it left the scene exactly as it was): the
        open fingers come down the last ``descend_m`` along the approach to where the pinch rule stopped
        them (``tip_m`` from ``T``), then close to ``closed_gap_m`` in ``close_s``, with physics; they
        stay in collision, closed, while the gripper moves (``follow``) until ``untouch``. The fingers
        are two boxes (``geometry.gripper.ParallelGripper``'s pads, ``FINGER_LENGTH_M`` long); they
        collide with the cloth only, and only in a miss (a pinch's squeezed fabric is the welds')."""
        self._finger_tip_m = float(tip_m) - descend_m
        self.finger_gap_m = self.gripper_geometry.opening_m
        self._fingers_collide(True)
        self.set_gripper(T)
        dt = self.params.follow_substep_s
        n = max(1, int(round(descend_s / dt)))
        for i in range(1, n + 1):
            self._finger_tip_m = float(tip_m) - descend_m * (1 - i / n)
            self._place_fingers(T)
            self.step(dt, slip=False)
        n = max(1, int(round(close_s / dt)))
        g0 = self.gripper_geometry.opening_m
        for i in range(1, n + 1):
            self.finger_gap_m = g0 + (closed_gap_m - g0) * i / n
            self._place_fingers(T)
            self.step(dt, slip=False)

    def untouch(self) -> None:
        """The fingers' collision body off again (see ``touch``)."""
        self._fingers_collide(False)
        self.finger_gap_m = self.gripper_geometry.opening_m

    def attach(self, vertex_ids) -> None:
        """Weld ``vertex_ids`` (global, at most PINCH_SLOTS) to the gripper where they are now."""
        self.release()
        m, d = self.model, self.data
        mujoco.mj_forward(m, d)
        G = self.gripper_pose()
        v = self.vertices()
        for k, vid in enumerate(list(vertex_ids)[:PINCH_SLOTS]):
            e = self.eq_ids[k]
            m.eq_obj1id[e] = self.vert_body[vid]
            m.eq_data[e, :3] = 0.0
            m.eq_data[e, 3:6] = G[:3, :3].T @ (v[vid] - G[:3, 3])
            d.eq_active[e] = 1
            self.attached.append(int(vid))

    def close(self, T: np.ndarray, pinch_params=None) -> PinchResult:
        """Gripper at ``T`` (sim world, fingertip centre, x sliding, z approach) closes: the pinch rule
        of ``sim.grasp.pinch_vertices`` over every cloth in the bin, then attach."""
        from .grasp import GraspCheckParams, pinch_analysis

        self.set_gripper(T)
        verts, faces, gids = self.mesh()
        if len(gids) == 0:
            return PinchResult(np.zeros(0, int), [], "off_cloth")
        if self._static_rs is None:   # the bin stops the fingers (sim.grasp's approach model)
            from .grasp import static_raycaster
            self._static_rs = static_raycaster(self.scene)
        a = pinch_analysis(T, verts, faces, pinch_params or GraspCheckParams(), self._static_rs)
        ids, reason = gids[a.vertex_ids], a.reason
        self.slipped = 0
        self.peak_pull_n = 0.0
        if len(ids):
            self.attach(ids)
        return PinchResult(ids, sorted(set(self.cloth_of[ids].tolist())), reason, round(float(a.fold_height_m), 4),
                           float(a.tip_depth_m))

    def release(self) -> None:
        for e in self.eq_ids:
            self.data.eq_active[e] = 0
        self.attached = []

    def _slot_forces(self) -> np.ndarray:
        """(slots, 3) constraint force of each active pinch slot (N, from the last step)."""
        d = self.data
        n = len(self.attached)
        out = np.zeros((n, 3))
        rows = np.nonzero(d.efc_type[:d.nefc] == mujoco.mjtConstraint.mjCNSTR_EQUALITY)[0]
        for k in range(n):
            r = rows[d.efc_id[rows] == self.eq_ids[k]]
            if len(r) == 3:   # connect rows are the world-frame force components (contact frame = world)
                out[k] = d.efc_force[r]
        return out

    def pull_n(self) -> float:
        """Magnitude of the net force the pinched vertices pull on the gripper with (N)."""
        return float(np.linalg.norm(self._slot_forces().sum(axis=0))) if self.attached else 0.0

    def hold_capacity_n(self) -> float:
        """What the pinch holds by friction at its two pads (N)."""
        return 2.0 * self.params.pad_friction * self.params.grip_force_n

    def step(self, seconds: float, slip: bool = True) -> None:
        n = max(1, int(round(seconds / self.model.opt.timestep)))
        t = time.perf_counter()
        for _ in range(n):
            mujoco.mj_step(self.model, self.data)
            if slip and self.attached and self.pull_n() > self.hold_capacity_n():
                self.slipped += len(self.attached)
                self.peak_pull_n = max(self.peak_pull_n, self.pull_n())
                self.release()
            elif slip and self.attached:
                self.peak_pull_n = max(self.peak_pull_n, self.pull_n())
        self.sim_time_s += n * self.model.opt.timestep
        self.wall_time_s += time.perf_counter() - t

    def follow(self, T: np.ndarray, duration_s: float) -> None:
        """Move the gripper to ``T`` on a straight line (orientation blended) over ``duration_s``."""
        T0 = self.gripper_pose()
        n = max(1, int(round(duration_s / self.params.follow_substep_s)))
        for i in range(1, n + 1):
            s = i / n
            Ti = np.eye(4)
            Ti[:3, 3] = (1 - s) * T0[:3, 3] + s * T[:3, 3]
            u, _, vt = np.linalg.svd((1 - s) * T0[:3, :3] + s * T[:3, :3])
            Ti[:3, :3] = u @ vt
            self.set_gripper(Ti)
            self.step(duration_s / n)

    def settle(self) -> bool:
        p = self.params
        t, prev = 0.0, self.vertices()
        while t < p.max_settle_s - 1e-9:
            self.step(p.settle_window_s, slip=False)
            t += p.settle_window_s
            if not self.ok():
                return False
            cur = self.vertices()
            disp = np.linalg.norm(cur - prev, axis=1)[self.in_bin[self.cloth_of]]
            prev = cur
            if len(disp) == 0 or (np.quantile(disp, 0.99) < p.settle_max_disp_m and disp.mean() < p.settle_mean_disp_m):
                return True
        return False

    # --- placing clothes ---------------------------------------------------------------------------
    def drop_into_bin(self, cloth: int, rng: np.random.Generator) -> None:
        """The cloth hangs as a vertical sheet from a random point of one of its edges above a random
        point of the bin's drop area (random yaw), is lowered at ``drop_lower_speed_m_s`` until the
        gripper is 0-15 cm above the rim (the hanging part piles up) and released (as sim.crumple)."""
        sc, spec = self.scene, self.specs[cloth]
        uv = material_uv(spec)
        long_is_y = spec.size_y_m >= spec.size_x_m
        along = (uv[:, 0] * spec.size_x_m) if long_is_y else (uv[:, 1] * spec.size_y_m)
        down = (uv[:, 1] * spec.size_y_m) if long_is_y else (uv[:, 0] * spec.size_x_m)
        if rng.random() < 0.5:
            down = down.max() - down
        c = sc.drop_center_world + np.r_[rng.uniform(-1, 1, 2) * sc.drop_half_extent_m, 0.0]
        top = sc.drop_center_world[2] + down.max() + 0.1
        yaw = rng.uniform(-np.pi, np.pi)
        a = rng.uniform(0.2, 0.8) * along.max()
        local = np.stack([along - a, np.zeros_like(along), top - down], axis=1)
        R = rot_z(yaw)
        xyz = local @ R.T + np.r_[c[:2], 0.0]
        self.in_bin[cloth] = True
        self.set_cloth_vertices(cloth, xyz)
        pinch = np.nonzero((np.abs(along - a) <= 1.1 * max(spec.spacing_m)) & (down <= 1e-6))[0]
        a0 = self.ranges[cloth][0]
        G = np.eye(4)
        G[:3, :3] = R
        G[:3, 3] = np.r_[c[:2], top]
        self.set_gripper(G)
        self.attach(pinch + a0)
        self.step(0.3, slip=False)
        z_rel = sc.drop_center_world[2] + rng.uniform(*self.params.drop_release_height_m)
        T1 = G.copy()
        T1[2, 3] = z_rel
        self.follow(T1, max(0.2, (top - z_rel) / self.params.drop_lower_speed_m_s))
        self.release()
        self.settle()

    def place_from_sample(self, cloth: int, vertices: np.ndarray, plastic: np.ndarray | None = None) -> None:
        self.set_cloth_vertices(cloth, vertices, plastic)
        self.in_bin[cloth] = True

    def after_release(self, return_outside: bool, rng: np.random.Generator) -> tuple[list, list]:
        """Park clothes fully outside the bin; with ``return_outside``, drop back in those more than
        half outside. Returns (removed, returned) cloth indices."""
        removed, returned = [], []
        if self.scene.kind == "washer":
            return self._after_release_washer()
        for i in range(len(self.specs)):
            if not self.in_bin[i]:
                continue
            f = self.bin_fraction(i)
            if return_outside and f < 0.5:
                self.drop_into_bin(i, rng)
                returned.append(i)
            elif not return_outside and f == 0.0:
                self.park(i)
                removed.append(i)
        return removed, returned

    def _after_release_washer(self) -> tuple[list, list]:
        """A cloth no longer hanging out of the door is taken away, and the next one is to be hung in
        (``refill``; module docstring). Returns (removed, to be hung in) cloth indices."""
        from .crumple import state_reject_reason

        removed, returned = [], []
        for i in range(len(self.specs)):
            if self.in_bin[i] and (self.rehang_every_grasp
                                   or state_reject_reason(self.scene, self.vertices(i)) != "ok"
                                   or self.outside_fraction(i) < MIN_OUTSIDE_FRACTION):
                self.park(i)
                removed.append(i)
                if self.hangs is not None:
                    self.refill_pending.append(i)
                    returned.append(i)
        return removed, returned

    def rehang(self) -> list[int]:
        """Washer: take every cloth away and hang the next configuration in (the person rearranging the cloth
        when the robot gives a configuration up, e.g. none of its poses is in reach). Returns the clothes hung in."""
        if self.hangs is None:
            return []
        for i in range(len(self.specs)):
            if self.in_bin[i]:
                self.park(i)
                self.refill_pending.append(i)
        return self.refill()

    def refill(self) -> list[int]:
        """Washer: hang the next configuration in for every cloth taken away (simulated once, then cached:
        the person keeping the experiment going, not part of a grasp). Returns the clothes hung in."""
        done, self.refill_pending = self.refill_pending, []
        for i in done:
            self.place_from_sample(i, *next(self.hangs))
        return done

    # --- camera ------------------------------------------------------------------------------------
    def render(self, profile, T_world_camera: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Noisy depth (float32 m, NaN = none) of the static scene and the clothes in the bin."""
        from .dataset import render_frame
        from .render import Renderer

        verts, faces, gids = self.mesh()
        r = Renderer(*self.static_mesh, verts if len(gids) else None, faces if len(gids) else None)
        f = render_frame(self.scene, None, None, None, profile, T_world_camera, rng, renderer=r,
                         with_ground_truth=False)
        return f.arrays["depth_m"]


# --- building the initial world --------------------------------------------------------------------

def build_world(cloths: list[str], seed: int, profile: str = "picoflexx", grid=None, cache_dir: str | None = None,
                params: WorldParams = WorldParams(), log=None, drop_seed: int | None = None):
    """(World, T_world_camera (sim world), K, profile) of a bin with ``cloths``: the first from the
    settled sample of ``seed`` (cached), the others dropped in one after another from ``drop_seed``
    (default ``seed``; the state after all drops is cached as ``world_<...>.npz`` beside the samples)."""
    from .camera import PROFILES

    sample = cached_sample("bin", cloths[0], seed, profile, grid, cache_dir, log)
    specs = [cloth_spec(c, tuple(grid) if grid else None) for c in cloths]
    world = World(sample.scene, specs, params)
    world.place_from_sample(0, sample.arrays["mesh_vertices"], sample.arrays.get("plastic"))
    if len(cloths) > 1:
        g = "x".join(map(str, grid)) if grid else "default"
        ds = seed if drop_seed is None else drop_seed
        stem = f"world_bin_{'+'.join(cloths)}_{g}_{sample.seed}" + (f"_drop{ds}" if ds != seed else "") + ".npz"
        cached = Path(cache_dir) / stem if cache_dir else None
        if cached is not None and cached.exists():
            with np.load(cached) as z:
                v = z["vertices"]
            for i in range(1, len(cloths)):
                a, b = world.ranges[i]
                world.place_from_sample(i, v[a:b])
        else:
            rng = np.random.default_rng([ds, 7])
            for i in range(1, len(cloths)):
                world.drop_into_bin(i, rng)
            if cached is not None:
                cached.parent.mkdir(parents=True, exist_ok=True)
                np.savez_compressed(cached, vertices=world.vertices())
    prof = PROFILES[profile]
    return world, sample.arrays["T_world_camera"], sample.arrays["K"], prof


def washer_hangs(scene: Scene, spec: ClothSpec, seed: int, cache_dir: str | None = None, log=None):
    """Endless iterator of (vertices, plastic): the cloth ``spec`` hung out of the door of the washer
    ``scene`` by ``sim.crumple.crumple`` from cloth seeds ``seed + 1000 k`` (k = 0, 1, ...; a rejected
    one is skipped), each kept in ``cache_dir`` (``washerhang_<cloth>_<nx>x<ny>_<scene seed>_<seed>.npz``)."""
    from .cache import attempt_seed
    from .crumple import crumple

    k = 0
    while True:
        s = attempt_seed(seed, k)
        k += 1
        stem = f"washerhang_{spec.name}_{spec.count_x}x{spec.count_y}_{scene.seed}_{s}"
        path = Path(cache_dir) / stem if cache_dir else None
        if path is not None and path.with_suffix(".rejected").exists():
            continue
        if path is not None and path.with_suffix(".npz").exists():
            with np.load(path.with_suffix(".npz")) as z:
                yield z["vertices"], z["plastic"]
            continue
        t = time.perf_counter()
        _, res = crumple(scene, spec, s)
        if log:
            log.info("washer cloth seed %d: %s (%.1f s)", s, res.reason, time.perf_counter() - t)
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            if res.reason != "ok":
                path.with_suffix(".rejected").write_text(res.reason)
            else:
                np.savez_compressed(path.with_suffix(".npz"), vertices=res.vertices, plastic=res.plastic)
        if res.reason == "ok":
            yield res.vertices, res.plastic


def build_washer_world(cloth: str, seed: int, profile: str = "picoflexx", grid=None, cache_dir: str | None = None,
                       params: WorldParams = WorldParams(), log=None, hang_seed: int | None = None,
                       has_cloth: bool = True, basket_m=(0.40, -0.35), rehang_every_grasp: bool = False):
    """(World, T_world_camera (sim world), K, profile) of the washer of scene ``seed`` with ``cloth``
    hanging out of its door (``washer_hangs`` from ``hang_seed``, default ``seed``; the first is what
    ``sim.dataset.make_sample("washer", cloth, seed)`` simulates) or, ``has_cloth`` False, none (the
    cloth is parked out of view). The camera as ``make_sample`` places it. ``rehang_every_grasp``: the next
    configuration after every grasp (``World.rehang_every_grasp``)."""
    from .camera import PROFILES, sample_camera_pose
    from .scenes import make_scene

    scene = make_scene("washer", seed)
    prof = PROFILES[profile]
    T_wc = sample_camera_pose(scene, prof, np.random.default_rng([seed, 3]))
    spec = cloth_spec(cloth, tuple(grid) if grid else None)
    world = World(scene, [spec], params)
    world.T_world_basket = washer_frames(scene, basket_m)[1]
    world.hangs = washer_hangs(scene, spec, seed if hang_seed is None else hang_seed, cache_dir, log)
    world.rehang_every_grasp = bool(rehang_every_grasp)
    if has_cloth:
        world.place_from_sample(0, *next(world.hangs))
    return world, T_wc, prof.K, prof


# names kept in their own modules, importable from here too (graph files name ``sim.world:SimWorld``)
_MOVED = {"GraspCycle": "sim.grasp_cycle", "GraspRecord": "sim.grasp_cycle", "SimWorld": "sim.world_node",
          "robot_from_sim": "sim.geometry"}


def __getattr__(name: str):
    if name in _MOVED:
        return getattr(importlib.import_module(_MOVED[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["World", "WorldParams", "PinchResult", "build_world", "build_washer_world", "washer_frames",
           "washer_hangs", "world_xml"]

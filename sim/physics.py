"""MuJoCo 4 world of one scene: static convex parts, the flex cloth and two mocap grippers.

Grippers pinch by attaching cloth vertices to a mocap body with ``connect`` equality constraints. Each
gripper owns ``PINCH_SLOTS`` inactive constraints compiled into the model; pinching re-targets slots at
run time (``eq_obj1id`` = vertex body, ``eq_data`` = anchors in both bodies) and activates them, so one
compiled model serves every pinch and the grasp check needs no recompilation.

Numerics (DESIGN.md): ``integrator="discrete"``, 5 ms step. Solver CG: measured here 1.7 s wall per
1.5 s simulated for a 20x32 cloth on a floor against 3.5 s with Newton, and Newton printed
"flex stiffness is too ill-conditioned" warnings on that cloth. Friction: elliptic cone with
``impratio="10"``; with the default pyramidal cone, MuJoCo's soft friction let a crumpled bath towel in
a bin creep at a mean 6-8 mm/s for seconds (it never met the settle test); elliptic + impratio 10
brought that to ~1.5 mm/s (measured, same scene and seed). ``noslip`` is not supported with flex.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import mujoco
import numpy as np

from .cloth import ClothSpec, flexcomp_xml
from .geometry import quat_wxyz, rot_z
from .scenes import Scene

PINCH_SLOTS = 16
N_GRIPPERS = 2


@dataclass
class SimParams:
    timestep_s: float = 0.005
    solver: str = "CG"
    iterations: int = 30
    cone: str = "elliptic"
    impratio: float = 10.0


def _mesh_xml(parts: list[np.ndarray]) -> tuple[str, str]:
    assets, geoms = [], []
    for i, p in enumerate(parts):
        vert = " ".join(f"{x:.5f}" for x in p.ravel())
        assets.append(f'<mesh name="part{i}" vertex="{vert}"/>')
        geoms.append(f'<geom name="part{i}" type="mesh" mesh="part{i}" friction="0.8" rgba=".6 .6 .6 1"/>')
    return "\n".join(assets), "\n".join(geoms)


def scene_mjcf(model_name: str, scene: Scene, bodies: str, equalities: str, params: SimParams = SimParams()) -> str:
    """Complete MJCF: the simulation options, the scene's static convex parts, then ``bodies`` (mocap
    grippers, flexcomp cloths) and ``equalities`` (the pinch welds). Shared by ``model_xml`` and
    ``sim.world.world_xml``."""
    assets, geoms = _mesh_xml(scene.parts)
    return f"""<mujoco model="{model_name}">
  <option timestep="{params.timestep_s}" integrator="discrete" solver="{params.solver}"
          iterations="{params.iterations}" cone="{params.cone}" impratio="{params.impratio}"/>
  <asset>{assets}</asset>
  <worldbody>
    {geoms}
    {bodies}
  </worldbody>
  <equality>{equalities}</equality>
</mujoco>"""


def pin_xml(name: str, gripper_body: str) -> str:
    """An inactive ``connect`` weld slot (its cloth vertex and anchor are set when it pinches)."""
    return (f'<connect name="{name}" body1="cloth_0" body2="{gripper_body}" anchor="0 0 0" active="false" '
            f'solref="0.01 1" solimp="0.99 0.9999 0.001"/>')


def simulation_ok(data: mujoco.MjData) -> bool:
    """False if the simulation blew up (NaN or bad accelerations)."""
    return bool(np.all(np.isfinite(data.qpos)) and data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number == 0)


def model_xml(scene: Scene, spec: ClothSpec | None, params: SimParams = SimParams()) -> str:
    """Complete MJCF of the scene; the cloth's rest shape is the flat grid centred at the origin."""
    grippers = "\n".join(f'<body name="grip{g}" mocap="true" pos="0 0 3"/>' for g in range(N_GRIPPERS))
    cloth = flexcomp_xml(spec, np.zeros(3), np.array([1.0, 0, 0, 0])) if spec else ""
    eqs = ""
    if spec:
        eqs = "\n".join(pin_xml(f"pin{g}_{k}", f"grip{g}") for g in range(N_GRIPPERS) for k in range(PINCH_SLOTS))
    return scene_mjcf(f"laundry_{scene.kind}", scene, grippers + "\n" + cloth, eqs, params)


class ClothSim:
    """The simulated world of one scene with one cloth."""

    def __init__(self, scene: Scene, spec: ClothSpec, params: SimParams = SimParams()):
        self.scene, self.spec, self.params = scene, spec, params
        self.model = mujoco.MjModel.from_xml_string(model_xml(scene, spec, params))
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.vert_body = m.flex_vertbodyid[m.flex_vertadr[0]: m.flex_vertadr[0] + m.flex_vertnum[0]].copy()
        self.vert_qadr = m.jnt_qposadr[m.body_jntadr[self.vert_body]]
        self.vert_dadr = m.jnt_dofadr[m.body_jntadr[self.vert_body]]
        self.body0 = m.body_pos[self.vert_body].copy()  # world positions at qpos = 0 (no parent rotation)
        self.faces = m.flex_elem[m.flex_elemdataadr[0]: m.flex_elemdataadr[0] + 3 * m.flex_elemnum[0]]
        self.faces = self.faces.reshape(-1, 3).copy()
        self.grip_mocap = [m.body_mocapid[m.body(f"grip{g}").id] for g in range(N_GRIPPERS)]
        self.grip_body = [m.body(f"grip{g}").id for g in range(N_GRIPPERS)]
        self.eq_ids = [[m.equality(f"pin{g}_{k}").id for k in range(PINCH_SLOTS)] for g in range(N_GRIPPERS)]
        self.sim_time_s = 0.0
        self.wall_time_s = 0.0
        mujoco.mj_forward(m, self.data)

    # --- state -----------------------------------------------------------------------------------
    def vertices(self) -> np.ndarray:
        return self.data.qpos[self.vert_qadr[:, None] + np.arange(3)] + self.body0

    def vertex_speeds(self) -> np.ndarray:
        v = self.data.qvel[self.vert_dadr[:, None] + np.arange(3)]
        return np.linalg.norm(v, axis=1)

    def set_vertices(self, xyz: np.ndarray, plastic: np.ndarray | None = None) -> None:
        """Place the cloth (V, 3 world), at rest; optionally restore the plastic (crease) state."""
        d = self.data
        d.qpos[self.vert_qadr[:, None] + np.arange(3)] = np.asarray(xyz) - self.body0
        d.qvel[:] = 0
        if plastic is not None and self.model.nplastic:
            d.plastic[:] = plastic
        mujoco.mj_forward(self.model, d)

    def place_flat(self, center: np.ndarray, yaw_rad: float) -> None:
        """Flat cloth centred at ``center``, rotated by ``yaw_rad`` about the vertical."""
        local = self.body0 - self.body0.mean(axis=0)
        self.set_vertices(local @ rot_z(yaw_rad).T + center)

    def plastic_state(self) -> np.ndarray:
        return self.data.plastic.copy()

    # --- grippers --------------------------------------------------------------------------------
    def gripper_pose(self, g: int) -> tuple[np.ndarray, np.ndarray]:
        mid = self.grip_mocap[g]
        return self.data.mocap_pos[mid].copy(), self.data.mocap_quat[mid].copy()

    def set_gripper(self, g: int, pos: np.ndarray, R: np.ndarray | None = None) -> None:
        mid = self.grip_mocap[g]
        self.data.mocap_pos[mid] = pos
        if R is not None:
            self.data.mocap_quat[mid] = quat_wxyz(R)

    def pinch(self, g: int, vertex_ids: np.ndarray) -> int:
        """Attach ``vertex_ids`` (at most PINCH_SLOTS, nearest first) rigidly to gripper ``g`` where they
        are now. Returns how many were attached. The gripper pose must already be set."""
        m, d = self.model, self.data
        self.release(g)
        mujoco.mj_forward(m, d)
        gp, gq = self.gripper_pose(g)
        Rg = np.zeros(9)
        mujoco.mju_quat2Mat(Rg, gq)
        Rg = Rg.reshape(3, 3)
        verts = self.vertices()
        ids = list(vertex_ids)[:PINCH_SLOTS]
        for k, v in enumerate(ids):
            e = self.eq_ids[g][k]
            m.eq_obj1id[e] = self.vert_body[v]
            m.eq_data[e, :3] = 0.0
            m.eq_data[e, 3:6] = Rg.T @ (verts[v] - gp)
            d.eq_active[e] = 1
        return len(ids)

    def release(self, g: int) -> None:
        for e in self.eq_ids[g]:
            self.data.eq_active[e] = 0

    # --- stepping --------------------------------------------------------------------------------
    def step(self, seconds: float) -> None:
        n = max(1, int(round(seconds / self.model.opt.timestep)))
        t = time.perf_counter()
        for _ in range(n):
            mujoco.mj_step(self.model, self.data)
        self.sim_time_s += n * self.model.opt.timestep
        self.wall_time_s += time.perf_counter() - t

    def move_grippers(self, targets: dict[int, tuple[np.ndarray, np.ndarray | None]], duration_s: float,
                      substep_s: float = 0.02) -> None:
        """Move grippers to ``targets`` {gripper: (pos, R or None)} over ``duration_s`` on a smooth
        (cosine) profile: positions linearly, rotations by blending the matrices and re-orthonormalising
        (adequate for the turns used here, under 180 deg)."""
        start = {}
        for g in targets:
            p, q = self.gripper_pose(g)
            R = np.zeros(9)
            mujoco.mju_quat2Mat(R, q)
            start[g] = (p, R.reshape(3, 3))
        n = max(1, int(round(duration_s / substep_s)))
        for i in range(1, n + 1):
            s = i / n
            s = 0.5 - 0.5 * np.cos(np.pi * s)  # smooth start and stop
            for g, (p1, R1) in targets.items():
                p0, R0 = start[g]
                R = None
                if R1 is not None:
                    u, _, vt = np.linalg.svd((1 - s) * R0 + s * R1)
                    R = u @ vt
                self.set_gripper(g, p0 + s * (np.asarray(p1) - p0), R)
            self.step(substep_s)

    def ok(self) -> bool:
        """False if the simulation blew up (NaN or bad accelerations)."""
        return simulation_ok(self.data)

    def settle(self, window_s: float, max_disp_m: float, mean_disp_m: float, max_s: float) -> bool:
        """Step in windows of ``window_s`` until, over one window, the 99th percentile of the vertex
        displacements is below ``max_disp_m`` and their mean below ``mean_disp_m``; False after ``max_s``
        of simulated time or if the simulation blew up. Displacement over a window, not instantaneous
        speed: contact chatter makes single vertices jitter at ~1-3 cm/s without going anywhere."""
        t, prev = 0.0, self.vertices()
        while t < max_s - 1e-9:
            self.step(window_s)
            t += window_s
            if not self.ok():
                return False
            cur = self.vertices()
            disp = np.linalg.norm(cur - prev, axis=1)
            prev = cur
            if np.quantile(disp, 0.99) < max_disp_m and disp.mean() < mean_disp_m:
                return True
        return False

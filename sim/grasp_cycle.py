"""One grasp replayed on a ``sim.world.World`` from the robot's end-effector trajectory, and its record.

``GraspCycle(world, attempt)``: ``close(T)`` at the first pose (the pinch rule over the clothes in the
bin), ``move(T, dt_s)`` for every following end-effector pose (the gripper follows with physics only
while something is held), ``open(return_outside, rng)`` releases, settles and returns the
``GraspRecord``: ``held`` (still attached after the gripper rose ``WorldParams.min_lift_m`` above the
close pose), ``dropped`` (slipped out), ``low_lift`` (still in the gripper, the arm rose less) or
``missed`` (nothing pinched). Poses in the sim world.

A miss touches the cloth (ours; ``World.touch``): the open fingers come down to where the pinch rule
stopped them, close, and stay in collision with the cloth while the gripper leaves, until it is
``clear_m`` (10 cm) from where it closed; then the world settles as after a release, and the record
says how far the cloth within 5 cm of the grasp moved (``moved_m``). Without it a miss never stepped the physics and the next
frame showed the scene exactly as before (a retry there is the same grasp again).

At the washer (``World.scene.kind == "washer"``, paper 001 sec. IV with the arm) the same cycle judges
the pull instead of the lift: ``held`` = the cloth left the door region (``World.door_fraction`` 0)
while still pinched, ``dropped`` = it slipped out (or was let go, ``released_by``) before that,
``low_lift`` = still in the gripper at the release but never out of the door region; ``pull_m`` is how
far the gripper came out along the door's normal while holding and ``in_basket`` the share of the cloth
that lies over the basket once settled.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from .world import PinchResult, World


@dataclass
class GraspRecord:
    """One grasp from close to settle."""

    attempt: int
    outcome: str                 # "held", "dropped", "missed", "low_lift"
    clothes: list                # cloths pinched
    cloth_names: list
    pinched_vertices: int
    attached_at_top: int         # vertices still attached at the highest point
    lift_m: float                # highest rise of the gripper above the close pose while attached
    slipped: int                 # vertices let go by the slip rule
    reason: str
    bin_cloth_names: list = field(default_factory=list)   # cloth types in the bin when the gripper closed
    removed: list = field(default_factory=list)    # clothes that left the bin at this release
    returned: list = field(default_factory=list)   # clothes put back into the bin
    in_bin: int = 0
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    settled: bool = True
    peak_pull_n: float = 0.0     # largest net pull on the gripper while attached (N)
    fold_height_m: float = 0.0   # the pinch rule's fold between the pads at the close
    scene: str = "bin"           # "bin" or "washer"
    left_door: bool = False      # washer: the cloth left the door region while pinched
    pull_m: float = 0.0          # washer: farthest the gripper came out along the door's normal while holding
    in_basket: float = 0.0       # washer: share of the cloth's vertices over the basket after the settle
    released_by: str = "gripper"  # "gripper" (opened), or "driver_lost" (the arm's driver went silent)
    touched: bool = False        # a miss whose fingers touched the cloth (World.touch)
    moved_m: float = 0.0         # a touched miss: largest displacement of the cloth within 5 cm of it, settled

    def to_json(self) -> str:
        return json.dumps({k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in self.__dict__.items()})


class GraspCycle:
    """Replays one grasp on a ``World``: ``close(T)`` at the first pose, ``move(T, dt)`` for every
    following end-effector pose, ``open(...)`` returns the ``GraspRecord``. Poses in the sim world."""

    def __init__(self, world: World, attempt: int, touch_misses: bool = True, clear_m: float = 0.10,
                 moved_radius_m: float = 0.05):
        """``touch_misses``: a miss's fingers touch the cloth (``World.touch``) until the gripper is
        ``clear_m`` from where it closed; ``moved_m`` of the record looks at the cloth within
        ``moved_radius_m`` of that point."""
        self.world, self.attempt = world, attempt
        self.moved_radius_m = moved_radius_m
        self.touch_misses, self.clear_m = touch_misses, clear_m
        self.touched = False
        self.before = np.zeros((0, 3))
        self.pinch: PinchResult | None = None
        self.bin_names: list = []
        self.z0 = 0.0
        self.top_rise_m = 0.0
        self.attached_at_top = 0
        self.t0_sim, self.t0_wall = world.sim_time_s, world.wall_time_s
        self.washer = world.scene.kind == "washer"
        self.left_door = False
        self.pull_m = 0.0
        self.p0 = np.zeros(3)

    def close(self, T: np.ndarray) -> PinchResult:
        w = self.world
        self.bin_names = sorted({w.specs[i].name for i in range(len(w.specs)) if w.in_bin[i]})
        self.before = w.vertices().copy()
        self.pinch = w.close(T)
        self.z0 = float(T[2, 3])
        self.p0 = np.asarray(T[:3, 3], float).copy()
        self.attached_at_top = len(self.world.attached)
        if len(self.pinch.vertex_ids) == 0 and self.touch_misses and w.in_bin.any():
            tip = self.pinch.tip_depth_m
            w.touch(T, tip if np.isfinite(tip) else w.gripper_geometry.max_insertion_m)
            self.touched = True
        return self.pinch

    def move(self, T: np.ndarray, dt_s: float) -> None:
        w = self.world
        if w.touching and np.linalg.norm(np.asarray(T[:3, 3]) - self.p0) > self.clear_m:
            w.untouch()        # a miss: the fingers are clear of the cloth again
        if w.attached or w.touching:
            w.follow(T, dt_s)
        else:   # nothing held or touched: the gripper's path does not matter to the cloth, no physics needed
            w.set_gripper(T)
        rise = float(w.gripper_pose()[2, 3]) - self.z0
        if self.washer:
            if w.attached:
                out = float((w.gripper_pose()[:3, 3] - self.p0) @ w.scene.T_world_object[:3, 0])
                self.pull_m = max(self.pull_m, out)
                self.top_rise_m = max(self.top_rise_m, rise)
                if not self.left_door and w.door_fraction() == 0.0:
                    self.left_door = True
                    self.attached_at_top = len(w.attached)
            return
        if w.attached and rise > self.top_rise_m:
            self.top_rise_m = rise
            self.attached_at_top = len(w.attached)

    def open(self, return_outside: bool, rng: np.random.Generator, released_by: str = "gripper") -> GraspRecord:
        """Release (``released_by``: ``gripper``, or ``driver_lost`` when the world let go because the
        arm's driver went silent), settle, and the record (module docstring)."""
        w = self.world
        p = self.pinch
        if self.washer:
            held = bool(p is not None and len(p.vertex_ids) and self.left_door)
        else:
            held = bool(p is not None and len(p.vertex_ids) and self.attached_at_top > 0
                        and self.top_rise_m >= w.params.min_lift_m)
        slipped = w.slipped > 0 or (released_by != "gripper" and not held)
        w.release()
        if w.touching:
            w.untouch()
        settled = w.settle() if (p is not None and len(p.vertex_ids)) or self.touched else True
        moved = 0.0
        if self.touched and len(self.before) == len(w.vertices()):
            near = w.in_bin[w.cloth_of] & (np.linalg.norm(self.before - self.p0, axis=1) <= self.moved_radius_m)
            d = np.linalg.norm(w.vertices() - self.before, axis=1)[near]
            moved = float(d.max()) if len(d) else 0.0
        in_basket = w.basket_fraction() if self.washer and w.in_bin.any() else 0.0
        removed, returned = w.after_release(return_outside, rng)
        if p is None or len(p.vertex_ids) == 0:
            outcome = "missed"
        else:   # not held: it slipped out, or it stayed in the gripper but the arm never rose min_lift_m
            outcome = "held" if held else ("dropped" if slipped else "low_lift")
        return GraspRecord(
            attempt=self.attempt, outcome=outcome, clothes=p.clothes if p else [],
            cloth_names=[w.specs[i].name for i in (p.clothes if p else [])],
            pinched_vertices=int(len(p.vertex_ids)) if p else 0, attached_at_top=int(self.attached_at_top),
            lift_m=round(self.top_rise_m, 3), slipped=int(w.slipped), peak_pull_n=round(w.peak_pull_n, 2), reason=p.reason if p else "no_close",
            fold_height_m=p.fold_height_m if p else 0.0,
            bin_cloth_names=self.bin_names, removed=removed, returned=returned, in_bin=int(w.in_bin.sum()),
            sim_time_s=round(w.sim_time_s - self.t0_sim, 2), wall_time_s=round(w.wall_time_s - self.t0_wall, 2),
            settled=bool(settled), scene=w.scene.kind, left_door=bool(self.left_door), pull_m=round(self.pull_m, 3),
            in_basket=round(in_basket, 3), released_by=released_by,
            touched=self.touched, moved_m=round(moved, 4))

"""The model point cloud P_O of the machine with the door open (paper 001 sec. IV-A: "computed offline"),
its reference plane (the machine's front face, sec. IV-B) and its door.

P_O is the machine as a camera sees it from the nominal recovery view (``geometry.nominal_camera_pose``),
ray cast with Open3D's ``RaycastingScene``. Choices (the paper gives none):

- the virtual camera has the pico flexx focal length but a wider image (``model_image_size``, 77 x 66 deg
  instead of 58 x 46 deg), so P_O holds the whole front face even when the real camera looks from the
  side: a scene point on the front must find its model counterpart for the difference map;
- the door is not in P_O: its opening angle changes between scenes (95-130 deg in the simulator), a
  door at the wrong angle misleads the registration and shows up in the difference map as a large
  "something in front of the machine". The model keeps the door's surface instead, sampled every
  ``model_voxel_m`` in its closed position (``door_points``), with its hinge axis; ``door_points_at``
  swings it open and ``estimate_door_angle`` finds the angle in a registered scene (1 deg steps);
- the points are kept in the washer frame, voxel-downsampled to ``model_voxel_m`` (5 mm: finer than the
  registration voxels, the difference map matches against it);
- the floor the machine stands on is part of the model (``floor_extent_m`` around the cabinet): the
  front face, the opening and the drum are symmetric under rotations about the door axis (by 15 deg for
  the 24-gon opening), and without the floor RANSAC + ICP often settled on a rotated copy (measured:
  3 of 20 synthetic frames right without the floor; docs/experiments/washer.md has the figures with it);
- the door axis (through the door centre along the front-face normal) is stored: registration tests
  rotations about it (see ``registration``);
- the reference plane is fitted (``geometry.planes.ransac_plane``: least squares over the RANSAC inliers) to
  P_O, oriented toward the camera, and stored with it. Transforming it with the registration result is
  the same as fitting it to the aligned model P_Ô each frame, and cheaper.

``python -m operators.washer.model`` regenerates ``operators/washer/model/washer_model.npz``.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import open3d as o3d

from geometry.camera import back_project, pinhole, transform_points
from geometry.planes import PlaneRansacParams, ransac_plane

from .geometry import WasherGeometry, door_mesh, nominal_camera_pose, render_depth, static_mesh

MODEL_PATH = Path(__file__).parent / "model" / "washer_model.npz"


@dataclass
class WasherModel:
    """P_O and what the difference map needs to know about it (all in the washer frame)."""

    points: np.ndarray            # (N, 3) float64
    plane: np.ndarray             # (4,) n.x + d = 0 of the front face, unit n toward the camera
    up: np.ndarray                # (3,) unit "up" of the machine (the floor is below)
    floor_height_m: float         # height of the floor along ``up`` (the floor plane is up.x = floor_height_m)
    drum_centre: np.ndarray       # (3,)
    door_axis: np.ndarray         # (3,) unit, the axis of the door opening (the front face normal)
    door_center: np.ndarray       # (3,)
    T_washer_camera_nominal: np.ndarray
    geometry: WasherGeometry
    voxel_m: float
    door_points: np.ndarray       # (D, 3) surface of the closed door
    hinge_point: np.ndarray       # (3,) on the door's hinge axis
    hinge_axis: np.ndarray        # (3,) unit; opening = rotation about it by a positive angle

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, points=self.points.astype(np.float32), plane=self.plane, up=self.up,
                            floor_height_m=self.floor_height_m, drum_centre=self.drum_centre,
                            door_axis=self.door_axis, door_center=self.door_center, T_washer_camera_nominal=self.T_washer_camera_nominal,
                            voxel_m=self.voxel_m, geometry=json.dumps(asdict(self.geometry)),
                            door_points=self.door_points.astype(np.float32), hinge_point=self.hinge_point,
                            hinge_axis=self.hinge_axis)
        return path

    @classmethod
    def load(cls, path: str | Path = MODEL_PATH) -> "WasherModel":
        z = np.load(path)
        return cls(points=z["points"].astype(np.float64), plane=z["plane"], up=z["up"],
                   floor_height_m=float(z["floor_height_m"]), drum_centre=z["drum_centre"], door_axis=z["door_axis"],
                   door_center=z["door_center"], T_washer_camera_nominal=z["T_washer_camera_nominal"],
                   geometry=WasherGeometry.from_dict(json.loads(str(z["geometry"]))), voxel_m=float(z["voxel_m"]),
                   door_points=z["door_points"].astype(np.float64), hinge_point=z["hinge_point"],
                   hinge_axis=z["hinge_axis"])

    def door_points_at(self, door_open_rad: float, points: np.ndarray | None = None) -> np.ndarray:
        """The door's surface points (or ``points`` of the closed door) open by ``door_open_rad`` (washer frame)."""
        from scipy.spatial.transform import Rotation

        R = Rotation.from_rotvec(self.hinge_axis * door_open_rad).as_matrix()
        return ((self.door_points if points is None else points) - self.hinge_point) @ R.T + self.hinge_point

    def door_search_points(self, cell_m: float = 0.02) -> np.ndarray:
        """The closed door's surface, one point per ``cell_m`` cube (the first in storage order); computed
        once per model (24 ms: it was a third of the door search's time per frame)."""
        cache = self.__dict__.setdefault("_door_search_points", {})
        if cell_m not in cache:
            keep = np.unique(np.floor(self.door_points / cell_m).astype(np.int64), axis=0, return_index=True)[1]
            cache[cell_m] = self.door_points[keep]
        return cache[cell_m]


def floor_mesh(g: WasherGeometry, floor_extent_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The floor (z = 0) from the back of the cabinet to ``floor_extent_m`` in front of and beside it."""
    e, w2 = floor_extent_m, g.width_m / 2
    v = np.array([[e, -w2 - e, 0], [e, w2 + e, 0], [-g.depth_m, w2 + e, 0], [-g.depth_m, -w2 - e, 0]], float)
    return v, np.array([[0, 1, 2], [0, 2, 3]], np.int32)


def build_model(g: WasherGeometry = WasherGeometry(), model_voxel_m: float = 0.005,
                model_image_size: tuple[int, int] = (320, 260), f_px: float = 200.0,
                floor_extent_m: float = 0.4) -> WasherModel:
    """Ray-cast P_O of machine ``g`` from its nominal view (see the module docstring for the choices)."""
    T_wc = nominal_camera_pose(g)
    w, h = model_image_size
    K = pinhole(w, h, f_px)
    depth, _ = render_depth([static_mesh(g), floor_mesh(g, floor_extent_m)], T_wc, K, w, h)
    pts = transform_points(T_wc, back_project(depth, K))
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts)).voxel_down_sample(model_voxel_m)
    pts = np.asarray(pc.points)
    # the front face: the largest plane above the floor
    plane = ransac_plane(pts[pts[:, 2] > 0.05], PlaneRansacParams(distance_m=0.005, iterations=500), np.random.default_rng(0)).plane
    if plane[:3] @ T_wc[:3, 3] + plane[3] < 0:  # toward the camera
        plane = -plane
    dv, df = door_mesh(g, 0.0)
    dm = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(dv), o3d.utility.Vector3iVector(df.astype(np.int32)))
    area = dm.get_surface_area()
    o3d.utility.random.seed(0)
    door = dm.sample_points_uniformly(int(4 * area / model_voxel_m ** 2)).voxel_down_sample(model_voxel_m)
    return WasherModel(points=pts, plane=plane, up=np.array([0.0, 0.0, 1.0]), floor_height_m=0.0,
                       drum_centre=g.drum_centre_m, door_axis=plane[:3].copy(), door_center=g.door_center_m,
                       T_washer_camera_nominal=T_wc, geometry=g, voxel_m=model_voxel_m,
                       door_points=np.asarray(door.points), hinge_point=g.hinge_point_m,
                       hinge_axis=np.array([0.0, 0.0, 1.0]))


def estimate_door_angle(scene_points_washer: np.ndarray, model: WasherModel,
                        range_rad: tuple[float, float] = (np.deg2rad(80), np.deg2rad(145)),
                        step_rad: float = np.deg2rad(1), distance_m: float = 0.01,
                        coarse_steps: int = 3) -> tuple[float, float]:
    """The door angle whose door surface has the most scene points (washer frame) within ``distance_m``,
    and that share of door points (0 when the door is out of view: the angle is then the middle of
    ``range_rad``). The door is subsampled to 2 cm for the search.

    Coarse to fine (choice, measured on 101 sim washer scenes: the exhaustive 1-deg search's angle on
    100, on the other an angle of equal share; with the subsample cached per model, 55-63 -> 14-17 ms
    per frame): every ``coarse_steps`` steps first, then each step within
    ``coarse_steps - 1`` of the best coarse angle. At ``distance_m`` 1 cm a door point at radius r
    stays matched over +-(0.01 / r) rad, 1.6 deg at the door's rim, 5.7 deg at 10 cm from the hinge,
    so a 3-deg grid does not step over the peak."""
    from scipy.spatial import cKDTree

    pts = np.asarray(scene_points_washer, np.float64)
    if len(pts) == 0:
        return float(np.mean(range_rad)), 0.0
    tree = cKDTree(pts)
    sub = model.door_search_points(0.02)
    angles = np.arange(range_rad[0], range_rad[1] + 1e-9, step_rad)
    shares: dict[int, float] = {}

    def share(i: int) -> float:
        if i not in shares:
            d, _ = tree.query(model.door_points_at(angles[i], sub), distance_upper_bound=distance_m)
            shares[i] = float(np.mean(np.isfinite(d)))
        return shares[i]

    c = max(1, int(coarse_steps))
    best = max(range(0, len(angles), c), key=lambda i: (share(i), -i))
    lo, hi = max(0, best - c + 1), min(len(angles) - 1, best + c - 1)
    best = max(range(lo, hi + 1), key=lambda i: (share(i), -i))
    if share(best) <= 0.0:
        return float(np.mean(range_rad)), 0.0
    return float(angles[best]), share(best)


_CACHE: dict = {}


def default_model() -> WasherModel:
    """The stored model of the nominal machine (loaded once per process)."""
    if "default" not in _CACHE:
        _CACHE["default"] = WasherModel.load(MODEL_PATH)
    return _CACHE["default"]


def main() -> None:
    m = build_model()
    path = m.save(MODEL_PATH)
    print(f"{path}: {len(m.points)} points, plane {np.round(m.plane, 4).tolist()}, {path.stat().st_size / 1024:.0f} KB")


if __name__ == "__main__":
    main()

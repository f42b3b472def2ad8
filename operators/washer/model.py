"""The model point cloud P_O of the machine with the door open (paper 001 sec. IV-A: "computed offline"),
and its reference plane (the machine's front face, sec. IV-B).

P_O is the machine as a camera sees it from the nominal recovery view (``geometry.nominal_camera_pose``),
ray cast with Open3D's ``RaycastingScene``. Choices (the paper gives none):

- the virtual camera has the pico flexx focal length but a wider image (``model_image_size``, 77 x 66 deg
  instead of 58 x 46 deg), so P_O holds the whole front face even when the real camera looks from the
  side: a scene point on the front must find its model counterpart for the difference map;
- the points are kept in the washer frame, voxel-downsampled to ``model_voxel_m`` (5 mm: finer than the
  registration voxels, the difference map matches against it);
- the floor the machine stands on is part of the model (``floor_extent_m`` around the cabinet): the
  front face, the opening and the drum are symmetric under rotations about the door axis (by 15 deg for
  the 24-gon opening), and without the floor RANSAC + ICP often settled on a rotated copy (measured:
  3 of 20 synthetic frames right without the floor; see the README figures with it);
- the door axis (through the door centre along the front-face normal) is stored: registration tests
  rotations about it (see ``registration``);
- the reference plane is fitted (least squares over the RANSAC inliers of Open3D ``segment_plane``) to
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

from .geometry import (PICOFLEXX_K, WasherGeometry, depth_to_points, nominal_camera_pose, pinhole,
                       render_depth, transform_points, washer_mesh)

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

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, points=self.points.astype(np.float32), plane=self.plane, up=self.up,
                            floor_height_m=self.floor_height_m, drum_centre=self.drum_centre,
                            door_axis=self.door_axis, door_center=self.door_center, T_washer_camera_nominal=self.T_washer_camera_nominal,
                            voxel_m=self.voxel_m, geometry=json.dumps(asdict(self.geometry)))
        return path

    @classmethod
    def load(cls, path: str | Path = MODEL_PATH) -> "WasherModel":
        z = np.load(path)
        return cls(points=z["points"].astype(np.float64), plane=z["plane"], up=z["up"],
                   floor_height_m=float(z["floor_height_m"]), drum_centre=z["drum_centre"], door_axis=z["door_axis"],
                   door_center=z["door_center"], T_washer_camera_nominal=z["T_washer_camera_nominal"],
                   geometry=WasherGeometry.from_dict(json.loads(str(z["geometry"]))), voxel_m=float(z["voxel_m"]))


def fit_plane(points: np.ndarray, distance_m: float = 0.005, seed: int = 0) -> np.ndarray:
    """Dominant plane (4,) of ``points``: RANSAC inliers of Open3D ``segment_plane`` (seeded), then least
    squares (the smallest principal axis of the inliers). Orientation is left to the caller."""
    o3d.utility.random.seed(seed)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    _, inl = pc.segment_plane(distance_m, 3, 500)
    q = np.asarray(points)[inl]
    c = q.mean(axis=0)
    n = np.linalg.svd(q - c, full_matrices=False)[2][2]
    return np.r_[n, -n @ c]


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
    depth, _ = render_depth([washer_mesh(g), floor_mesh(g, floor_extent_m)], T_wc, K, w, h)
    pts = transform_points(T_wc, depth_to_points(depth, K))
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts)).voxel_down_sample(model_voxel_m)
    pts = np.asarray(pc.points)
    plane = fit_plane(pts[pts[:, 2] > 0.05])  # the front face: the largest plane above the floor
    if plane[:3] @ T_wc[:3, 3] + plane[3] < 0:  # toward the camera
        plane = -plane
    return WasherModel(points=pts, plane=plane, up=np.array([0.0, 0.0, 1.0]), floor_height_m=0.0,
                       drum_centre=g.drum_centre_m, door_axis=plane[:3].copy(), door_center=g.door_center_m, T_washer_camera_nominal=T_wc,
                       geometry=g, voxel_m=model_voxel_m)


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

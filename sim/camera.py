"""Camera profiles (pinhole) and the randomised poses they take in each scene.

``picoflexx``: pmd CamBoard pico flexx ToF, 224 x 171 px, datasheet field of view 62 x 45 deg, range
0.1-4 m. We use square pixels f = 200 px (58.5 x 46.3 deg; a compromise between the
datasheet's horizontal and vertical FOV, which do not agree with square pixels), principal point at the
image centre. Eye-in-hand above the bin / in front of the washer door, as in paper 001.

``xtion``: ASUS Xtion PRO LIVE (PrimeSense structured light, same design as the Kinect v1), 640 x 480 px,
FOV 58 x 45 deg, f = 570 px (the usual Kinect/Xtion factory value), range 0.8-3.5 m, projector-camera
baseline 75 mm. Fixed above the table looking down, as in paper 000.

Poses (choices): picoflexx over a bin 0.45-0.65 m above the rim, 5 cm lateral jitter, looking at the
bin's bottom centre (+-5 cm) -> tilt under ~10 deg, image rotated -180..180 deg about the optical axis
(the wrist turns). Xtion 1.0-1.2 m above the table top, up to 10 cm lateral offset, then turned
about the point it looks at by 0-18 deg (``TABLE_TILT_RAD``) towards any azimuth, so the table is
not perpendicular to the optical axis: the real Kinect images of garments on a table of the CloPeMa
set show 2-16 deg (sim/README.md). Washer:
picoflexx 0.55-0.75 m in front of the door, 0.05-0.25 m above the door centre, looking 12 cm below it.

Wide bin scenes (``sim.scenes`` ``randomize="wide"``): 0.40-1.20 m above the rim (``WIDE_HEIGHT_M``),
the optical axis tilted 0-15 deg from straight down (``WIDE_TILT_RAD``) towards any azimuth, aimed at
the bin's bottom centre +-10 % of its size, image rotated -180..180 deg about the optical axis.
``camera_pose_values`` gives height above the rim, tilt and yaw of any pose over a bin (stored in
each scene's JSON, ``camera.pose``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from geometry.camera import look_at

from .geometry import rot_axis
from .scenes import Scene


@dataclass(frozen=True)
class CameraProfile:
    name: str
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    min_range_m: float
    max_range_m: float

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])


PROFILES = {
    "picoflexx": CameraProfile("picoflexx", 224, 171, 200.0, 200.0, 111.5, 85.0, 0.1, 4.0),
    "xtion": CameraProfile("xtion", 640, 480, 570.0, 570.0, 319.5, 239.5, 0.8, 3.5),
}

DEFAULT_PROFILE = {"bin": "picoflexx", "washer": "picoflexx", "table": "xtion"}
WIDE_HEIGHT_M = (0.40, 1.20)                  # camera above the bin rim
WIDE_TILT_RAD = (0.0, np.deg2rad(15.0))       # optical axis from straight down
TABLE_TILT_RAD = (0.0, np.deg2rad(18.0))      # xtion over a table: the table is not perpendicular to it


def camera_pose_values(scene: Scene, T_world_camera: np.ndarray) -> dict:
    """``height_above_rim_m`` (bin scenes; else above the scene's support), ``tilt_deg`` (optical
    axis from straight down), ``yaw_deg`` (azimuth of the image x axis in the world, -180..180)."""
    T = np.asarray(T_world_camera, float)
    ref = scene.drop_center_world[2] if scene.kind == "bin" else scene.support_z_m
    z = T[:3, 2]
    x = T[:3, 0]
    return {"height_above_rim_m": float(T[2, 3] - ref),
            "tilt_deg": float(np.degrees(np.arccos(np.clip(-z[2], -1.0, 1.0)))),
            "yaw_deg": float(np.degrees(np.arctan2(x[1], x[0])))}


def _wide_bin_pose(scene: Scene, rng: np.random.Generator) -> np.ndarray:
    T = scene.T_world_object
    size = np.asarray(scene.params["inner_size_m"], float)
    height = rng.uniform(*WIDE_HEIGHT_M)
    tilt = rng.uniform(*WIDE_TILT_RAD)
    azimuth = rng.uniform(-np.pi, np.pi)
    spin = rng.uniform(-np.pi, np.pi)
    jitter = T[:3, :2] @ (rng.uniform(-0.1, 0.1, 2) * size[:2])
    target = scene.camera_target_world + jitter
    drop = scene.drop_center_world[2] + height - target[2]        # eye above the target
    eye = target + np.r_[drop * np.tan(tilt) * np.array([np.cos(azimuth), np.sin(azimuth)]), drop]
    T_wc = look_at(eye, target, T[:3, 0])
    T_wc[:3, :3] = T_wc[:3, :3] @ rot_axis(np.array([0, 0, 1.0]), spin)
    return T_wc


def sample_camera_pose(scene: Scene, profile: CameraProfile, rng: np.random.Generator) -> np.ndarray:
    """``T_world_camera`` for ``profile`` in ``scene`` (see module docstring for the ranges)."""
    T = scene.T_world_object
    if scene.kind == "washer":
        x_out = T[:3, 0]
        door = scene.drop_center_world
        eye = door + x_out * rng.uniform(0.55, 0.75) + np.array([0, 0, rng.uniform(0.05, 0.25)])
        eye = eye + T[:3, 1] * rng.uniform(-0.08, 0.08)
        return look_at(eye, scene.camera_target_world, np.array([0, 0, 1.0]))
    if scene.kind == "bin" and scene.params.get("randomize") == "wide":
        return _wide_bin_pose(scene, rng)
    if scene.kind == "bin":
        rim = scene.drop_center_world
        height = rng.uniform(0.45, 0.65) if profile.name == "picoflexx" else rng.uniform(1.0, 1.2)
        eye = rim + np.r_[rng.uniform(-0.05, 0.05, 2), height]
        target = scene.camera_target_world + np.r_[rng.uniform(-0.05, 0.05, 2), 0.0]
    else:  # table
        top = scene.camera_target_world
        height = rng.uniform(1.0, 1.2) if profile.name == "xtion" else rng.uniform(0.45, 0.65)
        eye = top + np.r_[rng.uniform(-0.10, 0.10, 2), height]
        target = top + np.r_[rng.uniform(-0.05, 0.05, 2), 0.0]
    T_wc = look_at(eye, target, T[:3, 0])
    spin = rng.uniform(-np.pi, np.pi) if profile.name == "picoflexx" else rng.uniform(-0.2, 0.2)
    T_wc[:3, :3] = T_wc[:3, :3] @ rot_axis(np.array([0, 0, 1.0]), spin)
    if scene.kind == "table" and profile.name == "xtion":
        # drawn after every earlier draw: the untilted pose of a seed is the one it always had
        tilt, azimuth = rng.uniform(*TABLE_TILT_RAD), rng.uniform(-np.pi, np.pi)
        axis = np.array([np.cos(azimuth), np.sin(azimuth), 0.0])
        R = rot_axis(axis, tilt)
        T_wc[:3, :3] = R @ T_wc[:3, :3]
        T_wc[:3, 3] = target + R @ (T_wc[:3, 3] - target)
    return T_wc

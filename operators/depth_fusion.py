"""Depth frames of a static view fused into one: the per-pixel median over the frames since the scene
last changed. Shared by the perception nodes (wrinkles, washer).

A ToF camera streams 5-45 frames per second and a bin or a drum does not move between grasps, so the
range noise that is new in every frame (the ToF's temporal noise: photon shot noise, the pmd pico
flexx's "<= 1 % of distance" at 5 fps) averages out over frames; what is fixed for a static view
(multipath, mixed pixels at an occlusion edge, a per-pixel offset) does not, and the median keeps it.

* ``scene_changed(before, depth, change_m, share, noise_m)``: more than ``share`` of the pixels valid
  in both frames moved by more than ``max(change_m, 4 sqrt(2) noise_m)`` (the cloth was moved, the
  arm is in view). ``noise_m``: the frames' depth noise sigma, so that a far camera's noise alone is
  no change (two frames differ by sqrt(2) sigma per pixel).
* ``fuse_depth(frames)``: per-pixel median over the frames, NaN where no frame has data.
* ``StaticViewFusion(frames, change_m, share)``: the frames since the last change, at most ``frames``
  (this one included); ``add(depth, noise_m)`` returns the fused depth and the number of frames in it
  (``noise_m`` a sigma, or a function of the depth giving it, called only when there is an earlier
  frame to compare with).
"""

from __future__ import annotations

import warnings

import numpy as np


def scene_changed(before: np.ndarray, depth: np.ndarray, change_m: float, share: float,
                  noise_m: float = 0.0) -> bool:
    """Did the scene change between ``before`` and ``depth`` (module docstring)? Frames of another
    shape, or without a pixel valid in both, count as changed."""
    if np.shape(before) != np.shape(depth):
        return True
    both = np.isfinite(before) & np.isfinite(depth)
    n = int(np.count_nonzero(both))
    if n == 0:
        return True
    tol = max(float(change_m), 4.0 * np.sqrt(2.0) * float(noise_m))
    moved = np.abs(before[both] - depth[both]) > tol
    return int(np.count_nonzero(moved)) > share * n


def fuse_depth(frames) -> np.ndarray:
    """Per-pixel median (float32) over ``frames`` (equal-shape depth images, NaN = no data)."""
    frames = [np.asarray(f, dtype=np.float32) for f in frames]
    if len(frames) == 1:
        return frames[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)     # all-NaN pixels stay NaN
        return np.nanmedian(np.stack(frames), axis=0).astype(np.float32)


class StaticViewFusion:
    """The last frames of a static view (module docstring). ``frames`` <= 1: no fusion."""

    def __init__(self, frames: int, change_m: float = 0.05, share: float = 0.04):
        self.frames, self.change_m, self.share = int(frames), float(change_m), float(share)
        self.history: list = []

    def add(self, depth: np.ndarray, noise_m=0.0) -> tuple[np.ndarray, int]:
        """This frame fused with the earlier ones of the same view: (fused depth, frames used)."""
        depth = np.asarray(depth, dtype=np.float32)
        if self.frames <= 1:
            return depth, 1
        if self.history and scene_changed(self.history[-1], depth, self.change_m, self.share,
                                          noise_m(depth) if callable(noise_m) else noise_m):
            self.history = []
        self.history = (self.history + [depth])[-self.frames:]
        return fuse_depth(self.history), len(self.history)

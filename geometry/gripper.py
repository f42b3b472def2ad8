"""The parallel gripper: two flat finger pads, and which points lie between them along an approach.

Gripper frame (a grasp pose ``T``, 4x4): origin at the fingertip centre, x = sliding axis (along the
hem / wrinkle), y = the direction the jaws close along, z = approach direction. Each pad is
``pad_width_m`` along x, ``finger_thickness_m`` along y and ``pad_length_m`` along z back from the tip;
open, the inner pad faces are ``opening_m`` apart, centred on the origin. The gripper comes along +z
from ``approach_standoff_m`` behind the origin, the fingertips at most ``max_insertion_m`` beyond it.

A fold is pinched only if the fabric between the pads rises at least ``min_fold_height_m`` above the
fingertips (the pads' lower edges are rounded: material flush with the tips slides out beneath them
as the jaws close); the physics check (``sim.grasp``) and the wrinkle ranking (``operators.wrinkles.poses``)
both read it here.

The rules here work on points already in the gripper frame (``x, y, z`` arrays): the physics check
(``sim.grasp``) applies them to the cloth mesh, the washer recovery to the points the camera saw.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ParallelGripper:
    """Dimensions of the open gripper, metres."""

    opening_m: float = 0.04              # between the inner pad faces, open
    pad_width_m: float = 0.02            # pad extent along the sliding axis x
    pad_length_m: float = 0.03           # pad extent along the approach z, back from the fingertip
    finger_thickness_m: float = 0.008    # pad extent along the closing axis y
    max_insertion_m: float = 0.02        # the fingertips go at most this far beyond the pose origin
    approach_standoff_m: float = 0.3     # the approach starts this far behind the pose origin
    min_fold_height_m: float = 0.01      # fabric between the pads must rise this far above the fingertips

    @property
    def half_gap_m(self) -> float:
        return self.opening_m / 2

    def pad_footprint(self, nx: int = 5, ny: int = 3) -> np.ndarray:
        """(2 nx ny, 2) sample points (x, y) of both pads' footprints across the approach: ``nx`` along x
        over the pad width, ``ny`` across each pad's thickness; the -y pad first."""
        gx = np.linspace(-self.pad_width_m / 2, self.pad_width_m / 2, nx)
        gy = np.linspace(-self.finger_thickness_m / 2, self.finger_thickness_m / 2, ny)
        foot = []
        for side in (-1.0, 1.0):
            a, b = np.meshgrid(gx, side * (self.half_gap_m + self.finger_thickness_m / 2) + gy, indexing="ij")
            foot.append(np.column_stack([a.ravel(), b.ravel()]))
        return np.concatenate(foot)

    def in_gap(self, x: np.ndarray, y: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
        """Points across the approach in the column between the pads (x within the pad width widened by
        ``margin_m``, y within the opening)."""
        return (np.abs(x) <= self.pad_width_m / 2 + margin_m) & (np.abs(y) <= self.half_gap_m)

    def between_pads(self, x: np.ndarray, y: np.ndarray, z: np.ndarray, tip_m: float, margin_m: float = 0.0,
                     clearance_m: float = 0.0) -> np.ndarray:
        """Points between the pads with the fingertips at ``tip_m`` along the approach: in the gap
        (``in_gap``) and from ``clearance_m`` above the tips up to the pads' length above them."""
        return self.in_gap(x, y, margin_m) & (z <= tip_m - clearance_m) & (z >= tip_m - self.pad_length_m)

    def under_pad(self, x: np.ndarray, y: np.ndarray, side: float, margin_m: float = 0.0) -> np.ndarray:
        """Points across the approach under the pad on ``side`` (-1 or +1 along y), its footprint widened
        by ``margin_m`` on every side."""
        s = side * np.asarray(y)
        return ((np.abs(x) <= self.pad_width_m / 2 + margin_m) & (s >= self.half_gap_m - margin_m)
                & (s <= self.half_gap_m + self.finger_thickness_m + margin_m))

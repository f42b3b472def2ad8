"""Sensor noise models applied to a clean rendered depth image.

Both models are pure functions of the clean depth, per-pixel incidence angles and (structured light)
the projector-visibility mask, plus a seeded ``numpy`` generator.

Structured light (``xtion``; Kinect-v1 class, PrimeSense):
  Depth comes from the disparity ``d = f b / z`` between the projected speckle and a reference pattern.
  * Disparity noise: Gaussian, ``sigma_disparity_px = 0.07``. Error propagation gives a depth noise
    ``sigma_z = z^2 / (f b) * sigma_d`` growing with depth squared; with f = 570 px, b = 75 mm this is
    1.6 mm at 1 m and 4 cm at 5 m, matching Khoshelham & Elberink (2012, "Accuracy and resolution of
    Kinect depth data for indoor mapping applications", Sensors 12:1437): the random error grows
    quadratically with distance, from a few millimetres to about 4 cm at the 5 m maximum range.
  * Disparity quantisation to 1/8 px (``disparity_step_px``; Konolige & Mihelich 2011, "Technical
    description of Kinect calibration"), giving depth steps ``z^2 / (f b) / 8``: 2 mm at 1 m, 7 cm at
    5 m (Khoshelham & Elberink report 7 cm point spacing along depth at 5 m).
  * Shadow bands: a pixel whose surface point the projector (offset ``baseline_m`` along camera +x)
    cannot see gets no data; this makes the band of missing pixels beside every depth jump, on the side
    away from the projector.
  * Grazing angles: pixels are dropped with probability rising linearly from 0 at
    ``grazing_start_rad`` (60 deg) to 1 at ``grazing_end_rad`` (80 deg) between the viewing ray and
    the surface normal (the speckle is smeared beyond matching).
  * Range 0.8-3.5 m (Xtion PRO LIVE specification); outside: no data.

Time of flight (``picoflexx``; pmd CamBoard pico flexx):
  * Range noise: Gaussian along the ray, ``sigma = range_noise_fraction * range`` with 1 % (pmd pico
    flexx datasheet: depth resolution <= 1 % of distance at 0.5-4 m and 5 fps, <= 2 % at 0.1-1 m and
    45 fps; we take the 1 % bound as the standard deviation).
  * Flying pixels: a pixel whose 3x3 neighbourhood spans a depth jump over ``flying_jump_m`` (2 cm)
    sees both surfaces and measures a mixed range; with probability ``flying_probability`` (0.5) it
    gets ``r = a r_near + (1 - a) r_far``, ``a ~ U(0, 1)`` (the phase of a two-path return is close to
    the amplitude-weighted mean for small path differences). The probability is a choice; on real
    pico flexx images most edge pixels fly unless a flying-pixel filter is on.
  * Low amplitude: dropped with probability rising from 0 at 70 deg to 1 at 85 deg incidence (the
    returned amplitude falls with cos(incidence) and the camera's confidence filter removes them).
  * Range 0.1-4 m (datasheet); outside: no data.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage


@dataclass(frozen=True)
class StructuredLightParams:
    focal_px: float = 570.0
    baseline_m: float = 0.075
    sigma_disparity_px: float = 0.07
    disparity_step_px: float = 0.125
    grazing_start_rad: float = np.deg2rad(60.0)
    grazing_end_rad: float = np.deg2rad(80.0)
    min_range_m: float = 0.8
    max_range_m: float = 3.5


@dataclass(frozen=True)
class ToFParams:
    range_noise_fraction: float = 0.01
    flying_jump_m: float = 0.02
    flying_probability: float = 0.5
    grazing_start_rad: float = np.deg2rad(70.0)
    grazing_end_rad: float = np.deg2rad(85.0)
    min_range_m: float = 0.1
    max_range_m: float = 4.0


def _grazing_drop(incidence_rad: np.ndarray, start: float, end: float, rng: np.random.Generator) -> np.ndarray:
    p = np.clip((np.nan_to_num(incidence_rad, nan=0.0) - start) / (end - start), 0.0, 1.0)
    return rng.random(p.shape) < p


def structured_light(depth_m: np.ndarray, incidence_rad: np.ndarray, projector_visible: np.ndarray,
                     rng: np.random.Generator, p: StructuredLightParams = StructuredLightParams()) -> np.ndarray:
    """Noisy depth (float32, NaN = no data) from the clean ``depth_m`` (see module docstring)."""
    z = depth_m.astype(np.float64)
    fb = p.focal_px * p.baseline_m
    d = fb / z + rng.normal(0.0, p.sigma_disparity_px, z.shape)
    d = np.round(d / p.disparity_step_px) * p.disparity_step_px
    out = fb / d
    bad = ~np.isfinite(z) | ~projector_visible | (d <= 0)
    bad |= _grazing_drop(incidence_rad, p.grazing_start_rad, p.grazing_end_rad, rng)
    bad |= (out < p.min_range_m) | (out > p.max_range_m)
    out[bad] = np.nan
    return out.astype(np.float32)


def tof(depth_m: np.ndarray, ray_norm: np.ndarray, incidence_rad: np.ndarray, rng: np.random.Generator,
        p: ToFParams = ToFParams()) -> np.ndarray:
    """Noisy depth (float32, NaN = no data) from the clean ``depth_m``. ``ray_norm`` (H, W) is the length
    of the z = 1 pixel ray, so range = depth * ray_norm."""
    z = depth_m.astype(np.float64)
    r = z * ray_norm
    finite = np.isfinite(r)
    big = 1e3
    r_filled = np.where(finite, r, big)
    near = ndimage.minimum_filter(r_filled, size=3, mode="nearest")
    far = ndimage.maximum_filter(r_filled, size=3, mode="nearest")
    edge = finite & (far - near > p.flying_jump_m)
    fly = edge & (rng.random(r.shape) < p.flying_probability)
    a = rng.random(r.shape)
    far_valid = np.where(far >= big, r, far)  # next to no-data the far surface is unknown: keep r
    mixed = a * near + (1 - a) * far_valid
    r = np.where(fly, mixed, r)
    r = r + rng.normal(0.0, 1.0, r.shape) * p.range_noise_fraction * r
    bad = ~finite | _grazing_drop(incidence_rad, p.grazing_start_rad, p.grazing_end_rad, rng)
    bad |= (r < p.min_range_m) | (r > p.max_range_m)
    out = r / ray_norm
    out[bad] = np.nan
    return out.astype(np.float32)

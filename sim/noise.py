"""Sensor noise models applied to a clean rendered depth image.

Both models are pure functions of the clean depth, per-pixel incidence angles and (structured light)
the projector-visibility mask, plus a seeded ``numpy`` generator.

Structured light (``xtion``; Kinect-v1 class, PrimeSense):
  Depth comes from the disparity ``d = f b / z`` between the projected speckle and a reference pattern,
  found by correlating a window of pixels; every effect below is applied to the disparity.
  * Window matching (``window_px`` 5): the disparity of a pixel is that of its neighbourhood: the
    Gaussian-weighted mean (sigma ``window_px / 3``) where the window holds one surface (its
    disparities span less than ``window_jump_px``, 0.25 px = 6 mm at 1 m), the window's median where it
    straddles a jump (block matching picks one side: edges stay sharp but jagged, nothing flies). A
    single 2-4 mm cloth layer on the table is thus a step of about one quantisation level whose edge
    is spread over a few pixels, as on real Kinect images.
  * Disparity noise: Gaussian, ``sigma_disparity_px = 0.07`` in all, of which a part
    (``correlated_fraction`` 0.6 of the variance) is correlated over ``correlation_px`` (2 px,
    Gaussian) because neighbouring windows share pixels. Error propagation gives a depth noise
    ``sigma_z = z^2 / (f b) * sigma_d``: with f = 570 px, b = 75 mm this is 1.6 mm at 1 m and 4 cm at
    5 m, matching Khoshelham & Elberink (2012, "Accuracy and resolution of Kinect depth data for indoor
    mapping applications", Sensors 12:1437): the random error grows quadratically with distance, from
    a few millimetres to about 4 cm at the 5 m maximum range.
  * Low-frequency distortion (``distortion_disparity_px`` 0.05 px RMS, ~1.2 mm at 1 m, growing with
    z^2): a fixed smooth field of the device (drawn once from ``distortion_seed``), a sum of ``distortion_waves`` (6) plane waves with periods of
    0.5-2 image widths plus vertical bands (a column-only part, ``band_fraction`` 0.4 of the
    variance, periods 40-160 px). Smisek et al. (2011, "3D with Kinect", ICCV workshops) and Herrera
    et al. (2012, "Joint depth and color camera calibration with distortion correction", PAMI 34:2058)
    report such a fixed spatial pattern of the disparity error, a few mm at 1 m after calibration,
    with vertical stripes; on the real Kinect images of the CloPeMa garment set it is 0.95-1.2 mm RMS
    at 1.04-1.2 m (sim/README.md).
  * Disparity quantisation to 1/8 px (``disparity_step_px``; Konolige & Mihelich 2011, "Technical
    description of Kinect calibration"), giving depth steps ``z^2 / (f b) / 8``: 2.9 mm at 1 m, 7 cm
    at 5 m (Khoshelham & Elberink report 7 cm point spacing along depth at 5 m; the CloPeMa images have
    3-4 mm steps at 1.0-1.2 m).
  * Shadow bands: a pixel whose surface point the projector (offset ``baseline_m`` along camera +x)
    cannot see gets no data; this makes the band of missing pixels beside every depth jump, on the side
    away from the projector.
  * Grazing angles: pixels are dropped with probability rising linearly from 0 at
    ``grazing_start_rad`` (60 deg) to 1 at ``grazing_end_rad`` (80 deg) between the viewing ray and
    the surface normal (the speckle is smeared beyond matching).
  * Range 0.8-3.5 m (Xtion PRO LIVE specification); outside: no data.
  ``StructuredLightParams.ideal()`` switches the window, the correlation and the distortion off (the
  model before they were added: white disparity noise, quantisation, shadows, grazing dropouts).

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
  * What is new in each frame: every draw above comes from the one generator ``rng`` unless
    ``fixed_rng`` is given. For several frames of a static view (a fused estimate), pass a ``fixed_rng``
    seeded the same for every frame (a new generator each time) and a new ``rng`` stream per frame: then only the range noise is
    temporal (the datasheet's figure is the temporal noise, shot noise is new in every frame), while
    which edge pixels fly and how they mix, the low-amplitude dropouts and a per-pixel offset holding
    ``fixed_noise_fraction`` of the noise variance (0 by default: not modelled) stay with the view, as
    the geometry of a static scene (the two surfaces an edge pixel sees, the incidence) and the
    device's fixed-pattern error do on a real sensor. Multipath is not simulated at all.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy import ndimage


@dataclass(frozen=True)
class StructuredLightParams:
    focal_px: float = 570.0
    baseline_m: float = 0.075
    sigma_disparity_px: float = 0.05
    correlated_fraction: float = 0.95
    correlation_px: float = 4.0
    window_px: int = 5
    window_jump_px: float = 0.25
    distortion_disparity_px: float = 0.06
    distortion_waves: int = 6
    band_fraction: float = 0.4
    distortion_seed: int = 0
    disparity_step_px: float = 0.125
    grazing_start_rad: float = np.deg2rad(60.0)
    grazing_end_rad: float = np.deg2rad(80.0)
    min_range_m: float = 0.8
    max_range_m: float = 3.5

    @classmethod
    def ideal(cls) -> "StructuredLightParams":
        """White disparity noise and quantisation only (no window, correlation or distortion)."""
        return cls(correlated_fraction=0.0, window_px=0, distortion_disparity_px=0.0)


@dataclass(frozen=True)
class ToFParams:
    range_noise_fraction: float = 0.01
    flying_jump_m: float = 0.02
    flying_probability: float = 0.5
    grazing_start_rad: float = np.deg2rad(70.0)
    grazing_end_rad: float = np.deg2rad(85.0)
    min_range_m: float = 0.1
    max_range_m: float = 4.0
    fixed_noise_fraction: float = 0.0     # of the range-noise variance, fixed per view (``fixed_rng``)


def _grazing_drop(incidence_rad: np.ndarray, start: float, end: float, rng: np.random.Generator) -> np.ndarray:
    p = np.clip((np.nan_to_num(incidence_rad, nan=0.0) - start) / (end - start), 0.0, 1.0)
    return rng.random(p.shape) < p


def distortion_field(shape: tuple[int, int], rng: np.random.Generator, waves: int = 6,
                     band_fraction: float = 0.4) -> np.ndarray:
    """A smooth random field of unit RMS over an image of ``shape`` (H, W): ``waves`` plane waves
    (periods 0.5-2 image widths, any direction) plus vertical bands (column-only waves, periods
    40-160 px) holding ``band_fraction`` of the variance (module docstring)."""
    H, W = shape
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    smooth = np.zeros(shape)
    for _ in range(max(waves, 0)):
        period = rng.uniform(0.5, 2.0) * W
        a = rng.uniform(-np.pi, np.pi)
        smooth += np.cos(2 * np.pi * (u * np.cos(a) + v * np.sin(a)) / period + rng.uniform(-np.pi, np.pi))
    bands = np.zeros(W)
    for _ in range(4):
        bands += np.cos(2 * np.pi * np.arange(W) / rng.uniform(40, 160) + rng.uniform(-np.pi, np.pi))
    out = np.zeros(shape)
    if waves > 0:
        out += np.sqrt(1 - band_fraction) * smooth / max(np.std(smooth), 1e-12)
    out += np.sqrt(band_fraction) * (bands / max(np.std(bands), 1e-12))[None, :]
    return out / max(np.std(out), 1e-12)


@functools.lru_cache(maxsize=4)
def _device_field(shape: tuple[int, int], seed: int, waves: int, band_fraction: float) -> np.ndarray:
    f = distortion_field(shape, np.random.default_rng([seed, 77]), waves, band_fraction)
    f.setflags(write=False)
    return f


def _window_match(d: np.ndarray, p: StructuredLightParams) -> np.ndarray:
    """Disparity seen through the matching window (module docstring); ``d`` (H, W), NaN = none."""
    if p.window_px <= 1:
        return d
    fin = np.isfinite(d)
    d0 = np.where(fin, d, 0.0)
    s = p.window_px / 3.0
    w = ndimage.gaussian_filter(fin.astype(np.float64), s, truncate=1.5)
    mean = ndimage.gaussian_filter(d0, s, truncate=1.5) / np.maximum(w, 1e-9)
    hi = ndimage.maximum_filter(np.where(fin, d, -np.inf), p.window_px)
    lo = ndimage.minimum_filter(np.where(fin, d, np.inf), p.window_px)
    jump = ~(hi - lo < p.window_jump_px)                      # straddles a jump or missing data
    out = mean
    if jump.any():
        med = ndimage.median_filter(d0, p.window_px)          # missing data counts as disparity 0: edges erode
        out = np.where(jump, med, mean)
    return np.where(fin, out, np.nan)


def structured_light(depth_m: np.ndarray, incidence_rad: np.ndarray, projector_visible: np.ndarray,
                     rng: np.random.Generator, p: StructuredLightParams = StructuredLightParams()) -> np.ndarray:
    """Noisy depth (float32, NaN = no data) from the clean ``depth_m`` (see module docstring)."""
    z = depth_m.astype(np.float64)
    fb = p.focal_px * p.baseline_m
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.where(np.isfinite(z) & (z > 0), fb / z, np.nan)
    d = _window_match(d, p)
    white = rng.normal(0.0, 1.0, z.shape)
    noise = np.sqrt(1.0 - p.correlated_fraction) * white
    if p.correlated_fraction > 0:
        c = ndimage.gaussian_filter(rng.normal(0.0, 1.0, z.shape), p.correlation_px)
        noise += np.sqrt(p.correlated_fraction) * c / max(np.std(c), 1e-12)
    d = d + p.sigma_disparity_px * noise
    if p.distortion_disparity_px > 0:
        d = d + p.distortion_disparity_px * _device_field(z.shape, p.distortion_seed, p.distortion_waves,
                                                          p.band_fraction)
    d = np.round(d / p.disparity_step_px) * p.disparity_step_px
    with np.errstate(divide="ignore", invalid="ignore"):
        out = fb / d
    bad = ~np.isfinite(z) | ~np.isfinite(d) | ~projector_visible | (d <= 0)
    bad |= _grazing_drop(incidence_rad, p.grazing_start_rad, p.grazing_end_rad, rng)
    bad |= (out < p.min_range_m) | (out > p.max_range_m)
    out[bad] = np.nan
    return out.astype(np.float32)


def tof(depth_m: np.ndarray, ray_norm: np.ndarray, incidence_rad: np.ndarray, rng: np.random.Generator,
        p: ToFParams = ToFParams(), fixed_rng: np.random.Generator | None = None) -> np.ndarray:
    """Noisy depth (float32, NaN = no data) from the clean ``depth_m``. ``ray_norm`` (H, W) is the length
    of the z = 1 pixel ray, so range = depth * ray_norm. ``fixed_rng``: the stream of what stays with a
    static view (module docstring); None = ``rng`` (one frame: the same draws as without it)."""
    fixed = rng if fixed_rng is None else fixed_rng
    z = depth_m.astype(np.float64)
    r = z * ray_norm
    finite = np.isfinite(r)
    big = 1e3
    r_filled = np.where(finite, r, big)
    near = ndimage.minimum_filter(r_filled, size=3, mode="nearest")
    far = ndimage.maximum_filter(r_filled, size=3, mode="nearest")
    edge = finite & (far - near > p.flying_jump_m)
    fly = edge & (fixed.random(r.shape) < p.flying_probability)
    a = fixed.random(r.shape)
    far_valid = np.where(far >= big, r, far)  # next to no-data the far surface is unknown: keep r
    mixed = a * near + (1 - a) * far_valid
    r = np.where(fly, mixed, r)
    f = float(np.clip(p.fixed_noise_fraction, 0.0, 1.0))
    unit = rng.normal(0.0, 1.0, r.shape)
    if f > 0:
        unit = np.sqrt(1.0 - f) * unit + np.sqrt(f) * fixed.normal(0.0, 1.0, r.shape)
    r = r + unit * p.range_noise_fraction * r
    bad = ~finite | _grazing_drop(incidence_rad, p.grazing_start_rad, p.grazing_end_rad, fixed)
    bad |= (r < p.min_range_m) | (r > p.max_range_m)
    out = r / ray_norm
    out[bad] = np.nan
    return out.astype(np.float32)

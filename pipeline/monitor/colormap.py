"""Colour maps for score maps (entropy, likelihood) and other float images without a unit.

Rerun 0.41 colour-maps ``DepthImage`` only; a score map is not a depth (it must not be
back-projected in 3D), so the monitor colours it itself and logs an RGB ``Image``.
"""

from __future__ import annotations

import numpy as np

# Viridis sampled at 0, 1/8, ..., 1 (sRGB, 0..255); linear interpolation between samples is within
# a few levels of the full 256-entry table, which is plenty for a live view.
_VIRIDIS_KNOTS = np.array([
    [68, 1, 84], [71, 45, 123], [59, 82, 139], [44, 114, 142], [33, 145, 140],
    [39, 173, 129], [92, 200, 99], [170, 220, 50], [253, 231, 37]], dtype=np.float32)


def _lut(knots: np.ndarray, n: int = 256) -> np.ndarray:
    x = np.linspace(0.0, 1.0, len(knots))
    t = np.linspace(0.0, 1.0, n)
    return np.stack([np.interp(t, x, knots[:, c]) for c in range(3)], axis=1).round().astype(np.uint8)


VIRIDIS = _lut(_VIRIDIS_KNOTS)
NO_DATA_RGB = np.array([0, 0, 0], dtype=np.uint8)


def score_range(values: np.ndarray) -> tuple[float, float]:
    """(low, high) of the finite values; (0, 1) when there are none. Per-frame range: a score map's
    scale (entropy in nats, likelihood in 0..1) differs per operator; the monitor writes the range
    beside the image (``<entity>/range``)."""
    v = np.asarray(values, dtype=np.float32)
    finite = np.isfinite(v)
    if not finite.any():
        return 0.0, 1.0
    lo = float(np.min(v, where=finite, initial=np.inf))
    hi = float(np.max(v, where=finite, initial=-np.inf))
    return (lo, hi if hi > lo else lo + 1.0)


def colorize(values: np.ndarray, value_range: tuple[float, float] | None = None) -> np.ndarray:
    """(H, W) float -> (H, W, 3) uint8 viridis; NaN / inf (no data) black."""
    v = np.asarray(values, dtype=np.float32)
    lo, hi = value_range if value_range is not None else score_range(v)
    t = np.subtract(v, np.float32(lo), dtype=np.float32)
    t *= np.float32(255.0 / (hi - lo))
    finite = np.isfinite(t)
    t[~finite] = 0.0
    np.clip(t, 0.0, 255.0, out=t)
    rgb = VIRIDIS[t.astype(np.uint8)]
    rgb[~finite] = NO_DATA_RGB
    return rgb

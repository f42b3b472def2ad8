"""Real against simulated structured-light depth of cloth on a table (``laundry eval sensor``).

The same statistics of every depth image, real (16-bit PNG, millimetres, 0 = no data) or simulated
(``scene_XXXXX.npz`` of ``laundry sim generate --scene table``), without intrinsics (the real images
come without them):

- the table: a plane in inverse depth, ``1/z = a u + b v + c``, which is exact for a plane seen by a
  pinhole camera whatever its intrinsics, fitted by trimmed least squares (the 60 % of pixels closest
  to it, 6 rounds), then refitted on the table alone (pixels within 15 mm of it and away from the
  cloth); ``tilt_proxy`` = ``|grad(1/z)| / (1/z)`` at the image centre times 570 px, ~tan(tilt) for a
  Kinect-class focal length;
- ``plane_rms_mm``: RMS of the table's residual to its plane; ``lowfreq_rms_mm``: RMS of that residual
  smoothed by a Gaussian of 15 px (the low-frequency distortion); ``highfreq_rms_mm``: RMS of what is
  left (noise and quantisation);
- ``step_mm_at_1m``: median gap between adjacent distinct depth values on the table, divided by
  ``z^2`` (the disparity quantisation step seen in depth, reported at 1 m); ``change_rate``: share of
  horizontally adjacent table pixels whose values differ (the texture of the quantisation bands);
- the cloth: pixels whose residual, smoothed by a Gaussian of 3 px, is more than 1.5 mm above the
  table, opened 5x5 and kept as components of at least 2000 px; ``edge_mm``: median height above the
  plane of cloth pixels 2-6 px inside the cloth's outline minus that of table pixels 2-6 px outside it
  (a single layer along most of the outline), ``edge_cnr``: ``edge_mm / highfreq_rms_mm``;
  ``missing_pct``: pixels without data inside the image's valid frame.

Real data: the CloPeMa garment dataset's example images (Kinect, garments spread on a table at
1.0-1.3 m; BSD-3-Clause, https://github.com/CloPeMa/garment_dataset, ``example/cloD*.png``), fetched by
:func:`fetch_clopema` (``git clone``); nothing of it is in this repository.

Run: ``laundry eval sensor --data SIMDIR --real DIR`` (``DIR``: a folder searched for ``cloD*.png``,
``--real-glob``); ``python -m evaluation.sim.sensor ...`` before the entry point is installed.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
from scipy import ndimage

CLOPEMA_URL = "https://github.com/CloPeMa/garment_dataset"
COMMON = ("data",)


def fetch_clopema(dest: str | Path) -> Path:
    """Clone the CloPeMa garment dataset's repository (three Kinect depth images in ``example/``)
    into ``dest`` unless it is there; returns the folder of the images."""
    dest = Path(dest)
    if not (dest / "example").is_dir():
        subprocess.run(["git", "clone", "--depth", "1", CLOPEMA_URL, str(dest)], check=True)
    return dest / "example"


def _inverse_plane(z: np.ndarray, mask: np.ndarray, rounds: int = 6, keep: float = 0.6) -> tuple[np.ndarray, np.ndarray]:
    """Plane ``1/z = a u + b v + c`` by trimmed least squares on ``mask``: (plane depth (H, W), coefficients)."""
    H, W = z.shape
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    m = mask.copy()
    c = np.zeros(3)
    for _ in range(rounds):
        A = np.c_[u[m], v[m], np.ones(int(m.sum()))]
        c, *_ = np.linalg.lstsq(A, 1.0 / z[m], rcond=None)
        zp = 1.0 / (c[0] * u + c[1] * v + c[2])
        r = np.abs(z - zp)
        if keep < 1.0:
            m = mask & (r <= np.quantile(r[mask], keep))
    return 1.0 / (c[0] * u + c[1] * v + c[2]), c


def _smooth(x: np.ndarray, mask: np.ndarray, sigma: float) -> np.ndarray:
    w = ndimage.gaussian_filter(mask.astype(np.float64), sigma)
    return ndimage.gaussian_filter(np.where(mask, x, 0.0), sigma) / np.maximum(w, 1e-9)


def reference_cloth_mask(depth_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(cloth, near-plane pixels, residual mm) of one depth image: the cloth as this module finds it
    (module docstring), independent of the hem extraction's own mask; a reference for real images,
    which have no ground truth."""
    z = np.asarray(depth_m, np.float64)
    valid = np.isfinite(z) & (z > 0)
    zn = np.where(valid, z, np.nan)
    zp, _ = _inverse_plane(zn, valid)
    r = (zn - zp) * 1e3
    near = valid & (np.abs(r) < 15.0)
    up = _smooth(-r, near, 3.0)
    cloth = near & (up > 1.5)
    cloth = ndimage.binary_opening(cloth, np.ones((5, 5), bool))
    lab, n = ndimage.label(cloth)
    if n:
        sizes = ndimage.sum(np.ones_like(lab), lab, np.arange(1, n + 1))
        cloth = np.isin(lab, 1 + np.nonzero(sizes >= 2000)[0])
    return cloth, near, r


def depth_statistics(depth_m: np.ndarray) -> dict:
    """The statistics of one depth image (module docstring); ``depth_m`` (H, W) metres, NaN or 0 = none."""
    z = np.asarray(depth_m, np.float64)
    valid = np.isfinite(z) & (z > 0)
    rows, cols = np.nonzero(valid.any(axis=1))[0], np.nonzero(valid.any(axis=0))[0]
    frame = np.zeros_like(valid)
    frame[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1] = True
    zn = np.where(valid, z, np.nan)
    cloth, near, _ = reference_cloth_mask(z)
    table = near & ~ndimage.binary_dilation(cloth, iterations=8)
    zp, c = _inverse_plane(zn, table, rounds=3, keep=0.98)
    r = (zn - zp) * 1e3
    table &= np.abs(r) < 15.0
    lo = _smooth(r, table, 15.0)
    hi = r - lo
    zt = z[table]
    vals = np.unique(np.round(zt * 1e4) / 1e4)                              # 0.1 mm bins
    zmed = float(np.median(zt))
    band = vals[np.abs(vals - zmed) < 0.05]
    gaps, mids = np.diff(band), 0.5 * (band[1:] + band[:-1])
    ok = gaps > 0.0005                                                   # distinct levels, not float jitter
    step = float(np.median(gaps[ok] / mids[ok] ** 2)) if ok.any() else np.nan
    pair = table[:, 1:] & table[:, :-1]
    change = float(np.mean(np.abs(z[:, 1:] - z[:, :-1])[pair] > 1e-5)) if pair.any() else np.nan
    H, W = z.shape
    grad = np.hypot(c[0], c[1]) / max(c[0] * W / 2 + c[1] * H / 2 + c[2], 1e-12)
    out = {"depth_m": round(zmed, 3), "tilt_proxy": round(float(grad * 570.0), 3),
           "plane_rms_mm": float(np.sqrt(np.mean(r[table] ** 2))),
           "lowfreq_rms_mm": float(np.sqrt(np.mean(lo[table] ** 2))),
           "highfreq_rms_mm": float(np.sqrt(np.mean(hi[table] ** 2))),
           "step_mm_at_1m": step * 1e3, "change_rate": change,
           "missing_pct": 100.0 * float(np.mean(~valid[frame])), "cloth_pct": 100.0 * float(np.mean(cloth[frame]))}
    if cloth.any():
        d_in = ndimage.distance_transform_edt(cloth)
        d_out = ndimage.distance_transform_edt(~cloth)
        inner = cloth & (d_in >= 2) & (d_in <= 6) & valid
        outer = near & ~cloth & (d_out >= 2) & (d_out <= 6)
        if inner.any() and outer.any():
            out["edge_mm"] = float(np.median(-r[inner]) - np.median(-r[outer]))
            out["edge_cnr"] = out["edge_mm"] / max(out["highfreq_rms_mm"], 1e-9)
    return out


def _real_images(folder: str | Path, pattern: str) -> list[tuple[str, np.ndarray]]:
    from PIL import Image

    out = []
    for p in sorted(Path(folder).rglob(pattern)):
        a = np.asarray(Image.open(p)).astype(np.float64)
        if a.ndim != 2:
            raise ValueError(f"{p}: expected a single-channel 16-bit depth PNG (mm), got shape {a.shape}")
        out.append((str(p), np.where(a > 0, a / 1e3, np.nan)))
    return out


def _sim_images(folder: str | Path, max_scenes: int | None) -> list[tuple[str, np.ndarray]]:
    from sim.dataset import iter_scenes

    out = []
    for path, arrays, meta in iter_scenes(folder):
        if meta.get("scene") != "table":
            continue
        d = np.asarray(arrays["depth_m"], np.float64)
        out.append((str(path), np.round(d * 1e3) / 1e3))             # millimetres, as a Kinect driver gives
        if max_scenes and len(out) >= max_scenes:
            break
    return out


FIELDS = ("depth_m", "tilt_proxy", "plane_rms_mm", "lowfreq_rms_mm", "highfreq_rms_mm", "step_mm_at_1m",
          "change_rate", "edge_mm", "edge_cnr", "missing_pct", "cloth_pct")


def summarise(stats: list[dict]) -> dict:
    """Median and range of each field over images."""
    out = {"images": len(stats)}
    for f in FIELDS:
        v = np.array([s[f] for s in stats if f in s and np.isfinite(s[f])], float)
        if len(v):
            out[f] = [round(float(np.median(v)), 3), round(float(v.min()), 3), round(float(v.max()), 3)]
    return out


def add_arguments(ap) -> None:
    ap.add_argument("--real", default=None, metavar="DIR",
                    help=f"folder of real 16-bit depth PNGs in mm (e.g. a clone of {CLOPEMA_URL})")
    ap.add_argument("--real-glob", default="cloD*.png", help="file pattern of the real images (default %(default)s)")
    ap.add_argument("--max-scenes", type=int, default=20, help="simulated scenes read at most (default %(default)s)")
    ap.add_argument("--fetch", default=None, metavar="DIR", help=f"git clone {CLOPEMA_URL} into DIR first and use it")


def run(a) -> dict:
    rows = []
    real_dir = fetch_clopema(a.fetch) if a.fetch else a.real
    if real_dir:
        per = [dict(depth_statistics(d), image=Path(p).name) for p, d in _real_images(real_dir, a.real_glob)]
        if not per:
            raise SystemExit(f"laundry eval sensor: no {a.real_glob} under {real_dir}")
        rows.append({"source": "real", **summarise(per), "per_image": per})
    for folder in a.data or []:
        per = [dict(depth_statistics(d), image=Path(p).name) for p, d in _sim_images(folder, a.max_scenes)]
        if not per:
            raise SystemExit(f"laundry eval sensor: no table scenes under {folder}")
        rows.append({"source": f"sim {folder}", **summarise(per), "per_image": per})
    return {"rows": rows}


def format_table(result: dict) -> str:
    head = f"{'figure (median [min, max])':<22}" + "".join(f"{r['source'][-28:]:>30}" for r in result["rows"])
    lines = [head]
    for f in ("images",) + FIELDS:
        cells = []
        for r in result["rows"]:
            v = r.get(f, "-")
            cells.append(f"{v:>30}" if not isinstance(v, list) else f"{v[0]:>10.2f} [{v[1]:.2f}, {v[2]:.2f}]".rjust(30))
        lines.append(f"{f:<22}" + "".join(cells))
    return "\n".join(lines)


if __name__ == "__main__":
    import sys

    from pipeline.measure import execute

    raise SystemExit(execute("eval", "sensor", sys.modules[__name__], sys.argv[1:]))

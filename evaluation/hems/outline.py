"""Share of hem elements on the cloth's outline (issue figure: >= 70 % within 3 cm).

Ground truth from the simulated scene (``cloth_mask``, ``uv``, ``depth_clean_m``, ``K``): the
outline is every cloth pixel with a 4-neighbour that is not cloth (the projected outline, which
includes the crease of every fold that ends at the outline), plus every cloth pixel whose material
point (``uv`` times the cloth's size) is more than ``jump_m`` from a 4-neighbour's (the free edge
of a flap or folded half lying on the cloth). An element's distance to it is the image distance in
pixels times ``z / fx`` at the element (lateral metres at its depth).

``chance`` is the same share for every cloth pixel (a random point on the cloth).

Run: ``python -m evaluation.hems.outline --data DIR [--variants ...]`` (a table per extraction
variant, side by side); ``laundry eval hems`` reports ``outline_share_pct``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy import ndimage


@dataclass(frozen=True)
class OutlineParams:
    radius_m: float = 0.03
    """An element within this lateral distance of the outline counts (the issue's 3 cm)."""
    jump_m: float = 0.03
    """A material jump larger than this between neighbouring pixels is a flap's free edge."""


def outline_mask(scene: dict, size_m, p: OutlineParams = OutlineParams()) -> np.ndarray:
    """(H, W) bool: the ground-truth outline pixels of a simulated scene (module docstring)."""
    cloth = np.asarray(scene["cloth_mask"], bool)
    edge = cloth & ~ndimage.binary_erosion(cloth, border_value=1)
    uv = np.asarray(scene["uv"], np.float64) * np.asarray(size_m, float)[None, None, :2]
    for axis in (0, 1):
        a = np.take(uv, np.arange(uv.shape[axis] - 1), axis=axis)
        b = np.take(uv, np.arange(1, uv.shape[axis]), axis=axis)
        with np.errstate(invalid="ignore"):
            jump = np.linalg.norm(a - b, axis=-1) > p.jump_m
        both = np.take(cloth, np.arange(cloth.shape[axis] - 1), axis=axis) & \
            np.take(cloth, np.arange(1, cloth.shape[axis]), axis=axis) & jump
        pad = [(0, 0), (0, 0)]
        pad[axis] = (0, 1)
        edge |= np.pad(both, pad)
        pad[axis] = (1, 0)
        edge |= np.pad(both, pad)
    return edge


def outline_distance_m(scene: dict, size_m, p: OutlineParams = OutlineParams()) -> np.ndarray:
    """(H, W) lateral distance in metres from every pixel to the outline (inf without cloth)."""
    edge = outline_mask(scene, size_m, p)
    if not edge.any():
        return np.full(edge.shape, np.inf)
    d_px = ndimage.distance_transform_edt(~edge)
    z = np.asarray(scene.get("depth_clean_m", scene["depth_m"]), np.float64)
    zmed = float(np.nanmedian(z[np.asarray(scene["cloth_mask"], bool)]))
    z = np.where(np.isfinite(z), z, zmed)
    return d_px * z / float(np.asarray(scene["K"])[0, 0])


def element_outline_share(scene: dict, pixels: np.ndarray, size_m, p: OutlineParams = OutlineParams()) -> tuple[int, int]:
    """(elements within ``radius_m`` of the outline, elements) for element ``pixels`` (N, 2) (u, v)."""
    pixels = np.asarray(pixels, int).reshape(-1, 2)
    if len(pixels) == 0:
        return 0, 0
    d = outline_distance_m(scene, size_m, p)[pixels[:, 1], pixels[:, 0]]
    return int(np.sum(d <= p.radius_m)), len(pixels)


def chance_share(scene: dict, size_m, p: OutlineParams = OutlineParams()) -> tuple[int, int]:
    """(cloth pixels within ``radius_m`` of the outline, cloth pixels)."""
    cloth = np.asarray(scene["cloth_mask"], bool)
    d = outline_distance_m(scene, size_m, p)[cloth]
    return int(np.sum(d <= p.radius_m)), int(cloth.sum())


def share_over(data_dir, params=None, p: OutlineParams = OutlineParams()) -> dict:
    """Hem-element extraction over every scene of ``data_dir``: the pooled share on the outline,
    its median over scenes, elements per scene, the chance share, and extraction seconds."""
    import time

    from operators.hems.database import LabelParams, cloth_size_m, load_scene, scene_paths
    from operators.hems.elements import extract_hem_elements
    from operators.hems.params import HemParams

    hp = params or HemParams()
    on = tot = c_on = c_tot = 0
    per, counts, secs = [], [], []
    for path in scene_paths(data_dir):
        sc = load_scene(path)
        if "cloth_mask" not in sc or not np.asarray(sc["cloth_mask"]).any():
            continue
        size = cloth_size_m(sc, LabelParams())
        t0 = time.process_time()
        el = extract_hem_elements(sc["depth_m"], sc["K"], hp)
        secs.append(time.process_time() - t0)
        a, b = element_outline_share(sc, el.pixels, size, p)
        c, d = chance_share(sc, size, p)
        on, tot, c_on, c_tot = on + a, tot + b, c_on + c, c_tot + d
        per.append(100.0 * a / b if b else 0.0)
        counts.append(b)
    return {"scenes": len(per), "outline_share_pct": 100.0 * on / max(tot, 1),
            "median_scene_pct": float(np.median(per)) if per else 0.0,
            "min_scene_pct": float(np.min(per)) if per else 0.0,
            "elements_per_scene": float(np.median(counts)) if counts else 0.0,
            "chance_pct": 100.0 * c_on / max(c_tot, 1), "cpu_s_per_image": float(np.median(secs)) if secs else 0.0}


def real_share(folder, params=None, pattern: str = "cloD*.png", focal_px: float = 570.0,
               p: OutlineParams = OutlineParams()) -> dict:
    """Real 16-bit depth PNGs (mm) without ground truth: the share of hem elements within
    ``radius_m`` of the outline of ``evaluation.sim.sensor.reference_cloth_mask`` (a cloth detector
    independent of the extraction's, 3 px smoothing, 1.5 mm above the table; fine on 4-5 mm garment
    edges, not a ground truth).  ``focal_px``: the Kinect's nominal focal length, principal point
    at the centre (the images come without intrinsics)."""
    from PIL import Image

    from evaluation.sim.sensor import reference_cloth_mask
    from operators.hems.elements import extract_hem_elements
    from operators.hems.params import HemParams

    rows = []
    for f in sorted(Path(folder).rglob(pattern)):
        a = np.asarray(Image.open(f)).astype(np.float32)
        d = np.where(a > 0, a / 1e3, np.nan).astype(np.float32)
        H, W = d.shape
        K = np.array([[focal_px, 0, (W - 1) / 2], [0, focal_px, (H - 1) / 2], [0, 0, 1.0]])
        cloth, _, _ = reference_cloth_mask(d)
        el = extract_hem_elements(d, K, params or HemParams())
        edge = cloth & ~ndimage.binary_erosion(cloth, border_value=1)
        dist = ndimage.distance_transform_edt(~edge) * np.nan_to_num(d, nan=float(np.nanmedian(d))) / focal_px
        near = dist[el.pixels[:, 1], el.pixels[:, 0]] <= p.radius_m if len(el) else np.zeros(0, bool)
        chance = float(np.mean(dist[cloth] <= p.radius_m)) if cloth.any() else 0.0
        rows.append({"image": f.name, "elements": len(el), "outline_share_pct": 100.0 * float(np.mean(near)) if len(el) else 0.0,
                     "chance_pct": 100.0 * chance})
    return {"images": rows, "outline_share_pct": float(np.median([r["outline_share_pct"] for r in rows])) if rows else 0.0}


if __name__ == "__main__":
    import argparse

    from operators.hems.params import HemParams

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", nargs="*", default=[])
    ap.add_argument("--real", default=None, help="folder of real 16-bit depth PNGs (mm), e.g. CloPeMa's example/")
    ap.add_argument("--variants", nargs="*", default=["default"],
                    help="HemParams overrides as JSON objects, or 'default'")
    a = ap.parse_args()
    for folder in a.data:
        for v in a.variants:
            hp = HemParams() if v == "default" else replace(HemParams(), **json.loads(v))
            r = share_over(folder, hp)
            print(json.dumps({"data": str(Path(folder).name), "variant": v, **{k: round(x, 3) if isinstance(x, float) else x for k, x in r.items()}}), flush=True)
    if a.real:
        for v in a.variants:
            hp = HemParams() if v == "default" else replace(HemParams(), **json.loads(v))
            print(json.dumps({"data": "real", "variant": v, **real_share(a.real, hp)}, default=float), flush=True)

"""More evaluation images per settled towel: re-render stored sim scenes from other camera poses.

A table scene costs 10-250 s of physics (settling) but 0.5-3 s to render, so the ``>= 500 images``
of issue 8 are made as ``views`` camera poses per settled towel: each view draws a new xtion pose
with the simulator's own pose sampler (``sim.camera.sample_camera_pose``, 1.0-1.2 m above the
table, up to 10 cm lateral offset, +-0.2 rad about the optical axis) and new sensor noise, and
recomputes the ground truth (corners, ``uv``, masks) with the simulator's ``render_frame``.

Files: ``<out>/<prefix><scene stem>_v<NN>.npz`` + ``.json`` (the sidecar of the source scene plus
``"source_scene"`` = the source stem and ``"view"`` = NN); view 0 is the source image itself
(copied).  The mesh is the settled one, so ``sim.grasp.check_grasp`` runs on every view.

Because views of one towel share its shape, the evaluation leaves one *scene* out (all views of
the query's towel leave the learning set; ``evaluate.scene_group``).

Run: ``python -m evaluation.hems.views SRC_DIR OUT_DIR --views 10``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

import numpy as np


def render_views(src_npz, out_dir, views: int, prefix: str = "") -> list[Path]:
    """Write ``views`` images (view 0 = the source) of the settled scene ``src_npz``; existing
    view files are kept; ``prefix`` keeps stems of several source folders apart.  Returns the npz
    paths."""
    from sim.camera import sample_camera_pose
    from sim.dataset import render_frame, sample_from_file, save_sample_as

    src = Path(src_npz)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths, sample = [], None
    for v in range(views):
        name = prefix + src.stem
        stem = out / f"{name}_v{v:02d}"
        npz = stem.with_name(stem.name + ".npz")
        paths.append(npz)
        if npz.exists():
            continue
        if v == 0:
            shutil.copyfile(src, npz)
            meta = json.loads(src.with_suffix(".json").read_text())
            meta.update(source_scene=name, view=0)
            stem.with_name(stem.name + ".json").write_text(json.dumps(meta, indent=1))
            continue
        if sample is None:
            sample = sample_from_file(src)
        a = sample.arrays
        T_wc = sample_camera_pose(sample.scene, sample.profile, np.random.default_rng([sample.seed, 3, v]))
        frame = render_frame(sample.scene, sample.spec, a["mesh_vertices"], a["mesh_faces"], sample.profile, T_wc,
                             np.random.default_rng([sample.seed, 4, v]))
        arrays = dict(frame.arrays, plastic=a.get("plastic", np.zeros(0)))
        view = type(sample)(sample.scene, sample.spec, sample.profile, sample.seed, arrays,
                            dict(sample.meta, source_scene=name, view=v))
        save_sample_as(view, stem, v)
    return paths


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("src_dir")
    ap.add_argument("out_dir")
    ap.add_argument("--views", type=int, default=10)
    ap.add_argument("--prefix", default="", help="prepended to every output stem and source_scene")
    a = ap.parse_args(argv)
    srcs = sorted(p for p in Path(a.src_dir).glob("*.npz") if "_v" not in p.stem)
    t0 = time.perf_counter()
    for i, s in enumerate(srcs):
        render_views(s, a.out_dir, a.views, a.prefix)
        print(f"[{i + 1}/{len(srcs)}] {s.stem}: {a.views} views, {time.perf_counter() - t0:.1f} s", flush=True)


if __name__ == "__main__":
    main()

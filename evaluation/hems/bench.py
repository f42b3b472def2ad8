"""``laundry bench hems``: seconds per 640x480 xtion image of the whole hem-element detection on one core
(goal: <= 0.2 s at k = 1000; paper 000: 1.78 s, its original similarity 94.8 s).

Rows, each the whole ``HemGraspDetector.detect`` call (extraction, description, matching, voting or scoring,
the likelihood image and the candidates) on the same images:

- ``vote k=K``: the paper's method (sec. IV-V) against a database of ``--db-rows`` learning samples at
  k = ``--k`` (default 1000 and 400, the size of the paper's learning set);
- ``learned``: the pair scorer (``method: learned``, the packaged model unless ``--model``);
- ``original`` (the same-run baseline): the paper's original similarity (sec. V-A: every ordered pair's
  posture vector, no clustering, the exact best cosine per vector through a KD-tree, as in
  ``laundry eval hems``'s ``original`` row) for the same image: extraction, the query's pair vectors and
  ``--original-rows`` learning samples timed, the per-sample part scaled to ``--db-rows`` (it is linear
  in them; the learning samples' trees are built before timing, as a database would hold them).

Timing: process CPU time (``time.process_time``) with the process pinned to one CPU
(``os.sched_setaffinity``) and BLAS / OpenMP limited to one thread (``threadpoolctl``), medians over
``--repeats`` rounds; in each round every image runs every method, methods in a rotating order
(interleaved). Wall time is reported too; on a shared machine it also counts the wait for the core, so
the 1/5/15-minute load is printed before and after.

Images: ``--data DIR`` (the sim's scene files, e.g. ``laundry sim generate --scene table --placement
placed --camera xtion``), the first ``--images`` of them; without ``--data``, ``--images`` placed hand
towels simulated here from ``--seed`` (about 2 s each). The vote database: ``--database FILE``, or built
from the labelled ones of the same images at k = ``--k`` and repeated to ``--db-rows`` rows (timing only:
the cost of matching depends on the number of rows, not on what they hold; retrieval quality is
``laundry eval hems``'s).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from operators.hems.core import HemGraspDetector, HemParams, posture_vectors, unit_rows
from operators.hems.database import build_database, load_database, load_scene, prepare_samples
from operators.hems.elements import extract_hem_elements
from pipeline.load import load_line, machine_load

TARGET_S = 0.2
PAPER_S = {"k=1000": 1.78, "original": 94.8}

COMMON = ("data", "seed", "repeats")


def add_arguments(parser) -> None:
    parser.set_defaults(repeats=5)
    parser.add_argument("--images", type=int, default=5, help="images to time (default %(default)s)")
    parser.add_argument("--k", type=int, default=1000, help="k-means clusters per image (default %(default)s)")
    parser.add_argument("--db-rows", type=int, default=400,
                        help="learning samples in the vote database (default %(default)s)")
    parser.add_argument("--database", default=None, help="a database file to time instead (`laundry hems train`)")
    parser.add_argument("--model", default=None, help="pair-scorer model (default: the packaged one)")
    parser.add_argument("--original-rows", type=int, default=1,
                        help="learning samples timed for the original-similarity baseline (default %(default)s)")


# ----------------------------------------------------------------------------- inputs

def simulated_images(n: int, seed: int, out_dir: Path) -> list[Path]:
    """``n`` placed hand towels on the table, xtion camera, 14 x 22 grid, written as scene files."""
    from sim.dataset import generate

    generate("table", "hand_towel", n, out_dir, seed=seed, profile="xtion", grid=(14, 22), placement="placed",
             progress=lambda s: None)
    return sorted(Path(out_dir).glob("scene_*.npz"))


def scene_files(dirs, n: int) -> list[Path]:
    """The first ``n`` scene files (by path) under the folders, searched recursively."""
    files = sorted(p for d in dirs for p in Path(d).rglob("*.npz") if p.with_suffix(".json").exists()
                   or p.name.startswith("scene_"))
    if not files:
        raise SystemExit(f"laundry bench hems: no scene files (*.npz) under {', '.join(map(str, dirs))}")
    return files[:n]


def bench_database(paths, k: int, rows: int):
    """The vote database of the bench: the labelled images among ``paths`` at k clusters, repeated to
    ``rows`` rows."""
    p = HemParams(n_clusters=k)
    samples, _ = prepare_samples(paths, p)
    if not samples:
        raise SystemExit("laundry bench hems: none of the images has a label pair; give --database")
    db = build_database(samples, p)
    return db.subset(np.resize(np.arange(len(db)), rows))


# ----------------------------------------------------------------------------- one core

@contextlib.contextmanager
def one_core():
    """Pin this process to one CPU and BLAS / OpenMP to one thread (restored after)."""
    from threadpoolctl import threadpool_limits

    before = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    if before:
        os.sched_setaffinity(0, {max(before)})
    try:
        with threadpool_limits(1):
            yield
    finally:
        if before:
            os.sched_setaffinity(0, before)


class OriginalSimilarity:
    """The paper's original similarity (sec. V-A, eq. 9 over every ordered pair, no clustering) against
    some learning samples, their KD-trees built in advance (the baseline row)."""

    def __init__(self, db, rows: int, alpha_per_m: float):
        from scipy.spatial import cKDTree

        self.alpha = alpha_per_m
        pick = np.linspace(0, len(db) - 1, min(rows, len(db))).astype(int)
        self.trees = [cKDTree(unit_rows(posture_vectors(db.sample_elements(int(n)), alpha_per_m))) for n in pick]

    def query(self, frames: np.ndarray) -> float:
        """Best similarity of the query's elements over the trees (the retrieval's work)."""
        vq = unit_rows(posture_vectors(frames, self.alpha))
        best = -1.0
        for tree in self.trees:
            d, _ = tree.query(vq, k=1, workers=1)
            best = max(best, float(np.mean(1.0 - 0.5 * d ** 2)))
        return best


# ----------------------------------------------------------------------------- the measurement

def measure(images, db, scorer, repeats: int = 5, original_rows: int = 3) -> dict:
    """Per method, the median CPU and wall seconds per image over ``repeats`` interleaved rounds."""
    k = int(db.descriptors.shape[1])
    vote_name = f"vote k={k}"
    dets = {vote_name: HemGraspDetector(db, db.params),
            "learned": HemGraspDetector(None, replace(db.params, method="learned"), scorer)}
    orig = OriginalSimilarity(db, original_rows, db.params.alpha_per_m)
    scale = len(db) / max(len(orig.trees), 1)
    names = [*dets, "original"]
    cpu = {n: [] for n in names}
    wall = {n: [] for n in names}
    stages: dict = {n: {} for n in dets}
    status: dict = {n: {} for n in dets}
    elements = []
    with one_core():
        for depth, K in images:                           # warm-up: imports, caches, the vote transforms
            for det in dets.values():
                det.detect(depth, K)
        for r in range(repeats):
            for i, (depth, K) in enumerate(images):
                order = names[(r + i) % len(names):] + names[:(r + i) % len(names)]
                for n in order:
                    c0, t0 = time.process_time(), time.perf_counter()
                    if n == "original":
                        el = extract_hem_elements(depth, K, db.params)
                        c1, t1 = time.process_time(), time.perf_counter()
                        orig.query(el.frames)
                        c2, t2 = time.process_time(), time.perf_counter()
                        cpu[n].append((c1 - c0) + (c2 - c1) * scale)
                        wall[n].append((t1 - t0) + (t2 - t1) * scale)
                        continue
                    res = dets[n].detect(depth, K)
                    cpu[n].append(time.process_time() - c0)
                    wall[n].append(time.perf_counter() - t0)
                    status[n][res.status] = status[n].get(res.status, 0) + 1
                    for key, v in res.timings_s.items():
                        stages[n].setdefault(key, []).append(v)
                    if n == vote_name and r == 0:
                        elements.append(len(res.elements))
    rows = []
    for n in names:
        row = {"method": n, "cpu_s_per_image": round(float(np.median(cpu[n])), 4),
               "max_cpu_s": round(float(np.max(cpu[n])), 4), "wall_s_per_image": round(float(np.median(wall[n])), 4)}
        if n in stages:
            row["stages_s"] = {key.removesuffix("_s"): round(float(np.median(v)), 4)
                               for key, v in stages[n].items() if key != "total_s"}
            row["status"] = status[n]
        else:
            row["estimated_from_rows"] = len(orig.trees)
        rows.append(row)
    vote_s = rows[0]["cpu_s_per_image"]
    return {"rows": rows, "k": k, "db_rows": len(db), "images": len(images), "repeats": repeats,
            "elements_median": int(np.median(elements)) if elements else 0,
            "target_s_per_image": TARGET_S, "vote_over_target": round(vote_s / TARGET_S, 3),
            "learned_over_target": round(rows[1]["cpu_s_per_image"] / TARGET_S, 3),
            "original_over_vote": round(rows[2]["cpu_s_per_image"] / max(vote_s, 1e-9), 1)}


def run(args) -> dict:
    from operators.hems.scorer import DEFAULT_MODEL, load_scorer

    load_before = machine_load()
    print(load_line("before", load_before), flush=True)
    with tempfile.TemporaryDirectory(prefix="laundry-bench-hems-") as tmp:
        if args.data:
            paths = scene_files(args.data, args.images)
        else:
            print(f"simulating {args.images} placed hand towels (seed {args.seed}) ...", flush=True)
            paths = simulated_images(args.images, args.seed, Path(tmp))
        scenes = [load_scene(p) for p in paths]
        images = [(np.asarray(s["depth_m"], np.float32), np.asarray(s["K"], float)) for s in scenes]
        shapes = {f"{d.shape[1]}x{d.shape[0]}" for d, _ in images}
        db = load_database(args.database) if args.database else bench_database(paths, args.k, args.db_rows)
    scorer = load_scorer(args.model or DEFAULT_MODEL)
    out = measure(images, db, scorer, args.repeats, args.original_rows)
    out["image_size"] = ",".join(sorted(shapes))
    out["database"] = str(args.database) if args.database else f"bench images repeated to {len(db)} rows"
    out["load_before"] = load_before["loadavg"]
    out["load_after"] = machine_load()["loadavg"]
    out["cpus"] = load_before["cpus"]
    return out


def format_table(out: dict) -> str:
    lines = [f"hems bench: {out['images']} images {out['image_size']} x {out['repeats']} rounds, one core, "
             f"k = {out['k']}, {out['db_rows']} learning samples ({out['database']}), "
             f"{out['elements_median']} hem elements (median)",
             f"{'method':<14}{'CPU s/image':>12}{'max CPU s':>11}{'wall s':>9}  stages (median wall s) / status"]
    for r in out["rows"]:
        extra = " ".join(f"{k}={v:.3f}" for k, v in r.get("stages_s", {}).items())
        extra += "  " + " ".join(f"{k}:{v}" for k, v in r.get("status", {}).items())
        if "estimated_from_rows" in r:
            extra = f"baseline: {r['estimated_from_rows']} learning samples timed, scaled to {out['db_rows']}"
        lines.append(f"{r['method']:<14}{r['cpu_s_per_image']:>12.3f}{r['max_cpu_s']:>11.3f}"
                     f"{r['wall_s_per_image']:>9.3f}  {extra}")
    lines.append(f"target {out['target_s_per_image']} s/image: vote {out['vote_over_target']:.2f}x, learned "
                 f"{out['learned_over_target']:.2f}x of it; original / vote = {out['original_over_vote']:.0f}x "
                 f"(paper 000: k=1000 {PAPER_S['k=1000']} s, original {PAPER_S['original']} s)")
    la, lb = out["load_before"], out["load_after"]
    lines.append(f"load before {la[0]:.2f} {la[1]:.2f} {la[2]:.2f}, after {lb[0]:.2f} {lb[1]:.2f} {lb[2]:.2f} "
                 f"(1/5/15 min) on {out['cpus']} CPUs")
    return "\n".join(lines)


if __name__ == "__main__":
    import sys

    from pipeline.measure import execute

    raise SystemExit(execute("bench", "hems", sys.modules[__name__], sys.argv[1:]))

"""Learning data for the hem-element grasp detector: automatic labels, training, the ``.npz`` file.

Scenes are per-image ``.npz`` files of the simulator's layout (``depth_m``, ``K``, ``uv``,
``corner_px``, ``corner_visible``, ``corner_ids``; cloth size from ``size_m`` or the sim's JSON
sidecar ``cloth.size_x_m/size_y_m``); see
``evaluation.hems.scenes`` for a generator of the same layout.

Labelling (replaces the paper's operator, sec. VI-A): a hem element is *at* corner c when the
material at its pixel is within ``corner_radius_m`` (on the flat cloth, from ``uv`` x cloth size)
of corner c.  The label is the pair of elements at two visible corners that share an edge
(ids c and c+1 mod 4), each the element closest to its corner; among several such pairs the one
with the smallest summed distance.  Images without such a pair are not used, as in the paper.

Database file (``numpy.savez``, one file)::

    format            str   "laundry.hems.database/1"
    params_json       str   HemParams as JSON (extraction + description parameters used)
    sample_ids        (S,)  str
    descriptors       (S,k,6) float32  unit-normalised k-means centres of the posture vectors
    elements          (E,4,4) float32  all hem-element frames (camera frame), samples concatenated
    element_offsets   (S+1,) int64     sample n owns elements[offsets[n]:offsets[n+1]]
    grasp_index       (S,2) int32      the two labelled grasp elements, local to the sample
    grasp_corner_ids  (S,2) int32      corners they were labelled at
    coarse_descriptors (S,kc,6) float32 descriptors clustered again to kc (shortlist pass)
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .description import describe_shape
from .elements import HemElements, extract_hem_elements
from .matching import coarse_descriptor, unit_rows
from .params import HemParams

FORMAT = "laundry.hems.database/1"
DEFAULT_SIZE_M = (0.40, 0.30)


@dataclass
class Database:
    """Learning data in memory (training: :func:`train`, file format: the module docstring).

    ``descriptors`` (S,k,6) unit-normalised clustered posture vectors; ``elements`` (E,4,4) all
    samples' hem elements concatenated, ``element_offsets`` (S+1,) CSR offsets into it;
    ``grasp_index`` (S,2) indices (local to the sample) of the two grasp elements.
    """

    sample_ids: np.ndarray
    descriptors: np.ndarray
    elements: np.ndarray
    element_offsets: np.ndarray
    grasp_index: np.ndarray
    params: HemParams = field(default_factory=HemParams)
    grasp_corner_ids: np.ndarray | None = None
    coarse_descriptors: np.ndarray | None = None

    def __len__(self):
        return len(self.sample_ids)

    def sample_elements(self, n: int) -> np.ndarray:
        return self.elements[self.element_offsets[n]:self.element_offsets[n + 1]]

    def subset(self, keep) -> "Database":
        keep = np.asarray(keep, int)
        counts = np.diff(self.element_offsets)[keep]
        offs = np.concatenate([[0], np.cumsum(counts)])
        elems = [self.sample_elements(n) for n in keep]
        return Database(self.sample_ids[keep], self.descriptors[keep],
                        np.concatenate(elems) if elems else np.zeros((0, 4, 4)),
                        offs, self.grasp_index[keep], self.params,
                        None if self.grasp_corner_ids is None else self.grasp_corner_ids[keep],
                        None if self.coarse_descriptors is None else self.coarse_descriptors[keep])


@dataclass
class LabelParams:
    corner_radius_m: float = 0.03
    """An element is at a corner when its material point is this close to it on the flat cloth."""
    default_size_m: tuple[float, float] = DEFAULT_SIZE_M
    """Cloth size used when a scene file has no ``size_m``."""


def load_scene(path) -> dict:
    """Arrays of a scene file; ``size_m`` from the sim's JSON sidecar (``cloth.size_x_m``,
    ``cloth.size_y_m``) when the npz has none; ``path`` and ``meta`` (the sidecar, or {}) added
    for grasp-check hooks."""
    path = Path(path)
    with np.load(path, allow_pickle=False) as z:
        scene = {k: z[k] for k in z.files}
    side = path.with_suffix(".json")
    meta = json.loads(side.read_text()) if side.exists() else {}
    cloth = meta.get("cloth") or {}
    if "size_m" not in scene and "size_x_m" in cloth and "size_y_m" in cloth:
        scene["size_m"] = np.array([cloth["size_x_m"], cloth["size_y_m"]], float)
    scene["path"] = str(path)
    scene["meta"] = meta
    return scene


def scene_paths(data_dir) -> list[Path]:
    return sorted(Path(data_dir).glob("*.npz"))


def cloth_size_m(scene: dict, label: LabelParams) -> np.ndarray:
    for key in ("size_m", "cloth_size_m"):
        if key in scene:
            return np.asarray(scene[key], float).reshape(-1)[:2]
    return np.asarray(label.default_size_m, float)


def element_corner_distance_m(scene: dict, pixels: np.ndarray, label: LabelParams) -> np.ndarray:
    """(N,4) distance on the flat cloth from each element's material point to corners 0..3
    (inf where the element's pixel shows no cloth)."""
    size = cloth_size_m(scene, label)
    uv = np.asarray(scene["uv"], float)[pixels[:, 1], pixels[:, 0]]          # (N,2)
    corners_uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    d = np.linalg.norm((uv[:, None, :] - corners_uv[None]) * size, axis=2)
    return np.where(np.isfinite(d), d, np.inf)


def visible_corner_ids(scene: dict) -> set[int]:
    ids = np.asarray(scene.get("corner_ids", np.arange(4))).astype(int)
    vis = np.asarray(scene.get("corner_visible", np.zeros(len(ids), bool))).astype(bool)
    return {int(c) for c, v in zip(ids, vis) if v}


@dataclass
class EdgeProxyParams:
    """The paper's criterion (sec. VI-A: "spread by picking two grasp points out of five
    candidates", judged by a person) as a geometric rule on the flat cloth: two candidates whose
    material points lie on the same outer edge, far enough apart along it.  Validated against the
    physics judge ``evaluation.hems.judge`` (docs/experiments/hems.md)."""

    edge_band_m: float = 0.03
    """A material point is on an edge when it is this close to it on the flat cloth (the sim's
    hem band, ``ground_truth.hem_width_m``)."""
    min_span_fraction: float = 0.9
    """Their distance along that edge is at least this fraction of the edge's length.  Validated
    on 42 pairs of 14 sim towels against ``judge.judge_spread``: agreement 73.8 / 76.2 / 81.0 /
    83.3 / 85.7 % at 0.5 / 0.6 / 0.7 / 0.8 / 0.9 (corner proxy 88.1 %): pairs 50-85 % of an edge
    apart hang with their ends flopped over (coverage 0.5-0.8), so the physics asks for nearly
    the whole edge."""


def edge_spans(scene: dict, pixels: np.ndarray, label: LabelParams,
               edge: EdgeProxyParams = EdgeProxyParams()) -> np.ndarray:
    """(n, n) float: for element pairs ``(i, j)`` (pixels) on one outer edge, their distance along
    it as a fraction of its length (the largest over shared edges; 0 where they share none).
    Edges: 0 = v=0 (corners 0-1), 1 = u=1 (1-2), 2 = v=1 (2-3), 3 = u=0 (3-0); an element's
    material point is the ``uv`` at its pixel."""
    pixels = np.asarray(pixels, int).reshape(-1, 2)
    size = cloth_size_m(scene, label)
    uv = np.asarray(scene["uv"], float)[pixels[:, 1], pixels[:, 0]]
    m = uv * size                                                   # (n, 2) on the flat cloth
    ok = np.isfinite(m).all(axis=1)
    m = np.where(ok[:, None], m, -1.0)
    across = np.stack([m[:, 1], size[0] - m[:, 0], size[1] - m[:, 1], m[:, 0]], axis=1)   # (n, 4)
    along = np.stack([m[:, 0], m[:, 1], m[:, 0], m[:, 1]], axis=1)
    length = np.array([size[0], size[1], size[0], size[1]])
    on = (np.abs(across) <= edge.edge_band_m) & ok[:, None]
    span = np.abs(along[:, None, :] - along[None, :, :]) / length            # (n, n, 4)
    return np.where(on[:, None, :] & on[None, :, :], span, 0.0).max(axis=2)


def label_scene(scene: dict, elements: HemElements, label: LabelParams | None = None):
    """Two grasp elements that spread the towel: ``((i, j), (corner_i, corner_j))`` or None."""
    lp = label or LabelParams()
    if len(elements) < 2:
        return None
    d = element_corner_distance_m(scene, elements.pixels, lp)
    visible = visible_corner_ids(scene)
    best = None
    for c in range(4):
        c2 = (c + 1) % 4
        if c not in visible or c2 not in visible:
            continue
        i, j = int(np.argmin(d[:, c])), int(np.argmin(d[:, c2]))
        if i == j or d[i, c] > lp.corner_radius_m or d[j, c2] > lp.corner_radius_m:
            continue
        cost = d[i, c] + d[j, c2]
        if best is None or cost < best[0]:
            best = (cost, (i, j), (c, c2))
    return None if best is None else (best[1], best[2])


@dataclass
class Sample:
    """One labelled learning image in memory."""

    sample_id: str
    elements: HemElements
    grasp_index: tuple[int, int]
    grasp_corner_ids: tuple[int, int]
    extract_s: tuple[float, float] = (0.0, 0.0)
    """(wall, CPU) seconds of the hem-element extraction (evaluation timing)."""


def prepare_samples(paths, params: HemParams, label: LabelParams | None = None):
    """Extract and label every scene file; returns (samples, n_rejected)."""
    samples, rejected = [], 0
    for path in paths:
        scene = load_scene(path)
        t0, c0 = time.perf_counter(), time.process_time()
        elements = extract_hem_elements(scene["depth_m"], scene["K"], params)
        took = (time.perf_counter() - t0, time.process_time() - c0)
        lab = label_scene(scene, elements, label)
        if lab is None or len(elements) < params.min_elements:
            rejected += 1
            continue
        samples.append(Sample(Path(path).stem, elements, lab[0], lab[1], took))
    return samples, rejected


def build_database(samples: list[Sample], params: HemParams, descriptors=None) -> Database:
    """Database from prepared samples; clustering done here, in advance (sec. V-B)."""
    if not samples:
        return Database(np.zeros(0, "<U1"), np.zeros((0, max(params.n_clusters, 1), 6), np.float32),
                        np.zeros((0, 4, 4)), np.zeros(1, np.int64), np.zeros((0, 2), np.int32), params)
    if descriptors is None:
        descriptors = np.stack([unit_rows(describe_shape(s.elements.frames, params)) for s in samples])
    descriptors = np.asarray(descriptors, np.float32)
    coarse = np.stack([coarse_descriptor(d, params.coarse_clusters, params.kmeans_seed) for d in descriptors])
    counts = [len(s.elements) for s in samples]
    return Database(
        sample_ids=np.array([s.sample_id for s in samples]),
        descriptors=descriptors,
        elements=np.concatenate([s.elements.frames for s in samples]),
        element_offsets=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        grasp_index=np.array([s.grasp_index for s in samples], np.int32),
        params=params,
        grasp_corner_ids=np.array([s.grasp_corner_ids for s in samples], np.int32),
        coarse_descriptors=coarse)


def train(data_dir, params: HemParams | None = None, label: LabelParams | None = None) -> Database:
    """Build the learning database from every ``*.npz`` scene in ``data_dir``.

    ``params.n_clusters`` must be > 0 (the file stores equal-size clustered descriptors)."""
    p = params or HemParams()
    if p.n_clusters <= 0:
        raise ValueError("train() stores clustered descriptors; use n_clusters > 0")
    samples, _ = prepare_samples(scene_paths(data_dir), p, label)
    return build_database(samples, p)


def save_database(db: Database, path) -> None:
    corner_ids = db.grasp_corner_ids if db.grasp_corner_ids is not None else np.full((len(db), 2), -1, np.int32)
    np.savez(path, format=np.array(FORMAT), params_json=np.array(json.dumps(asdict(db.params))),
             sample_ids=np.asarray(db.sample_ids, str), descriptors=db.descriptors.astype(np.float32),
             elements=db.elements.astype(np.float32), element_offsets=db.element_offsets.astype(np.int64),
             grasp_index=db.grasp_index.astype(np.int32), grasp_corner_ids=np.asarray(corner_ids, np.int32),
             coarse_descriptors=(db.coarse_descriptors if db.coarse_descriptors is not None
                                 else np.zeros((len(db), 0, 6), np.float32)).astype(np.float32))


def load_database(path) -> Database:
    with np.load(path, allow_pickle=False) as z:
        if str(z["format"]) != FORMAT:
            raise ValueError(f"{path}: not a {FORMAT} file")
        raw = json.loads(str(z["params_json"]))
        known = HemParams.__dataclass_fields__
        params = HemParams(**{k: v for k, v in raw.items() if k in known})
        db = Database(sample_ids=z["sample_ids"], descriptors=z["descriptors"],
                      elements=z["elements"].astype(np.float64), element_offsets=z["element_offsets"],
                      grasp_index=z["grasp_index"], params=params, grasp_corner_ids=z["grasp_corner_ids"],
                      coarse_descriptors=z["coarse_descriptors"] if z["coarse_descriptors"].shape[1] else None)
    return db


def main(argv=None):
    """``python -m operators.hems.database DATA_DIR OUT.npz [--k 200]``: train and save."""
    import argparse

    ap = argparse.ArgumentParser(description="Train the hem-element learning database from scene files.")
    ap.add_argument("data_dir")
    ap.add_argument("out")
    ap.add_argument("--k", type=int, default=HemParams().n_clusters, help="k-means clusters per image")
    a = ap.parse_args(argv)
    db = train(a.data_dir, HemParams(n_clusters=a.k))
    save_database(db, a.out)
    print(f"{len(db)} learning samples of {len(scene_paths(a.data_dir))} scenes -> {a.out}")


if __name__ == "__main__":
    main()

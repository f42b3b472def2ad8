"""Scene generation: simulate, render, add noise, compute ground truth, store as npz + JSON.

File format (version ``laundry-sim-scene/1``, documented in sim/README.md): ``scene_XXXXX.npz`` with
``depth_m``, ``depth_clean_m``, ``K``, ``T_world_camera``, ``cloth_mask``, ``hem_mask``, ``corner_px``,
``corner_visible``, ``corner_ids``, ``uv``, ``ridge_map``, ``mesh_vertices``, ``mesh_faces``, ``mesh_uv``,
``plastic``, and for bin scenes ``bin_T_world`` + ``bin_size_m``; ``scene_XXXXX.json`` beside it.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import sys
import time
from collections import Counter
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from geometry.camera import pixel_rays

from . import noise as noise_mod
from .camera import DEFAULT_PROFILE, PROFILES, CameraProfile, camera_pose_values, sample_camera_pose
from .cloth import ClothSpec, cloth_spec, material_uv, randomize_cloth
from .crumple import CrumpleParams, crumple
from .geometry import merge_convex_parts
from .placement import PLACEMENTS, PlacementParams, place
from .groundtruth import GroundTruthParams, ground_truth
from .render import Renderer
from .scenes import Scene, make_scene, scene_from_meta

FORMAT = "laundry-sim-scene/1"
WIDE_MAX_CLOTH_TO_BIN_AREA = 3.0   # wide bin scenes: cloth area at most this many times the bin's floor


@dataclass
class Frame:
    """One rendered frame: noisy + clean depth and ground truth (arrays as stored in the npz)."""

    arrays: dict
    render_ms: float
    noise_ms: float


@dataclass
class SceneSample:
    scene: Scene
    spec: ClothSpec | None
    profile: CameraProfile
    seed: int
    arrays: dict
    meta: dict


def render_frame(scene: Scene, spec: ClothSpec | None, vertices: np.ndarray | None, faces: np.ndarray | None,
                 profile: CameraProfile, T_world_camera: np.ndarray, rng: np.random.Generator,
                 gt_params: GroundTruthParams = GroundTruthParams(), renderer: Renderer | None = None,
                 with_ground_truth: bool = True, fixed_rng: np.random.Generator | None = None,
                 tof_params: noise_mod.ToFParams | None = None) -> Frame:
    """Render ``scene`` (+ cloth mesh) from ``T_world_camera``, apply ``profile``'s noise, compute GT
    (unless ``with_ground_truth`` is False: then only ``depth_m``, ``depth_clean_m``, ``K``,
    ``T_world_camera``). ToF only: ``fixed_rng`` the draws that stay with a static view
    (``noise.tof``), ``tof_params`` the noise parameters (default ``ToFParams()``)."""
    if renderer is None:
        sv, sf = merge_convex_parts(scene.parts)
        renderer = Renderer(sv, sf, vertices, faces)
    K = profile.K
    t0 = time.perf_counter()
    r = renderer.render(K, T_world_camera, profile.width, profile.height)
    t1 = time.perf_counter()
    rays_cam = pixel_rays(K, profile.width, profile.height, np.float32)
    ray_norm = np.linalg.norm(rays_cam, axis=-1)
    d_world = rays_cam @ T_world_camera[:3, :3].T.astype(np.float32)
    cosang = np.abs(np.einsum("hwc,hwc->hw", r.normal_world, d_world)) / ray_norm
    incidence = np.arccos(np.clip(cosang, 0.0, 1.0))
    if profile.name == "xtion":
        proj = T_world_camera[:3, 3] + T_world_camera[:3, 0] * noise_mod.StructuredLightParams().baseline_m
        lit = renderer.visible_from(proj, r.points_world, tol_m=2e-3)
        depth = noise_mod.structured_light(r.depth_m, incidence, lit, rng)
    else:
        depth = noise_mod.tof(r.depth_m, ray_norm, incidence, rng, tof_params or noise_mod.ToFParams(),
                              fixed_rng=fixed_rng)
    t2 = time.perf_counter()
    H, W = profile.height, profile.width
    arrays = {"depth_m": depth, "depth_clean_m": r.depth_m, "K": K, "T_world_camera": T_world_camera}
    if not with_ground_truth:
        return Frame(arrays, render_ms=(t1 - t0) * 1e3, noise_ms=(t2 - t1) * 1e3)
    if spec is not None and vertices is not None:
        gt = ground_truth(r, renderer, spec, vertices, faces, K, T_world_camera, gt_params)
        arrays.update(cloth_mask=gt.cloth_mask, hem_mask=gt.hem_mask, corner_px=gt.corner_px,
                      corner_visible=gt.corner_visible, corner_ids=gt.corner_ids, uv=gt.uv, ridge_map=gt.ridge_map,
                      mesh_vertices=vertices.astype(np.float64), mesh_faces=faces.astype(np.int32),
                      mesh_uv=material_uv(spec))
    else:
        arrays.update(cloth_mask=np.zeros((H, W), bool), hem_mask=np.zeros((H, W), bool),
                      corner_px=np.zeros((0, 2)), corner_visible=np.zeros(0, bool), corner_ids=np.zeros(0, np.int64),
                      uv=np.full((H, W, 2), np.nan, np.float32), ridge_map=np.zeros((H, W), np.int8),
                      mesh_vertices=np.zeros((0, 3)), mesh_faces=np.zeros((0, 3), np.int32),
                      mesh_uv=np.zeros((0, 2), np.float32))
    if scene.kind == "bin":
        arrays["bin_T_world"] = scene.bin_T_world
        arrays["bin_size_m"] = scene.bin_size_m
    return Frame(arrays, render_ms=(t1 - t0) * 1e3, noise_ms=(t2 - t1) * 1e3)


def static_view_frames(arrays: dict, meta: dict, n: int, stream: int = 60, fixed_view: bool = True,
                       noise: noise_mod.ToFParams | None = None) -> list:
    """``n`` noisy depth frames of a stored scene as a static camera streams them while the cloth stays
    put: its static parts and settled cloth mesh (``mesh_vertices``, ``mesh_faces``) rendered again from
    ``T_world_camera``, the profile's noise drawn from (scene seed, ``stream``, k), k = 1..n. With
    ``fixed_view`` (ToF profiles) what stays with a static view (``noise.tof``: flying pixels, dropouts,
    the fixed part of the range noise) is drawn once from (scene seed, ``stream``, 0) and only the
    temporal range noise is new per frame; otherwise every draw is new (structured light: always).
    ``noise``: ToF parameters (default ``ToFParams()``)."""
    sc = scene_from_meta(dict(meta, has_cloth=True))
    verts, faces = arrays["mesh_vertices"], arrays["mesh_faces"]
    ren = Renderer(*merge_convex_parts(sc.parts), verts, faces)
    prof = PROFILES[meta["camera"]["profile"]]
    seed = meta["seed"]
    out = []
    for k in range(1, n + 1):
        rng = np.random.default_rng([seed, stream, k])
        fixed = np.random.default_rng([seed, stream, 0]) if fixed_view else None
        out.append(render_frame(sc, None, verts, faces, prof, arrays["T_world_camera"], rng, renderer=ren,
                                with_ground_truth=False, fixed_rng=fixed, tof_params=noise).arrays["depth_m"])
    return out


def make_sample(kind: str, cloth: str, seed: int, profile: str | None = None, grid: tuple[int, int] | None = None,
                params: CrumpleParams = CrumpleParams(),
                gt_params: GroundTruthParams = GroundTruthParams(),
                bin_inner_range_m=None, randomize: str = "tuned", placement: str = "crumpled",
                placement_params: PlacementParams = PlacementParams()) -> tuple[SceneSample | None, dict]:
    """Simulate one scene from ``seed``. ``cloth="none"`` gives the empty scene (no physics).
    ``bin_inner_range_m``: bin scenes, the inner size ranges ((x lo, hi), (y lo, hi)) m the bin is
    drawn from (``sim.scenes.bin_inner_range``; default the original 0.40-0.60 x 0.30-0.45 m).
    ``randomize="wide"`` (bin scenes): the wide bin, surroundings and camera (``sim.scenes``,
    ``sim.camera``) and the cloth's size, grid and stiffness drawn too (``sim.cloth.randomize_cloth``,
    stream ``[seed, 5]``; ``grid`` then only sets the starting counts).
    ``placement``: ``"crumpled"`` (``sim.crumple``, the default) or ``"placed"`` (table only:
    ``sim.placement``, laid down and folded 0-2 times with ``placement_params``).
    Returns (sample or None if rejected, stats with ``reason``)."""
    t0 = time.perf_counter()
    has_cloth = cloth != "none"
    scene = make_scene(kind, seed, has_cloth=has_cloth, bin_inner_range_m=bin_inner_range_m, randomize=randomize)
    prof = PROFILES[profile or DEFAULT_PROFILE[kind]]
    spec, verts, faces, plastic = None, None, None, np.zeros(0)
    stats: dict = {"reason": "ok", "settled": True, "sim_time_s": 0.0, "physics_wall_s": 0.0}
    if placement not in PLACEMENTS:
        raise ValueError(f"placement: {placement!r} is not one of {PLACEMENTS}")
    if placement == "placed" and kind != "table":
        raise ValueError(f"placement 'placed' is for scene 'table', not {kind!r}")
    placement_meta: dict = {"kind": placement}
    if has_cloth:
        spec = cloth_spec(cloth, grid)
        if randomize == "wide":
            spec = randomize_cloth(spec, np.random.default_rng([seed, 5]))
            inner = scene.params["inner_size_m"]
            if kind == "bin" and spec.area_m2 > WIDE_MAX_CLOTH_TO_BIN_AREA * inner[0] * inner[1]:
                # cannot lie inside: rejected before any physics (a bath towel in a 0.3 m bin)
                stats.update(reason="cloth_too_large", wall_s=round(time.perf_counter() - t0, 3))
                return None, stats
            if params.release_height_m == CrumpleParams().release_height_m and kind == "bin":
                # deep bins and long cloths: release anywhere from 6 cm above the bottom to 10 cm above
                # the rim, or most of the cloth piles up over the rim (measured: 4 of 6 over_wall)
                params = replace(params, release_height_m=(-(scene.params["inner_size_m"][2] - 0.06), 0.10))
        if placement == "placed":
            sim, res = place(scene, spec, seed, placement_params)
            placement_meta.update(params=asdict(placement_params), drawn=res.drawn, area_share=res.area_share)
        else:
            sim, res = crumple(scene, spec, seed, params)
        stats = {"reason": res.reason, "settled": res.settled, "sim_time_s": round(res.sim_time_s, 3),
                 "physics_wall_s": round(res.wall_time_s, 3),
                 "final_max_speed_m_s": round(res.final_max_speed_m_s, 4)}
        if res.reason != "ok":
            stats["wall_s"] = round(time.perf_counter() - t0, 3)
            return None, stats
        verts, faces, plastic = res.vertices, sim.faces, res.plastic
    T_wc = sample_camera_pose(scene, prof, np.random.default_rng([seed, 3]))
    frame = render_frame(scene, spec, verts, faces, prof, T_wc, np.random.default_rng([seed, 4]), gt_params)
    arrays = dict(frame.arrays, plastic=plastic)
    stats.update(render_ms=round(frame.render_ms, 2), noise_ms=round(frame.noise_ms, 2),
                 wall_s=round(time.perf_counter() - t0, 3))
    meta = {
        "format": FORMAT, "scene": kind, "seed": seed, "has_cloth": has_cloth,
        "cloth": asdict(spec) if spec else None,
        "randomize": randomize,
        "camera": {"profile": prof.name, "width": prof.width, "height": prof.height,
                   "pose": camera_pose_values(scene, T_wc)},
        "scene_params": scene.params, "settle": stats, "ground_truth": asdict(gt_params),
        "crumple": asdict(params), "placement": placement_meta,
    }
    return SceneSample(scene, spec, prof, seed, arrays, meta), stats


def save_sample(sample: SceneSample, out_dir: str | Path, index: int) -> Path:
    """Write ``scene_<index>.npz`` + ``.json`` into ``out_dir``; returns the npz path."""
    return save_sample_as(sample, Path(out_dir) / f"scene_{index:05d}", index)


def save_sample_as(sample: SceneSample, stem: str | Path, index: int = 0) -> Path:
    """Write ``<stem>.npz`` + ``<stem>.json``; returns the npz path."""
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    npz = stem.with_name(stem.name + ".npz")
    np.savez_compressed(npz, **sample.arrays)
    meta = dict(sample.meta, index=index)
    stem.with_name(stem.name + ".json").write_text(json.dumps(meta, indent=1, default=_json_default))
    return npz


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    raise TypeError(type(o))


def load_sample(path: str | Path) -> tuple[dict, dict]:
    """(arrays, meta) of ``scene_XXXXX.npz`` and its JSON sidecar."""
    p = Path(path)
    with np.load(p.with_suffix(".npz")) as z:
        arrays = {k: z[k] for k in z.files}
    return arrays, json.loads(p.with_suffix(".json").read_text())


def sample_from_file(path: str | Path) -> SceneSample:
    """A stored scene back as a ``SceneSample`` (static scene rebuilt from its seed)."""
    arrays, meta = load_sample(path)
    scene = scene_from_meta(meta)
    spec = ClothSpec(**meta["cloth"]) if meta.get("cloth") else None
    return SceneSample(scene, spec, PROFILES[meta["camera"]["profile"]], meta["seed"], arrays, meta)


def iter_scenes(folder: str | Path):
    """Yield (path, arrays, meta) for every ``scene_XXXXX.npz`` in ``folder``, in index order."""
    for p in sorted(Path(folder).glob("scene_*.npz")):
        arrays, meta = load_sample(p)
        yield p, arrays, meta


@dataclass
class GenerateSummary:
    kept: int = 0
    attempts: int = 0
    rejected: dict = field(default_factory=dict)
    wall_s: float = 0.0
    seconds_per_attempt: float = 0.0
    seconds_per_kept_scene: float = 0.0
    files: list = field(default_factory=list)

    def table(self) -> str:
        rej = ", ".join(f"{k} {v}" for k, v in sorted(self.rejected.items())) or "none"
        return (f"kept {self.kept} of {self.attempts} attempts; rejected: {rej}; "
                f"{self.seconds_per_attempt:.1f} s per attempt (per worker), "
                f"{self.seconds_per_kept_scene:.1f} s wall per kept scene")


def _attempt(args):
    kind, cloth, seed, profile, grid, params, bin_range, randomize, placement = args
    sample, stats = make_sample(kind, cloth, seed, profile, grid, params, bin_inner_range_m=bin_range,
                                randomize=randomize, placement=placement)
    return seed, sample, stats


def generate(scene: str, cloth: str, count: int, out_dir: str | Path, seed: int = 0, jobs: int = 1,
             profile: str | None = None, grid: tuple[int, int] | None = None,
             params: CrumpleParams = CrumpleParams(), max_attempts: int | None = None,
             progress=None, bin_inner_range_m=None, randomize: str = "tuned",
             placement: str = "crumpled") -> GenerateSummary:
    """Generate ``count`` kept scenes into ``out_dir``. Attempt ``a`` uses scene seed
    ``seed * 1_000_000 + a`` (stored in each JSON, so any scene can be remade alone with
    ``make_sample``); rejected attempts are counted by reason and retried with the next seed, up to
    ``max_attempts`` (default 4 * count). ``bin_inner_range_m``, ``randomize``, ``placement``: see ``make_sample``. ``progress`` is called with a line of text per attempt
    (default: print to stderr)."""
    progress = progress or (lambda s: print(s, file=sys.stderr, flush=True))
    max_attempts = max_attempts or 4 * count
    summ = GenerateSummary()
    rejected: Counter = Counter()
    t0 = time.perf_counter()
    per_attempt = []
    seeds = iter(range(seed * 1_000_000, seed * 1_000_000 + max_attempts))
    ctx = mp.get_context("spawn") if jobs > 1 else None
    pool = ctx.Pool(jobs) if ctx else None
    try:
        pending = []
        while summ.kept < count:
            while len(pending) < max(1, jobs) and summ.attempts + len(pending) < max_attempts:
                s = next(seeds)
                a = (scene, cloth, s, profile, grid, params, bin_inner_range_m, randomize, placement)
                pending.append(pool.apply_async(_attempt, (a,)) if pool else a)
            if not pending:
                break
            job = pending.pop(0)
            s, sample, stats = job.get() if pool else _attempt(job)
            summ.attempts += 1
            per_attempt.append(stats.get("wall_s", 0.0))
            if sample is not None and summ.kept < count:
                path = save_sample(sample, out_dir, summ.kept)
                summ.files.append(str(path))
                summ.kept += 1
            elif sample is None:
                rejected[stats["reason"]] += 1
            progress(f"[{summ.kept}/{count}] seed {s}: {stats['reason']} ({stats.get('wall_s', 0):.1f} s)")
    finally:
        if pool:
            pool.terminate()
    summ.rejected = dict(rejected)
    summ.wall_s = round(time.perf_counter() - t0, 2)
    summ.seconds_per_attempt = round(float(np.mean(per_attempt)) if per_attempt else 0.0, 2)
    summ.seconds_per_kept_scene = round(summ.wall_s / max(1, summ.kept), 2)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(asdict(summ), indent=1))
    return summ

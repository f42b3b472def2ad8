"""One settled single-cloth scene per (scene, cloth, seed, camera profile, cloth grid), simulated once and
kept in a folder: the scene cache shared by the camera node's sim source (``operators.camera``) and the
world operator (``sim.world``), so either reuses the other's scenes.

Files in ``cache_dir``: ``<scene>_<cloth>_<profile>_<grid>_<seed>.npz`` (+ ``.json``, ``sim.dataset``'s
layout) for a kept scene, ``....rejected`` (the reason) for a seed whose crumple was rejected. A rejected
seed retries with ``seed + 1000 k`` (k = 1 .. 19): the first bin is kept where it can be.
"""

from __future__ import annotations

from pathlib import Path

ATTEMPTS = 20


def attempt_seed(seed: int, attempt: int) -> int:
    """The scene seed of retry ``attempt`` (0 = the first) of ``seed``."""
    return seed + 1000 * attempt


def cached_sample(scene_kind: str, cloth: str, seed: int, profile: str, grid=None, cache_dir: str | Path | None = None,
                  log=None, params=None):
    """A settled ``sim.dataset.SceneSample`` of scene seed ``seed`` (the first of its retries that is not
    rejected), read from ``cache_dir`` when there, else simulated (``sim.dataset.make_sample`` with crumple
    ``params``, default ``CrumpleParams()``) and saved there (``cache_dir`` None: nothing kept).
    ``log``: a logger told where each scene came from. Raises RuntimeError after 20 rejected attempts."""
    from .dataset import make_sample, sample_from_file, save_sample_as

    g = "x".join(map(str, grid)) if grid else "default"
    cache = Path(cache_dir) if cache_dir else None
    kw = {} if params is None else {"params": params}
    for attempt in range(ATTEMPTS):
        s = attempt_seed(seed, attempt)
        stem = cache / f"{scene_kind}_{cloth}_{profile}_{g}_{s}" if cache else None
        if stem is not None and stem.with_name(stem.name + ".npz").exists():
            if log:
                log.info("sim scene seed %d from cache %s", s, stem)
            return sample_from_file(stem.with_name(stem.name + ".npz"))
        if stem is not None and stem.with_name(stem.name + ".rejected").exists():
            continue
        sample, stats = make_sample(scene_kind, cloth, s, profile, tuple(grid) if grid else None, **kw)
        if sample is not None:
            if log:
                log.info("sim scene seed %d ready (%s s)", s, stats.get("wall_s"))
            if stem is not None:
                save_sample_as(sample, stem)
            return sample
        if log:
            log.info("sim scene seed %d rejected: %s", s, stats["reason"])
        if stem is not None:
            stem.parent.mkdir(parents=True, exist_ok=True)
            stem.with_name(stem.name + ".rejected").write_text(stats["reason"])
    raise RuntimeError(f"no usable {scene_kind} scene in {ATTEMPTS} attempts from seed {seed}")

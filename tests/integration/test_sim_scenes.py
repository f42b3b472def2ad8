"""Scenes: reproducibility, ground truth consistent with the depth image, file format, washer mesh."""

import json

import numpy as np
import open3d as o3d
import pytest

from sim.cli import add_subcommands
from sim.crumple import CrumpleParams
from sim.dataset import generate, iter_scenes, load_sample, make_sample
from geometry.washer import washer_mesh, write_obj

FAST = CrumpleParams(hang_s=0.5, carry_s=0.5, max_settle_s=3.0)
GRID = (8, 12)


@pytest.fixture(scope="module")
def bin_scene(tmp_path_factory):
    out = tmp_path_factory.mktemp("bin")
    summary = generate("bin", "hand_towel", 1, out, seed=5, grid=GRID, params=FAST, progress=lambda s: None)
    assert summary.kept == 1
    return out


def test_generate_writes_npz_json_and_summary(bin_scene):
    arrays, meta = load_sample(bin_scene / "scene_00000.npz")
    for key in ("depth_m", "depth_clean_m", "K", "T_world_camera", "cloth_mask", "hem_mask", "corner_px",
                "corner_visible", "corner_ids", "uv", "ridge_map", "mesh_vertices", "mesh_faces",
                "bin_T_world", "bin_size_m"):
        assert key in arrays, key
    H, W = arrays["depth_m"].shape
    assert (H, W) == (171, 224) and arrays["depth_m"].dtype == np.float32
    assert arrays["uv"].shape == (H, W, 2) and arrays["ridge_map"].dtype == np.int8
    assert arrays["corner_px"].shape == (4, 2)
    assert meta["format"] == "laundry-sim-scene/1" and meta["camera"]["profile"] == "picoflexx"
    assert meta["settle"]["reason"] == "ok" and meta["cloth"]["count_x"] == GRID[0]
    assert [p.name for p, _, _ in iter_scenes(bin_scene)] == ["scene_00000.npz"]
    summary = json.loads((bin_scene / "summary.json").read_text())
    assert summary["kept"] == 1 and summary["attempts"] == summary["kept"] + sum(summary["rejected"].values())


def test_same_seed_same_scene(bin_scene):
    arrays, meta = load_sample(bin_scene / "scene_00000.npz")
    again, _ = make_sample("bin", "hand_towel", meta["seed"], grid=GRID, params=FAST)
    assert np.array_equal(again.arrays["mesh_vertices"], arrays["mesh_vertices"])
    assert np.array_equal(again.arrays["depth_m"], arrays["depth_m"], equal_nan=True)
    assert np.array_equal(again.arrays["T_world_camera"], arrays["T_world_camera"])


def test_ground_truth_consistent_with_depth(bin_scene):
    a, _ = load_sample(bin_scene / "scene_00000.npz")
    mask, K, T = a["cloth_mask"], a["K"], a["T_world_camera"]
    assert mask.sum() > 200
    # mask pixels back-project onto the cloth mesh
    v, u = np.nonzero(mask)
    z = a["depth_clean_m"][v, u]
    pc = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], axis=1)
    pw = pc @ T[:3, :3].T + T[:3, 3]
    rs = o3d.t.geometry.RaycastingScene()
    rs.add_triangles(o3d.core.Tensor(a["mesh_vertices"].astype(np.float32)),
                     o3d.core.Tensor(a["mesh_faces"].astype(np.uint32)))
    dist = rs.compute_distance(o3d.core.Tensor(pw.astype(np.float32))).numpy()
    assert np.quantile(dist, 0.99) < 1e-3
    # uv defined exactly on the cloth, in [0, 1]; hem and ridges only on cloth
    uv = a["uv"]
    assert np.isfinite(uv[mask]).all() and np.isnan(uv[~mask]).all()
    assert uv[mask].min() >= -1e-5 and uv[mask].max() <= 1 + 1e-5
    assert not (a["hem_mask"] & ~mask).any() and a["hem_mask"].any()
    assert not ((a["ridge_map"] != 0) & ~mask).any()
    # visible corners project inside the image, next to cloth pixels at the corner's depth (a corner is
    # the tip of the mesh, so the pixel centres right around it may miss the cloth)
    H, W = mask.shape
    T_cw = np.linalg.inv(T)
    for (x, y), vis, cid in zip(a["corner_px"], a["corner_visible"], a["corner_ids"]):
        if not vis:
            continue
        assert -0.5 <= x <= W - 0.5 and -0.5 <= y <= H - 0.5
        from sim.cloth import ClothSpec, corner_vertex_ids
        spec = ClothSpec(name="t", size_x_m=0.30, size_y_m=0.50, count_x=GRID[0], count_y=GRID[1])
        pcorner = a["mesh_vertices"][corner_vertex_ids(spec)[cid]]
        zc = (T_cw[:3, :3] @ pcorner + T_cw[:3, 3])[2]
        xi, yi = int(np.clip(round(x), 0, W - 1)), int(np.clip(round(y), 0, H - 1))
        sl = np.s_[max(0, yi - 2): yi + 3, max(0, xi - 2): xi + 3]
        win = np.where(mask[sl], a["depth_clean_m"][sl], np.nan)
        assert np.nanmin(np.abs(win - zc)) < 0.015


def test_washer_without_cloth_and_mesh(tmp_path):
    sample, stats = make_sample("washer", "none", 3)
    assert stats["reason"] == "ok" and not sample.arrays["cloth_mask"].any()
    d = sample.arrays["depth_clean_m"]
    assert np.isfinite(d).mean() > 0.95   # the camera sees the machine front and the drum
    v, f = washer_mesh()
    assert len(v) < 2000 and f.max() < len(v)
    path = write_obj(tmp_path / "washer.obj")
    assert path.stat().st_size < 100_000
    # the OBJ in the repo (for viewers) is what the generator makes with default parameters
    from importlib.resources import files
    assert (files("sim") / "washer.obj").read_text() == path.read_text()


def test_cli_registers_generate():
    import argparse
    p = argparse.ArgumentParser()
    add_subcommands(p.add_subparsers(dest="cmd"))
    args = p.parse_args(["generate", "--scene", "washer", "--cloth", "none", "--count", "2", "--out", "x",
                         "--seed", "3", "--jobs", "2"])
    assert (args.scene, args.cloth, args.count, args.out, args.seed, args.jobs) == ("washer", "none", 2, "x", 3, 2)


def test_sample_from_file_round_trip(bin_scene):
    from sim.dataset import sample_from_file
    s = sample_from_file(bin_scene / "scene_00000.npz")
    assert s.scene.kind == "bin" and s.spec.count_x == GRID[0] and s.profile.name == "picoflexx"
    assert np.allclose(s.scene.bin_T_world, s.arrays["bin_T_world"])


def test_wide_bin_scene_records_its_draws_and_rebuilds():
    from sim.cloth import WIDE_HAND_TOWEL_SIZE_M
    from sim.scenes import scene_from_meta

    sample, stats = make_sample("bin", "hand_towel", 5, grid=GRID, params=FAST, randomize="wide")
    assert stats["reason"] == "ok"
    m = sample.meta
    assert m["randomize"] == "wide" and m["scene_params"]["randomize"] == "wide"
    assert m["scene_params"]["surround"] in ("floor", "table") and isinstance(m["scene_params"]["objects"], list)
    pose = m["camera"]["pose"]
    assert 0.4 <= pose["height_above_rim_m"] <= 1.2 + 1e-6 and 0.0 <= pose["tilt_deg"] <= 15.0 + 1e-6
    (x0, x1), (y0, y1) = WIDE_HAND_TOWEL_SIZE_M
    assert x0 <= m["cloth"]["size_x_m"] <= x1 and y0 <= m["cloth"]["size_y_m"] <= y1
    again = scene_from_meta(json.loads(json.dumps(m, default=float)))
    assert len(again.parts) == len(sample.scene.parts)
    assert all(np.array_equal(a, b) for a, b in zip(again.parts, sample.scene.parts))
    # the tuned default draws what it always drew
    tuned, _ = make_sample("bin", "none", 5)
    assert tuned.meta["randomize"] == "tuned" and "surround" not in tuned.meta["scene_params"]

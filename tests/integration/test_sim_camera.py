"""Camera operator: file readers (core) and the shell over real Zenoh."""

import numpy as np
import open3d as o3d

from operators.camera import fit_intrinsics, read_depth_file
from pipeline import msgs
from pipeline.testing import RunningGraph

K = np.array([[200.0, 0, 31.5], [0, 200.0, 23.5], [0, 0, 1]])


def _depth(h=48, w=64):
    d = np.full((h, w), 0.8, np.float32)
    d[10:20, 10:30] = 0.6
    d[0, 0] = np.nan
    return d


def test_read_png_npy_pcd(tmp_path):
    d = _depth()
    mm = np.nan_to_num(d * 1000).astype(np.uint16)
    o3d.io.write_image(str(tmp_path / "a.png"), o3d.geometry.Image(mm))
    np.save(tmp_path / "b.npy", d)
    np.save(tmp_path / "c.npy", mm)
    for name in ("a.png", "b.npy", "c.npy"):
        depth, k, _ = read_depth_file(tmp_path / name)
        assert np.isnan(depth[0, 0]) and np.allclose(depth[1:], d[1:], atol=1e-3) and k is None
    # organized PCD (ascii) from the same depth and K
    H, W = d.shape
    v, u = np.mgrid[0:H, 0:W]
    xyz = np.stack([(u - K[0, 2]) / K[0, 0] * d, (v - K[1, 2]) / K[1, 1] * d, d], -1).reshape(-1, 3)
    lines = ["VERSION .7", "FIELDS x y z", "SIZE 4 4 4", "TYPE F F F", "COUNT 1 1 1", f"WIDTH {W}", f"HEIGHT {H}",
             "VIEWPOINT 0 0 0 1 0 0 0", f"POINTS {W * H}", "DATA ascii"]
    lines += [" ".join("nan" if not np.isfinite(x) else f"{x:.6f}" for x in p) for p in xyz]
    (tmp_path / "d.pcd").write_text("\n".join(lines) + "\n")
    depth, k, _ = read_depth_file(tmp_path / "d.pcd")
    assert np.allclose(depth[1:], d[1:], atol=1e-5) and np.allclose(k, K, atol=1e-2)
    assert np.allclose(fit_intrinsics(xyz.reshape(H, W, 3)), K, atol=1e-2)


def test_camera_files_source_publishes_depth_info_and_tf(tmp_path):
    frames = tmp_path / "frames"
    frames.mkdir()
    for i in range(2):
        np.save(frames / f"f{i}.npy", _depth() + 0.1 * i)
    g = f"""\
name: t
nodes:
  - id: camera
    operator: operators.camera:Camera
    params: {{source: files, path: "{frames}", K: [200.0, 200.0, 31.5, 23.5], rate_hz: 20}}
"""
    with RunningGraph(tmp_path, g) as run:
        with run.tap("laundry/camera/depth", "sensor_msgs/msg/Image") as td, \
                run.tap("laundry/camera/camera_info", "sensor_msgs/msg/CameraInfo") as ti, \
                run.tap("laundry/tf", "tf2_msgs/msg/TFMessage") as tt:
            _, img, _ = td.next(timeout=30)
            _, info, _ = ti.next(timeout=10)
            _, tf, _ = tt.next(timeout=10)
        depth = msgs.depth_array(img)
        assert depth.shape == (48, 64) and img.encoding == "32FC1"
        assert np.allclose(msgs.intrinsics(info), K)
        T = msgs.transforms(tf)[("world", "camera")]
        assert np.allclose(T[2, 3], 1.0) and np.allclose(T[:3, 2], [0, 0, -1])
        run.stop()


def test_camera_sim_source_publishes_simulated_frames(tmp_path):
    cache = tmp_path / "cache"
    g = f"""\
name: t
nodes:
  - id: camera
    operator: operators.camera:Camera
    params: {{source: sim, scene: bin, cloth: hand_towel, grid: [8, 12], seed: 2, rate_hz: 10, cache_dir: "{cache}"}}
"""
    with RunningGraph(tmp_path, g) as run:
        with run.tap("laundry/camera/depth", "sensor_msgs/msg/Image") as td, \
                run.tap("laundry/tf", "tf2_msgs/msg/TFMessage") as tt:
            _, a, _ = td.next(timeout=90)
            _, b, _ = td.next(timeout=10)
            _, tf, _ = tt.next(timeout=10)
        da, db = msgs.depth_array(a), msgs.depth_array(b)
        assert da.shape == (171, 224) and np.isfinite(da).mean() > 0.5
        assert not np.array_equal(da, db, equal_nan=True)   # fresh noise every frame
        assert ("world", "camera") in msgs.transforms(tf)
        run.stop()
    assert len(list(cache.glob("bin_hand_towel_picoflexx_8x12_*.npz"))) == 1   # kept for the next start


def test_sim_record_writes_a_camera_stream_and_ground_truth(tmp_path):
    from pipeline.recording.fileinfo import read_info
    from sim.dataset import load_sample
    from sim.record import record

    out = record(tmp_path / "w.mcap", "washer", "none", frames=3, seed=1)
    info = read_info(out["mcap"])
    counts = {k: c.count for k, c in info.channels.items()}
    truth = {f"laundry/camera/truth/{k}": 1 for k in ("depth_clean", "cloth_mask", "hem_mask", "ridge_map", "uv",
                                                      "corners")}
    assert counts == {"laundry/camera/depth": 3, "laundry/camera/camera_info": 3, "laundry/tf": 3, **truth}
    assert all(c.missed == 0 for c in info.channels.values())
    arrays, meta = load_sample(out["ground_truth"])
    assert meta["scene"] == "washer" and arrays["depth_m"].shape == (171, 224)
    # The truth in the recording is the truth beside it.
    from mcap.reader import make_reader

    from pipeline import msgs

    with open(out["mcap"], "rb") as f:
        got = {ch.topic: msgs.decode(m.data, sch.name) for sch, ch, m in make_reader(f).iter_messages()
               if "/truth/" in ch.topic}
    np.testing.assert_array_equal(msgs.float_array(got["laundry/camera/truth/depth_clean"]), arrays["depth_clean_m"])
    mask = np.asarray(got["laundry/camera/truth/cloth_mask"].data).reshape(171, 224) > 0
    np.testing.assert_array_equal(mask, arrays["cloth_mask"])
    assert list(got["laundry/camera/truth/corners"].ids) == list(arrays["corner_ids"])

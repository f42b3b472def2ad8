"""``laundry run graphs/towel.yaml --set camera.source=files --set camera.path=DIR`` on a folder of a
user's organized clouds (binary PCD, ascii PCD, (H, W, 3) npy) and one corrupt file: grasp candidates
without training anything, the corrupt file skipped with its name in the log, the graph running on."""

from pathlib import Path

import numpy as np

from evaluation.hems.scenes import make_towel_scene
from geometry.camera import back_project
from pipeline import msgs
from pipeline.testing import RunningGraph, wait_for

GRAPH = Path(__file__).resolve().parents[2] / "graphs" / "towel.yaml"


def write_pcd(path: Path, xyz: np.ndarray, binary: bool) -> None:
    """An organized PCD (x y z float32), as PCL and structured-light drivers write them."""
    H, W, _ = xyz.shape
    head = ["VERSION .7", "FIELDS x y z", "SIZE 4 4 4", "TYPE F F F", "COUNT 1 1 1", f"WIDTH {W}", f"HEIGHT {H}",
            "VIEWPOINT 0 0 0 1 0 0 0", f"POINTS {W * H}", f"DATA {'binary' if binary else 'ascii'}"]
    pts = xyz.reshape(-1, 3).astype(np.float32)
    if binary:
        path.write_bytes(("\n".join(head) + "\n").encode() + pts.tobytes())
    else:
        path.write_text("\n".join(head + [" ".join("nan" if not np.isfinite(v) else f"{v:.5f}" for v in p)
                                          for p in pts]) + "\n")


def test_towel_graph_on_a_folder_of_organized_clouds(tmp_path):
    clouds = tmp_path / "clouds"
    clouds.mkdir()
    for i, seed in enumerate((77, 78, 79)):
        s = make_towel_scene(seed)
        xyz = back_project(s["depth_m"], s["K"], organized=True)[0]
        if i == 0:
            write_pcd(clouds / "a_towel.pcd", xyz, binary=True)
        elif i == 1:
            write_pcd(clouds / "b_towel.pcd", xyz, binary=False)
        else:
            np.save(clouds / "c_towel.npy", xyz.astype(np.float32))
    (clouds / "0_corrupt.pcd").write_text("VERSION .7\nFIELDS x y z\nWIDTH 10\nHEIGHT 10\nDATA binary\nshort")
    sets = ["camera.source=files", f"camera.path={clouds}", "camera.rate_hz=2"]
    with RunningGraph(tmp_path, GRAPH, sets=sets) as run:
        wait_for(lambda: (run.run_dir / "bus.json").read_text().strip(), 10, what="bus.json written")
        got = []
        with run.tap("laundry/hems/grasps", "geometry_msgs/msg/PoseArray") as grasps, \
                run.tap("laundry/hems/status", "laundry_msgs/msg/Status") as status:
            wait_for(lambda: got.extend(m for _, m, _ in grasps.drain()) or sum(len(m.poses) == 5 for m in got) >= 3,
                     120, interval=0.5, what="three frames with five grasp candidates")
            st = [m for _, m, _ in status.drain()]
        assert run.stop() == 0
    assert all(m.header.frame_id == "camera" for m in got)
    P = msgs.pose_matrices(next(m for m in got if len(m.poses) == 5))
    assert np.all((P[:, 2, 3] > 0.3) & (P[:, 2, 3] < 1.5))      # on the towel, in front of the camera
    assert {m.code for m in st} <= {"ok"}, [(m.code, m.detail) for m in st]
    assert "0_corrupt.pcd" in run.output and "restarting" not in run.output

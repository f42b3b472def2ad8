"""The HemGrasps node on bad input, real processes over real Zenoh: an empty table, all-NaN depth, a
wrong encoding, a size mismatch, a corrupt database and a missing model file each give a clear status
(naming the file where there is one) and no candidates, and the node keeps running: a good frame after
them gets candidates."""

import numpy as np

from evaluation.hems.scenes import make_towel_scene
from pipeline import bus, msgs
from pipeline.testing import RunningGraph, wait_for

GRAPH = """\
name: hems-bad
nodes:
  - id: hems
    operator: operators.hems.node:HemGrasps
    params: {{method: learned}}
    inputs: {{depth: /laundry/test/depth, camera_info: /laundry/test/camera_info}}
  - id: hemsdb
    operator: operators.hems.node:HemGrasps
    params: {{database: {db}}}
    inputs: {{depth: /laundry/test/depth, camera_info: /laundry/test/camera_info}}
  - id: hemsmodel
    operator: operators.hems.node:HemGrasps
    params: {{method: learned, model: {model}}}
    inputs: {{depth: /laundry/test/depth, camera_info: /laundry/test/camera_info}}
"""


def put(session, key, msg, typename):
    session.put(key, bytes(msgs.encode(msg, typename)), encoding=bus.encoding(typename))


def test_bad_input_gives_a_status_and_the_node_keeps_running(tmp_path):
    corrupt = tmp_path / "corrupt_db.npz"
    corrupt.write_bytes(b"PK\x03\x04 not a zip archive at all")
    missing = tmp_path / "no_such_model.npz"
    scene = make_towel_scene(77)
    H, W = scene["depth_m"].shape
    table = np.full((H, W), 0.7, np.float32)                   # a bare table: nothing on it
    cases = [
        ("empty table", msgs.depth_image(table, 1), "no_cloth", "table"),
        ("all NaN", msgs.depth_image(np.full((H, W), np.nan, np.float32), 1), "no_valid_depth", "no valid depth"),
        ("rgb8", msgs.make("sensor_msgs/msg/Image", header=msgs.header(1, "camera"), height=H, width=W,
                           encoding="rgb8", is_bigendian=0, step=3 * W, data=np.zeros(3 * W * H, np.uint8)),
         "bad_input", "'rgb8'"),
        ("size mismatch", msgs.depth_image(scene["depth_m"][:100, :100], 1), "bad_input", "camera_info is"),
        ("towel", msgs.depth_image(scene["depth_m"], 1), "ok", "hem elements"),
    ]
    with RunningGraph(tmp_path, GRAPH.format(db=corrupt, model=missing)) as run:
        wait_for(lambda: (run.run_dir / "bus.json").read_text().strip(), 10, what="bus.json written")
        s = run.session()
        with run.tap("laundry/hems/status", "laundry_msgs/msg/Status") as st, \
                run.tap("laundry/hems/grasps", "geometry_msgs/msg/PoseArray") as grasps, \
                run.tap("laundry/hemsdb/status", "laundry_msgs/msg/Status") as st_db, \
                run.tap("laundry/hemsmodel/status", "laundry_msgs/msg/Status") as st_model:
            for name, depth_msg, code, says in cases:
                got = []

                def answered():
                    put(s, "laundry/test/camera_info", msgs.camera_info(scene["K"], W, H, 1),
                        "sensor_msgs/msg/CameraInfo")
                    put(s, "laundry/test/depth", depth_msg, "sensor_msgs/msg/Image")
                    got.extend(m for _, m, _ in st.drain())
                    return any(m.code == code and says in m.detail for m in got)

                try:
                    wait_for(answered, 90, interval=1.0, what=f"status {code} for the {name} frame")
                except TimeoutError:
                    print(run.output[-3000:], [(m.code, m.detail) for m in got])
                    raise
                g = [m for _, m, _ in grasps.drain()]
                assert g, name
                if code != "ok":
                    assert len(g[-1].poses) == 0, f"{name}: candidates on bad input"
            db_status, model_status = [], []

            def both_said():                                    # the other two nodes, on the towel frame
                put(s, "laundry/test/camera_info", msgs.camera_info(scene["K"], W, H, 1), "sensor_msgs/msg/CameraInfo")
                put(s, "laundry/test/depth", cases[-1][1], "sensor_msgs/msg/Image")
                db_status.extend(m for _, m, _ in st_db.drain())
                model_status.extend(m for _, m, _ in st_model.drain())
                return {m.code for m in db_status} >= {"bad_database"} and {m.code for m in model_status} >= {"no_model"}

            wait_for(both_said, 90, interval=1.0, what="statuses of the nodes with a corrupt database / missing model")
        assert run.stop() == 0
    assert len(g[-1].poses) == 5                                 # the good frame after the bad ones
    assert any(m.code == "bad_database" and str(corrupt) in m.detail for m in db_status), \
        [(m.code, m.detail) for m in db_status]
    assert any(m.code == "no_model" and str(missing) in m.detail and "does not exist" in m.detail
               for m in model_status), [(m.code, m.detail) for m in model_status]
    assert "restarting" not in run.output
    assert f"{missing} does not exist" in run.output                # the startup error names the file

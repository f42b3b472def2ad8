"""The default graph closes the loop: real processes, real Zenoh, the simulated world measures a
grasp's outcome, the executive tallies it, and both land in the MCAP recording (read with rosbags)."""

import json
from pathlib import Path

from rosbags.highlevel import AnyReader

from pipeline.testing import RunningGraph

DEFAULT_GRAPH = Path(__file__).parents[2] / "pipeline.yaml"


def test_default_graph_publishes_and_records_a_measured_grasp_outcome(tmp_path):
    rec = tmp_path / "loop.mcap"
    # fresh scene (no cache in tmp_path): the first start simulates it, as on a new machine
    with RunningGraph(tmp_path, DEFAULT_GRAPH, args=["--record", str(rec)]) as run:
        with run.tap("laundry/camera/grasp_outcome", "laundry_msgs/msg/Status") as outcomes:
            _, msg, _ = outcomes.next(timeout=150)
            assert msg.code in ("held", "dropped", "missed", "low_lift")
            detail = json.loads(msg.detail)
            assert detail["attempt"] == 1 and detail["bin_cloth_names"] == ["hand_towel"]
        run.wait_output("success rate hand_towel", timeout=10)
        assert run.stop() == 0
    got = {}
    with AnyReader([rec]) as r:
        for conn, _t, raw in r.messages():
            if conn.topic in ("laundry/camera/grasp_outcome", "laundry/executive/stats", "laundry/camera/world_state"):
                got.setdefault(conn.topic, []).append(r.deserialize(raw, conn.msgtype))
    assert [m.code for m in got["laundry/camera/grasp_outcome"]][:1] == [msg.code]
    stats = json.loads(got["laundry/executive/stats"][-1].detail)
    assert stats["hand_towel"]["grasps"] >= 1
    assert {"ready", "holding"} <= {m.code for m in got["laundry/camera/world_state"]}

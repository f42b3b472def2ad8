"""pipeline.pairing: paired inputs hand each primary over with its partners, whatever the order
the messages arrive in (the runtime's hook; replayed recordings in every key order are in
tests/integration/test_replay_barrier.py)."""

import itertools

import pytest

from pipeline.node import Input, Meta, Operator
from pipeline.pairing import Pairer


def meta(stamp):
    return Meta("k", 0, stamp, 0)


def inputs(by="latest", queue=1):
    return {"depth": Input("sensor_msgs/msg/Image", queue=queue, pair_with=("camera_info",), pair_by=by),
            "camera_info": Input("sensor_msgs/msg/CameraInfo"),
            "tf": Input("tf2_msgs/msg/TFMessage")}


def run(p, events):
    out = []
    for name, msg, stamp in events:
        out += [(n, m, mt.paired) for n, m, mt in p.offer(name, msg, meta(stamp))]
    return out


@pytest.mark.parametrize("by", ["latest", "stamp"])
@pytest.mark.parametrize("order", list(itertools.permutations(["depth", "camera_info", "tf"])))
def test_one_frame_in_every_order_is_handed_over_once(by, order):
    frame = {"depth": ("D1", 5), "camera_info": ("C1", 5), "tf": ("T1", 5)}
    out = run(Pairer(inputs(by)), [(k, *frame[k]) for k in order])
    assert [x for x in out if x[0] == "depth"] == [("depth", "D1", {"camera_info": "C1"})]
    assert [x[0] for x in out if x[0] != "depth"] == ["tf"]        # partners come only with their primary


@pytest.mark.parametrize("by", ["latest", "stamp"])
def test_frames_interleaved_any_way_pair_by_stamp_or_latest(by):
    # depth of frame 2 before camera_info of frame 2; a latched-style repeat is not needed for latest
    ev = [("depth", "D1", 1), ("camera_info", "C1", 1), ("depth", "D2", 2), ("camera_info", "C2", 2),
          ("camera_info", "C3", 3), ("depth", "D3", 3)]
    out = run(Pairer(inputs(by)), ev)
    got = [(m, paired["camera_info"]) for n, m, paired in out]
    if by == "stamp":
        assert got == [("D1", "C1"), ("D2", "C2"), ("D3", "C3")]
    else:
        assert got == [("D1", "C1"), ("D2", "C1"), ("D3", "C3")]


def test_latest_with_one_camera_info_for_many_frames():
    out = run(Pairer(inputs("latest", queue=4)), [("depth", "D1", 1), ("depth", "D2", 2), ("camera_info", "C0", 0),
                                                   ("depth", "D3", 3)])
    assert [(m, p["camera_info"]) for _, m, p in out] == [("D1", "C0"), ("D2", "C0"), ("D3", "C0")]


def test_held_beyond_the_queue_and_unpaired_are_counted():
    drops = []
    p = Pairer(inputs("latest", queue=1), lambda n, k, why: drops.append((n, k, why)))
    assert run(p, [("depth", "D1", 1), ("depth", "D2", 2)]) == []
    assert drops == [("depth", 1, "held")]
    assert [m for _, m, _ in run(p, [("camera_info", "C", 2)])] == ["D2"]

    drops.clear()
    p = Pairer(inputs("stamp", queue=4), lambda n, k, why: drops.append((n, k, why)))
    out = run(p, [("depth", "D1", 1), ("camera_info", "C2", 2), ("depth", "D2", 2)])
    assert [m for _, m, _ in out] == ["D2"] and drops == [("depth", 1, "unpaired")]


def test_stamp_slop():
    i = {"depth": Input("sensor_msgs/msg/Image", pair_with="camera_info", pair_by="stamp", pair_slop_s=0.01),
         "camera_info": Input("sensor_msgs/msg/CameraInfo")}
    out = run(Pairer(i), [("camera_info", "C", 1_000_000_000), ("depth", "D", 1_005_000_000)])
    assert out == [("depth", "D", {"camera_info": "C"})]


def test_bad_declarations_name_the_operator_and_input():
    with pytest.raises(ValueError, match="Bad: input 'depth' is paired with 'info', which is not an input"):
        class Bad(Operator):
            inputs = {"depth": Input("sensor_msgs/msg/Image", pair_with=("info",))}
    with pytest.raises(ValueError, match="pair_by must be one of"):
        Input("sensor_msgs/msg/Image", pair_with=("x",), pair_by="nearest")


def test_graph_validation_names_an_unconnected_partner(tmp_path):
    from pipeline.graph import GraphError, load

    g = tmp_path / "g.yaml"
    g.write_text("name: t\nnodes:\n  - id: w\n    operator: operators.wrinkles.node:WrinkleGrasps\n"
                 "    inputs: {depth: /laundry/x/depth}\n")
    with pytest.raises(GraphError) as e:
        load(str(g))
    assert any("input 'depth' is handled together with 'camera_info', which is not connected" in p
               for p in e.value.problems), e.value.problems

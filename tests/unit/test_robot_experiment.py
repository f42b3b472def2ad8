"""laundry experiment: the summary and table of measured outcomes, and the verb is registered."""

import json

from pipeline.cli import build_parser
from robot.experiment import merge_summaries, summarise, table


def rec(outcome, cloth="hand_towel", lift=1.0, in_bin=1):
    return {"outcome": outcome, "cloth_names": [cloth] if outcome != "missed" else [], "bin_cloth_names": [cloth],
            "lift_m": lift,
            "wall_time_s": 2.0, "in_bin": in_bin}


def test_summary_counts_rates_and_table():
    records = [rec("held"), rec("held"), rec("dropped", lift=0.1), rec("missed", lift=0.0)]
    s = summarise(records, not_executed=2, wall_s=80.0, experiment="bin-picking")
    assert (s["grasps"], s["held"], s["dropped"], s["missed"], s["not_executed"]) == (4, 2, 1, 1, 2)
    assert s["success_rate"] == 0.5 and s["by_cloth"]["hand_towel"]["grasps"] == 4
    json.dumps(s)
    t = table(s)
    assert "50%" in t and "not executed" in t


def test_several_cloths_one_bin_each_merged_per_cloth():
    a = summarise([rec("held"), rec("missed")], 0, 30.0, wall_per_grasp_s=10.0, stalled=False, interrupted=False,
                  graph_exit=None, experiment="bin-picking")
    b = summarise([rec("held", "shirt"), rec("held", "shirt"), rec("dropped", "shirt")], 1, 40.0,
                  wall_per_grasp_s=14.0, stalled=False, interrupted=False, graph_exit=None, experiment="bin-picking")
    s = merge_summaries([a, b], 75.0)
    assert (s["grasps"], s["held"], s["missed"], s["dropped"], s["not_executed"]) == (5, 3, 1, 1, 1)
    assert s["by_cloth"]["hand_towel"]["grasps"] == 2 and s["by_cloth"]["shirt"]["held"] == 2
    assert s["success_rate"] == 0.6 and s["wall_per_grasp_s"] == 12.0 and len(s["blocks"]) == 2
    t = table(s)
    assert "shirt" in t and "hand_towel" in t and "60%" in t
    json.dumps(s)


def test_empty_bin_summary_and_verb_registered():
    s = summarise([rec("held", in_bin=3), rec("missed"), rec("held", in_bin=0)], 0, 10.0,
                  emptied=True, grasps_to_empty=3, left_in_bin=0, clothes=4)
    assert "grasps needed: 3" in table(s)
    args = build_parser().parse_args(["experiment", "empty-bin", "--clothes", "4"])
    assert args.kind == "empty-bin" and args.clothes == 4


def test_place_bin_tuned_stands_every_seed_where_the_graphs_bin_stands():
    from pathlib import Path

    import numpy as np

    from robot.experiment import bin_at_tuned_placement
    from robot.reach import bin_in_robot_world, graph_placement

    graph = Path(__file__).parents[2] / "pipeline.yaml"
    origin1, yaw1 = graph_placement(graph)
    T1, _ = bin_in_robot_world(1, origin1, yaw1)
    assert bin_at_tuned_placement(1, graph) == (origin1, round(yaw1, 4))
    for seed in (2, 3, 5):
        origin, yaw = bin_at_tuned_placement(seed, graph)
        T, _ = bin_in_robot_world(seed, origin, yaw)
        np.testing.assert_allclose(T[:3, 3], T1[:3, 3], atol=1e-3)
        turn = np.arctan2(T[1, 0], T[0, 0]) - np.arctan2(T1[1, 0], T1[0, 0])
        assert abs((turn + np.pi / 2) % np.pi - np.pi / 2) < 1e-3        # the same way round, up to a half turn
        assert origin[2] == origin1[2]

"""The bin-picking cycle (grasp, lift 1 m straight up, release over the bin) is reachable from the
default graph's bin placement (``pipeline.yaml``: sim_origin_m, sim_yaw_rad); ``python -m robot.reach``
runs the full grid (robot/README.md)."""

import numpy as np
import pytest

from robot.placements import SCENES
from robot.model import load_arm
from robot.reach import bin_in_robot_world, graph_placement, reach_grid, top_grasp


def test_top_grasp_frame():
    T = np.eye(4)
    T[:3, 3] = [0.4, 0.3, -0.6]
    G = top_grasp(T, (0.1, 0.0, 0.05), 0.0)
    np.testing.assert_allclose(G[:3, 3], [0.5, 0.3, -0.55])
    np.testing.assert_allclose(G[:3, 2], [0, 0, -1])
    assert np.linalg.det(G[:3, :3]) == pytest.approx(1.0)


def test_graph_bin_is_in_front_of_the_left_arm_and_seen():
    origin, yaw = graph_placement()
    T, size = bin_in_robot_world(1, origin, yaw)
    assert 0.3 < T[0, 3] < 0.6 and 0.1 < T[1, 3] < 0.5   # in front of the left shoulder (0.11, 0.31)
    assert -0.7 < T[2, 3] < -0.5                           # the floor below the torso frame
    assert abs(T[0, 0]) < 0.05                             # long side across the robot


def test_lift_1m_reachable_at_centre_and_hard_corners():
    """Centre, and the corner nearest the body high on a pile (the hardest lift: 0.97 m in the grid)."""
    origin, yaw = graph_placement()
    T, size = bin_in_robot_world(1, origin, yaw)
    pts = []
    for fractions, h in (((0.0,), 0.10), ((-1.0,), 0.20)):
        pts += reach_grid(load_arm("baxter_left"), T, size, SCENES["baxter_left"], fractions, (h,), (0.0,))
    for p in pts:
        assert p.success, p
        assert p.lift_m >= 0.95, p


def test_chained_cycles_and_summary():
    from robot.reach import chain_cycles, chain_summary

    T, size = bin_in_robot_world(1, *graph_placement())
    rows = chain_cycles(load_arm("baxter_left"), T, size, SCENES["baxter_left"], 2, seed=0)
    assert [r["k"] for r in rows] == [0, 1] and all(r["ok"] for r in rows)   # the first two of seed 0 complete
    s = chain_summary(rows + [{"ok": False, "phases": ["pre_grasp", "return_home", "failed"], "lift_m": None}] * 2)
    assert s["cycles"] == 4 and s["complete"] == 2 and s["longest_failure_run"] == 2 and s["return_home"] == 2

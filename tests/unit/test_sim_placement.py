"""Placed towels (sim.placement): laid on the table, settled, mostly spread, deterministic, recorded."""

import argparse

import numpy as np
import pytest

from sim.cli import add_subcommands
from sim.cloth import cloth_spec
from sim.dataset import make_sample
from sim.placement import place, top_area_share
from sim.scenes import make_scene

GRID = (10, 16)
SEED = 1   # two corners held, one edge flap: measured area share 0.99 at this grid
MIN_AREA_SHARE = 0.8   # measured 0.96-1.0 without a fold, 0.76-0.99 with a flap, ~0.47 after a half fold


@pytest.fixture(scope="module")
def placed():
    sample, stats = make_sample("table", "hand_towel", SEED, grid=GRID, placement="placed")
    assert sample is not None, stats
    return sample, stats


def test_placed_towel_is_settled_on_the_table_and_spread(placed):
    sample, stats = placed
    assert stats["reason"] == "ok" and stats["settled"]
    v = sample.arrays["mesh_vertices"]
    sp = sample.meta["scene_params"]
    T = sample.scene.T_world_object
    local = (v - T[:3, 3]) @ T[:3, :3]
    hx, hy = np.array(sp["top_size_m"]) / 2
    assert np.all(np.abs(local[:, 0]) < hx) and np.all(np.abs(local[:, 1]) < hy)
    assert local[:, 2].min() > -0.005 and local[:, 2].max() < 0.05   # lying on the top, at most a few layers
    share = top_area_share(sample.spec, v, sample.arrays["mesh_faces"])
    assert share >= MIN_AREA_SHARE, share
    pm = sample.meta["placement"]
    assert pm["kind"] == "placed" and abs(pm["area_share"] - share) < 1e-3
    drawn = pm["drawn"]
    assert drawn["grasp"]["kind"] in ("one_corner", "one_edge_point", "two_corners", "two_edge_points")
    assert 1 <= len(drawn["grasp"]["vertex_ids"]) <= 2
    assert 0.3 <= drawn["side_speed_m_s"] <= 0.6 and drawn["travel_m"] > 0
    assert len(drawn["folds"]) <= 2 and all(f["kind"] in ("half_fold", "corner_flap", "edge_flap")
                                            for f in drawn["folds"])
    assert list(pm["params"]["side_speed_m_s"]) == [0.3, 0.6]
    assert sample.arrays["cloth_mask"].sum() > 0 and sample.arrays["hem_mask"].sum() > 0


def test_placed_is_deterministic_for_a_seed(placed):
    sample, _ = placed
    scene = make_scene("table", SEED)
    _, res = place(scene, cloth_spec("hand_towel", GRID), SEED)
    np.testing.assert_array_equal(res.vertices, sample.arrays["mesh_vertices"])
    assert res.drawn == sample.meta["placement"]["drawn"]


def test_placed_is_for_the_table_and_crumpled_stays_the_default():
    with pytest.raises(ValueError, match="table"):
        make_sample("bin", "hand_towel", 0, grid=GRID, placement="placed")
    with pytest.raises(ValueError, match="placement"):
        make_sample("table", "hand_towel", 0, grid=GRID, placement="folded")
    p = argparse.ArgumentParser()
    add_subcommands(p.add_subparsers(dest="command"))
    assert p.parse_args(["generate", "--scene", "table", "--out", "x"]).placement == "crumpled"
    assert p.parse_args(["generate", "--scene", "table", "--out", "x", "--placement", "placed"]).placement == "placed"

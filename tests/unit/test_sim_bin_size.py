"""Bin-size option of the bin scenes: default draw unchanged, ranges respected, stored and rebuilt."""

import argparse

import numpy as np
import pytest

from sim.cli import add_subcommands
from sim.scenes import BIN_INNER_RANGE_M, bin_inner_range, make_scene, scene_from_meta



def test_default_range_draws_what_the_fixed_range_drew():
    # the original draw, inlined: uniform(0.40, 0.60), uniform(0.30, 0.45), uniform(0.15, 0.30), then pose
    for seed in (0, 7, 6000000000, 8000000001):
        rng = np.random.default_rng([seed, 1])
        inner = [rng.uniform(0.40, 0.60), rng.uniform(0.30, 0.45), rng.uniform(0.15, 0.30)]
        centre = [rng.uniform(0.55, 0.70), rng.uniform(-0.10, 0.10)]
        yaw = rng.uniform(-np.pi / 6, np.pi / 6)
        for sc in (make_scene("bin", seed), make_scene("bin", seed, bin_inner_range_m=BIN_INNER_RANGE_M)):
            assert sc.params["inner_size_m"] == inner
            assert sc.params["center_m"][:2] == centre and sc.params["yaw_rad"] == yaw


def test_range_is_respected_and_only_the_size_changes():
    r = ((0.50, 0.70), (0.40, 0.55))
    sizes = []
    for seed in range(40):
        a, b = make_scene("bin", seed), make_scene("bin", seed, bin_inner_range_m=r)
        x, y, d = b.params["inner_size_m"]
        assert 0.50 <= x <= 0.70 and 0.40 <= y <= 0.55
        assert d == a.params["inner_size_m"][2] and b.params["yaw_rad"] == a.params["yaw_rad"]
        assert b.params["center_m"] == a.params["center_m"]
        sizes.append((x, y))
    assert np.ptp(np.array(sizes), axis=0).min() > 0.1  # still random across seeds
    fixed = make_scene("bin", 3, bin_inner_range_m=((0.6, 0.6), (0.5, 0.5)))
    assert fixed.params["inner_size_m"][:2] == [0.6, 0.5]


def test_stored_range_rebuilds_the_same_bin():
    r = ((0.50, 0.70), (0.40, 0.55))
    sc = make_scene("bin", 11, bin_inner_range_m=r)
    meta = {"scene": "bin", "seed": 11, "has_cloth": True, "scene_params": sc.params}
    again = scene_from_meta(meta)
    assert again.params == sc.params
    assert all(np.array_equal(p, q) for p, q in zip(again.parts, sc.parts))
    # files written before the option have no inner_range_m: the default range
    old = {"scene": "bin", "seed": 11, "has_cloth": True, "scene_params": {"inner_size_m": [0, 0, 0]}}
    assert scene_from_meta(old).params["inner_size_m"] == make_scene("bin", 11).params["inner_size_m"]
    assert scene_from_meta({"scene": "table", "seed": 2, "scene_params": {}}).kind == "table"


def test_bad_ranges_and_cli():
    for bad in (((0.7, 0.5), (0.4, 0.5)), ((0.0, 0.5), (0.4, 0.5)), (0.5, 0.6, 0.4)):
        with pytest.raises(ValueError):
            bin_inner_range(bad)
    with pytest.raises(ValueError):
        make_scene("table", 1, bin_inner_range_m=BIN_INNER_RANGE_M)
    assert bin_inner_range([0.5, 0.7, 0.4, 0.55]) == ((0.5, 0.7), (0.4, 0.55))
    parser = argparse.ArgumentParser()
    add_subcommands(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["generate", "--scene", "bin", "--out", "x", "--bin-size", "0.5", "0.7", "0.4", "0.55"])
    assert args.bin_size == [0.5, 0.7, 0.4, 0.55]
    assert parser.parse_args(["generate", "--scene", "bin", "--out", "x"]).bin_size is None

"""The committed sample recordings: complete, readable by an independent reader, truth consistent."""

from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from pipeline import msgs

SAMPLES = sorted((Path(__file__).parents[2] / "recordings").glob("sample-*.mcap"))


def test_there_are_samples_of_every_scene():
    assert {p.stem for p in SAMPLES} == {"sample-bin", "sample-washer", "sample-table"}


@pytest.mark.parametrize("path", SAMPLES, ids=lambda p: p.stem)
def test_sample_decodes_with_rosbags_and_its_truth_matches_the_npz(path):
    from sim.dataset import load_sample

    store = get_typestore(Stores.ROS2_HUMBLE)
    with AnyReader([path], default_typestore=store) as reader:
        topics = {c.topic for c in reader.connections}
        assert {"laundry/camera/depth", "laundry/camera/camera_info", "laundry/tf",
                "laundry/camera/truth/cloth_mask", "laundry/camera/truth/corners"} <= topics
        depth = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()
                 if c.topic == "laundry/camera/depth"]
    arrays, meta = load_sample(path.with_name(path.stem + "_scene.npz"))
    assert len(depth) >= 2
    d = msgs.depth_array(depth[0])
    assert d.shape == arrays["depth_m"].shape
    # Noisy depth of the stream agrees with the scene's clean depth where both have data.
    both = np.isfinite(d) & np.isfinite(arrays["depth_clean_m"])
    assert both.mean() > 0.5
    assert np.median(np.abs(d[both] - arrays["depth_clean_m"][both])) < 0.02

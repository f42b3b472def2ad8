"""``laundry bench hems``'s measurement: every method on every image, interleaved, the baseline scaled."""

import numpy as np

from evaluation.hems.bench import format_table, measure
from evaluation.hems.scenes import make_towel_scene
from operators.hems import core
from operators.hems.database import Sample, build_database
from operators.hems.scorer import DEFAULT_MODEL, load_scorer


def test_measure_times_vote_learned_and_the_original_on_the_same_images():
    p = core.HemParams(n_clusters=40, coarse_clusters=8, max_pairs_for_clustering=2000, match_shortlist=2)
    scenes = [make_towel_scene(s) for s in (1, 2, 3)]
    samples = []
    for i, sc in enumerate(scenes):
        el = core.extract_hem_elements(sc["depth_m"], sc["K"], p)
        samples.append(Sample(f"s{i}", el, (0, len(el) - 1), (0, 1)))
    db = build_database(samples, p).subset([0, 1, 2, 0, 1, 2])
    images = [(sc["depth_m"], sc["K"]) for sc in scenes[:2]]
    out = measure(images, db, load_scorer(DEFAULT_MODEL), repeats=2, original_rows=1)
    names = [r["method"] for r in out["rows"]]
    assert names == ["vote k=40", "learned", "original"]
    assert out["db_rows"] == 6 and out["images"] == 2 and out["repeats"] == 2
    for r in out["rows"][:2]:
        assert r["status"] == {"ok": 4} and r["cpu_s_per_image"] > 0
    assert out["rows"][2]["estimated_from_rows"] == 1
    assert out["vote_over_target"] == round(out["rows"][0]["cpu_s_per_image"] / 0.2, 3)
    text = format_table({**out, "image_size": "320x240", "database": "test", "load_before": [1, 1, 1],
                         "load_after": [1, 1, 1], "cpus": 2})
    assert "vote k=40" in text and "original" in text and "load before" in text

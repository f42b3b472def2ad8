import math

from evaluation.robot import bench


def test_bench_runs_and_reports_every_controller():
    r = bench.run(ticks=80, verbose=False, repeats=2)
    assert "ours_pinv" in r and "pink_fastest" in r
    for name, fig in r.items():
        if not isinstance(fig, dict) or "p50_ms" not in fig:   # load, targets
            continue
        assert math.isfinite(fig["p50_ms"]) and fig["p99_ms"] >= fig["p50_ms"], name
    assert r["ours_pinv"]["tracking_error_p50_mm"] < 5.0

"""``benchmarks/env_speed.py --baseline-rev``: its workers and the old-against-new summary."""

from __future__ import annotations

import json

import pytest

from benchmarks import env_speed as bench
from benchmarks.env_timing import SINGLE_ENV_CASES, Timing


def test_compare_runs_gives_new_over_baseline() -> None:
    baseline = [
        Timing(walls=[1.0, 1.0], cpu=2.0, units_per_burst=100),
        Timing(walls=[2.0], cpu=2.0, units_per_burst=100),
    ]
    new = [
        Timing(walls=[0.5, 0.5], cpu=1.0, units_per_burst=100),
        Timing(walls=[2.0], cpu=1.0, units_per_burst=100),
    ]
    summary = bench.compare_runs(baseline, new)
    assert summary["runs_wall_per_second"] == {"baseline": [100.0, 50.0], "new": [200.0, 50.0]}
    assert summary["pair_ratios_wall"] == [2.0, 1.0] and summary["median_pair_ratio_wall"] == 1.5
    assert summary["ratio_new_over_baseline"]["per_second_wall"] == 2.0  # best over best
    assert summary["ratio_new_over_baseline"]["per_second_best_burst"] == 2.0


def test_worker_measures_the_tree_it_is_given() -> None:
    worker = bench.Worker(bench.REPO_ROOT)
    try:
        timing = worker.fly(SINGLE_ENV_CASES[0], 20)
    finally:
        worker.close()
    assert timing.units_per_burst == 20 and len(timing.walls) == 1 and timing.walls[0] > 0


@pytest.mark.expensive
def test_baseline_comparison_end_to_end(tmp_path) -> None:
    """The checkout against its own HEAD (compiles an exported copy): both rates and their ratio recorded."""
    out = tmp_path / "compare.json"
    bench.main(["--baseline-rev", "HEAD", "--steps", "20", "--repeats", "2", "--out", str(out)])
    report = json.loads(out.read_text())
    comparison = report["comparison"]
    assert comparison["orders"] == [["baseline", "new"], ["new", "baseline"]]
    assert len(comparison["baseline"]["commit"]) == 40 and "cpu" in report["machine"]
    assert set(comparison["single_env_steps_per_second"]) == set(SINGLE_ENV_CASES)
    for case in comparison["single_env_steps_per_second"].values():
        assert case["ratio_new_over_baseline"]["per_second_wall"] > 0 and len(case["pair_ratios_wall"]) == 2

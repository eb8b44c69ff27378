"""``benchmarks/memory_run.py``: the summary of a flight log, the figure of a record, one tiny real run."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from benchmarks import memory_run
from benchmarks.suite import records

pytestmark = pytest.mark.filterwarnings("ignore::sb3_pilco.common.warnings.PILCOWarning")

#: PILCO settings that make the helicopter run take seconds (``--set`` overrides); one thread.
TINY = {
    "n_initial_transitions": 10,
    "horizon": 2,
    "max_horizon": 2,
    "policy_opt_iters": 2,
    "gp_train_iters": 3,
    "n_threads": 1,
}


def flight(trial: int, rss_mb: float, horizon: int = 60, policy_opt_s: float = 10.0, **fields: Any) -> dict:
    """A flight-log entry with the fields the summary and the figure read."""
    entry = {"trial": trial, "rerun": 0, "horizon": horizon, "rss_mb": rss_mb, "policy_opt_s": policy_opt_s}
    return {"model_fit_s": 1.0, "flight_s": 0.5, "dataset_size": 100.0 + trial, **entry, **fields}


def grown(rss_last: float, trials: int = 12) -> list[dict]:
    """Trials 1..``trials``: the RSS 400 MiB up to trial 10, then ``rss_last``; the horizon 5, 15, ..., 60."""
    return [
        flight(t, 400.0 if t < trials else rss_last, horizon=min(5 + 10 * (t - 1), 60), policy_opt_s=float(t))
        for t in range(1, trials + 1)
    ]


# ------------------------------------------------------------------------------------------------ summary
@pytest.mark.parametrize(("rss_last", "met"), [(590.0, True), (600.0, True), (610.0, False)])
def test_the_rss_ratio_is_the_last_trial_over_trial_10(rss_last: float, met: bool) -> None:
    summary = memory_run.summarise(grown(rss_last), max_horizon=60)
    assert summary["trials"] == summary["last_trial"] == 12
    assert summary["rss_reference_mb"] == 400.0 and summary["rss_last_mb"] == rss_last
    assert summary["rss_ratio"] == pytest.approx(rss_last / 400.0)
    assert summary["rss_target_met"] is met


def test_before_trial_10_the_ratio_is_unknown() -> None:
    summary = memory_run.summarise(grown(500.0, trials=4), max_horizon=60)
    assert summary["rss_reference_mb"] is None and summary["rss_last_mb"] == 500.0
    assert summary["rss_ratio"] is None and summary["rss_target_met"] is None


def test_the_plateau_is_the_first_trial_at_max_horizon_and_the_times_after_it() -> None:
    flights = grown(400.0)  # horizons 5, 15, 25, 35, 45, 55, 60, 60, ...: 60 from trial 7
    flights[8]["rerun"] = 1  # a re-flight optimises nothing: its 0 s are not a time per trial
    flights[8]["policy_opt_s"] = flights[8]["model_fit_s"] = 0.0
    summary = memory_run.summarise(flights, max_horizon=60)
    assert summary["plateau_trial"] == 7
    assert summary["policy_opt_s"] == {
        "n": 5,
        "min": 7.0,
        "median": 10.0,
        "max": 12.0,
        "last_over_first": 12 / 7,
    }
    assert summary["model_fit_s"]["n"] == 5 and summary["model_fit_s"]["last_over_first"] == 1.0


def test_without_the_plateau_there_are_no_time_figures() -> None:
    summary = memory_run.summarise(grown(400.0, trials=3), max_horizon=60)
    assert summary["plateau_trial"] is None
    assert summary["policy_opt_s"] is None and summary["model_fit_s"] is None


def test_the_summary_of_no_trials_and_of_entries_without_rss() -> None:
    empty = memory_run.summarise([], max_horizon=60)
    assert empty["trials"] == 0 and empty["last_trial"] is None and empty["rss_ratio"] is None
    old = [{k: v for k, v in f.items() if k != "rss_mb"} for f in grown(400.0)]  # before rss_mb existed
    summary = memory_run.summarise(old, max_horizon=60)
    assert summary["rss_last_mb"] is None and summary["rss_target_met"] is None


def test_a_zero_first_time_has_no_ratio() -> None:
    assert memory_run.spread([0.0, 1.0]) == {
        "n": 2, "min": 0.0, "median": 0.5, "max": 1.0, "last_over_first": None
    }  # fmt: skip
    assert memory_run.spread([]) is None


# ------------------------------------------------------------------------------------------------- figure
@pytest.mark.parametrize("trials", [12, 3])
def test_the_figure_of_a_record_is_a_png(tmp_path: Path, trials: int) -> None:
    flights = grown(500.0, trials=trials)
    record = {
        "status": "partial",
        "settings": {"mdp": 0, "seed": 0},
        "flight_log": flights,
        "summary": memory_run.summarise(flights, max_horizon=60),
    }
    path = records.write_json(tmp_path / "record.json", record)
    out = tmp_path / "figs" / "memory.png"
    assert memory_run.main(["--plot-only", str(path), "--plot", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plot_only_needs_an_output(tmp_path: Path) -> None:
    with pytest.raises(SystemExit):
        memory_run.main(["--plot-only", str(tmp_path / "record.json")])


# ---------------------------------------------------------------------------------------------- a real run
def test_a_tiny_run_records_every_trial(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    written: list[tuple[str, int]] = []
    write_json = memory_run.write_json

    def spy(path: Path, data: Any) -> Path:
        written.append((data["status"], len(data["flight_log"])))
        return write_json(path, data)

    monkeypatch.setattr(memory_run, "write_json", spy)
    out, figure = tmp_path / "memory.json", tmp_path / "memory.png"
    overrides = [arg for key, value in TINY.items() for arg in ("--set", f"{key}={json.dumps(value)}")]
    argv = ["--trials", "2", "--allow-dirty", "--out", str(out), "--plot", str(figure), *overrides]
    assert memory_run.main(argv) == 0
    # started, after trial 1, and the end (the stop skips on_rollout_end, so trial 2 only there)
    assert written == [("partial", 0), ("partial", 1), ("complete", 2)]
    record = json.loads(out.read_text())
    assert record["schema"] == memory_run.SCHEMA and record["status"] == "complete"
    assert record["settings"] == {"mdp": 0, "seed": 0, "trials": 2, "policy": "MlpPolicy", **TINY}
    assert {"commit", "dirty", "code", "machine", "versions", "load_avg_before", "cpu_steal"} <= set(record)
    flights = record["flight_log"]
    assert [f["trial"] for f in flights] == [1.0, 2.0]
    for f in flights:
        assert f["rss_mb"] > 0 and f["horizon"] == 2.0 and f["policy_opt_evals"] >= 1
        assert min(f["model_fit_s"], f["policy_opt_s"], f["flight_s"]) > 0
    assert flights[1]["dataset_size"] > flights[0]["dataset_size"]
    summary = record["summary"]
    assert summary["trials"] == 2 and summary["rss_last_mb"] == flights[-1]["rss_mb"]
    assert summary["rss_ratio"] is None  # no trial 10
    assert summary["plateau_trial"] == 1 and summary["policy_opt_s"]["n"] == 2
    assert figure.read_bytes()[:4] == b"\x89PNG"

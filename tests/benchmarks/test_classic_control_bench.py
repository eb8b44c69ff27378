"""``benchmarks/classic_control.py``: a record per (task, seed) from the examples' learning, and the resume.

The runs use the examples' smoke budgets (``CI=1``: 10- or 20-step episodes, at most 2 trials), a few
seconds each.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from benchmarks import classic_control as bench
from tests.support.records import fake_code_key

pytestmark = pytest.mark.filterwarnings("ignore::sb3_pilco.common.warnings.PILCOWarning")

RECORD_KEYS = {
    "commit",
    "dirty",
    "code",
    "machine",
    "versions",
    "task",
    "seed",
    "settings",
    "status",
    "total_wall_s",
    "load_avg_before",
    "load_avg_after",
    "cpu_steal",
    "summary",
    "flight_log",
}


def test_runs_are_recorded_and_skipped_when_resumed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    monkeypatch.setenv("CI", "1")  # the examples' smoke budgets
    monkeypatch.setattr(bench, "code_key", fake_code_key("code-1"))
    out = tmp_path / "records.json"
    argv = ["--envs", "cartpole_swingup", "Pendulum-v1", "--seeds", "0", "--out", str(out), "--allow-dirty"]
    assert bench.main(argv) == 0
    doc = json.loads(out.read_text())
    assert doc["schema"] == bench.SCHEMA
    assert sorted(doc["runs"]) == ["Pendulum-v1/seed0", "cartpole_swingup/seed0"]
    for key, record in doc["runs"].items():
        assert RECORD_KEYS <= set(record), f"{key} lacks {sorted(RECORD_KEYS - set(record))}"
        assert record["status"] == "complete" and record["seed"] == 0
        summary = record["summary"]
        assert summary["trials"] == len(record["flight_log"])
        assert summary["trial_lengths"] == [int(f["length"]) for f in record["flight_log"]]
        assert summary["trial_returns"] == [f["return"] for f in record["flight_log"]]
        assert summary["eval_episodes"] == 10 and summary["settings"] == record["settings"]
        assert (
            record["settings"]["args"]["smoke_test"] is True
            and record["settings"]["args"]["tensorboard"] is False
        )
        assert len(record["load_avg_before"]) == 3 and len(record["load_avg_after"]) == 3
    # the cart-pole flies the smoke cap of 2 trials; a 20-step Pendulum episode returns more than -300, the
    # issue's target that the benchmark sets, so its first evaluation is solved and learning stops there
    pendulum = doc["runs"]["Pendulum-v1/seed0"]
    assert pendulum["settings"]["target_return"] == bench.TARGET_RETURNS["Pendulum-v1"] == -300.0
    assert pendulum["summary"]["eval_return_mean"] >= -300.0
    assert pendulum["summary"]["solved"] is True and pendulum["summary"]["solved_at_trial"] == 1
    assert pendulum["summary"]["trials"] == 1
    assert doc["runs"]["cartpole_swingup/seed0"]["summary"]["trials"] == 2
    assert doc["runs"]["cartpole_swingup/seed0"]["summary"]["solved"] is False
    assert doc["runs"]["cartpole_swingup/seed0"]["settings"]["args"]["gif"] is False
    assert "run cartpole_swingup/seed0" in capsys.readouterr().out

    assert doc["runs"]["Pendulum-v1/seed0"]["code"]["hash"] == "code-1"
    assert set(bench.CODE_FILES) <= set(doc["runs"]["Pendulum-v1/seed0"]["code"]["trees"])

    # resumed with the same code and settings: nothing runs, the file is unchanged
    assert bench.main(argv) == 0
    printed = capsys.readouterr().out
    assert "skip cartpole_swingup/seed0: complete with this code" in printed
    assert "skip Pendulum-v1/seed0: complete with this code" in printed
    assert json.loads(out.read_text()) == doc

    # other code: both run again (stand-in runs; the real ones were checked above)
    with monkeypatch.context() as patch:
        patch.setattr(bench, "code_key", fake_code_key("code-2"))
        part = {k: v for k, v in pendulum.items() if k not in ("commit", "dirty", "code", "settings")}
        patch.setattr(bench, "run_one", lambda *args: part)
        assert bench.main(argv) == 0
        printed = capsys.readouterr().out
        assert "run cartpole_swingup/seed0" in printed and "run Pendulum-v1/seed0" in printed
        assert {r["code"]["hash"] for r in json.loads(out.read_text())["runs"].values()} == {"code-2"}
        out.write_text(json.dumps(doc))  # back to the real records

    # other settings are another run: it runs again and replaces the record
    assert (
        bench.main([*argv[:2], "--seeds", "0", "--max-trials", "1", "--out", str(out), "--allow-dirty"]) == 0
    )
    assert "run cartpole_swingup/seed0" in capsys.readouterr().out
    again = json.loads(out.read_text())["runs"]["cartpole_swingup/seed0"]
    assert again["summary"]["trials"] == 1 and again["settings"]["max_trials"] == 1


def test_a_dirty_tree_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from benchmarks.suite import records

    monkeypatch.setattr(records, "git_revision", lambda: {"commit": "abc", "dirty": True})
    with pytest.raises(SystemExit):
        bench.main(["--envs", "Pendulum-v1", "--out", str(tmp_path / "r.json")])
    assert not (tmp_path / "r.json").exists()


def test_example_args_follow_the_task(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("CI", raising=False)
    ns = argparse.Namespace(verbose=0, max_trials=None)
    cartpole, _ = bench.example_for("cartpole_swingup", 1, ns)
    assert cartpole.seed == 1 and cartpole.max_trials == 15 and not cartpole.smoke_test
    car, _ = bench.example_for("MountainCarContinuous-v0", 2, ns)
    assert car.env == "MountainCarContinuous-v0" and car.target() == 90.0  # its spec's reward_threshold
    pendulum, _ = bench.example_for("Pendulum-v1", 0, argparse.Namespace(verbose=0, max_trials=7))
    assert pendulum.target() == -300.0 and pendulum.max_trials == 7

"""``benchmarks/pilco_learn.py`` (a thin entry point of the suite), the flight-log summary, the one stop rule,
and ``pilco_learn_table.py`` (tables from suite records)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

import heli_gym
from benchmarks import pilco_learn, pilco_learn_table
from benchmarks.suite import convert, flight_log, runners
from benchmarks.suite.config import RunSpec
from benchmarks.suite.progress import StopRule, SuiteCallback, TrainingLog
from benchmarks.suite.skip import record_path, run_key
from tests.support.records import fake_code_key

FULL = heli_gym.FULL_FLIGHT_STEPS


def flight(
    length: int, ret: float, *, timesteps: int, optimisation: int, fit: float = 1.0
) -> dict[str, float]:
    return {
        "length": float(length),
        "return": ret,
        "timesteps": float(timesteps),
        "optimisation": float(optimisation),
        "model_fit_s": fit,
        "policy_opt_s": 2.0 * fit,
        "flight_s": 0.5,
    }


# ------------------------------------------------------------------------------------------------ summary
def test_summary_of_a_run_that_flies_at_the_third_trial() -> None:
    flights = [
        flight(10, -50.0, timesteps=110, optimisation=1),
        flight(40, -90.0, timesteps=150, optimisation=2),
        flight(6000, -900.0, timesteps=6150, optimisation=3),
        flight(6000, -700.0, timesteps=12150, optimisation=4),
        flight(200, -5e5, timesteps=12350, optimisation=5),
    ]
    summary = flight_log.summarise(flights, [1.0, 2.0, 3.0, 4.0, 5.0], FULL)
    first = summary["first_full_flight"]
    assert summary["flights"] == 5
    assert first["flights_to"] == 3 and first["optimisations_to"] == 3
    assert first["experience_before_s"] == pytest.approx(15.0)  # 150 steps before it, 0.1 s each
    assert first["wall_to_s"] == 3.0
    assert first["wall_by_phase_s"] == {"model_fit_s": 3.0, "policy_opt_s": 6.0, "flight_s": 1.5}
    assert first["return"] == -900.0
    assert first["best_return_then_5_more"] == -700.0  # the best *full* flight, not the short one
    assert first["full_flights_after"] == [True, False]


def test_summary_without_a_full_flight_gives_the_longest() -> None:
    flights = [
        flight(10, -1.0, timesteps=110, optimisation=1),
        flight(70, -1.0, timesteps=180, optimisation=2),
    ]
    summary = flight_log.summarise(flights, [1.0, 2.0], FULL)
    assert summary == {"flights": 2, "first_full_flight": None, "longest_flight": 70.0}


# ------------------------------------------------------------------------------------------------ stop rule
class FakeMonitor:
    """The ``Monitor`` bookkeeping the callback polls: episode lengths and returns so far."""

    def __init__(self) -> None:
        self.lengths: list[int] = []

    def get_episode_lengths(self) -> list[int]:
        return self.lengths

    def get_episode_rewards(self) -> list[float]:
        return [-float(n) for n in self.lengths]


def pilco_answers(stop: StopRule, episodes: list[tuple[str, int]]) -> tuple[list[bool], SuiteCallback]:
    """Feed ``(phase, length)`` PILCO episode ends to a suite callback; what its ``_on_step`` answered."""
    monitor = FakeMonitor()
    callback = SuiteCallback(None, success_steps=FULL, eval_every=0, monitors=[monitor], stop=stop)
    answers = []
    for phase, length in episodes:
        monitor.lengths.append(length)
        callback.locals = {"phase": phase}
        answers.append(callback._on_step())
    return answers, callback


def test_one_stop_rule_goes_on_for_the_extra_trials_after_the_first_full_flight() -> None:
    rule = StopRule(stop_on_success=True, extra_trials=2, max_trials=10)
    # random episodes are not trials (not even a full one); the first full flight is trial 2, then 2 more
    answers, callback = pilco_answers(
        rule, [("random", FULL), ("trial", 100), ("trial", FULL), ("trial", 5), ("trial", 9)]
    )
    assert answers == [True, True, True, True, False]
    assert callback.log.first_success is not None and callback.log.first_success["trial"] == 2
    assert callback.stopped_because == "success" and len(callback.log.trial_end_s()) == 4
    # without extra trials it stops at the full flight itself, as StopTrainingOnFlightLength does
    answers, _ = pilco_answers(StopRule(True, 0, 10), [("trial", FULL - 1), ("trial", FULL)])
    assert answers == [True, False]
    # and without a full flight at max_trials
    answers, never = pilco_answers(StopRule(True, 5, 2), [("trial", FULL - 1), ("trial", 3)])
    assert answers == [True, False] and never.log.first_success is None
    assert never.stopped_because == "max_trials"
    # without stop_on_success a full flight ends nothing: the budget does
    answers, _ = pilco_answers(StopRule(False, 0, 0), [("trial", FULL), ("trial", FULL)])
    assert answers == [True, True]


def test_sb3_training_episodes_meet_the_same_rule() -> None:
    callback = SuiteCallback(None, success_steps=200, eval_every=0, stop=StopRule(True, 1, 0))
    answers = []
    for lengths in ([50], [200, 30], [7]):  # a vec env: episodes of several envs end in one step
        callback.locals = {"infos": [{"episode": {"l": n, "r": -1.0}} for n in lengths]}
        answers.append(callback._on_step())
    assert answers == [True, False, False]  # trial 2 flew 200 steps; trial 3 is the extra one
    assert callback.log.first_success is not None and callback.log.first_success["trial"] == 2


def test_the_rule_reads_the_log_and_the_wall_time() -> None:
    log = TrainingLog()
    assert StopRule(max_wall_s=10.0).reason(log, 11.0) == "max_wall_s"
    assert StopRule(max_wall_s=10.0).reason(log, 9.0) is None
    assert StopRule(max_trials=1).reason(log, 0.0) is None  # no trial yet


# ------------------------------------------------------------------------------------------------ entry point
def fake_pilco_record(spec: RunSpec) -> dict[str, Any]:
    """What ``runners.run_one`` writes for a PILCO run, from a made-up flight log (no learning)."""
    flights = [
        flight(10, -5.0, timesteps=110, optimisation=1),
        flight(FULL, -9.0, timesteps=6110, optimisation=2),
    ]
    log = TrainingLog()
    for k, f in enumerate(flights):
        log.add_episode(int(f["length"]), f["return"], int(f["timesteps"]), 10.0 * (k + 1), FULL, "trial")
    end_s = log.trial_end_s()
    outcome = runners.RunOutcome(
        log=log,
        final=None,
        env_steps=6110,
        train_wall_s=20.0,
        wall_total_s=20.0,
        stopped_because="success",
        torch_threads=1,
        pilco={
            "policy": "LinearPolicy",
            "kernel_workers": 2,
            "flight_log": flights,
            "flight_end_s": end_s,
            "summary": flight_log.summarise(flights, end_s, FULL),
        },
    )
    record = runners.build_record(spec, outcome, None, "now")
    record.update(load_avg_before=[1.0, 1.0, 1.0], load_avg_after=[2.0, 1.0, 1.0], cpu_steal=0.0)
    runners.write_json(record_path(spec), record)
    return record


@pytest.fixture
def fake_runs(monkeypatch: pytest.MonkeyPatch) -> list[RunSpec]:
    """``run_one`` replaced by :func:`fake_pilco_record`; the specs it was given; the code key ``code-1``."""
    ran: list[RunSpec] = []

    def run_one(spec: RunSpec) -> dict[str, Any]:
        ran.append(spec)
        return fake_pilco_record(spec)

    monkeypatch.setattr(pilco_learn.runners, "run_one", run_one)
    monkeypatch.setattr(pilco_learn, "code_key", fake_code_key("code-1"))
    monkeypatch.setattr(runners, "code_key", fake_code_key("code-1"))
    return ran


def test_the_entry_point_builds_suite_specs_and_writes_suite_records(
    tmp_path: Path, fake_runs: list[RunSpec], capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "out"
    argv = ["--mdps", "3", "--sampled-tasks", "3", "--only-sampled", "1", "--seeds", "0", "2"]
    argv += ["--set", "horizon=40", "--set", 'cost="saturating"', "--label", "known-cost"]
    argv += ["--max-flights", "7", "--extra-trials", "2", "--checkpoint-dir", str(tmp_path / "ck")]
    assert pilco_learn.main([*argv, "--out", str(out), "--allow-dirty"]) == 0
    ids = [s.run_id for s in fake_runs]
    assert ids == [
        "pilco-linear_known-cost_mdp3_seed0",
        "pilco-linear_known-cost_mdp3_seed2",
        "pilco-linear_known-cost_sampled1_seed0",
        "pilco-linear_known-cost_sampled1_seed2",
    ]
    spec = fake_runs[2]
    assert spec.wind_params is not None and len(spec.wind_params) == 8 and spec.gym_kwargs["wind_params"]
    assert spec.extra_kwargs == {"policy": "MlpPolicy", "horizon": 40, "cost": "saturating"}
    assert (spec.stop_on_success, spec.extra_trials, spec.max_trials) == (True, 2, 7)
    assert (spec.eval_episodes, spec.curve_episodes, spec.torch_threads) == (0, 0, 0)
    assert spec.checkpoint_dir == str(tmp_path / "ck" / "known-cost" / "sampled1" / "seed0")
    record = json.loads((out / "runs" / f"{ids[2]}.json").read_text())
    assert record["schema"] == "heli_suite/run/v2" and record["key"] == run_key(spec)
    assert record["task"]["name"] == "sampled1" and record["label"] == "known-cost"
    assert record["code"]["hash"] == "code-1"

    capsys.readouterr()
    fake_runs.clear()
    assert pilco_learn.main([*argv, "--out", str(out), "--allow-dirty"]) == 0  # all complete: skipped
    assert fake_runs == [] and capsys.readouterr().out.count("complete with this code") == 4
    # other settings are other runs (the settings hash), other code too
    assert pilco_learn.main([*argv, "--max-flights", "8", "--out", str(out), "--allow-dirty"]) == 0
    assert len(fake_runs) == 4
    monkeypatch.setattr(pilco_learn, "code_key", fake_code_key("code-2"))
    fake_runs.clear()
    assert pilco_learn.main([*argv, "--seeds", "0", "--out", str(out), "--allow-dirty"]) == 0
    assert [s.run_id for s in fake_runs] == [ids[0], ids[2]]


def test_out_is_a_folder_now(tmp_path: Path, fake_runs: list[RunSpec]) -> None:
    with pytest.raises(SystemExit):
        pilco_learn.main(["--mdps", "0", "--out", str(tmp_path / "part.json"), "--allow-dirty"])
    with pytest.raises(SystemExit):  # nothing to run
        pilco_learn.main(["--out", str(tmp_path / "out"), "--allow-dirty"])
    assert fake_runs == []


TINY = [
    "--set",
    "n_initial_transitions=20",
    "--set",
    "horizon=2",
    "--set",
    "horizon_increment=1",
    "--set",
    "max_horizon=3",
    "--set",
    "policy_opt_iters=2",
    "--set",
    "gp_train_iters=3",
    "--set",
    "log_figures=false",
]


def test_a_tiny_real_run_records_every_pilco_field(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(pilco_learn, "code_key", fake_code_key("code-1"))
    monkeypatch.setattr(runners, "code_key", fake_code_key("code-1"))
    out = tmp_path / "out"
    argv = ["--mdps", "0", "--max-flights", "2", "--extra-trials", "0", "--label", "tiny", *TINY]
    assert pilco_learn.main([*argv, "--out", str(out), "--allow-dirty"]) == 0
    record = json.loads((out / "runs" / "pilco-linear_tiny_mdp0_seed0.json").read_text())
    assert record["status"] == "ok", record.get("error")
    assert record["spec"]["extra_kwargs"]["horizon"] == 2 and record["stopped_because"] == "max_trials"
    for key in ("git", "machine", "versions", "code", "load_avg_before", "load_avg_after", "cpu_steal"):
        assert key in record
    assert "cpu_flags" in record["machine"] and record["versions"]["sb3_pilco"]
    assert record["torch_threads"] >= 1 and record["pilco"]["kernel_workers"] >= 1
    pilco = record["pilco"]
    assert len(pilco["flight_log"]) == pilco["summary"]["flights"] == record["total"]["trials"] == 2
    assert len(pilco["flight_end_s"]) == 2 and pilco["flight_end_s"][0] < pilco["flight_end_s"][1]
    assert pilco["summary"]["first_full_flight"] is None and record["first_success"] is None
    assert record["total"]["env_steps"] == int(pilco["flight_log"][-1]["timesteps"])
    assert record["curve"] == [] and record["final_eval"] is None and record["best_eval"] is None


# ------------------------------------------------------------------------------------------------ table
def test_the_table_reads_every_figure_from_suite_records(tmp_path: Path) -> None:
    out = tmp_path / "out"
    for seed in (0, 1):
        spec = RunSpec("pilco-linear", 4, seed, 10, 0, 0, 0, str(out), task="mdp4", label="d", max_trials=9)
        record = fake_pilco_record(spec)
        record["git"] = {"commit": "abcdef0123", "dirty": False}
        if seed == 1:  # a run without a full flight
            record["pilco"]["flight_log"] = record["pilco"]["flight_log"][:1]
            record["pilco"]["summary"] = flight_log.summarise(record["pilco"]["flight_log"], [10.0], FULL)
        runners.write_json(record_path(spec), record)
    runs = pilco_learn_table.load_runs([out], label="d")
    rows = pilco_learn_table.run_rows(runs)
    assert rows[2] == (
        "| d/mdp4/seed0 | abcdef0 | 1.0, 2.0 | 2 | 2 | 11.0 | 20 | 2 / 4 / 1 | -9.0 | -9.0 | 10, 6000 |"
    )
    assert rows[3].startswith("| d/mdp4/seed1 | abcdef0 | 1.0, 2.0 | none in 1 |")
    lines = pilco_learn_table.target_lines(runs, max_flights=10)
    assert lines[0].startswith("- runs: 2; first 6000-step flight within 10 flights: 1/2")
    assert "median 2.0 (range 2.0–2.0)" in lines[1]
    assert pilco_learn_table.load_runs([out], label="other") == []
    # one record file, and the same numbers through --update-doc
    one = pilco_learn_table.load_runs([out / "runs" / "pilco-linear_d_mdp4_seed0.json"])
    assert pilco_learn_table.run_rows(one)[2] == rows[2]
    doc = tmp_path / "page.md"
    doc.write_text(f"a\n{pilco_learn_table.BEGIN}\nold\n{pilco_learn_table.END}\nb\n")
    assert pilco_learn_table.main(["--update-doc", str(doc), "--label", "d", str(out)]) == 0
    assert rows[2] in doc.read_text() and doc.read_text().startswith("a\n") and "old" not in doc.read_text()


def test_the_table_reads_old_files_through_the_converter(tmp_path: Path) -> None:
    flights = [
        flight(10, -50.0, timesteps=110, optimisation=1),
        flight(6000, -900.0, timesteps=6110, optimisation=2),
    ]
    run = {
        "status": "complete",
        "commit": "abcdef0123",
        "dirty": False,
        "machine": {},
        "versions": {},
        "task": {"name": "mdp4", "mdp": 4, "wind_params": None},
        "seed": 0,
        "policy": "MlpPolicy",
        "settings": {"overrides": {}, "max_flights": 10, "extra_trials": 5},
        "wall_s": 70.0,
        "load_avg_before": [1.04, 1.0, 1.0],
        "load_avg_after": [2.0, 1.0, 1.0],
        "flight_log": flights,
        "flight_end_s": [5.0, 60.0],
        "num_timesteps": 6110,
        "summary": flight_log.summarise(flights, [5.0, 60.0], FULL),
    }
    path = tmp_path / "r.json"
    path.write_text(json.dumps({"schema": convert.V1_SCHEMA, "runs": {"d/mdp4/seed0": run}}))
    rows = pilco_learn_table.run_rows(pilco_learn_table.load_runs([path], label="d"))
    assert rows[2] == (
        "| d/mdp4/seed0 | abcdef0 | 1.0, 2.0 | 2 | 2 | 11.0 | 60 | 2 / 4 / 1 | -900.0 | -900.0 | 10, 6000 |"
    )


def test_the_doc_block_is_replaced_and_the_rest_kept(tmp_path: Path) -> None:
    doc = tmp_path / "page.md"
    doc.write_text(f"intro\n{pilco_learn_table.BEGIN}\nold table\n{pilco_learn_table.END}\noutro\n")
    pilco_learn_table.update_doc(doc, "| new |")
    assert doc.read_text() == f"intro\n{pilco_learn_table.BEGIN}\n| new |\n{pilco_learn_table.END}\noutro\n"
    doc.write_text("no markers")
    with pytest.raises(ValueError, match="has no"):
        pilco_learn_table.update_doc(doc, "x")


def test_a_named_block_is_replaced_and_the_default_one_kept(tmp_path: Path) -> None:
    doc = tmp_path / "page.md"
    default = f"{pilco_learn_table.BEGIN}\nold\n{pilco_learn_table.END}"
    doc.write_text(f"{default}\n<!-- other -->\nx\n<!-- /other -->\n")
    pilco_learn_table.update_doc(doc, "| other |", block="other")
    assert doc.read_text() == f"{default}\n<!-- other -->\n| other |\n<!-- /other -->\n"


def test_records_refuse_a_dirty_tree(monkeypatch: pytest.MonkeyPatch) -> None:
    import argparse

    from benchmarks.suite import records

    parser = argparse.ArgumentParser()
    monkeypatch.setattr(records, "git_revision", lambda: {"commit": "abc", "dirty": True})
    with pytest.raises(SystemExit):
        records.clean_revision(parser, allow_dirty=False)
    assert records.clean_revision(parser, allow_dirty=True) == {"commit": "abc", "dirty": True}
    monkeypatch.setattr(records, "git_revision", lambda: {"commit": "abc", "dirty": False})
    assert records.clean_revision(parser, allow_dirty=False)["commit"] == "abc"


@pytest.mark.parametrize(
    "script",
    [
        "pilco_learn.py",
        "pilco_learn_table.py",
        "memory_run.py",
        "float_paths.py",
        "classic_control.py",
        "classic_control_table.py",
    ],
)
def test_the_scripts_run_as_scripts_from_any_folder(tmp_path: Path, script: str) -> None:
    """``python benchmarks/<script> --help`` from another folder finds the ``benchmarks`` package."""
    root = Path(__file__).resolve().parents[2]
    result = subprocess.run(
        [sys.executable, str(root / "benchmarks" / script), "--help"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=False,
        env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"},
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert "usage:" in result.stdout

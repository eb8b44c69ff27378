"""``benchmarks/pilco_learn.py`` (records, summary, resume) and ``pilco_learn_table.py`` (tables)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import heli_gym
from benchmarks import pilco_learn, pilco_learn_table
from tests.support.records import fake_code_key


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


def test_summary_of_a_run_that_flies_at_the_third_trial() -> None:
    flights = [
        flight(10, -50.0, timesteps=110, optimisation=1),
        flight(40, -90.0, timesteps=150, optimisation=2),
        flight(6000, -900.0, timesteps=6150, optimisation=3),
        flight(6000, -700.0, timesteps=12150, optimisation=4),
        flight(200, -5e5, timesteps=12350, optimisation=5),
    ]
    summary = pilco_learn.summarise(flights, [1.0, 2.0, 3.0, 4.0, 5.0], first_full=3)
    first = summary["first_full_flight"]
    assert summary["flights"] == 5
    assert first["flights_to"] == 3 and first["optimisations_to"] == 3
    assert first["experience_before_s"] == pytest.approx(15.0)  # 150 steps before it, 0.1 s each
    assert first["wall_to_s"] == 3.0
    assert first["wall_by_phase_s"] == {"model_fit_s": 3.0, "policy_opt_s": 6.0, "flight_s": 1.5}
    assert first["return"] == -900.0
    assert first["best_return_then_5_more"] == -700.0  # the best *full* flight, not the short one
    assert first["full_flights_after"] == [True, False]


def stopper_steps(stopper: pilco_learn.FlightStopper, episodes: list[tuple[str, int]]) -> list[bool]:
    """Feed ``(phase, length)`` episode ends to the stopper; what its ``_on_step`` answered at each."""
    answers = []
    for phase, length in episodes:
        stopper.locals = {"phase": phase, "dones": [True], "episode_length": length}
        answers.append(stopper._on_step())
    return answers


def test_the_flight_stopper_is_the_library_s_stop_rule_with_extra_trials() -> None:
    from sb3_pilco import StopTrainingOnFlightLength

    full = heli_gym.FULL_FLIGHT_STEPS
    stopper = pilco_learn.FlightStopper(max_flights=10, extra=2)
    assert isinstance(stopper, StopTrainingOnFlightLength) and stopper.min_length == full == 6000
    # random episodes are not trials; the first full flight is trial 2, then 2 more trials
    answers = stopper_steps(
        stopper, [("random", full), ("trial", 100), ("trial", full), ("trial", 5), ("trial", 9)]
    )
    assert answers == [True, True, True, True, False]
    assert stopper.first_full == 2 and stopper.success_length == full and len(stopper.flight_end_s) == 4
    # without extra trials it stops at the full flight itself, as StopTrainingOnFlightLength does
    assert stopper_steps(pilco_learn.FlightStopper(10, 0), [("trial", full - 1), ("trial", full)]) == [
        True,
        False,
    ]
    # and without a full flight at max_flights
    never = pilco_learn.FlightStopper(max_flights=2, extra=5)
    assert (
        stopper_steps(never, [("trial", full - 1), ("trial", 3)]) == [True, False]
        and never.first_full is None
    )


def test_summary_without_a_full_flight_gives_the_longest() -> None:
    flights = [
        flight(10, -1.0, timesteps=110, optimisation=1),
        flight(70, -1.0, timesteps=180, optimisation=2),
    ]
    summary = pilco_learn.summarise(flights, [1.0, 2.0], first_full=None)
    assert summary == {"flights": 2, "first_full_flight": None, "longest_flight": 70.0}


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


def test_a_tiny_run_is_recorded_and_skipped_when_resumed(
    tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(pilco_learn, "code_key", fake_code_key("code-1"))
    out = tmp_path / "runs.json"
    argv = ["--mdps", "0", "--max-flights", "2", "--extra-trials", "0", "--label", "tiny", *TINY]
    assert pilco_learn.main([*argv, "--out", str(out), "--allow-dirty"]) == 0
    doc = json.loads(out.read_text())
    record = doc["runs"]["tiny/mdp0/seed0"]
    assert record["status"] == "complete" and record["settings"]["overrides"]["horizon"] == 2
    for key in ("commit", "dirty", "machine", "versions", "load_avg_before", "load_avg_after", "flight_log"):
        assert key in record
    assert record["code"]["hash"] == "code-1" and "benchmarks/pilco_learn.py" in record["code"]["trees"]
    assert len(record["flight_log"]) == record["summary"]["flights"] == 2  # stopped at --max-flights
    assert len(record["flight_end_s"]) == 2 and record["flight_end_s"][0] < record["flight_end_s"][1]
    capsys.readouterr()

    assert pilco_learn.main([*argv, "--out", str(out), "--allow-dirty"]) == 0
    assert "skip tiny/mdp0/seed0: complete with this code" in capsys.readouterr().out
    assert json.loads(out.read_text()) == doc

    # other code is a different run: it runs again (a stand-in run, the real one was checked above)
    with monkeypatch.context() as patch:
        patch.setattr(pilco_learn, "code_key", fake_code_key("code-2"))
        measured = {k: v for k, v in record.items() if k not in ("commit", "dirty", "code", "settings")}
        patch.setattr(pilco_learn, "run_one", lambda *args: measured)
        assert pilco_learn.main([*argv, "--out", str(out), "--allow-dirty"]) == 0
        assert "run tiny/mdp0/seed0" in capsys.readouterr().out
        assert json.loads(out.read_text())["runs"]["tiny/mdp0/seed0"]["code"]["hash"] == "code-2"
        out.write_text(json.dumps(doc))  # back to the real record

    # other settings are a different run: it is run again, not skipped
    assert pilco_learn.main([*argv, "--max-flights", "1", "--out", str(out), "--allow-dirty"]) == 0
    assert "run tiny/mdp0/seed0" in capsys.readouterr().out

    rows = pilco_learn_table.run_rows(pilco_learn_table.load_runs([out]))
    assert rows[2].startswith("| tiny/mdp0/seed0 |") and "none in 1" in rows[2]


def test_the_table_reads_every_figure_from_the_records(tmp_path: Path) -> None:
    flights = [
        flight(10, -50.0, timesteps=110, optimisation=1),
        flight(6000, -900.0, timesteps=6110, optimisation=2),
    ]

    def record(seed: int, first_full: int | None) -> dict:
        return {
            "status": "complete",
            "commit": "abcdef0123",
            "task": {"name": "mdp4", "mdp": 4, "wind_params": None},
            "seed": seed,
            "load_avg_before": [1.04, 1.0, 1.0],
            "load_avg_after": [2.0, 1.0, 1.0],
            "flight_log": flights if first_full else flights[:1],
            "summary": pilco_learn.summarise(flights if first_full else flights[:1], [5.0, 60.0], first_full),
        }

    path = tmp_path / "r.json"
    path.write_text(json.dumps({"runs": {"d/mdp4/seed0": record(0, 2), "d/mdp4/seed1": record(1, None)}}))
    runs = pilco_learn_table.load_runs([path], label="d")
    rows = pilco_learn_table.run_rows(runs)
    assert rows[2] == (
        "| d/mdp4/seed0 | abcdef0 | 1.0, 2.0 | 2 | 2 | 11.0 | 60 | 2 / 4 / 1 | -900.0 | -900.0 | 10, 6000 |"
    )
    assert rows[3].startswith("| d/mdp4/seed1 | abcdef0 | 1.0, 2.0 | none in 1 |")
    lines = pilco_learn_table.target_lines(runs, max_flights=10)
    assert lines[0].startswith("- runs: 2; first 6000-step flight within 10 flights: 1/2")
    assert "median 2.0 (range 2.0–2.0)" in lines[1]
    assert pilco_learn_table.load_runs([path], label="other") == []


def test_the_doc_block_is_replaced_and_the_rest_kept(tmp_path: Path) -> None:
    doc = tmp_path / "page.md"
    doc.write_text(f"intro\n{pilco_learn_table.BEGIN}\nold table\n{pilco_learn_table.END}\noutro\n")
    pilco_learn_table.update_doc(doc, "| new |")
    assert doc.read_text() == f"intro\n{pilco_learn_table.BEGIN}\n| new |\n{pilco_learn_table.END}\noutro\n"
    doc.write_text("no markers")
    with pytest.raises(ValueError, match="has no"):
        pilco_learn_table.update_doc(doc, "x")


def test_records_refuse_a_dirty_tree(monkeypatch):
    import argparse

    from benchmarks.suite import records

    parser = argparse.ArgumentParser()
    monkeypatch.setattr(records, "git_revision", lambda: {"commit": "abc", "dirty": True})
    with pytest.raises(SystemExit):
        records.clean_revision(parser, allow_dirty=False)
    assert records.clean_revision(parser, allow_dirty=True) == {"commit": "abc", "dirty": True}
    monkeypatch.setattr(records, "git_revision", lambda: {"commit": "abc", "dirty": False})
    assert records.clean_revision(parser, allow_dirty=False)["commit"] == "abc"

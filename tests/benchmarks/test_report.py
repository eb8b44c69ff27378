"""``docs/results.md`` from run records (``benchmarks/suite/report.py``, ``selection.py``), and the committed
PILCO suite records: the converted ``pilco_learn/run/v1`` runs come back whole.

The report tests use a handful of synthetic records (a PILCO run with a full flight, one without, a repeat,
records of other configurations, a SAC run); nothing learns or flies."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from benchmarks import heli_suite
from benchmarks.suite import convert, report, selection
from benchmarks.suite.flight_log import summarise
from benchmarks.suite.records import REPO_ROOT, load_records
from benchmarks.suite.summary import build_summary

COMMITTED_V1 = REPO_ROOT / "benchmarks" / "results" / "pilco_learn"
COMMITTED_PILCO = REPO_ROOT / "benchmarks" / "results" / "pilco_learn_suite"
RANDOM_STEPS = 100


def new_commit(commit: str, ancestor: str) -> bool:
    """The history test of these records: commits named ``new…`` come after the configuration's commit."""
    return commit.startswith("new")


def pilco_record(
    mdp: int,
    seed: int,
    lengths: list[int],
    *,
    commit: str = "new1",
    label: str = "defaults_1thread",
    overrides: dict[str, Any] | None = None,
    started_at: str | None = "2026-12-22T08:00:00+00:00",
    max_trials: int = 15,
    run_id: str | None = None,
) -> dict[str, Any]:
    """A suite record of a ``pilco_learn.py`` run whose trials flew ``lengths`` (each with return -length)."""
    flights, steps = [], RANDOM_STEPS
    for k, length in enumerate(lengths):
        steps += length
        flights.append(
            {
                "trial": k + 1.0,
                "optimisation": k + 1.0,
                "length": float(length),
                "return": -10.0 * length,
                "timesteps": float(steps),
                "model_fit_s": 1.0,
                "policy_opt_s": 2.0,
                "flight_s": 0.5,
            }
        )
    end_s = [3.5 * (k + 1) for k in range(len(flights))]
    summary = summarise(flights, end_s, 6000)
    first = summary["first_full_flight"]
    extra = {"policy": "MlpPolicy", "n_threads": 1, **(overrides or {})}
    return {
        "schema": "heli_suite/run/v2",
        "run_id": run_id or f"pilco-linear_{label}_mdp{mdp}_seed{seed}",
        "algo": "pilco-linear",
        "family": "pilco",
        "label": label,
        "task": {"name": f"mdp{mdp}", "mdp": mdp, "wind_params": None},
        "mdp": mdp,
        "seed": seed,
        "budget_steps": 10**9,
        "status": "ok",
        "started_at": started_at,
        "spec": {"extra_kwargs": extra, "env_kwargs": {}, "max_trials": max_trials, "extra_trials": 0},
        "machine": {"cpu": "CPU-A", "cpu_count": 2, "platform": "linux-a", "python": "3.11.7"},
        "versions": {"torch": "2.13.0"},
        "git": {"commit": commit, "dirty": False},
        "stopped_because": "success" if first else "max_trials",
        "total": {"env_steps": steps, "episodes": 20, "trials": len(lengths), "wall_s": end_s[-1]},
        "first_success": None
        if first is None
        else {"episode": 20, "trial": first["flights_to"], "env_steps": steps, "length": 6000, "wall_s": 7.0},
        "longest_training_flight": max(lengths),
        "best_eval": None,
        "final_eval": None,
        "load_avg_before": [1.5, 1.0, 1.0],
        "load_avg_after": [2.0, 1.0, 1.0],
        "pilco": {"policy": "MlpPolicy", "kernel_workers": 1, "flight_log": flights, "summary": summary},
    }


def sac_record(seed: int = 0, first_steps: int | None = None) -> dict[str, Any]:
    """A ``heli_suite/run/v1`` SAC record of 100,000 env steps (a full flight at ``first_steps`` if given)."""
    best = {
        "return_mean": -9.8e6,
        "return_std": 9000.0,
        "n_flights": 10,
        "survival": 0.0,
        "flight_time_mean_s": 40.3,
        "env_steps": 75_000,
    }
    return {
        "schema": "heli_suite/run/v1",
        "run_id": f"sac-tuned_mdp0_seed{seed}",
        "algo": "sac-tuned",
        "family": "sac",
        "mdp": 0,
        "seed": seed,
        "budget_steps": 100_000,
        "status": "ok",
        "started_at": "2026-12-20T08:58:27+00:00",
        "spec": {"extra_kwargs": {}, "env_kwargs": {}},
        "machine": {
            "cpu": "CPU-B",
            "cpu_count": 2,
            "platform": "linux-b",
            "python": "3.11.7",
            "load_avg_1m": 2.0,
        },
        "versions": {"torch": "2.13.0"},
        "git": {"commit": "old9", "dirty": False},
        "stopped_because": "budget",
        "total": {"env_steps": 100_000, "episodes": 12_503, "trials": 12_503, "wall_s": 1904.0},
        "first_success": None
        if first_steps is None
        else {"episode": 900, "trial": 900, "env_steps": first_steps, "length": 6000, "wall_s": 50.0},
        "longest_training_flight": 536 if first_steps is None else 6000,
        "best_eval": best,
        "final_eval": {**best, "env_steps": 100_000},
    }


FLEW = [8, 26, 6000]  # flies 6000 steps at trial 3, after 100 + 8 + 26 + 6000 = 6134 env steps
STEPS_FLEW = RANDOM_STEPS + sum(FLEW)


@pytest.fixture
def records() -> list[dict[str, Any]]:
    return [
        pilco_record(0, 0, FLEW),
        pilco_record(1, 0, [10, 20, 30]),
        pilco_record(0, 0, FLEW, label="again", started_at="2026-12-23T00:00:00+00:00"),  # a repeat
        pilco_record(2, 0, [9, 6000], commit="old1", label="defaults"),  # before the configuration's commit
        pilco_record(2, 0, [9, 6000], label="horizon", overrides={"horizon": 40}),  # other settings
        pilco_record(3, 0, [9, 6000], max_trials=12),  # another stop rule
        sac_record(),
    ]


@pytest.fixture
def chosen(records: list[dict[str, Any]]) -> selection.Selection:
    return selection.select(records, descends=new_commit)


def _row(lines: list[str], first_cell: str) -> list[str]:
    """The cells of the Markdown table row whose first cell is ``first_cell``."""
    for line in lines:
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells[0] == first_cell:
            return cells
    raise AssertionError(f"no row {first_cell!r} in {lines}")


def test_the_configuration_is_chosen_by_settings_and_history_not_by_label(
    chosen: selection.Selection,
) -> None:
    pilco = chosen.group("PILCO defaults")
    assert pilco is not None
    assert [r["run_id"] for r in pilco.records] == [
        "pilco-linear_defaults_1thread_mdp0_seed0",
        "pilco-linear_defaults_1thread_mdp1_seed0",
    ]
    # the later record of the same (task, seed) is a repeat, whatever its label
    assert {k: [r["run_id"] for r in v] for k, v in pilco.repeats.items()} == {
        "pilco-linear_defaults_1thread_mdp0_seed0": ["pilco-linear_again_mdp0_seed0"]
    }
    assert sorted(r["label"] for r in chosen.history) == ["defaults", "defaults_1thread", "horizon"]
    why = {r["label"]: chosen.configuration.mismatches(r, new_commit) for r in chosen.history}
    assert why == {
        "defaults": ["before 52d84f1"],
        "horizon": ["other settings"],
        "defaults_1thread": ["another stop rule"],
    }
    assert (0, 2) in pilco.missing and (9, 2) in pilco.missing and (0, 0) not in pilco.missing
    sac = chosen.group("sac-tuned")
    assert sac is not None and [r["run_id"] for r in sac.records] == ["sac-tuned_mdp0_seed0"]
    assert sac.missing == [(0, 1), (0, 2)]
    weak = chosen.group("weak")
    assert weak is not None and weak.records == [] and len(weak.missing) == 10


def test_converted_records_are_older_than_the_suite_runners(records: list[dict[str, Any]]) -> None:
    converted = {
        **records[0],
        "run_id": "pilco-linear_defaults_1thread_mdp0_seed0__old_file",
        "started_at": None,
    }
    kept, repeats = selection.one_per_run([records[0], converted])
    assert [r["run_id"] for r in kept] == [converted["run_id"]]
    assert [r["run_id"] for r in repeats[str(converted["run_id"])]] == [records[0]["run_id"]]


def test_per_algorithm_and_per_mdp_cells(chosen: selection.Selection) -> None:
    algo = report.algo_table(chosen)
    pilco = _row(algo, "PILCO defaults")
    assert pilco[1].startswith("2 (MDPs 0, 1; seed 0); not run: ")
    assert pilco[3:6] == ["1/2", "3", f"{STEPS_FLEW:,}"]
    assert pilco[6] == f"{(RANDOM_STEPS + 8 + 26) * 0.1:.1f}"  # experience before the full flight
    assert pilco[8] == "30"  # the longest flight of the run without one
    assert pilco[9] == "– (no evaluation flights)"
    sac = _row(algo, "sac-tuned")
    assert sac[1] == "1 (MDP 0; seed 0); not run: MDP 0, seeds 1, 2"
    assert sac[2] == "100,000; budget ×1" and sac[3] == "0/1" and sac[8] == "536"
    assert _row(algo, "sac-default")[1] == "not run (MDP 0, seed 0)"
    group = chosen.group("PILCO defaults")
    assert group is not None
    mdps = report.pilco_mdp_table(group, [0, 1, 2], list(range(10)))
    assert _row(mdps, "0")[1:5] == ["3 / 13.4 / -60,000.0", "not run", "not run", "1/1"]
    assert _row(mdps, "1")[1] == "none in 3 (longest 30)" and _row(mdps, "1")[4] == "0/1"
    assert _row(mdps, "5")[1:5] == ["not run", "not run", "not run", "not run"]
    totals = "\n".join(report.pilco_totals(group))
    assert "**1/2** within the runs' limit of 15 trials" in totals and f"median {STEPS_FLEW:,}" in totals
    (repeat,) = report.repeats_text(group)
    assert "is a repeat with the same flight lengths" in repeat


def test_data_efficiency_without_and_with_a_sac_full_flight(records: list[dict[str, Any]]) -> None:
    table, text = report.efficiency(selection.select(records, descends=new_commit))
    assert _row(table, "sac-tuned")[-1] == f"> {100_000 / STEPS_FLEW:.0f}× (lower bound)"
    assert _row(table, "PILCO defaults, the same MDPs")[1:5] == ["0", "1", "1/1", f"{STEPS_FLEW:,}"]
    (sac_text,) = [t for t in text if "sac-tuned" in t]
    assert sac_text.startswith("- No sac-tuned run flew 6000 steps: 1 run(s) of 100,000 env steps")
    assert f"a median of {STEPS_FLEW:,} env steps on MDP 0" in sac_text
    assert any(t.startswith("- ppo-tuned: not run (MDP 0, seeds 0–2)") for t in text)
    flew = [*records[:-1], sac_record(0, first_steps=10 * STEPS_FLEW)]
    table, text = report.efficiency(selection.select(flew, descends=new_commit))
    assert _row(table, "sac-tuned")[-1] == "10.0×"
    assert any("a ratio of **10.0×**" in t for t in text)


def test_report_tables_2_and_3_beside_the_published_ones(chosen: selection.Selection) -> None:
    t2 = report.table2(chosen)
    assert _row(t2, "")[1:5] == list(report.PUBLISHED_TABLE2)
    returns = _row(t2, "Max. return")
    assert returns[1:5] == ["-132.6", "-142.25", "-126.6", "-328.0"]
    assert returns[5] == report.NOT_RUN  # weak
    assert returns[6] == "-60,000.0 (one 6000-step training flight, mdp0 seed 0; best of 1 runs)"
    assert returns[8].startswith("-9.8e+06 ± 9,000 (best evaluation, 10 flights, mean flight 40.3 s")
    trials = _row(t2, "Training trials")
    assert trials[6] == "3 in 1/2 runs; none in 3 for the other 1"
    assert trials[8] == "no 6000-step flight in 1 run(s) (up to 12,503 trials)"
    t3 = report.table3(chosen)
    success = _row(t3, "Success rate")
    assert success[1:3] == ["8/10", "10/10"]
    assert success[3] == "seed 0: 1/2; 1/2 MDPs flown by some seed"


def test_generalisation_shows_only_the_configurations_policies(chosen: selection.Selection) -> None:
    group = chosen.group("PILCO defaults")
    text = "\n".join(report.generalisation_text(None, group))
    assert text.startswith(report.NOT_RUN) and "--save-models pilco" in text and "generalise" in text
    cells = [{"mdp": m, "survival": 1.0 if m < 9 else 0.0} for m in range(10)]
    matrix = {
        "n_flights": 5,
        "survival_rule": "a policy survives a task when none of its flights on it crashes",
        "rows": [
            {"run_id": "pilco-linear_defaults_1thread_mdp0_seed0", "cells": cells, "tasks_survived": 9},
            {
                "run_id": "pilco-linear_mdp0_seed0",
                "cells": cells,
                "tasks_survived": 9,
            },  # another configuration
        ],
    }
    lines = report.generalisation_text(matrix, group)
    assert "**1/1**" in lines[0]
    assert _row(lines, "pilco-linear_defaults_1thread_mdp0_seed0")[-1] == "9/10"
    assert not any("| pilco-linear_mdp0_seed0 |" in line for line in lines)


def test_the_page_is_made_of_records_only(chosen: selection.Selection) -> None:
    text = report.render_results(chosen, sources=["records/a", "records/b"])
    assert "from `records/a`, `records/b`" in text
    assert report.CITATION in text and "## Notes" not in text
    assert "| M1 | CPU-A | 2 |" in text and "| M2 | CPU-B | 2 |" in text
    assert "new1 (3)" in text  # the commits of the PILCO row: two runs and the repeat
    assert "--algos sac-tuned --mdps 0 --seeds 1 2 --budget sac-tuned=100000" in text  # runs still to make
    assert "pilco_learn.py --mdps 0 1 --seeds 1 2 --label defaults_1thread --set n_threads=1" in text
    assert "pilco_learn.py --mdps 2 3 4 5 6 7 8 9 --seeds 0 1 2 " in text
    history = text.split("## History")[1]
    assert '| horizon | `{"horizon": 40, "n_threads": 1}` |' in history
    empty = report.render_results(selection.select([], descends=new_commit), sources=["none"])
    for published in report.PUBLISHED_TABLE2:
        assert published in empty
    assert empty.count(report.NOT_RUN) >= len(selection.PLAN)


def test_the_cli_writes_the_page_from_the_records_folders(
    tmp_path: Path, records: list[dict[str, Any]], monkeypatch: pytest.MonkeyPatch
) -> None:
    folder = tmp_path / "records"
    folder.mkdir()
    for record in records:
        (folder / f"{record['run_id']}.json").write_text(json.dumps(record))
    monkeypatch.setattr(selection, "git_descends", new_commit)
    doc, images = tmp_path / "docs" / "results.md", tmp_path / "docs" / "images"
    images.mkdir(parents=True)
    (images / "heli_suite_old_figure.png").write_bytes(b"stale")
    argv = ["report", "--out", str(tmp_path / "out"), "--doc", str(doc), "--images", str(images)]
    assert heli_suite.main([*argv, "--records", str(folder)]) == 0
    text = doc.read_text()
    assert "| PILCO defaults | 2 (MDPs 0, 1; seed 0)" in text
    assert "images/heli_suite_pilco_defaults_flights.png" in text
    assert (images / "heli_suite_pilco_defaults_flights.png").stat().st_size > 1_000
    assert not (images / "heli_suite_old_figure.png").exists()  # a figure of an earlier report


def test_a_summary_of_converted_records_knows_no_episodes(tmp_path: Path) -> None:
    path = tmp_path / "old.json"
    run = pilco_record(0, 0, FLEW)
    v1 = {
        "commit": "c0ffee",
        "dirty": False,
        "machine": {},
        "versions": {},
        "task": run["task"],
        "seed": 0,
        "policy": "MlpPolicy",
        "settings": {"overrides": {}, "max_flights": 15, "extra_trials": 0},
        "status": "complete",
        "wall_s": 1.0,
        "load_avg_before": [0.0, 0.0, 0.0],
        "load_avg_after": [0.0, 0.0, 0.0],
        "summary": run["pilco"]["summary"],
        "flight_end_s": [1.0, 2.0, 3.0],
        "flight_log": run["pilco"]["flight_log"],
        "num_timesteps": STEPS_FLEW,
    }
    path.write_text(json.dumps({"schema": convert.V1_SCHEMA, "runs": {"d/mdp0/seed0": v1}}))
    summary = build_summary(convert.convert_file(path))
    stats = summary["algos"]["pilco-linear/d"]
    assert stats["episodes_to_success"] is None and stats["trials_to_success"]["median"] == 3


def test_the_committed_converted_records_give_every_v1_run_back() -> None:
    converted = [r for r in load_records([COMMITTED_PILCO]) if r.get("source")]
    by_source = {(r["source"]["file"], r["source"]["key"]): r for r in converted}
    assert len(by_source) == len(converted)
    runs = 0
    for path in sorted(COMMITTED_V1.glob("*.json")):
        for key, run in json.loads(path.read_text())["runs"].items():
            runs += 1
            assert convert.to_v1(by_source[(path.name, key)]) == (key, run)
    assert runs == len(converted) > 0


def test_the_committed_records_hold_the_defaults_over_ten_mdps_and_three_seeds() -> None:
    if not selection.git_descends("HEAD", selection.CURRENT_PILCO.since):
        pytest.skip(f"{selection.CURRENT_PILCO.since} is not in this clone's history")
    chosen = selection.select(load_records(list(heli_suite.COMMITTED_RECORDS)))
    pilco = chosen.group("PILCO defaults")
    assert pilco is not None and pilco.missing == []
    assert sorted((r["mdp"], r["seed"]) for r in pilco.records) == [
        (m, s) for m in range(10) for s in range(3)
    ]
    assert all(not chosen.configuration.mismatches(r) for r in pilco.records)

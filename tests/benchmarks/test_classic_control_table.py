"""``benchmarks/classic_control_table.py``: one Markdown row per classic-control record."""

from __future__ import annotations

import json

import pytest

from benchmarks import classic_control_table as cct


def record(task: str, seed: int, *, solved: bool, stall: object = "absent") -> dict:
    pilco = {} if stall == "absent" else {"policy_opt_stall": stall}
    return {
        "task": task,
        "seed": seed,
        "commit": "1763a27aaaaaaaa",
        "load_avg_before": [0.64, 0.8, 0.9],
        "load_avg_after": [2.31, 2.0, 1.5],
        "settings": {"pilco": pilco},
        "summary": {
            "solved": solved,
            "solved_at_trial": 4 if solved else None,
            "trials": 4 if solved else 15,
            "experience_s": 45.0,
            "wall_s": 114.5,
            "eval_return_mean": -173.4955,
            "eval_return_std": 98.21,
            "trial_eval_return_means": [-1050.81, -173.5],
        },
    }


def test_rows_and_the_doc_block(tmp_path):
    runs = {"Pendulum-v1/seed0": record("Pendulum-v1", 0, solved=True)}
    runs["cartpole_swingup/seed1"] = record("cartpole_swingup", 1, solved=False, stall=None)
    path = tmp_path / "records.json"
    path.write_text(json.dumps({"schema": cct.SCHEMA, "runs": runs}))
    doc = tmp_path / "doc.md"
    doc.write_text("before\n<!-- classic-control-table -->\nold\n<!-- /classic-control-table -->\nafter\n")
    assert cct.main([str(path), "--update-doc", str(doc)]) == 0
    text = doc.read_text()
    assert "old" not in text and text.startswith("before\n") and text.endswith("after\n")
    lines = [line for line in text.splitlines() if line.startswith("| ")]
    assert lines[0] == cct.HEADER
    assert lines[1] == (
        "| Pendulum-v1/seed0 | 1763a27 | 0.6, 2.3 | default | yes, trial 4 | 4 | 45.0 | 114 | "
        "-173.5 ± 98.2 | -1050.8, -173.5 |"
    )
    assert lines[2].startswith("| cartpole_swingup/seed1 | 1763a27 | 0.6, 2.3 | none | no | 15 |")


def test_another_schema_is_refused(tmp_path):
    path = tmp_path / "other.json"
    path.write_text(json.dumps({"schema": "memory_run/v1", "runs": {}}))
    with pytest.raises(ValueError, match="memory_run/v1"):
        cct.load_records([path])


def test_a_record_without_load_averages_shows_a_dash():
    bare = record("Pendulum-v1", 2, solved=True)
    del bare["load_avg_before"]
    bare["load_avg_after"] = []
    assert cct.row(bare).startswith("| Pendulum-v1/seed2 | 1763a27 | –, – | default |")

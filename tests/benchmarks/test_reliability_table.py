"""``benchmarks/reliability_table.py``: the stress and memory blocks of ``docs/reliability.md``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from benchmarks import reliability_table as rt
from sb3_pilco.models.training import fallback_message
from sb3_pilco.pilco.optimise import backed_off_message

CHOLESKY = (
    "PILCONumericalError: Cholesky of B failed although it is I + (PSD); the input covariance is not PSD"
)


def stress_record(index: int, label: str, **fields) -> dict:
    record = {
        "commit": "b3b941baaaaaaa",
        "spec": {"index": index, "label": label, "task": "mdp0", "N": 200, "H": 30},
        "completed": True,
        "finite": True,
        "not_worse": True,
        "error": None,
        "restarts": 0,
        "failed_evaluations": 0,
        "fit_log": {"train/gp_n_fallback": 0.0, "train/reward_gp_fallback": 0.0},
        "warnings": [],
        "unwarned": [],
        "wall_s": 100.0 + index,
        "torch_threads": 1,
        "load_avg_before": [1.0, 1.0, 1.0],
        "load_avg_after": [2.0, 2.0, 2.0],
        "cpu_steal": 0.001,
    }
    record.update(fields)
    return record


def warning(message: str) -> dict:
    return {"phase": "optimise", "category": "PILCONumericalWarning", "message": message}


def stress_doc() -> dict:
    backed_off = backed_off_message(4, 60, ((CHOLESKY, 3), ("NonFiniteObjective: J = nan", 1)))
    runs = {
        "run000": stress_record(0, "defaults", failed_evaluations=4, warnings=[warning(backed_off)]),
        "run001": stress_record(
            1,
            "tiny_noise_floor",
            fit_log={"train/gp_n_fallback": 1.0},
            warnings=[warning(fallback_message(3, ["NonFiniteObjective: the GP objective = nan"]))],
        ),
        "run002": stress_record(
            2,
            "defaults",
            completed=False,
            finite=False,
            not_worse=False,
            error={"phase": "fit", "type": "PILCONumericalError", "message": "Cholesky failed"},
            unwarned=["restarts=1"],
        ),
    }
    return {"schema": rt.STRESS_SCHEMA, "plan": {"runs": 100, "seed0": 0}, "runs": runs}


def test_the_causes_are_read_from_the_warnings_of_both_kinds():
    causes = rt.repair_causes(stress_doc()["runs"].values())
    assert causes == {
        ("line search", CHOLESKY): 3,
        ("line search", "NonFiniteObjective: J = nan"): 1,
        ("GP fit", "NonFiniteObjective: the GP objective = nan"): 1,
    }


def test_the_stress_block_counts_per_label_and_names_the_missed_runs():
    text = rt.stress_block(stress_doc())
    lines = text.splitlines()
    assert lines[0] == "3 of the plan's 100 runs (seed0 0) are recorded."
    rows = [line for line in lines if line.startswith("| ")]
    assert rows[0] == rt.STRESS_HEADER
    # defaults first, then the others alphabetically, then all runs
    assert rows[1] == "| defaults | 2 | 1 | 1 | 1 | 1 | 0 | 0 | 1 | 101 |"
    assert rows[2] == "| tiny_noise_floor | 1 | 1 | 1 | 1 | 0 | 0 | 1 | 0 | 101 |"
    assert rows[3] == "| **all** | 3 | 2 | 2 | 2 | 1 | 0 | 1 | 1 | 101 |"
    assert f"- line search, 3×: `{CHOLESKY}`" in lines
    assert (
        "- **missed**: run 2 (defaults, mdp0, N 200, H 30): PILCONumericalError in fit: Cholesky failed"
        in lines
    )
    assert lines[-1] == (
        "Commit b3b941b; torch threads 1; 1-minute load 1.0–2.0; CPU steal 0.10–0.10 %; 0.1 h of runs."
    )


def memory_doc(ratio: float | None) -> dict:
    spread = {"n": 3, "min": 40.0, "median": 50.0, "max": 70.0, "last_over_first": 0.9}
    return {
        "schema": rt.MEMORY_SCHEMA,
        "status": "complete",
        "commit": "b3b941baaaaaaa",
        "settings": {"mdp": 0, "n_threads": 1},
        "load_avg_before": [0.8, 1, 1],
        "load_avg_after": [2.1, 2, 2],
        "cpu_steal": 0.0006,
        "wall_s": 2000.0,
        "flight_log": [
            {
                "trial": t,
                "rerun": 0,
                "policy_opt_s": 10.0 * t,
                "policy_opt_evals": 20,
                "dataset_size": 100 * t,
            }
            for t in (6, 7, 8, 9)
        ]
        + [{"trial": 10, "rerun": 1, "policy_opt_s": 0.0, "policy_opt_evals": 0, "dataset_size": 900}],
        "summary": {
            "trials": 30,
            "reference_trial": 10,
            "rss_reference_mb": 700.0,
            "last_trial": 30,
            "rss_last_mb": None if ratio is None else 700.0 * ratio,
            "rss_ratio": ratio,
            "target_ratio": 1.5,
            "rss_target_met": None if ratio is None else ratio <= 1.5,
            "max_horizon": 60,
            "plateau_trial": 7,
            "policy_opt_s": spread,
            "model_fit_s": None,
        },
    }


@pytest.mark.parametrize(
    ("ratio", "verdict"), [(1.1, "1.100: met"), (1.6, "1.600: **not met**"), (None, "–: not known yet")]
)
def test_the_memory_block_says_whether_the_target_is_met(ratio, verdict):
    lines = rt.memory_block(memory_doc(ratio)).splitlines()
    assert f"| ratio (target ≤ 1.5) | {verdict} |" in lines
    assert (
        "| policy optimisation per trial from then on | median 50 s (min 40, max 70; last / first 0.90) "
        "over 3 trials |" in lines
    )
    assert "| model fit per trial from then on | not reached |" in lines
    # from the plateau (trial 7) on, first flights only: trial 7 and trial 9
    evaluation = (
        "| seconds per evaluation of J + ∇J from then on | 3.5 s at N = 700 (trial 7) → 4.5 s at N = 900 "
        "(trial 9) |"
    )
    assert evaluation in lines
    assert lines[-1].startswith(
        'Commit b3b941b; settings {"mdp": 0, "n_threads": 1}; 1-minute load 0.8 before, 2.1 after'
    )


def test_the_blocks_go_into_the_doc_and_other_schemas_are_refused(tmp_path: Path):
    stress, memory = tmp_path / "stress.json", tmp_path / "memory.json"
    stress.write_text(json.dumps(stress_doc()))
    memory.write_text(json.dumps(memory_doc(1.2)))
    doc = tmp_path / "reliability.md"
    doc.write_text(
        "top\n<!-- stress-table -->\nold\n<!-- /stress-table -->\nmiddle\n"
        "<!-- memory-table -->\nold\n<!-- /memory-table -->\nend\n"
    )
    assert rt.main(["--stress", str(stress), "--memory", str(memory), "--update-doc", str(doc)]) == 0
    text = doc.read_text()
    assert "old" not in text and text.startswith("top\n") and text.endswith("end\n")
    assert rt.STRESS_HEADER in text and "| ratio (target ≤ 1.5) | 1.200: met |" in text
    with pytest.raises(ValueError, match="memory_run/v1"):
        rt.main(["--stress", str(memory)])

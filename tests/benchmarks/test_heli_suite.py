"""Smoke tests of ``benchmarks/heli_suite.py``: the whole suite end to end on tiny budgets.

Flights are shortened to 200 steps (the ``max_steps`` env kwarg) so the weak baseline's evaluation flights and
the full-flight detection stay cheap; SAC and PPO learn for a few hundred steps; PILCO learns for 40 steps
(it needs no optional extra, so it always runs). The JSON fields, the figures and the generated ``results.md``
are checked.
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks import heli_suite  # noqa: E402
from benchmarks.suite.config import ALGOS, EVAL_SEED_OFFSET, eval_seeds  # noqa: E402
from benchmarks.suite.report import NOT_RUN, PUBLISHED_TABLE2, render_results  # noqa: E402
from benchmarks.suite.summary import build_summary, data_efficiency_ratio  # noqa: E402

ENV_KWARGS = '{"max_steps": 200}'
FLIGHT = 200
RUN_KEYS = {
    "schema",
    "run_id",
    "algo",
    "family",
    "mdp",
    "seed",
    "budget_steps",
    "status",
    "spec",
    "machine",
    "versions",
    "git",
    "settings",
    "total",
    "first_success",
    "best_eval",
    "final_eval",
    "curve",
    "training_episodes",
    "flight_steps",
    "stopped_because",
}
EVAL_KEYS = {"return_mean", "return_std", "length_mean", "length_std", "survival", "n_flights", "env_steps"}
#: PILCO settings that keep one iteration (model fit, policy optimisation, flight) to a few seconds.
PILCO_TINY = json.dumps(
    {"n_initial_transitions": 20, "gp_train_iters": 5, "policy_opt_iters": 3, "horizon": 3, "max_reruns": 0}
)
CURVE_KEYS = {"env_steps", "episodes", "experience_s", "wall_s", "return_mean", "return_std", "length_mean"}


def _run(out: Path, *args: str) -> int:
    return heli_suite.main(
        [
            "run",
            "--out",
            str(out),
            "--mdps",
            "0",
            "--seeds",
            "0",
            "--env-kwargs",
            ENV_KWARGS,
            "--eval-episodes",
            "2",
            "--curve-episodes",
            "2",
            *args,
        ]
    )


def _record(out: Path, run_id: str) -> dict[str, Any]:
    return json.loads((out / "runs" / f"{run_id}.json").read_text())


def _check_record(record: dict[str, Any]) -> None:
    assert record["status"] == "ok", record.get("error")
    assert RUN_KEYS <= set(record)
    assert EVAL_KEYS <= set(record["best_eval"])
    assert EVAL_KEYS <= set(record["final_eval"])
    assert record["final_eval"]["n_flights"] == 2
    assert record["curve"] and all(CURVE_KEYS <= set(p) for p in record["curve"])
    assert record["total"]["experience_s"] == pytest.approx(record["total"]["env_steps"] * 0.1)
    assert record["flight_steps"] == FLIGHT
    assert record["machine"]["cpu_count"] >= 1
    assert record["versions"]["stable_baselines3"]
    assert record["best_eval"]["return_mean"] >= record["final_eval"]["return_mean"] - 1e-9


@pytest.fixture(scope="module")
def sweep(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("suite")
    rc = _run(
        out,
        "--algos",
        "weak",
        "sac-default",
        "ppo-default",
        "--budget",
        "sac=200",
        "ppo=256",
        "--eval-every",
        "sac=100",
        "ppo=128",
        "--algo-kwargs",
        'ppo-default={"n_steps": 128}',
    )
    assert rc == 0
    return out


def test_records_have_the_documented_fields(sweep: Path) -> None:
    for run_id in ("weak_mdp0_seed0", "sac-default_mdp0_seed0", "ppo-default_mdp0_seed0"):
        _check_record(_record(sweep, run_id))


def test_weak_baseline_flies_full_flights_without_training(sweep: Path) -> None:
    record = _record(sweep, "weak_mdp0_seed0")
    assert record["final_eval"]["survival"] == 1.0
    assert record["final_eval"]["lengths"] == [FLIGHT, FLIGHT]
    assert record["first_success"]["env_steps"] == 0


def test_sb3_runs_respect_budget_and_log_episodes(sweep: Path) -> None:
    sac = _record(sweep, "sac-default_mdp0_seed0")
    assert sac["total"]["env_steps"] == 200
    assert sac["total"]["episodes"] >= 1 and sac["training_episodes"]
    assert [p["env_steps"] for p in sac["curve"]][:3] == [0, 100, 200]
    ppo = _record(sweep, "ppo-default_mdp0_seed0")
    assert ppo["settings"]["n_steps"] == 128 and ppo["total"]["env_steps"] == 256


def test_summary_and_plots(sweep: Path) -> None:
    summary = json.loads((sweep / "summary.json").read_text())
    assert {r["run_id"] for r in summary["runs"]} >= {"weak_mdp0_seed0", "sac-default_mdp0_seed0"}
    assert summary["weak_baseline"]["0"]["survival"] == 1.0
    for name in ("flight_time_vs_experience.png", "return_vs_experience.png", "learning_curves_mdp0.png"):
        assert (sweep / "plots" / name).stat().st_size > 1_000


def test_report_marks_missing_cells_not_run(sweep: Path, tmp_path: Path) -> None:
    doc, images = tmp_path / "results.md", tmp_path / "images"
    assert heli_suite.main(["report", "--out", str(sweep), "--doc", str(doc), "--images", str(images)]) == 0
    text = doc.read_text()
    assert "-132.6" in text and "~10^5" in text  # published Table 2 / Table 3 cells
    assert NOT_RUN in text  # e.g. sac-tuned and ppo-tuned were not run
    assert (images / "heli_suite_learning_curves_mdp0.png").exists()
    assert "images/heli_suite_learning_curves_mdp0.png" in text


def _generalise(out: Path, *args: str) -> int:
    """``heli_suite generalise`` over MDPs 0 and 1, one flight each, with the fast env settings."""
    return heli_suite.main(
        [
            "generalise",
            "--out",
            str(out),
            *args,
            "--mdps",
            "0",
            "1",
            "--flights",
            "1",
            "--env-kwargs",
            ENV_KWARGS,
        ]
    )


def test_generalisation_matrix_with_weak_reference(sweep: Path) -> None:
    rc = _generalise(sweep, "--algos", "weak", "--include-weak")
    assert rc == 0
    result = json.loads((sweep / "generalisation.json").read_text())
    assert [c["mdp"] for c in result["rows"][0]["cells"]] == [0, 1]
    assert (sweep / "plots" / "generalisation.png").exists()


def test_process_pool_backend(tmp_path: Path) -> None:
    rc = heli_suite.main(
        [
            "run",
            "--out",
            str(tmp_path),
            "--algos",
            "weak",
            "--mdps",
            "1",
            "2",
            "--workers",
            "2",
            "--env-kwargs",
            ENV_KWARGS,
            "--eval-episodes",
            "1",
            "--no-summary",
        ]
    )
    assert rc == 0
    assert {p.name for p in (tmp_path / "runs").iterdir()} == {"weak_mdp1_seed0.json", "weak_mdp2_seed0.json"}


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray is not installed (optional extra)")
def test_ray_backend_local_instance(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    rc = heli_suite.main(
        [
            "run",
            "--out",
            str(tmp_path),
            "--algos",
            "weak",
            "--mdps",
            "3",
            "4",
            "--workers",
            "1",
            "--backend",
            "ray",
            "--env-kwargs",
            ENV_KWARGS,
            "--eval-episodes",
            "1",
            "--no-summary",
        ]
    )
    assert rc == 0
    record = _record(tmp_path, "weak_mdp4_seed0")
    assert record["status"] == "ok" and record["final_eval"]["survival"] == 1.0


def test_pilco_tiny_budget_and_generalisation(tmp_path: Path) -> None:
    """PILCO through the suite; it needs no optional extra, so a broken import fails here, never skips."""
    from sb3_pilco import PILCO  # noqa: F401 - imported here so the weak, SAC and PPO tests do not depend on it

    rc = _run(
        tmp_path, "--algos", "pilco-linear", "--budget", "pilco=40", "--algo-kwargs", f"pilco={PILCO_TINY}"
    )
    record = _record(tmp_path, "pilco-linear_mdp0_seed0")
    assert rc == 0, record.get("error")
    _check_record(record)
    assert record["model_path"] and (tmp_path / record["model_path"]).exists()
    assert record["total"]["episodes"] >= 1
    rc = _generalise(tmp_path)
    assert rc == 0


def test_eval_seeds_are_disjoint_from_training_seeds() -> None:
    seeds = eval_seeds(3, 10)
    assert len(set(seeds)) == 10 and min(seeds) >= EVAL_SEED_OFFSET
    assert set(seeds).isdisjoint(eval_seeds(4, 10))


def _row(algo: str, mdp: int, steps: int | None, total: int) -> dict[str, Any]:
    """A compact summary row, as :func:`compact_run` writes it."""
    first = (
        None
        if steps is None
        else {"episodes": 3, "env_steps": steps, "experience_s": steps / 10, "wall_s": 1.0}
    )
    flight = {"return_mean": -1.0, "return_std": 0.0, "survival": 1.0, "n_flights": 1, "env_steps": total}
    return {
        "run_id": f"{algo}_{mdp}",
        "algo": algo,
        "family": ALGOS[algo].family,
        "mdp": mdp,
        "seed": 0,
        "status": "ok",
        "budget_steps": total,
        "total": {"env_steps": total, "episodes": 9},
        "first_success": first,
        "best_eval": flight,
        "final_eval": flight,
    }


def test_data_efficiency_ratio_exact_and_lower_bound() -> None:
    assert build_summary([])["data_efficiency"]["kind"] == "not run"
    exact = data_efficiency_ratio([_row("pilco-linear", 0, 1000, 1000), _row("sac-tuned", 0, 50_000, 10**5)])
    assert exact["kind"] == "exact" and exact["ratio"] == pytest.approx(50.0)
    bound = data_efficiency_ratio([_row("pilco-linear", 0, 1000, 1000), _row("ppo-tuned", 0, None, 500_000)])
    assert bound["kind"] == "lower bound" and bound["ratio"] == pytest.approx(500.0)
    none = data_efficiency_ratio([_row("pilco-rbf", 0, None, 1000), _row("sac-tuned", 0, 50_000, 10**5)])
    assert none["ratio"] is None


def test_render_results_without_runs_says_not_run() -> None:
    text = render_results(build_summary([]), [], None, "images", "summary.json")
    for published in PUBLISHED_TABLE2:
        assert published in text
    assert text.count(NOT_RUN) >= len(ALGOS)

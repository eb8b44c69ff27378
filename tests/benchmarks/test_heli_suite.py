"""Smoke tests of ``benchmarks/heli_suite.py``: the whole suite end to end on tiny budgets.

Flights are shortened to 200 steps (the ``max_steps`` env kwarg) so the weak baseline's evaluation flights and
the full-flight detection stay cheap; SAC and PPO learn for a few hundred steps; PILCO learns for 40 steps
(it needs no optional extra, so it always runs). The JSON fields, the figures and the generated ``results.md``
are checked.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks import heli_suite  # noqa: E402
from benchmarks.suite import runners  # noqa: E402
from benchmarks.suite.config import ALGOS, EVAL_SEED_OFFSET, RunSpec, eval_seeds  # noqa: E402
from benchmarks.suite.report import NOT_RUN, PUBLISHED_TABLE2, render_results  # noqa: E402
from benchmarks.suite.resume import V2_FIELDS  # noqa: E402
from benchmarks.suite.resume import run_key as resume_key  # noqa: E402
from benchmarks.suite.selection import PLAN, select  # noqa: E402
from benchmarks.suite.skip import run_key  # noqa: E402
from benchmarks.suite.summary import build_summary, data_efficiency_ratio  # noqa: E402
from tests.support.records import fake_code_key  # noqa: E402

ENV_KWARGS = '{"max_steps": 200}'
FLIGHT = 200
RUN_KEYS = {
    "schema",
    "run_id",
    "key",
    "label",
    "task",
    "torch_threads",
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
    "code",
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
    assert RUN_KEYS <= set(record) and record["schema"] == "heli_suite/run/v2"
    assert record["key"] == run_key(RunSpec.from_dict(record["spec"]))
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
    argv = ["report", "--out", str(sweep), "--doc", str(doc), "--images", str(images)]
    assert heli_suite.main([*argv, "--records", str(sweep)]) == 0
    text = doc.read_text()
    assert f"from `{sweep}`" in text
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
    pilco = record["pilco"]  # the flight log and its summary, as pilco_learn.py records it
    assert len(pilco["flight_log"]) == len(pilco["flight_end_s"]) == record["total"]["trials"]
    assert pilco["summary"]["flights"] == record["total"]["trials"] and pilco["kernel_workers"] >= 1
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
    text = render_results(select([]), sources=["records"])
    for published in PUBLISHED_TABLE2:
        assert published in text
    assert text.count(NOT_RUN) >= len(PLAN)


# --- resumable SAC/PPO runs ---------------------------------------------------------------------
SAC_ID = "sac-default_mdp0_seed0"
PPO_ID = "ppo-tuned_mdp0_seed0"
#: SAC learning from step 50 for 500 steps, a checkpoint every 100 steps, one 200-step flight per checkpoint.
SAC_RESUME_ARGS = (
    "--algos",
    "sac-default",
    "--budget",
    "sac=500",
    "--eval-every",
    "sac=100",
    "--algo-kwargs",
    'sac-default={"learning_starts": 50}',
    "--curve-episodes",
    "1",
    "--no-summary",
)


class Interrupted(KeyboardInterrupt):
    """Raised by the tests' hooks in place of a Ctrl-C or a killed session."""


def _interrupt_after_partial_write(monkeypatch: pytest.MonkeyPatch, n: int) -> None:
    """The ``n``-th partial record of the run is written, then the run is interrupted."""
    real = runners._partial_writer

    def writer(*args: Any, **kwargs: Any) -> Any:
        write = real(*args, **kwargs)
        calls = [0]

        def interrupted(callback: Any) -> None:
            write(callback)
            calls[0] += 1
            if calls[0] == n:
                raise Interrupted

        return interrupted

    monkeypatch.setattr(runners, "_partial_writer", writer)


def _interrupt_after_resume_save(monkeypatch: pytest.MonkeyPatch) -> None:
    """The run is interrupted right after it saved its first resume state."""
    real = runners.save_state

    def save(*args: Any, **kwargs: Any) -> Path:
        real(*args, **kwargs)
        raise Interrupted

    monkeypatch.setattr(runners, "save_state", save)


def _spy(
    monkeypatch: pytest.MonkeyPatch, name: str, seen: list[Any], pick: Callable[[Any, Any], Any]
) -> None:
    """Wrap ``runners.<name>`` so that ``pick(args, result)`` is appended to ``seen`` at every call."""
    real = getattr(runners, name)

    def spy(*args: Any, **kwargs: Any) -> Any:
        result = real(*args, **kwargs)
        seen.append(pick(args, result))
        return result

    monkeypatch.setattr(runners, name, spy)


def _state(out: Path, run_id: str) -> dict[str, Any]:
    return json.loads((out / "resume" / run_id / "state.json").read_text())


def _checkpoint_steps(record: dict[str, Any]) -> list[int]:
    return [int(p["env_steps"]) for p in record["curve"] if not p.get("final")]


@pytest.fixture(scope="module")
def sac_resumed(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A SAC run interrupted at its third checkpoint (step 200, resume state saved at step 100), resumed."""
    from stable_baselines3.common.save_util import load_from_pkl

    out = tmp_path_factory.mktemp("sac_resume")
    with pytest.MonkeyPatch.context() as mp:
        _interrupt_after_partial_write(mp, 3)
        with pytest.raises(Interrupted):
            _run(out, *SAC_RESUME_ARGS)
    state = _state(out, SAC_ID)
    interrupted = _record(out, SAC_ID)
    buffer = load_from_pkl(out / "resume" / SAC_ID / state["folder"] / "replay_buffer.pkl")
    models: list[Any] = []
    printed = io.StringIO()
    with pytest.MonkeyPatch.context() as mp, contextlib.redirect_stdout(printed):
        _spy(mp, "_learn_evaluate_save", models, lambda args, result: args[1])
        rc = _run(out, *SAC_RESUME_ARGS)
    return {
        "out": out,
        "rc": rc,
        "state": state,
        "interrupted": interrupted,
        "buffer": buffer,
        "model": models[0],
        "printed": printed.getvalue(),
        "record": _record(out, SAC_ID),
    }


def test_interrupted_sac_run_resumes_without_counting_a_step_twice(sac_resumed: dict[str, Any]) -> None:
    assert sac_resumed["state"]["num_timesteps"] == 100
    assert sac_resumed["interrupted"]["status"] == "partial"
    assert _checkpoint_steps(sac_resumed["interrupted"]) == [0, 100, 200]
    assert f"resume {SAC_ID} from step 100" in sac_resumed["printed"]
    record = sac_resumed["record"]
    assert sac_resumed["rc"] == 0
    _check_record(record)
    assert _checkpoint_steps(record) == [0, 100, 200, 300, 400, 500]  # each once, strictly increasing
    assert record["curve"][-1]["final"] and record["curve"][-1]["env_steps"] == 500
    assert record["total"]["env_steps"] == 500 and sac_resumed["model"].num_timesteps == 500
    episode_steps = [e["env_steps"] for e in record["training_episodes"]]
    assert episode_steps == sorted(episode_steps) and episode_steps[-1] <= 500
    parts = record["parts"]
    assert [(p["env_steps_from"], p["env_steps_to"]) for p in parts] == [(0, 100), (100, 500)]
    assert record["total"]["wall_s"] == pytest.approx(sum(p["train_wall_s"] for p in parts))
    assert record["total"]["wall_total_s"] == pytest.approx(sum(p["wall_total_s"] for p in parts))
    assert not (sac_resumed["out"] / "resume").exists()  # removed when the run completed


def test_resumed_sac_keeps_its_replay_buffer(sac_resumed: dict[str, Any]) -> None:
    saved, buffer = sac_resumed["buffer"], sac_resumed["model"].replay_buffer
    assert saved.size() == 100
    assert buffer.size() == 500  # the 100 transitions before the interruption + the 400 after
    np.testing.assert_array_equal(buffer.observations[:100], saved.observations[:100])
    np.testing.assert_array_equal(buffer.actions[:100], saved.actions[:100])


def test_resumed_ppo_tuned_restores_vecnormalize_statistics(tmp_path: Path) -> None:
    from stable_baselines3.common.save_util import load_from_pkl

    args = (
        "--algos",
        "ppo-tuned",
        "--budget",
        "ppo=512",
        "--eval-every",
        "ppo=128",
        "--algo-kwargs",
        'ppo-tuned={"n_steps": 16}',
        "--curve-episodes",
        "1",
        "--eval-episodes",
        "1",
        "--no-summary",
    )
    with pytest.MonkeyPatch.context() as mp:
        _interrupt_after_resume_save(mp)
        with pytest.raises(Interrupted):
            _run(tmp_path, *args)
    state = _state(tmp_path, PPO_ID)
    assert state["num_timesteps"] == 128
    saved = load_from_pkl(tmp_path / "resume" / PPO_ID / state["folder"] / "vecnormalize.pkl")
    norms: list[Any] = []

    def pick(args: Any, result: Any) -> Any:  # the VecNormalize layer, and its statistics as loaded
        return result[1], result[1].obs_rms.copy(), result[1].ret_rms.copy()

    with pytest.MonkeyPatch.context() as mp:
        _spy(mp, "build_train_env", norms, pick)
        rc = _run(tmp_path, *args)
    record = _record(tmp_path, PPO_ID)
    assert rc == 0, record.get("error")
    norm, loaded, loaded_ret = norms[0]
    assert saved.obs_rms.count > 1
    np.testing.assert_array_equal(loaded.mean, saved.obs_rms.mean)
    np.testing.assert_array_equal(loaded.var, saved.obs_rms.var)
    assert loaded.count == saved.obs_rms.count
    assert loaded_ret.count == saved.ret_rms.count and loaded_ret.var == pytest.approx(saved.ret_rms.var)
    assert norm.training and norm.obs_rms.count > saved.obs_rms.count  # it went on learning the statistics
    assert _checkpoint_steps(record) == [0, 128, 256, 384, 512]
    assert record["total"]["env_steps"] == 512 and len(record["parts"]) == 2


def test_resume_state_with_other_settings_or_no_resume_is_not_used(tmp_path: Path) -> None:
    args = [*SAC_RESUME_ARGS]
    args[args.index("sac=500")] = "sac=300"
    args[args.index('sac-default={"learning_starts": 50}')] = 'sac-default={"learning_starts": 1000}'  # cheap
    with pytest.MonkeyPatch.context() as mp:
        _interrupt_after_resume_save(mp)
        with pytest.raises(Interrupted):
            _run(tmp_path, *args)
    assert _state(tmp_path, SAC_ID)["num_timesteps"] == 100
    other = [*args]
    other[other.index("sac=100")] = "sac=150"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert _run(tmp_path, *other) == 0
    assert "has other settings (eval_every)" in printed.getvalue()
    record = _record(tmp_path, SAC_ID)
    assert _checkpoint_steps(record) == [0, 150, 300] and len(record["parts"]) == 1
    with pytest.MonkeyPatch.context() as mp:
        _interrupt_after_resume_save(mp)
        with pytest.raises(Interrupted):
            _run(tmp_path, *args)
    assert _run(tmp_path, *args, "--no-resume") == 0
    record = _record(tmp_path, SAC_ID)
    assert _checkpoint_steps(record) == [0, 100, 200, 300] and record["parts"][0]["env_steps_from"] == 0


def test_skip_existing_skips_only_complete_current_records(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(heli_suite, "code_key", fake_code_key("code-1"))
    algos = ["sac-default", "sac-tuned", "ppo-default", "ppo-tuned", "weak", "pilco-linear"]
    argv = ["run", "--out", str(tmp_path), "--algos", *algos, "--budget", "sac=300"]
    specs = {s.algo: s for s in heli_suite.build_specs(heli_suite.build_parser().parse_args(argv))}
    key = fake_code_key("code-1")(extra=runners.CODE_FILES)
    runs = tmp_path / "runs"
    runs.mkdir()

    def write(algo: str, status: str = "ok", code: dict[str, Any] = key, **spec: Any) -> None:
        record = {"status": status, "spec": {**specs[algo].to_dict(), **spec}, "code": code, "git": {}}
        (runs / f"{specs[algo].run_id}.json").write_text(json.dumps(record))

    write("sac-default")  # complete and current: skipped
    write("sac-tuned", status="partial")  # not complete: runs (and resumes)
    write("ppo-default", status="error")
    write("ppo-tuned", code={**key, "hash": "code-0"})  # made by other code: runs again
    write("weak", budget_steps=5)  # other settings: runs again
    write("pilco-linear", out_dir="/elsewhere", resume=False, verbose=1)  # how it was run does not count
    args = heli_suite.build_parser().parse_args([*argv, "--skip-existing"])
    left = heli_suite.build_specs(args)
    assert [s.algo for s in left] == ["sac-tuned", "ppo-default", "ppo-tuned", "weak"]
    assert all(s.resume for s in left)
    # the same records against other code: none is current
    monkeypatch.setattr(heli_suite, "code_key", fake_code_key("code-2"))
    assert len(heli_suite.build_specs(args)) == len(algos)


def test_records_carry_the_suite_code_key(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setattr(runners, "code_key", fake_code_key("code-1"))
    spec = heli_suite.build_specs(heli_suite.build_parser().parse_args(["run", "--out", str(tmp_path)]))[0]
    record = runners.build_record(spec, None, "boom", "now")
    assert record["code"]["hash"] == "code-1"
    assert set(record["code"]["trees"]) == {"sb3_pilco", "heli_gym", *runners.CODE_FILES}


def test_report_and_summary_read_the_records_folders(tmp_path: Path, sweep: Path) -> None:
    """The tables come from the records of every folder given (a suite ``--out`` or a folder of records),
    not from a ``summary.json`` found there."""
    extra = tmp_path / "records"
    extra.mkdir()
    record = _record(sweep, "weak_mdp0_seed0")
    (extra / "weak_mdp5_seed0.json").write_text(json.dumps({**record, "run_id": "weak_mdp5_seed0", "mdp": 5}))
    (extra / "weak_mdp0_seed0.json").write_text(json.dumps({**record, "status": "error"}))  # the first wins
    out = tmp_path / "out"
    (out).mkdir()
    (out / "summary.json").write_text(json.dumps({"hand": "made"}))
    doc, images = tmp_path / "results.md", tmp_path / "images"
    argv = ["report", "--out", str(out), "--doc", str(doc), "--images", str(images)]
    assert heli_suite.main([*argv, "--records", str(sweep), str(extra)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["schema"] == "heli_suite/summary/v2" and summary["sources"] == [str(sweep), str(extra)]
    weak = {r["run_id"]: r["status"] for r in summary["runs"] if r["algo"] == "weak"}
    assert weak == {"weak_mdp0_seed0": "ok", "weak_mdp5_seed0": "ok"}
    assert set(summary["weak_baseline"]) == {"0", "5"}
    default = heli_suite.record_folders(heli_suite.build_parser().parse_args(["report", "--out", str(out)]))
    assert default == [out, *heli_suite.COMMITTED_RECORDS]


def test_labelled_configurations_have_rows_of_their_own() -> None:
    """In the summary (the report chooses its rows in ``selection.py``; test_report.py tests them)."""
    base = _row("pilco-linear", 0, 1000, 1000)
    labelled = {**_row("pilco-linear", 0, 50, 1000), "label": "defaults", "config": "pilco-linear/defaults"}
    rows = [base, labelled, _row("sac-tuned", 0, 50_000, 10**5)]
    assert data_efficiency_ratio(rows)["pilco_median_steps"] == 1000  # the suite's protocol only


def test_sampled_tasks_labels_and_the_stop_rule_reach_the_specs(tmp_path: Path) -> None:
    argv = ["run", "--out", str(tmp_path), "--algos", "pilco-linear", "sac-default", "--mdps"]
    argv += ["--sampled-tasks", "4", "--only-sampled", "3", "--label", "wind", "--max-trials", "9"]
    argv += ["--extra-trials", "2", "--stop-on-success", "all"]
    specs = heli_suite.build_specs(heli_suite.build_parser().parse_args(argv))
    assert [s.run_id for s in specs] == [
        "pilco-linear_wind_sampled3_seed0",
        "sac-default_wind_sampled3_seed0",
    ]
    spec = specs[0]
    assert (
        spec.mdp == 0
        and spec.wind_params is not None
        and spec.gym_kwargs["wind_params"] == list(spec.wind_params)
    )
    assert (spec.max_trials, spec.extra_trials, spec.stop_on_success) == (9, 2, True)
    assert runners.stop_rule(spec).max_trials == 9
    plain = heli_suite.build_specs(heli_suite.build_parser().parse_args(["run", "--out", str(tmp_path)]))[0]
    assert plain.run_id == f"{plain.algo}_mdp0_seed0" and plain.gym_kwargs == {}


def test_the_settings_hash_tells_configurations_apart() -> None:
    spec = RunSpec("pilco-linear", 0, 0, 100, 0, 1, 1, "/a", label="x")
    same = RunSpec("pilco-linear", 0, 0, 100, 0, 1, 1, "/b", label="x", verbose=2, checkpoint_dir="/c")
    assert run_key(spec) == run_key(same)
    for other in (
        RunSpec("pilco-linear", 0, 0, 100, 0, 1, 1, "/a", label="x", extra_kwargs={"horizon": 4}),
        RunSpec("pilco-linear", 0, 0, 100, 0, 1, 1, "/a", label="x", extra_trials=1),
        RunSpec("pilco-linear", 0, 0, 100, 0, 1, 1, "/a", label="x", wind_params=(1.0,) * 8),
    ):
        assert run_key(other)["settings_hash"] != run_key(spec)["settings_hash"]
    # a v1 record's spec (no v2 fields) has the key of today's spec with their defaults
    v1 = {
        k: v
        for k, v in RunSpec("sac-tuned", 0, 0, 100, 10, 1, 1, "/a").to_dict().items()
        if k not in V2_FIELDS
    }
    assert run_key(RunSpec.from_dict(v1)) == run_key(RunSpec("sac-tuned", 0, 0, 100, 10, 1, 1, "/z"))


def test_a_resume_state_saved_before_the_v2_fields_stays_usable() -> None:
    spec = RunSpec("sac-default", 0, 0, 500, 100, 1, 1, "/a")
    key = resume_key(spec, {})
    assert not set(V2_FIELDS) & set(key)  # the key of a v1 state: the same hash
    assert resume_key(RunSpec("sac-default", 0, 0, 500, 100, 1, 1, "/a", label="l"), {})["label"] == "l"

"""``benchmarks/stress_pilco.py``: the plan, the real data, its adversarial transforms, runs, resume.

Runs are made cheap by ``--max-n`` / ``--max-h`` and tiny budgets (``--set``); the plan is checked at its
full size without running it.
"""

from __future__ import annotations

import json
import warnings
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from benchmarks import stress_pilco as stress
from sb3_pilco import PILCO
from sb3_pilco.common.warnings import PILCONumericalWarning
from sb3_pilco.models.training import fallback_message
from sb3_pilco.pilco.optimise import backed_off_message
from sb3_pilco.pilco.start_state import estimate_start_distribution
from tests.support.records import fake_code_key

TINY = ["--max-n", "30", "--max-h", "2", "--set", "policy_opt_iters=2", "--set", "gp_train_iters=3"]
TINY_SETTINGS = {"policy_opt_iters": 2, "gp_train_iters": 3}


def tiny_spec(label: str = "defaults", data: str = "mixed", n: int = 40, seed: int = 3) -> stress.RunSpec:
    return stress.RunSpec(index=0, seed=seed, task="mdp0", data=data, N=n, H=2, label=label)


@pytest.fixture(scope="module")
def mixed_data() -> stress.RunData:
    return stress.collect_data(tiny_spec())


# ------------------------------------------------------------------------------------------------ the plan
def test_the_plan_is_deterministic_and_covers_the_mix() -> None:
    plan = stress.make_plan(100, 0)
    assert plan == stress.make_plan(100, 0)
    assert plan != stress.make_plan(100, 1)
    assert [s.index for s in plan] == list(range(100)) and [s.seed for s in plan] == list(range(100))
    labels = Counter(s.label for s in plan)
    assert labels["defaults"] == 67
    assert {k: labels[k] for k in stress.ADVERSARIAL} == {
        "tiny_noise_floor": 9,
        "duplicated_inputs": 8,
        "constant_targets": 8,
        "wide_start": 8,
    }
    assert {s.N for s in plan} == set(stress.SIZES) and min(s.N for s in plan) == 100
    assert max(s.N for s in plan) == 1000
    assert all(10 <= s.H <= 60 for s in plan) and {min(s.H for s in plan), max(s.H for s in plan)} == {10, 60}
    assert {s.data for s in plan} == set(stress.DATA_KINDS)
    tasks = {s.task for s in plan}
    assert any(t.startswith("mdp") for t in tasks) and any(t.startswith("sampled") for t in tasks)
    assert {int(t[3:]) for t in tasks if t.startswith("mdp")} <= set(range(10))
    # the adversarial kinds meet every data kind somewhere: they are not all on one kind of data
    assert len({s.data for s in plan if s.label != "defaults"}) == 3


def test_tasks_and_settings_of_a_spec() -> None:
    assert stress.task_of("mdp7").mdp == 7 and stress.task_of("mdp7").wind_params is None
    sampled = stress.task_of("sampled3")
    assert sampled.name == "sampled3" and sampled.wind_params is not None and len(sampled.wind_params) == 8
    assert stress.run_settings(tiny_spec(), {}) == {"n_threads": 1}
    tiny = stress.run_settings(tiny_spec("tiny_noise_floor"), {"gp_kwargs": {"learn_inducing": True}})
    assert tiny["gp_kwargs"] == {"learn_inducing": True, "noise_floor": stress.TINY_NOISE_FLOOR}
    capped = stress.make_plan(3)[0].capped(30, 2)
    assert capped.N <= 30 and capped.H == 2


# ------------------------------------------------------------------------------------------------ the data
def test_the_data_is_real_and_deterministic_in_the_seed(mixed_data: stress.RunData) -> None:
    data = mixed_data.dataset
    assert len(data) == 40 and data.num_episodes == mixed_data.starts.shape[0] >= 2
    again = stress.collect_data(tiny_spec())
    np.testing.assert_array_equal(again.dataset.observations, data.observations)
    np.testing.assert_array_equal(again.dataset.actions, data.actions)
    other = stress.collect_data(tiny_spec(seed=4))
    assert not np.array_equal(other.dataset.actions, data.actions)
    # mixed: 20 random transitions (uniform actions, short crashes), then weak-baseline flights near hover
    first_flight = data.episode_ids[20]
    assert np.all(data.episode_ids[:20] < first_flight)
    from heli_gym.baselines import weak_baseline

    flown = data.episode_ids >= first_flight
    off_baseline = np.abs(data.actions[flown] - weak_baseline(data.observations[flown]))
    assert 0 < off_baseline.std() < 0.2  # the baseline's action plus noise of std 0.05..0.15
    # every episode starts where the data set has its first observation
    for k, episode in enumerate(np.unique(data.episode_ids)):
        first = data.episode_indices(int(episode))[0]
        np.testing.assert_array_equal(mixed_data.starts[k], data.observations[first])


def test_duplicated_inputs_has_every_row_twice(mixed_data: stress.RunData) -> None:
    out, info = stress.adversarial_data(tiny_spec("duplicated_inputs"), mixed_data)
    data, orig = out.dataset, mixed_data.dataset
    assert len(data) == len(orig) == 40 and info == {"distinct_rows": 20}
    inputs, targets = data.raw_training_data()
    np.testing.assert_array_equal(inputs[0::2], inputs[1::2])
    np.testing.assert_array_equal(targets[0::2], targets[1::2])
    np.testing.assert_array_equal(data.observations[0::2], orig.observations[:20])
    np.testing.assert_array_equal(data.rewards[1::2], orig.rewards[:20])


def test_constant_targets_makes_one_delta_column_constant(mixed_data: stress.RunData) -> None:
    out, info = stress.adversarial_data(tiny_spec("constant_targets"), mixed_data)
    j = info["constant_delta_index"]
    assert j in mixed_data.dataset.delta_indices
    targets, before = out.dataset.targets().numpy(), mixed_data.dataset.targets().numpy()
    assert np.ptp(targets[:, j]) < 1e-12 < np.ptp(before[:, j])
    assert targets[0, j] == pytest.approx(before[:, j].mean())
    others = [k for k in range(targets.shape[1]) if k != j]
    np.testing.assert_array_equal(targets[:, others], before[:, others])
    np.testing.assert_array_equal(out.dataset.observations, mixed_data.dataset.observations)


def test_wide_start_widens_the_start_distribution(mixed_data: stress.RunData) -> None:
    out, info = stress.adversarial_data(tiny_spec("wide_start"), mixed_data)
    assert out.dataset is mixed_data.dataset and info == {"extra_starts": stress.WIDE_EXTRA_STARTS}
    assert out.starts.shape[0] == mixed_data.starts.shape[0] + stress.WIDE_EXTRA_STARTS

    def trace(starts: np.ndarray) -> float:
        return float(np.trace(estimate_start_distribution(starts, warn=False).cov))

    assert trace(out.starts) > 100 * trace(mixed_data.starts)


def test_the_defaults_leave_the_data_alone(mixed_data: stress.RunData) -> None:
    for label in ("defaults", "tiny_noise_floor"):
        out, info = stress.adversarial_data(tiny_spec(label), mixed_data)
        assert out is mixed_data and info == {}


# ------------------------------------------------------------------------------------------------ runs
RECORD_FIELDS = {
    "completed",
    "error",
    "J_start",
    "J_end",
    "finite",
    "not_worse",
    "evaluations",
    "iterations",
    "restarts",
    "failed_evaluations",
    "values",
    "warnings",
    "unwarned",
    "wall_s",
    "data_s",
    "fit_s",
    "optimise_s",
    "N_data",
    "n_starts",
    "sparse",
    "noise_floor",
    "fit_log",
    "start_cov_trace",
    "torch_threads",
    "kernel_workers",
    "load_avg_before",
    "load_avg_after",
    "cpu_steal",
    "transform",
}


def test_a_tiny_run_completes_with_every_field() -> None:
    spec = tiny_spec("tiny_noise_floor")
    record = stress.run_one(spec, stress.run_settings(spec, TINY_SETTINGS))
    assert RECORD_FIELDS <= set(record)
    assert record["completed"] and record["error"] is None, record["error"]
    assert record["finite"] and record["not_worse"]
    assert np.isfinite(record["J_start"]) and record["J_end"] <= record["J_start"]
    assert record["J_start"] == record["values"][0] and record["J_end"] == min(record["values"])
    assert record["evaluations"] == len(record["values"]) >= 1
    assert record["N_data"] == 40 and not record["sparse"]
    assert record["noise_floor"] == stress.TINY_NOISE_FLOOR  # the setting reached the fitted GP
    assert record["torch_threads"] == 1 and record["kernel_workers"] == 1
    assert record["fit_log"]["train/dataset_size"] == 40
    assert record["wall_s"] >= record["fit_s"] + record["optimise_s"]


def test_an_exception_is_a_failed_run_not_a_crash(monkeypatch: pytest.MonkeyPatch) -> None:
    def boom(self: PILCO, horizon: int) -> None:
        raise RuntimeError(f"boom at H={horizon}")

    monkeypatch.setattr(PILCO, "_optimise_policy", boom)
    record = stress.run_one(tiny_spec(), TINY_SETTINGS)
    assert not record["completed"] and not record["finite"] and not record["not_worse"]
    error = record["error"]
    assert (error["phase"], error["type"], error["message"]) == ("optimise", "RuntimeError", "boom at H=2")
    assert "boom" in error["traceback"]
    assert record["fit_s"] > 0 and "J_end" not in record


def test_warnings_inside_a_run_are_recorded_with_category_and_text(monkeypatch: pytest.MonkeyPatch) -> None:
    optimise = PILCO._optimise_policy

    def warn_then_optimise(self: PILCO, horizon: int):  # noqa: ANN202
        warnings.warn("Cholesky needed jitter 1e-6 (the cause)", PILCONumericalWarning, stacklevel=1)
        warnings.warn("Cholesky needed jitter 1e-6 (the cause)", PILCONumericalWarning, stacklevel=1)
        return optimise(self, horizon)

    monkeypatch.setattr(PILCO, "_optimise_policy", warn_then_optimise)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a filter outside does not hide them from the record
        record = stress.run_one(tiny_spec(), TINY_SETTINGS)
    assert record["completed"]
    ours = [w for w in record["warnings"] if "the cause" in w["message"]]
    assert len(ours) == 2  # "always": a repeated warning is recorded each time
    assert ours[0]["category"] == "PILCONumericalWarning" and ours[0]["phase"] == "optimise"
    assert ours[0]["message"] == "Cholesky needed jitter 1e-6 (the cause)"


def test_numerical_repairs_without_a_warning_are_flagged() -> None:
    base = {
        "warnings": [],
        "restarts": 0,
        "failed_evaluations": 0,
        "fit_log": {"train/gp_n_noise_added": 0.0},
    }
    assert stress.unwarned_problems(base) == []
    silent = {
        **base,
        "failed_evaluations": 3,
        "fit_log": {"train/gp_n_noise_added": 2.0, "train/gp_n_fallback": 1.0},
    }
    both = ["failed_evaluations=3", "train/gp_n_fallback=1"]
    assert stress.unwarned_problems(silent) == both
    assert stress.snr_control(silent) == 2.0  # the SNR control's noise is designed, counted apart

    def warned(*messages: str, category: str = "PILCONumericalWarning") -> dict:
        return {**silent, "warnings": [{"category": category, "message": m} for m in messages]}

    # a warning of another kind does not report a repair
    assert stress.unwarned_problems(warned("Cholesky of K failed; added jitter")) == both
    backed_off = backed_off_message(3, 40, (("PILCONumericalError: Cholesky of S failed", 3),))
    fallback = fallback_message(2, ["NonFiniteObjective: the GP objective = nan"])
    assert stress.unwarned_problems(warned(backed_off)) == ["train/gp_n_fallback=1"]
    assert stress.unwarned_problems(warned(backed_off, fallback)) == []
    assert stress.unwarned_problems(warned(backed_off, fallback, category="UserWarning")) == both


# ------------------------------------------------------------------------------------------------ driver
def test_the_sweep_records_summarises_and_resumes(
    tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(stress, "code_key", fake_code_key("code-1"))
    out = tmp_path / "stress.json"
    argv = ["--runs", "6", "--only", "0", "2", *TINY, "--out", str(out), "--allow-dirty"]
    assert stress.main(argv) == 0
    doc = json.loads(out.read_text())
    assert doc["schema"] == stress.SCHEMA and set(doc["runs"]) == {"run000", "run002"}
    plan = stress.make_plan(6)
    for key, index in (("run000", 0), ("run002", 2)):
        record = doc["runs"][key]
        assert record["spec"] == {**plan[index].__dict__, "N": min(plan[index].N, 30), "H": 2}
        assert record["settings"] == stress.run_settings(plan[index], TINY_SETTINGS)
        for field in ("commit", "dirty", "code", "machine", "versions"):
            assert field in record
        assert record["code"]["hash"] == "code-1" and set(stress.CODE_FILES) <= set(record["code"]["trees"])
        assert record["completed"] and record["finite"]
    summary = doc["summary"]
    assert summary["runs"] == summary["completed"] == summary["finite"] == 2
    assert summary["target_met"] == summary["not_worse"] and summary["failures"] == []
    capsys.readouterr()

    assert stress.main(argv) == 0  # the second invocation skips the recorded runs
    printed = capsys.readouterr().out
    assert "skip run000: recorded with this code" in printed and "skip run002" in printed
    assert "run run0" not in printed
    assert json.loads(out.read_text()) == doc

    # other code runs them again (stand-in runs; the real ones were checked above)
    with monkeypatch.context() as patch:
        patch.setattr(stress, "code_key", fake_code_key("code-2"))
        kept = ("commit", "dirty", "code", "machine", "versions", "spec", "settings")
        measured = {k: v for k, v in doc["runs"]["run000"].items() if k not in kept}
        patch.setattr(stress, "run_one", lambda *args: measured)
        assert stress.main(argv) == 0
        printed = capsys.readouterr().out
        assert "run run000" in printed and "run run002" in printed
        assert {r["code"]["hash"] for r in json.loads(out.read_text())["runs"].values()} == {"code-2"}
        out.write_text(json.dumps(doc))  # back to the real records

    # another run joins the file; other settings run a recorded one again
    changed = [*argv[:-3], "--set", "policy_opt_iters=1", "--only", "2", "--out", str(out), "--allow-dirty"]
    assert stress.main(changed) == 0
    assert "run run002" in capsys.readouterr().out
    doc = json.loads(out.read_text())
    assert doc["runs"]["run002"]["settings"]["policy_opt_iters"] == 1 and "run000" in doc["runs"]


def test_a_failing_run_is_listed_with_its_seed_and_retried_on_request(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    def boom(self: PILCO, horizon: int) -> None:
        raise ValueError("bad J")

    out = tmp_path / "stress.json"
    argv = ["--runs", "6", "--only", "1", "3", *TINY, "--out", str(out), "--allow-dirty"]
    monkeypatch.setattr(PILCO, "_optimise_policy", boom)
    monkeypatch.setattr(stress, "code_key", fake_code_key("code-1"))
    assert stress.main(argv) == 0  # both runs fail; the sweep goes on to the end
    summary = json.loads(out.read_text())["summary"]
    assert summary["completed"] == 0 and summary["runs"] == 2
    assert [(f["index"], f["seed"], f["error"]) for f in summary["failures"]] == [
        (1, 1, "ValueError: bad J"),
        (3, 3, "ValueError: bad J"),
    ]
    monkeypatch.undo()
    monkeypatch.setattr(stress, "code_key", fake_code_key("code-1"))
    capsys.readouterr()
    assert stress.main(argv) == 0
    assert "skip run001" in capsys.readouterr().out  # a recorded failure is a result...
    assert stress.main([*argv, "--retry-failed"]) == 0  # ...run again on request
    assert json.loads(out.read_text())["summary"]["completed"] == 2


def test_only_refuses_indices_outside_the_plan(tmp_path: Path) -> None:
    with pytest.raises(SystemExit):
        stress.main(["--runs", "3", "--only", "3", "--out", str(tmp_path / "x.json"), "--allow-dirty"])

"""``benchmarks/planning.py`` on the checkpoints of a tiny run: the loop's objective, as learn() built it."""

from __future__ import annotations

import pytest

from benchmarks import planning as bench
from sb3_pilco import PILCO, CheckpointEveryTrial
from sb3_pilco.pilco import planning
from tests.support.pilco_envs import pendulum, tiny_pilco

pytestmark = pytest.mark.filterwarnings("ignore::sb3_pilco.common.warnings.PILCOWarning")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("checkpoints")
    model = PILCO("LinearPolicy", pendulum(), **tiny_pilco())
    model.learn(total_timesteps=95, callback=CheckpointEveryTrial(folder))
    assert model.n_trials >= 3
    return folder, model


def test_the_problem_of_trial_k_is_the_one_the_run_optimised(run):
    """Optimising the reconstructed problem of trial 2 gives the policy that flew trial 2, and its J."""
    folder, _ = run
    algo = bench.load_problem_state(folder, 2)
    flown = PILCO.load(folder / "pilco_2_trials.zip")
    horizon = int(flown.flight_log[-1]["horizon"])
    algo._optimise_policy(horizon)
    for name, value in flown.policy.state_dict().items():
        assert algo.policy.state_dict()[name].allclose(value, rtol=1e-9, atol=1e-12), name
    j = planning.predict_trajectory(algo, horizon).total.item()
    assert j == pytest.approx(flown.flight_log[-1]["predicted_cost"], rel=1e-9)


def test_run_case_times_the_loop_and_its_kernel(run):
    folder, _ = run
    case = {"checkpoints": str(folder), "trial": 3, "H": 3, "threads": 1, "repeats": 1, "optimise": True}
    record = bench.run_case({**case, "cold": True})
    assert record["N"] > 0 and record["sparse_M"] is None
    for key in ("setup_s", "J_s", "J_grad_s", "J_grad_full_cost_s", "kernel_J_s", "kernel_J_grad_s"):
        assert record[key] > 0, key
    assert record["objective_over_full_cost"] == record["J_grad_s"] / record["J_grad_full_cost_s"]
    assert set(record["profile_s"]) == {"controller", "reward_cost", "dynamics_moment_matching", "backward"}
    assert all(v >= 0 for v in record["profile_s"].values())
    for start in ("warm", "cold"):
        opt = record["optimisations"][start]
        assert opt["evaluations"] == len(opt["values"]) >= 1
        assert opt["best_J"] == pytest.approx(min(opt["values"]))
    assert record["optimisations"]["cold"]["initial_J"] != pytest.approx(
        record["optimisations"]["warm"]["initial_J"]
    )


def test_alternating_times_calls_each_in_turn():
    calls: list[str] = []
    first, second = bench.alternating_times(lambda: calls.append("a"), lambda: calls.append("b"), 3)
    assert calls == ["a", "b"] * 3 and first >= 0 and second >= 0


def test_the_first_trial_has_no_problem(run):
    with pytest.raises(ValueError, match="trial must be >= 2"):
        bench.load_problem_state(run[0], 1)


def test_variants_alternate_and_restore_the_settings(run):
    folder, _ = run
    case = {"checkpoints": str(folder), "trial": 3, "H": 3, "threads": 1, "repeats": 1, "rounds": 2}
    variants = {"old": {}, "stall": {"policy_opt_stall": [1, 10.0], "n_threads": 1}}
    record = bench.run_case({**case, "variants": variants})
    assert [len(v) for v in record["variants"].values()] == [2, 2]
    old, stall = record["variants"]["old"][0], record["variants"]["stall"][0]
    assert not old["stalled"] and stall["stalled"] and stall["evaluations"] == 2
    assert stall["settings"] == variants["stall"]
    # every round starts from the same warm policy: the first J is the same
    assert {o["initial_J"] for v in record["variants"].values() for o in v} == {old["initial_J"]}


def test_optimise_with_restores_the_settings(run):
    folder, _ = run
    algo = bench.load_problem_state(folder, 3)
    before = (algo.policy_opt_stall, algo.n_threads)
    out = bench.optimise_with(algo, 3, {"policy_opt_stall": [1, 10.0], "n_threads": 1})
    assert out["stalled"] and out["torch_threads"] == 1
    assert (algo.policy_opt_stall, algo.n_threads) == before


def test_checkpoints_of_another_run_are_refused(run, tmp_path):
    folder, _ = run
    other = PILCO("LinearPolicy", pendulum(), **tiny_pilco(seed=1, n_initial_transitions=30))
    other.learn(total_timesteps=80)
    (tmp_path / "pilco_2_trials.zip").write_bytes((folder / "pilco_2_trials.zip").read_bytes())
    other.save(tmp_path / "pilco_3_trials.zip")
    with pytest.raises(ValueError, match="not one optimisation apart"):
        bench.load_problem_state(tmp_path, 3)


def _variant(settings, seconds, values):
    return {
        "settings": settings,
        "seconds": seconds,
        "evaluations": len(values),
        "best_J": min(values),
        "values": values,
    }


def test_variants_table_counts_evaluations_to_the_reference_j_and_time_ratios():
    from benchmarks import planning_table

    record = {
        "trial": 7,
        "H": 60,
        "cpu_steal": 0.1,
        "variants": {
            "old": [
                _variant({"a": 1}, 100.0, [-1.0, -2.0, -3.0, -4.0]),
                _variant({"a": 1}, 120.0, [-1.0, -4.0]),
            ],
            "new": [_variant({}, 25.0, [-1.0, -3.5, -4.5]), _variant({}, 60.0, [-1.0, -3.0, -3.9])],
        },
    }
    rows = planning_table.variants_table([record]).splitlines()[2:]
    assert rows[0].split("|")[3:12] == [
        " old ",
        ' `{"a": 1}` ',
        " 2 ",
        " 3 ",
        " -4.0000 ",
        " 3 ",
        " 110 ",
        " 1.00 ",
        " 10.0 % ",
    ]
    new = rows[1].split("|")
    assert new[8] == " not reached in 1 of 2 "  # round 2: -3.9 never reaches -4.0
    assert new[10] == " 0.38 "  # median of 25/100 and 60/120
    by_new = planning_table.variants_table([record], reference="new").splitlines()[2:]
    assert by_new[0].split("|")[8] == " not reached in 1 of 2 "  # old never reaches new's -4.5 of round 1

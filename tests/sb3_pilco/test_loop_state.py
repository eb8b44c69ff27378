"""The loop's state changes are made by ``PILCO`` itself (``pilco.py``): its helpers return what they did.

``experience`` flies and returns the flight, ``planning`` optimises the policy's parameters and returns the
optimisation, ``diagnostics`` builds a ``flight_log`` entry; none of them counts trials, keeps start states,
adds data or stores the prediction. And no module of the package needs an import inside a function (the
old planning ↔ logging cycle), except matplotlib, an optional dependency loaded only for figures.
"""

from __future__ import annotations

import ast
import copy
from pathlib import Path

import numpy as np
import pytest
from gymnasium.envs.classic_control import PendulumEnv
from gymnasium.wrappers import TimeLimit
from stable_baselines3.common.callbacks import BaseCallback

import sb3_pilco
from sb3_pilco import PILCO
from sb3_pilco.pilco import diagnostics, experience, planning
from sb3_pilco.pilco.diagnostics import PhaseTimes

#: function-level imports allowed in ``sb3_pilco``: optional dependencies only
OPTIONAL = {"matplotlib", "matplotlib.figure", "matplotlib.pyplot"}


class _NoCallback(BaseCallback):
    def _on_step(self) -> bool:
        return True


def _fitted() -> PILCO:
    env = TimeLimit(PendulumEnv(), max_episode_steps=12)
    model = PILCO(
        "LinearPolicy", env, seed=0, n_initial_transitions=15, horizon=4, policy_opt_iters=3,
        gp_train_iters=10, cost="saturating", n_threads=1,
    )  # fmt: skip
    model.learn(total_timesteps=16)  # random data, a fit, one optimisation, one flight
    assert model.n_trials == 1 and model.dynamics is not None
    return model


def _loop_state(model: PILCO) -> dict:
    return {
        "n_trials": model.n_trials,
        "n_policy_optimisations": model.n_policy_optimisations,
        "flight_log": copy.deepcopy(model.flight_log),
        "start_states": model.start_states.copy(),
        "dataset": (model.dataset.observations.copy(), model.dataset.actions.copy()),
        "last_prediction": copy.deepcopy(model.last_prediction),
        "initialised": (model._policy_initialised, model._start_checked),
    }


def _assert_same(before: dict, after: dict) -> None:
    for key in before:
        a, b = before[key], after[key]
        if key in ("start_states",):
            np.testing.assert_array_equal(a, b, err_msg=key)
        elif key == "dataset":
            np.testing.assert_array_equal(a[0], b[0], err_msg=key)
            np.testing.assert_array_equal(a[1], b[1], err_msg=key)
        elif key == "last_prediction":
            np.testing.assert_array_equal(a["cost_mean"], b["cost_mean"], err_msg=key)
        else:
            assert a == b, key


@pytest.fixture(scope="module")
def fitted() -> PILCO:
    return _fitted()


def _ready(fitted: PILCO, **changes) -> tuple[PILCO, BaseCallback, dict]:
    """A copy of ``fitted`` (with ``changes``) at an episode start, a callback on it, and its loop state."""
    model = copy.deepcopy(fitted)
    for name, value in changes.items():
        setattr(model, name, value)
    callback = _NoCallback()
    callback.init_callback(model)
    experience.ensure_episode_start(model)
    return model, callback, _loop_state(model)


def test_a_flight_is_returned_not_stored(fitted):
    model, callback, before = _ready(fitted)
    flight = experience.fly(model, callback)
    _assert_same(before, _loop_state(model))
    assert flight.length >= 1
    np.testing.assert_array_equal(flight.start, flight.data.observations[0])
    kept = experience.selected_transitions(model, flight, None)
    assert len(kept) == min(flight.length, model.max_new_transitions)
    _assert_same(before, _loop_state(model))


def test_random_data_is_returned_not_stored(fitted):
    model, callback, before = _ready(fitted, n_initial_transitions=len(fitted.dataset) + 20)
    random = experience.collect_random(model, callback)
    _assert_same(before, _loop_state(model))
    assert sum(len(e) for e in random.episodes) == 20 and random.keep_going
    assert random.starts.shape == (len(random.episodes), model.observation_space.shape[0])


def test_the_optimisation_changes_only_the_policy(fitted):
    model = copy.deepcopy(fitted)
    before = _loop_state(model)
    weight = model.policy.controller.controller.weight.detach().clone()
    optimisation = planning.optimise_policy(model, 4, model.start_distribution())
    _assert_same(before, _loop_state(model))
    assert not model.policy.controller.controller.weight.detach().equal(weight)
    assert optimisation.cost_mean.shape == (4,) and optimisation.result.evaluations >= 1


def test_the_loop_stores_what_the_helpers_return(fitted):
    model = copy.deepcopy(fitted)
    optimisation = model._optimise_policy(4)
    assert optimisation.evaluations >= 1
    predicted = model.predict_trajectory(4).total.item()  # the optimised policy's J, now stored
    assert model.last_prediction["cost_mean"].sum() == pytest.approx(predicted, rel=1e-9)
    trials, starts, size = model.n_trials, model.start_states.shape[0], len(model.dataset)
    callback = _NoCallback()
    callback.init_callback(model)
    assert model._run_trials(callback, PhaseTimes(1.5, 2.5, 7.0))
    assert model.n_trials == trials + 1
    assert model.start_states.shape[0] == starts + 1
    entry = model.flight_log[-1]
    assert len(model.dataset) == size + min(int(entry["length"]), model.max_new_transitions)
    assert (entry["model_fit_s"], entry["policy_opt_s"], entry["policy_opt_evals"]) == (1.5, 2.5, 7.0)


def test_a_re_flight_records_no_phase_times(fitted):
    record = diagnostics.flight_record(
        fitted, _flight(fitted), nlpd=None, real_cost=np.zeros(3), accepted=False, rerun=1,
        phase=PhaseTimes(1.0, 2.0, 3.0),
    )  # fmt: skip
    assert (record["model_fit_s"], record["policy_opt_s"], record["policy_opt_evals"]) == (0.0, 0.0, 0.0)
    assert record["rerun"] == 1.0 and record["accepted"] == 0.0


def _flight(model: PILCO) -> experience.Flight:
    data = model.dataset.select(np.arange(3))
    return experience.Flight(data=data, done=True, terminated=True, stopped=False, wall_s=0.0)


def test_no_function_level_imports_in_the_package():
    found = []
    for path in sorted(Path(sb3_pilco.__file__).parent.rglob("*.py")):
        tree = ast.parse(path.read_text())
        for fn in ast.walk(tree):
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for node in ast.walk(fn):
                    if isinstance(node, (ast.Import, ast.ImportFrom)):
                        names = (
                            [node.module]
                            if isinstance(node, ast.ImportFrom)
                            else [a.name for a in node.names]
                        )
                        found += [f"{path.name}:{node.lineno} {n}" for n in names if n not in OPTIONAL]
    assert not found, found

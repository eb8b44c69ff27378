"""Where the RBF centres start (``rbf_centres``): at visited states (``"data"``) or from ``N(μ0, Σ0)``.

With a nearly fixed start, as the cart-pole swing-up's (one random episode, so ``Σ0`` is the variance floor),
the centres drawn from the start distribution collapse onto one point; those chosen from the visited states
spread over the region the random actions reached.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces

from examples.envs.cartpole_swingup import CartPoleSwingUpEnv
from sb3_pilco import PILCO, RBFPolicy
from tests.support.pilco_envs import pendulum, tiny_pilco

pytestmark = pytest.mark.filterwarnings("ignore::sb3_pilco.common.warnings.PILCOWarning")

F64 = torch.float64
N_RANDOM = 30  # < the episode's 40 steps: one random episode, one start
N_BASIS = 8


def _cartpole_pilco(rbf_centres: str, seed: int = 0) -> PILCO:
    """A cart-pole PILCO with a tiny budget (known cost, no reward GP), not yet run."""
    return PILCO(
        "RBFPolicy",
        CartPoleSwingUpEnv(),
        n_initial_transitions=N_RANDOM,
        horizon=3,
        max_horizon=3,
        policy_opt_iters=2,
        gp_train_iters=5,
        cost="saturating",
        policy_kwargs=dict(controller_kwargs=dict(n_basis=N_BASIS)),
        seed=seed,
        rbf_centres=rbf_centres,
    )


def _after_random_data(rbf_centres: str = "data", seed: int = 0) -> PILCO:
    model = _cartpole_pilco(rbf_centres, seed)
    model.learn(N_RANDOM)  # the random data only: no model fit, no optimisation
    assert model.dataset_size == N_RANDOM and model.n_policy_optimisations == 0
    return model


def _rbf_parameters(model: PILCO) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in model.policy.controller.controller.state_dict().items()}


def test_the_default_is_data_and_a_bad_value_names_the_setting():
    assert PILCO("RBFPolicy", CartPoleSwingUpEnv()).rbf_centres == "data"
    for bad in ("Data", "random", None, 1):
        with pytest.raises(ValueError, match=r"rbf_centres must be one of \('data', 'start'\)"):
            PILCO("RBFPolicy", CartPoleSwingUpEnv(), rbf_centres=bad)  # type: ignore[arg-type]


def test_the_visited_states_are_the_observations_then_each_episodes_last_next_state():
    model = _after_random_data()
    visited = model.visited_states()
    np.testing.assert_array_equal(visited[:N_RANDOM], model.dataset.observations)
    np.testing.assert_array_equal(visited[N_RANDOM:], model.dataset.next_observations[-1:])


def test_data_centres_are_distinct_visited_policy_inputs_with_the_spread_as_lengthscales():
    model = _after_random_data("data")
    model._initialise_policy(model.start_distribution())  # the reset before the first optimisation
    rbf = model.policy.controller.controller
    centres = rbf.pseudo_inputs.detach()
    states = torch.as_tensor(model.visited_states(), dtype=F64)
    inputs = model.policy.policy_input(states)  # (31, 5): x, dx, dtheta, sin theta, cos theta
    assert centres.shape == (N_BASIS, 5)
    matches = (centres[:, None, :] == inputs[None, :, :]).all(-1)  # (n_basis, N): exact equality
    assert bool(matches.any(1).all()), "every centre is the policy input of a visited state"
    assert len({tuple(c.tolist()) for c in centres}) == N_BASIS
    spread = model.policy.input_spread(states)
    # spread over the whole visited region (a farthest-point choice takes its edges), not the start's corner
    ratio = centres.std(0) / inputs.std(0)
    assert bool((ratio > 0.7).all()), f"centre std / visited std per input: {ratio.tolist()}"
    nearest_mean = int(((inputs - inputs.mean(0)) / spread).norm(dim=-1).argmin())
    torch.testing.assert_close(centres[0], inputs[nearest_mean], rtol=0, atol=0)
    torch.testing.assert_close(rbf.lengthscales.detach(), spread.expand(1, 5), rtol=1e-15, atol=0)
    assert rbf.pseudo_targets.shape == (N_BASIS, 1) and float(rbf.pseudo_targets.detach().abs().max()) < 1.0


def test_data_centres_span_the_visited_region_start_centres_collapse():
    """The centres as ``learn()`` sets them before its first optimisation (the search then moves them)."""
    stds = {}
    for mode in ("data", "start"):
        model = _cartpole_pilco(mode)
        initial: list[torch.Tensor] = []
        reset = model._initialise_policy

        def initialise_and_keep(start, model=model, reset=reset, initial=initial):
            reset(start)
            initial.append(model.policy.controller.controller.pseudo_inputs.detach().clone())

        model._initialise_policy = initialise_and_keep  # type: ignore[method-assign]
        model.learn(N_RANDOM + 1)  # the random data, one model fit, a 2-iteration optimisation, a flight
        assert model.n_policy_optimisations == 1 and len(initial) == 1
        stds[mode] = initial[0].std(0)
        visited = model.policy.policy_input(torch.as_tensor(model.dataset.observations[:N_RANDOM]))
        moving = visited.std(0) > 0.1  # the inputs that the random actions moved
    assert int(moving.sum()) >= 3
    ratio = stds["data"][moving] / stds["start"][moving]
    assert bool((ratio > 10).all()), f"centre std ratio data/start on the moving inputs: {ratio.tolist()}"


def test_start_is_the_start_distribution_reset_bit_for_bit():
    model = _after_random_data("start")
    start = model.start_distribution()
    rng = torch.get_rng_state()
    model._initialise_policy(start)
    via_setting = _rbf_parameters(model)
    torch.set_rng_state(rng)
    model.policy.reset_controller(start.mean, start.cov)  # what the loop called before the setting existed
    direct = _rbf_parameters(model)
    assert via_setting.keys() == direct.keys()
    for name, value in direct.items():
        torch.testing.assert_close(via_setting[name], value, rtol=0, atol=0, msg=name)
    assert bool((via_setting["log_lengthscales"] == 0).all())
    assert float(via_setting["pseudo_inputs"].std(0).max()) < 0.05  # Σ0 = 1e-4·I: collapsed


@pytest.mark.parametrize("mode", ["data", "start"])
def test_same_seed_same_centres(mode):
    runs = []
    for seed in (0, 0, 1):
        model = _after_random_data(mode, seed)
        model._initialise_policy(model.start_distribution())
        runs.append(_rbf_parameters(model))
    for name in runs[0]:
        torch.testing.assert_close(runs[1][name], runs[0][name], rtol=0, atol=0, msg=name)
    assert not torch.equal(runs[2]["pseudo_inputs"], runs[0]["pseudo_inputs"])


def _policy(**controller_kwargs) -> RBFPolicy:
    """An RBF policy on a 3-D state whose last entry is an angle (policy input: 2 + sin, cos = 4)."""
    obs = spaces.Box(-np.inf, np.inf, (3,), np.float64)
    act = spaces.Box(-1.0, 1.0, (1,), np.float64)
    return RBFPolicy(obs, act, controller_kwargs=dict(n_basis=7, **controller_kwargs), angle_indices=(2,))


def test_with_fewer_distinct_states_than_centres_the_rest_are_perturbed_copies():
    distinct = np.array([[0.0, 0.0, 0.0], [1.0, -2.0, 0.5], [3.0, 1.0, -1.0]])
    states = np.concatenate([distinct] * 4)  # 12 states, 3 distinct
    pol = _policy(generator=torch.Generator().manual_seed(0))
    pol.reset_controller_from_states(states)
    centres = pol.controller.controller.pseudo_inputs.detach()
    inputs = pol.policy_input(torch.as_tensor(distinct))
    spread = pol.input_spread(torch.as_tensor(states))
    assert {tuple(c) for c in centres[:3].tolist()} == {tuple(c) for c in inputs.tolist()}
    offsets = (centres[3:, None, :] - inputs[None]) / spread  # (4, 3, 4) in input spreads
    nearest = offsets.norm(dim=-1).min(1).values
    assert bool((nearest > 0).all()) and bool((nearest < 0.1 * 4 * 4**0.5).all())  # 0.1·s noise, < 4σ
    again = _policy(generator=torch.Generator().manual_seed(0))
    again.reset_controller_from_states(states)
    other = _policy(generator=torch.Generator().manual_seed(1))
    other.reset_controller_from_states(states)
    for a, b in zip(pol.parameters(), again.parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert not torch.equal(other.controller.controller.pseudo_inputs[3:], centres[3:])
    # without a generator of its own, torch's global one (which PILCO seeds) draws
    torch.manual_seed(5)
    first = _policy()
    first.reset_controller_from_states(states)
    torch.manual_seed(5)
    second = _policy()
    second.reset_controller_from_states(states)
    torch.testing.assert_close(
        first.controller.controller.pseudo_inputs, second.controller.controller.pseudo_inputs, rtol=0, atol=0
    )


def test_the_linear_controller_ignores_the_setting():
    model = PILCO("LinearPolicy", pendulum(), **tiny_pilco(rbf_centres="data"))
    model.learn(20)
    before = {k: v.clone() for k, v in model.policy.state_dict().items()}
    model._initialise_policy(model.start_distribution())
    for name, value in model.policy.state_dict().items():
        torch.testing.assert_close(value, before[name], rtol=0, atol=0, msg=name)


@pytest.mark.parametrize("mode", ["data", "start"])
def test_save_load_keeps_the_setting(tmp_path: Path, mode: str):
    model = PILCO("RBFPolicy", pendulum(), **tiny_pilco("RBFPolicy", rbf_centres=mode))
    model.save(tmp_path / "model.zip")
    assert PILCO.load(tmp_path / "model.zip", env=pendulum()).rbf_centres == mode


def test_a_zip_without_the_setting_loads_with_the_old_behaviour(tmp_path: Path):
    model = PILCO("RBFPolicy", pendulum(), **tiny_pilco("RBFPolicy"))
    del model.rbf_centres  # as a zip written before the setting existed
    model.save(tmp_path / "old.zip")
    env: gym.Env = pendulum()
    assert PILCO.load(tmp_path / "old.zip", env=env).rbf_centres == "start"  # the centres of that code
    assert PILCO.load(tmp_path / "old.zip", env=env, rbf_centres="data").rbf_centres == "data"

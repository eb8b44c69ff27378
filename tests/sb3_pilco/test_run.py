"""sb3-contrib-style run tests for PILCO (``tests/test_run.py::test_ars``): it runs, on tiny budgets."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

import heli_gym  # noqa: F401  (registers HeliCompetition-v0)
from sb3_pilco import PILCO, LinearPolicy, MlpPolicy, RBFPolicy, StopTrainingOnFlightLength
from sb3_pilco.common.warnings import PILCOInputWarning, PILCONumericalWarning, PILCOWarning
from sb3_pilco.controllers import LinearController, RBFController
from sb3_pilco.models import SparseDynamicsGP
from sb3_pilco.moment_matching.types import GaussianMoments
from tests.support.pilco_envs import EPISODE, pendulum, tiny_pilco

pytestmark = pytest.mark.filterwarnings("ignore::sb3_pilco.common.warnings.PILCOWarning")


class CountingCallback(BaseCallback):
    """Counts every callback event and checks num_timesteps against the on_step count."""

    def __init__(self) -> None:
        super().__init__()
        self.steps = 0
        self.rollout_starts = 0
        self.rollout_ends = 0
        self.training_start = 0
        self.training_end = 0

    def _on_training_start(self) -> None:
        self.training_start += 1

    def _on_rollout_start(self) -> None:
        self.rollout_starts += 1

    def _on_step(self) -> bool:
        self.steps += 1
        assert self.model.num_timesteps == self.num_timesteps
        return True

    def _on_rollout_end(self) -> None:
        self.rollout_ends += 1

    def _on_training_end(self) -> None:
        self.training_end += 1


def test_policy_aliases():
    assert PILCO.policy_aliases["MlpPolicy"] is MlpPolicy is LinearPolicy  # the report's helicopter policy
    assert PILCO.policy_aliases["RBFPolicy"] is RBFPolicy
    assert PILCO.policy_aliases["LinearPolicy"] is LinearPolicy


@pytest.mark.parametrize(
    ("policy_class", "name", "inner"),
    [(RBFPolicy, "rbf", RBFController), (LinearPolicy, "linear", LinearController)],
)
def test_each_policy_class_builds_its_own_controller(policy_class, name, inner):
    env = pendulum()
    kwargs = {"n_basis": 3} if name == "rbf" else {"init_std": 0.5}
    # positional as before: (observation_space, action_space, controller_kwargs, angle_indices, trapezoid)
    policy = policy_class(env.observation_space, env.action_space, kwargs, (1,), False)
    assert policy.controller_name == name and type(policy.controller.controller) is inner
    assert policy.controller.controller.state_dim == 4 and policy.trapezoid is False  # D + 1 angle
    params = policy._get_constructor_parameters()  # what SB3's BasePolicy.load passes back
    assert params["controller"] == name and params["controller_kwargs"] == kwargs
    assert type(policy_class(**params).controller.controller) is inner
    other = "linear" if name == "rbf" else "rbf"
    with pytest.raises(ValueError, match=f"{policy_class.__name__} always uses the '{name}' controller"):
        policy_class(env.observation_space, env.action_space, controller=other)


@pytest.mark.parametrize("policy", ["MlpPolicy", "RBFPolicy", "LinearPolicy"])
def test_pendulum_string_id(policy):
    model = PILCO(policy, "Pendulum-v1", verbose=1, **tiny_pilco(policy)).learn(
        total_timesteps=30, log_interval=1
    )
    # 20 random steps, then one full 200-step flight
    assert model.num_timesteps == 220
    assert model.n_trials == 1
    assert model.dataset_size == 40
    assert model.dynamics is not None and model.reward_model is not None


def test_wide_start_distribution_warns():
    model = PILCO("LinearPolicy", pendulum(), **tiny_pilco())
    with pytest.warns(PILCOInputWarning, match="initial observations vary"):
        model.learn(total_timesteps=50)  # the second optimisation has seen two (random) Pendulum starts
    assert model.n_trials == 2
    assert model.start_distribution().cov[0, 0] > 1e-3


def test_learn_with_callback_and_progress_bar():
    callback = CountingCallback()
    model = PILCO("LinearPolicy", pendulum(), **tiny_pilco())
    model.learn(total_timesteps=60, callback=callback, progress_bar=True)
    assert callback.steps == model.num_timesteps
    assert callback.training_start == callback.training_end == 1
    # one rollout for the random data, one per trial
    assert callback.rollout_starts == callback.rollout_ends == 1 + model.n_trials
    assert model.num_timesteps >= 60


def test_on_step_false_stops_training():
    class StopAfter(BaseCallback):
        def _on_step(self) -> bool:
            return self.num_timesteps < 30

    model = PILCO("LinearPolicy", pendulum(), **tiny_pilco())
    model.learn(total_timesteps=1000, callback=StopAfter())
    assert model.num_timesteps == 30
    assert model.n_trials == 1
    # the 10 steps of the interrupted flight are real data too
    assert model.dataset_size == 30


def test_stop_on_flight_length():
    model = PILCO("LinearPolicy", pendulum(), **tiny_pilco())
    stopper = StopTrainingOnFlightLength(EPISODE)
    model.learn(total_timesteps=10_000, callback=stopper)
    assert stopper.success_length == EPISODE
    assert model.n_trials == 1


def test_continue_learning_and_horizon_schedule():
    model = PILCO("LinearPolicy", pendulum(), **tiny_pilco(max_horizon=10))
    assert model.next_horizon == model.last_horizon == 3  # before any optimisation: both are `horizon`
    model.learn(total_timesteps=45)
    assert model.n_trials == 1 and model.next_horizon == 4
    assert model.last_horizon == model.flight_log[-1]["horizon"] == 3  # the policy flown planned over 3
    steps = model.num_timesteps
    model.learn(total_timesteps=EPISODE, reset_num_timesteps=False)
    assert model.num_timesteps == steps + EPISODE
    assert model.n_trials == 2
    assert model.n_policy_optimisations == 2
    assert model.next_horizon == 5 and model.last_horizon == 4


def test_short_flights_are_reflown_and_count_as_trials():
    # every Pendulum flight lasts EPISODE steps < min_trial_length, so each policy is flown 1 + max_reruns
    # times
    model = PILCO("LinearPolicy", pendulum(), **tiny_pilco(min_trial_length=100, max_reruns=2))
    model.learn(total_timesteps=21)
    assert model.n_policy_optimisations == 1
    assert model.n_trials == 3
    assert model.dataset_size == 20 + 3 * 20


def test_short_flights_can_be_dropped():
    model = PILCO(
        "LinearPolicy",
        pendulum(),
        **tiny_pilco(min_trial_length=100, max_reruns=2, keep_short_flights=False),
    )
    model.learn(total_timesteps=21)
    assert model.n_trials == 3
    assert model.dataset_size == 20 + 20  # only the accepted (last) flight


def test_vec_env_with_one_env():
    env = make_vec_env(pendulum, n_envs=1, seed=0)
    model = PILCO("LinearPolicy", env, **tiny_pilco()).learn(total_timesteps=21)
    assert model.n_trials == 1
    mean, _ = evaluate_policy(model, env, n_eval_episodes=2, deterministic=True)
    assert np.isfinite(mean)


@pytest.mark.parametrize(
    ("cost_settings", "cost_of_reward"),
    [
        # report eq. 26, r0 = reward_scale (default 5)
        (dict(cost="reward_model", cost_transform="pessimistic"), lambda r: -np.exp(r / 5.0)),
        (
            dict(cost="reward_model", cost_transform="optimistic", reward_scale=10.0),
            lambda r: 1.0 - np.exp(r / 10.0),
        ),
        (dict(cost="saturating", cost_kwargs=dict(target=[1.0, 0.0, 0.0], width=0.5)), None),
    ],
    ids=["pessimistic", "optimistic", "saturating"],
)
def test_cost_modes_plan_with_the_cost_they_name(cost_settings, cost_of_reward):
    """Each mode trains on, predicts and scores flights with its own cost, not just some finite J."""
    from sb3_pilco.costs import SaturatingCost
    from sb3_pilco.pilco.planning import real_cost

    # no SNR noise on the targets (snr_threshold=inf), so the reward GP's targets are exactly C(r)
    settings = tiny_pilco(**cost_settings, snr_threshold=math.inf)
    model = PILCO("LinearPolicy", pendulum(), **settings).learn(total_timesteps=21)
    traj = model.predict_trajectory(4)
    assert torch.isfinite(traj.total).all()
    rewards = model.dataset.rewards
    if cost_of_reward is None:
        assert model.reward_model is None
        block = SaturatingCost(torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64), None, width=0.5).moments
        # the real cost is the saturating cost of the observed states: 0 at the target, 1 far from it
        states = model.dataset.next_observations
        expected = 1.0 - np.exp(-((states - [1.0, 0.0, 0.0]) ** 2).sum(-1) / (2 * 0.5**2))
        np.testing.assert_allclose(real_cost(model, model.dataset), expected, rtol=1e-12, atol=1e-15)
    else:
        assert model.reward_model is not None
        assert model.reward_model.transform_name == cost_settings["cost_transform"]
        block = model.reward_model.cost_moments
        # the reward GP is trained on C(r), and flights are scored with the same C(r)
        trained_on = model.reward_model.rewards.numpy()
        assert trained_on.size >= 20
        np.testing.assert_allclose(model.reward_model.targets.numpy().ravel(), cost_of_reward(trained_on))
        np.testing.assert_allclose(real_cost(model, model.dataset), cost_of_reward(rewards))
    # the predicted trajectory's cost is that block's expected cost of each predicted state x_1..x_H
    predicted = block(traj.means[1:], traj.covs[1:]).mean.reshape(traj.cost_mean.shape)
    torch.testing.assert_close(traj.cost_mean, predicted, rtol=1e-12, atol=1e-14)
    torch.testing.assert_close(traj.total, traj.cost_mean.sum(0), rtol=1e-12, atol=1e-14)


def test_the_gp_trains_on_trig_augmented_inputs_and_the_raw_data_stays_raw():
    model = PILCO("LinearPolicy", pendulum(), **tiny_pilco(angle_indices=(1,))).learn(total_timesteps=21)
    data = model.dataset
    raw_x, raw_y = data.raw_training_data()
    x, y = model.gp_training_data(data)
    obs, act = data.observations, data.actions
    assert raw_x.shape == (len(data), 3 + 1) and x.shape == (len(data), 2 + 2 + 1)  # D + U vs D − 1 + 2 + U
    np.testing.assert_array_equal(raw_x.numpy(), np.concatenate([obs, act], axis=1))
    expected = np.concatenate([obs[:, [0, 2]], np.sin(obs[:, [1]]), np.cos(obs[:, [1]]), act], axis=1)
    np.testing.assert_allclose(x.numpy(), expected, rtol=0, atol=1e-15)
    torch.testing.assert_close(y, raw_y, rtol=0, atol=0)
    assert model.dynamics is not None and model.dynamics.input_dim == 5  # fitted on the augmented inputs


def _checkpointing_of_the_optimisation(monkeypatch, **settings) -> tuple[PILCO, set[bool]]:
    """A tiny PILCO run, and the ``checkpoint`` values its policy optimisation passed to the rollout.

    Only the rollouts under autograd count: the optimisation's objective (the prediction logged after it runs
    without gradients, where checkpointing does nothing).
    """
    from sb3_pilco.pilco import planning

    seen: set[bool] = set()
    original = planning.PlanningProblem._rollout

    def rollout(self, policy, cost, gradient_checkpointing):
        if torch.is_grad_enabled():
            seen.add(gradient_checkpointing)
        return original(self, policy, cost, gradient_checkpointing)

    monkeypatch.setattr(planning.PlanningProblem, "_rollout", rollout)
    model = PILCO("LinearPolicy", pendulum(), **tiny_pilco(**settings)).learn(total_timesteps=21)
    return model, seen


@pytest.mark.parametrize("on", [False, True])
def test_gradient_checkpointing_reaches_the_policy_optimisation(monkeypatch, on):
    model, seen = _checkpointing_of_the_optimisation(monkeypatch, gradient_checkpointing=on)
    assert model.gradient_checkpointing is on and seen == {on}


def test_gradient_checkpointing_is_off_by_default(monkeypatch):
    model, seen = _checkpointing_of_the_optimisation(monkeypatch)
    assert model.gradient_checkpointing is False and seen == {False}


def test_the_old_name_checkpoint_still_works_with_a_deprecation_warning(monkeypatch):
    with pytest.warns(DeprecationWarning, match="pass gradient_checkpointing="):
        model, seen = _checkpointing_of_the_optimisation(monkeypatch, checkpoint=True)
    assert model.gradient_checkpointing is True and seen == {True}
    assert "checkpoint" not in model.__dict__  # one attribute, under its new name


def test_predict_trajectory_takes_gradient_checkpointing_and_its_old_name():
    model = PILCO("LinearPolicy", pendulum(), **tiny_pilco()).learn(total_timesteps=21)
    plain = model.predict_trajectory(3).total
    per_step = model.predict_trajectory(3, gradient_checkpointing=True).total
    torch.testing.assert_close(per_step, plain, rtol=1e-12, atol=0)
    with pytest.warns(
        DeprecationWarning, match=r"PILCO\.predict_trajectory\(checkpoint=\.\.\.\) is deprecated"
    ):
        old = model.predict_trajectory(3, checkpoint=True).total
    torch.testing.assert_close(old, plain, rtol=1e-12, atol=0)
    with pytest.raises(ValueError, match="PILCO.predict_trajectory got both"):
        model.predict_trajectory(3, gradient_checkpointing=True, checkpoint=True)


@pytest.mark.parametrize("new", [False, True])
def test_both_names_of_gradient_checkpointing_are_refused(new):
    with pytest.raises(ValueError, match="both gradient_checkpointing and checkpoint"):
        PILCO("LinearPolicy", pendulum(), **tiny_pilco(gradient_checkpointing=new, checkpoint=True))


def test_custom_cost_block():
    from sb3_pilco.costs import saturating_cost_moments

    target = torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)
    weight = torch.eye(3, dtype=torch.float64)
    calls = []

    def cost(mean: torch.Tensor, cov: torch.Tensor) -> GaussianMoments:
        calls.append(1)
        return saturating_cost_moments(mean, cov, target=target, weight=weight)

    model = PILCO("LinearPolicy", pendulum(), **tiny_pilco(cost=cost)).learn(total_timesteps=21)
    assert calls and model.reward_model is None


def test_nlpd_data_selection():
    model = PILCO("LinearPolicy", pendulum(), **tiny_pilco(data_selection="nlpd", max_new_transitions=5))
    model.learn(total_timesteps=21)
    assert model.dataset_size == 20 + 5


def test_sparse_switch():
    model = PILCO("LinearPolicy", pendulum(), **tiny_pilco(sparse_threshold=30, n_inducing=10))
    model.learn(total_timesteps=21 + EPISODE)  # second fit sees 40 > 30 transitions
    assert isinstance(model.dynamics, SparseDynamicsGP)
    assert model.dynamics.posterior().inputs.shape[0] == 10


@pytest.mark.parametrize("n_inducing, sparse", [(15, True), (25, False)])
def test_sparse_switch_auto_is_once_the_data_outgrow_the_inducing_set(n_inducing, sparse):
    assert PILCO("LinearPolicy", pendulum(), **tiny_pilco()).resolved_sparse_threshold == 300  # the default
    # "auto": sparse above n_inducing transitions (pilco-matlab's N > M); the fit sees 20
    model = PILCO("LinearPolicy", pendulum(), **tiny_pilco(n_inducing=n_inducing, sparse_threshold="auto"))
    assert model.resolved_sparse_threshold == n_inducing
    model.learn(total_timesteps=21)
    assert isinstance(model.dynamics, SparseDynamicsGP) is sparse


def test_heli_tiny():
    model = PILCO(
        "LinearPolicy",
        "HeliCompetition-v0",
        **tiny_pilco(n_initial_transitions=30, cost="saturating", max_new_transitions=30),
    )
    model.learn(total_timesteps=31)
    assert model.n_trials >= 1
    assert model.dataset_size >= 31
    np.testing.assert_allclose(model.start_distribution().mean, 0.0, atol=1e-12)
    np.testing.assert_allclose(model.start_distribution().cov, 1e-4 * np.eye(12), atol=1e-12)


@pytest.mark.parametrize("policy", ["MlpPolicy", "LinearPolicy"])
def test_predict_single_and_batched(policy):
    env = gym.make("Pendulum-v1")
    model = PILCO(policy, env, **tiny_pilco(policy))
    obs, _ = env.reset(seed=0)
    action, state = model.predict(obs, deterministic=True)
    assert state is None
    assert action.shape == env.action_space.shape
    assert action.dtype == env.action_space.dtype
    assert env.action_space.contains(action)
    vec = make_vec_env("Pendulum-v1", n_envs=2, seed=0)
    batch = vec.reset()
    actions, _ = model.predict(batch, deterministic=True)
    assert actions.shape == (2, *env.action_space.shape)
    assert actions.dtype == env.action_space.dtype
    # deterministic: the flag changes nothing
    np.testing.assert_array_equal(model.predict(obs, deterministic=False)[0], action)
    with pytest.raises(ValueError):
        model.predict((obs, {}))


def test_predict_float64_action_space_and_bounds():
    """The squash maps to the bounds of an asymmetric box, and keeps a float64 dtype."""

    class Shifted(gym.ActionWrapper):
        def __init__(self, env: gym.Env) -> None:
            super().__init__(env)
            self.action_space = gym.spaces.Box(-1.0, 3.0, (1,), np.float64)

        def action(self, action):
            return np.asarray(action, dtype=np.float32) - 1.0

    env = Shifted(pendulum())
    model = PILCO(
        "LinearPolicy", env, **tiny_pilco(policy_kwargs=dict(controller_kwargs=dict(init_std=10.0)))
    )
    obs = np.stack([env.observation_space.sample() for _ in range(200)])
    actions, _ = model.predict(obs)
    assert actions.dtype == np.float64
    assert actions.min() >= -1.0 and actions.max() <= 3.0
    assert actions.min() < 0.0 and actions.max() > 2.0  # large weights reach both ends of [-1, 3]


def _one_weight(value: float) -> torch.nn.Linear:
    """A float64 ``Linear(1, 1)`` without bias whose weight is ``value``: a one-parameter objective."""
    module = torch.nn.Linear(1, 1, bias=False).double()
    with torch.no_grad():
        module.weight.fill_(value)
    return module


def test_lbfgs_backs_off_from_non_finite_points():
    from sb3_pilco.common.warnings import PILCONumericalError
    from sb3_pilco.pilco.optimise import minimise_lbfgs

    module = _one_weight(0.0)

    def objective() -> torch.Tensor:
        w = module.weight.sum()
        w_value = float(w.detach())
        if w_value > 1.5:  # the "diverged rollout" region
            raise PILCONumericalError("diverged")
        return (w - 3.0) ** 2

    with pytest.warns(
        PILCONumericalWarning, match=r"evaluations of J failed \(\d+x PILCONumericalError: diverged\)"
    ):
        result = minimise_lbfgs(objective, module, max_iter=20)
    assert result.failed_evaluations >= 1
    assert result.failure_causes == (("PILCONumericalError: diverged", result.failed_evaluations),)
    assert result.best_value < result.initial_value == 9.0
    assert 0.0 < float(module.weight) <= 1.5
    assert np.isclose(result.best_value, objective().item())


def test_lbfgs_without_failures_warns_nothing():
    from sb3_pilco.pilco.optimise import minimise_lbfgs

    module = _one_weight(0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = minimise_lbfgs(lambda: (module.weight.sum() - 3.0) ** 2, module, max_iter=20)
    assert result.failed_evaluations == 0 and result.failure_causes == ()


def test_lbfgs_restarts_when_the_start_fails():
    from sb3_pilco.pilco.optimise import minimise_lbfgs

    module = _one_weight(0.0)

    def objective() -> torch.Tensor:
        w = module.weight.sum()
        w_value = float(w.detach())
        if w_value == 0.0:
            return w * float("nan")
        return (w - 1.0) ** 2

    with pytest.warns(PILCOWarning, match="restarting"):
        result = minimise_lbfgs(objective, module, max_iter=20, max_restarts=2)
    assert result.restarts == 1
    assert result.best_value < 1e-6

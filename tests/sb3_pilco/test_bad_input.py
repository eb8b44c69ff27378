"""Bad input gives a clear error that names the problem (STYLE.md guideline 10)."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3.common.env_util import make_vec_env

from sb3_pilco import PILCO
from tests.support.pilco_envs import ToyEnv

pytestmark = pytest.mark.filterwarnings("ignore::sb3_pilco.common.warnings.PILCOWarning")

TINY = dict(
    n_initial_transitions=10,
    horizon=2,
    max_horizon=3,
    max_new_transitions=10,
    gp_train_iters=3,
    policy_opt_iters=2,
    max_reruns=0,
    seed=0,
)


def test_toy_env_itself_works():
    model = PILCO("LinearPolicy", ToyEnv(), cost="saturating", **TINY).learn(total_timesteps=11)
    assert model.n_trials == 1


@pytest.mark.parametrize(
    ("observation_space", "match"),
    [
        (spaces.Discrete(4), "Box observation space"),
        (spaces.Dict({"a": spaces.Box(-1, 1, (2,))}), "Box observation space"),
        (spaces.Box(0, 255, (16, 16, 3), np.uint8), "image observations"),
        (spaces.Box(-1.0, 1.0, (3, 4), np.float64), "multi-dimensional observations"),
    ],
)
def test_bad_observation_space(observation_space, match):
    with pytest.raises(ValueError, match=match):
        PILCO("LinearPolicy", ToyEnv(observation_space=observation_space), **TINY)


@pytest.mark.parametrize(
    ("action_space", "match"),
    [
        (spaces.Discrete(3), "continuous Box action space"),
        (spaces.MultiBinary(2), "continuous Box action space"),
        (spaces.Box(-np.inf, np.inf, (1,), np.float64), "must be bounded"),
        (spaces.Box(np.array([-1.0]), np.array([np.inf]), dtype=np.float64), "must be bounded"),
        (spaces.Box(-1.0, 1.0, (2, 2), np.float64), "1-D Box action space"),
    ],
)
def test_bad_action_space(action_space, match):
    with pytest.raises(ValueError, match=match):
        PILCO("LinearPolicy", ToyEnv(action_space=action_space), **TINY)


def test_multi_env_vecenv():
    with pytest.raises(ValueError, match="one environment, but the VecEnv has 2 envs"):
        PILCO("LinearPolicy", make_vec_env(ToyEnv, n_envs=2), **TINY)


@pytest.mark.parametrize("bad_value", [np.nan, np.inf, -np.inf])
def test_non_finite_observation_at_step(bad_value):
    model = PILCO("LinearPolicy", ToyEnv(bad_obs_at=5, bad_value=bad_value), **TINY)
    with pytest.raises(ValueError, match="non-finite observation"):
        model.learn(total_timesteps=20)


def test_non_finite_observation_at_reset():
    model = PILCO("LinearPolicy", ToyEnv(bad_obs_at=0), **TINY)
    with pytest.raises(ValueError, match="non-finite observation .* at reset"):
        model.learn(total_timesteps=20)


@pytest.mark.parametrize("bad_value", [np.nan, np.inf])
def test_non_finite_reward(bad_value):
    model = PILCO("LinearPolicy", ToyEnv(bad_reward_at=3, bad_value=bad_value), **TINY)
    with pytest.raises(ValueError, match="non-finite reward"):
        model.learn(total_timesteps=20)


def test_unknown_policy_name():
    with pytest.raises(ValueError, match="unknown"):
        PILCO("CnnPolicy", ToyEnv(), **TINY)


@pytest.mark.parametrize(
    ("settings", "match"),
    [
        (dict(horizon=0), "horizon must be >= 1"),
        (dict(horizon=10, max_horizon=5), "max_horizon"),
        (dict(max_new_transitions=0), "max_new_transitions"),
        (dict(n_initial_transitions=0), "n_initial_transitions"),
        (dict(max_reruns=-1), "max_reruns"),
        (dict(min_trial_length=0), "min_trial_length"),
        (dict(data_selection="random"), "data_selection"),
        (dict(cost="quadratic"), "cost must be"),
        (dict(cost=3.0), "cost must be"),
        (dict(cost_transform="neutral"), "cost_transform"),
        (dict(reward_scale=0.0), "reward_scale"),
        (dict(sparse_threshold=0), "sparse_threshold"),
        (dict(sparse_threshold="sometimes"), "sparse_threshold"),
        (dict(start_var_floor=0.0), "start_var_floor"),
        (dict(angle_indices=[5]), "angle_indices"),
    ],
)
def test_bad_settings(settings, match):
    kwargs = {**TINY, **settings}
    with pytest.raises(ValueError, match=match):
        PILCO("LinearPolicy", ToyEnv(), **kwargs)


def test_bad_policy_kwargs():
    with pytest.raises(ValueError, match="always uses the 'linear' controller"):
        PILCO("LinearPolicy", ToyEnv(), policy_kwargs=dict(controller="mlp"), **TINY)
    from sb3_pilco import PILCOPolicy

    with pytest.raises(ValueError, match="controller must be 'rbf' or 'linear'"):
        PILCO(PILCOPolicy, ToyEnv(), policy_kwargs=dict(controller="mlp"), **TINY)


class _BrokenLayoutEnv(ToyEnv):
    """A ToyEnv whose ``observation_layout`` property has a bug (PILCO reads it at construction)."""

    @property
    def observation_layout(self) -> None:
        raise RuntimeError("bug inside observation_layout")


class _BrokenPeriodEnv(ToyEnv):
    """A ToyEnv whose ``dt`` property has a bug (``PILCO.control_period`` reads it)."""

    @property
    def dt(self) -> float:
        raise RuntimeError("bug inside dt")


@pytest.mark.parametrize("wrap", [lambda env: env, lambda env: make_vec_env(lambda: env, n_envs=1)])
def test_an_env_attribute_that_fails_is_not_taken_for_a_missing_one(wrap):
    with pytest.raises(RuntimeError, match="bug inside observation_layout"):
        PILCO("LinearPolicy", wrap(_BrokenLayoutEnv()), **TINY)
    model = PILCO("LinearPolicy", wrap(_BrokenPeriodEnv()), **TINY)  # no observation_layout: fine
    with pytest.raises(RuntimeError, match="bug inside dt"):
        _ = model.control_period
    plain = PILCO("LinearPolicy", wrap(ToyEnv()), **TINY)  # neither attribute: both are "unknown"
    assert plain.angle_indices == () and plain.control_period is None

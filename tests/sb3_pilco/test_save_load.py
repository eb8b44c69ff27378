"""Save/load tests after sb3-contrib's ``tests/test_save_load.py``: the zip holds everything PILCO learned."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest
import torch
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_pilco import PILCO, LinearPolicy, RBFPolicy
from sb3_pilco.models import SparseDynamicsGP
from tests.support.pilco_envs import EPISODE, pendulum, tiny_pilco

pytestmark = pytest.mark.filterwarnings("ignore::sb3_pilco.common.warnings.PILCOWarning")


def observations(n: int = 16) -> np.ndarray:
    rng = np.random.default_rng(1)
    return rng.uniform(-1.0, 1.0, size=(n, 3)).astype(np.float32)


@pytest.mark.parametrize("policy", ["MlpPolicy", "LinearPolicy"])
@pytest.mark.parametrize("cost", ["reward_model", "saturating"])
def test_save_load_round_trip(tmp_path, policy, cost):
    model = PILCO(policy, pendulum(), **tiny_pilco(policy, cost=cost, sparse_threshold=30, n_inducing=8))
    model.learn(total_timesteps=21 + EPISODE)  # two fits: exact, then sparse
    assert isinstance(model.dynamics, SparseDynamicsGP)
    obs = observations()
    actions, _ = model.predict(obs, deterministic=True)
    params = {
        name: {k: v.clone() for k, v in state.items()} for name, state in model.get_parameters().items()
    }
    gp_before = model.dynamics.posterior()

    path = tmp_path / "pilco.zip"
    model.save(path)
    with zipfile.ZipFile(path) as archive:
        names = set(archive.namelist())
    expected = {"data", "policy.pth", "dynamics.pth", "pytorch_variables.pth"}
    if cost == "reward_model":
        expected.add("reward_model.pth")
    assert expected <= names

    for device in ("auto", "cpu"):
        loaded = PILCO.load(path, env=pendulum(), device=device)
        np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], actions)
        for name, state in params.items():
            for key, value in state.items():
                torch.testing.assert_close(loaded.get_parameters()[name][key], value, rtol=0, atol=0)
        # the whole data set and the learning state come back
        np.testing.assert_array_equal(loaded.dataset.observations, model.dataset.observations)
        np.testing.assert_array_equal(loaded.dataset.actions, model.dataset.actions)
        np.testing.assert_array_equal(loaded.dataset.next_observations, model.dataset.next_observations)
        np.testing.assert_array_equal(loaded.dataset.rewards, model.dataset.rewards)
        np.testing.assert_array_equal(loaded.start_states, model.start_states)
        assert loaded.n_trials == model.n_trials
        assert loaded.next_horizon == model.next_horizon
        assert len(model.flight_log) == model.n_trials
        np.testing.assert_equal(loaded.flight_log, model.flight_log)  # NaN entries compare equal here
        if cost == "reward_model":
            reward_before, reward_after = model.reward_model.posterior(), loaded.reward_model.posterior()
            for field in ("inputs", "beta", "lengthscales", "signal_var", "noise_var"):
                torch.testing.assert_close(
                    getattr(reward_after, field), getattr(reward_before, field), rtol=1e-10, atol=1e-12
                )
        # the GP is rebuilt with the same data and hyperparameters: the same posterior
        gp_after = loaded.dynamics.posterior()
        for field in ("inputs", "beta", "lengthscales", "signal_var", "noise_var"):
            torch.testing.assert_close(
                getattr(gp_after, field), getattr(gp_before, field), rtol=1e-10, atol=1e-12
            )

    # learning continues where it stopped
    steps, trials = loaded.num_timesteps, loaded.n_trials
    loaded.learn(total_timesteps=EPISODE, reset_num_timesteps=False)
    assert loaded.num_timesteps == steps + EPISODE
    assert loaded.n_trials == trials + 1
    assert [entry["trial"] for entry in loaded.flight_log] == [float(k) for k in range(1, trials + 2)]
    assert loaded.dataset_size == model.dataset_size + 20
    mean, _ = evaluate_policy(loaded, loaded.get_env(), n_eval_episodes=1)
    assert np.isfinite(mean)


def test_save_load_before_learning(tmp_path):
    model = PILCO("LinearPolicy", pendulum(), **tiny_pilco("LinearPolicy"))
    obs = observations()
    actions, _ = model.predict(obs)
    model.save(tmp_path / "fresh.zip")
    loaded = PILCO.load(tmp_path / "fresh.zip", env=pendulum())
    np.testing.assert_array_equal(loaded.predict(obs)[0], actions)
    assert loaded.dynamics is None and loaded.dataset_size == 0
    loaded.learn(total_timesteps=21)
    assert loaded.n_trials == 1


def test_load_without_env_predicts(tmp_path):
    model = PILCO("LinearPolicy", pendulum(), **tiny_pilco("LinearPolicy")).learn(total_timesteps=21)
    model.save(tmp_path / "m.zip")
    loaded = PILCO.load(tmp_path / "m.zip")
    obs = observations()
    np.testing.assert_array_equal(loaded.predict(obs)[0], model.predict(obs)[0])
    assert loaded.get_env() is None
    loaded.set_env(pendulum())
    loaded.learn(total_timesteps=EPISODE, reset_num_timesteps=False)
    assert loaded.n_trials == 2


def test_set_parameters_errors():
    model = PILCO("LinearPolicy", pendulum(), **tiny_pilco("LinearPolicy")).learn(total_timesteps=21)
    # state dicts share storage with the live parameters: clone them before changing the model
    params = {
        name: {k: v.clone() for k, v in state.items()} for name, state in model.get_parameters().items()
    }
    assert set(params) == {"policy", "dynamics", "reward_model"}
    with pytest.raises(ValueError):
        model.set_parameters({"not_an_object": {}}, exact_match=False)
    with pytest.raises(ValueError):
        model.set_parameters({"not_an_object": {}}, exact_match=True)
    missing = {k: v for k, v in params.items() if k != "dynamics"}
    with pytest.raises(ValueError):
        model.set_parameters(missing, exact_match=True)
    # changed parameters change the predictions, and restoring them restores the predictions
    obs = observations()
    before = model.predict(obs)[0]
    randomized = {k: dict(v) for k, v in params.items()}
    randomized["policy"] = {k: v + torch.randn_like(v) for k, v in params["policy"].items()}
    model.set_parameters(randomized, exact_match=True)
    assert not np.array_equal(model.predict(obs)[0], before)
    model.set_parameters(params, exact_match=True)
    np.testing.assert_array_equal(model.predict(obs)[0], before)


def test_set_env():
    model = PILCO("LinearPolicy", pendulum(), **tiny_pilco("LinearPolicy"))
    model.learn(total_timesteps=21)
    model.set_env(DummyVecEnv([pendulum]))
    model.learn(total_timesteps=EPISODE, reset_num_timesteps=False)
    model.set_env(pendulum())
    model.learn(total_timesteps=EPISODE, reset_num_timesteps=False)
    assert model.n_trials == 3
    with pytest.raises(ValueError, match="one environment"):
        model.set_env(make_vec_env(pendulum, n_envs=2))


def test_exclude_include_saved_params(tmp_path):
    model = PILCO("LinearPolicy", pendulum(), verbose=2, **tiny_pilco("LinearPolicy"))
    model.save(tmp_path / "a.zip", exclude=["verbose"])
    assert PILCO.load(tmp_path / "a.zip").verbose == 0  # the default comes back
    model.save(tmp_path / "b.zip", exclude=["verbose"], include=["verbose"])
    assert PILCO.load(tmp_path / "b.zip").verbose == 2


@pytest.mark.parametrize("policy_class", [RBFPolicy, LinearPolicy])
def test_save_load_policy(tmp_path, policy_class):
    name = "RBFPolicy" if policy_class is RBFPolicy else "LinearPolicy"
    model = PILCO(name, pendulum(), **tiny_pilco(name)).learn(total_timesteps=21)
    obs = observations()
    actions, _ = model.policy.predict(obs, deterministic=True)
    model.policy.save(tmp_path / "policy.pth")
    loaded = policy_class.load(tmp_path / "policy.pth")
    assert type(loaded) is policy_class
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], actions)
    assert loaded._get_constructor_parameters()["controller"] == model.policy.controller_name

"""The batched vector env: HeliBatch and the SB3 VecEnv HeliVecEnv (spec/sb3_contract.md §6.9)."""

from __future__ import annotations

import numpy as np
import pytest
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

from heli_gym.baselines import weak_baseline
from heli_gym.envs.heli_competition import HeliCompetitionEnv
from heli_gym.tasks.mdps import MDPS_2009
from heli_gym.vector import HeliBatch, HeliVecEnv


@pytest.mark.parametrize("rng", ["java", "numpy"])
def test_vec_env_equals_single_envs_bit_for_bit(rng: str) -> None:
    """Helicopter i seeded with s + i equals a single env reset(seed=s + i), across auto-resets."""
    batch = 4 if rng == "java" else 1  # the numpy stream is shared by the batch, so compare B = 1
    venv = HeliVecEnv(batch, rng=rng, mdp=[3, 5, 3, 0][:batch], max_steps=40)
    venv.seed(100)
    obs = venv.reset()
    assert isinstance(obs, np.ndarray)
    envs = [HeliCompetitionEnv(rng=rng, mdp=[3, 5, 3, 0][i], max_steps=40) for i in range(batch)]
    for i, env in enumerate(envs):
        env.reset(seed=100 + i)
    done_seen = False
    for _ in range(100):
        actions = weak_baseline(obs)
        obs, rewards, dones, infos = venv.step(actions)
        assert isinstance(obs, np.ndarray)
        for i, env in enumerate(envs):
            o, r, terminated, truncated, _ = env.step(actions[i])
            assert dones[i] == (terminated or truncated) and rewards[i] == r
            if dones[i]:
                done_seen = True
                np.testing.assert_array_equal(infos[i]["terminal_observation"], o)
                assert infos[i]["TimeLimit.truncated"] == (truncated and not terminated)
                o, _ = env.reset()
            np.testing.assert_array_equal(obs[i], o)
    assert done_seen


def test_batch_is_a_vecenv_with_same_step_reset() -> None:
    venv = HeliVecEnv(2, max_steps=3, noise=False)
    assert isinstance(venv, VecEnv) and venv.num_envs == 2
    assert venv.observation_space.shape == (12,) and venv.action_space.shape == (4,)
    obs = venv.reset()
    assert isinstance(obs, np.ndarray) and obs.shape == (2, 12) and not obs.any()
    actions = np.array([[0.02, 0.0, 0.0, 0.23], [1.0, -1.0, 1.0, 1.0]])  # hover trim; a violent manoeuvre
    crash_step = None
    for step in range(1, 4):
        obs, rewards, dones, infos = venv.step(actions)
        assert isinstance(obs, np.ndarray)
        assert rewards.dtype == np.float64 and dones.dtype == bool and len(infos) == 2
        assert dones[0] == (step == 3)
        if dones[1] and crash_step is None:
            crash_step = step
            assert infos[1]["crashed"] is True and infos[1]["TimeLimit.truncated"] is False
            assert np.abs(infos[1]["terminal_observation"]).max() > 0 and not obs[1].any()
    assert crash_step is not None and crash_step < 3
    assert infos[0]["TimeLimit.truncated"] is True and infos[0]["crashed"] is False
    assert infos[0]["terminal_observation"].any() and not obs[0].any()  # obs is the next episode's first
    assert venv.get_attr("mdp") == [0, 0] and venv.get_attr("render_mode", [1]) == [None]
    assert venv.env_is_wrapped(Monitor) == [False, False]
    with pytest.raises(AttributeError):
        venv.get_attr("no_such_attribute")


def test_vec_env_options_and_seed_apply_once() -> None:
    venv = HeliVecEnv(2, rng="java")
    venv.set_options({"mdp": 4})
    venv.seed(7)
    venv.reset()
    assert venv.get_attr("mdp") == [4, 4]
    first = venv.step(np.zeros((2, 4)))[0]
    assert isinstance(first, np.ndarray)
    env = HeliCompetitionEnv(mdp=4, rng="java")
    env.reset(seed=7)
    np.testing.assert_array_equal(first[0], env.step(np.zeros(4))[0])
    venv.set_options([{"mdp": 1}, {"wind_params": MDPS_2009[2]}])
    venv.reset()
    assert venv.get_attr("mdp") == [1, 4]
    venv.set_options({"bad": 1})
    with pytest.raises(ValueError, match="unknown reset options"):
        venv.reset()


def test_vec_monitor_and_noise_carry_over() -> None:
    venv = VecMonitor(HeliVecEnv(2, max_steps=4))
    venv.seed(0)
    obs = venv.reset()
    for _ in range(4):
        assert isinstance(obs, np.ndarray)
        obs, _, dones, infos = venv.step(weak_baseline(obs))
    assert dones.all() and all("episode" in info for info in infos)
    heli = venv.unwrapped
    assert isinstance(heli, HeliVecEnv)
    assert heli.state.noise.any()  # the disturbance carried over into the new episodes


def test_batch_per_row_tasks_and_errors() -> None:
    batch = HeliBatch(3, mdp=[0, 1, 2], wind_params=[None, MDPS_2009[5], None])
    assert batch.mdp.tolist() == [0, 1, 2]
    single = HeliBatch(2, wind_params=MDPS_2009[5])
    np.testing.assert_array_equal(single.wind_coef[0], batch.wind_coef[1])
    with pytest.raises(ValueError, match="mdp"):
        HeliBatch(2, mdp=[0, 1, 2])
    with pytest.raises(ValueError, match="num_envs"):
        HeliBatch(0)
    with pytest.raises(ValueError, match="row 1"):
        batch.step(np.array([[0.0] * 4, [np.nan] * 4, [0.0] * 4]))
    with pytest.raises(ValueError, match="shape"):
        batch.step(np.zeros((2, 4)))
    assert not batch.state.n.any()


def test_batch_reset_rows_and_seeds() -> None:
    batch = HeliBatch(3, rng="java")
    batch.reset(seeds=[1, 2, 3])
    for _ in range(5):
        batch.step(np.tile([0.02, 0.0, 0.0, 0.23], (3, 1)))
    noise = batch.state.noise.copy()
    batch.reset(np.array([0, 2]), seeds=[None, 9])
    assert batch.state.n.tolist() == [0, 5, 0]
    np.testing.assert_array_equal(batch.state.noise[0], noise[0])  # carried over
    assert not batch.state.noise[2].any()  # a seeded row is a fresh simulator


def test_sb3_ppo_runs_on_vec_env() -> None:
    from stable_baselines3 import PPO

    venv = VecMonitor(HeliVecEnv(4, max_steps=50))
    venv.seed(0)
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=128)
    action, _ = model.predict(np.zeros(12), deterministic=True)
    assert action.shape == (4,)


def test_parallel_kernel_equals_serial_bit_for_bit() -> None:
    batches = [
        HeliBatch(300, rng="java", mdp=[i % 10 for i in range(300)], max_steps=30, parallel=flag)
        for flag in (False, True)
    ]
    assert not HeliBatch(300).parallel  # opt-in
    for batch in batches:
        batch.reset(seeds=list(range(300)))
    obs = [np.zeros((300, 12)), np.zeros((300, 12))]
    for _ in range(35):  # past max_steps: the wind memo falls back to the direct formula
        results = [batch.step(weak_baseline(o)) for batch, o in zip(batches, obs, strict=True)]
        np.testing.assert_array_equal(results[0].raw, results[1].raw)
        np.testing.assert_array_equal(results[0].terminated, results[1].terminated)
        np.testing.assert_array_equal(results[0].truncated, results[1].truncated)
        obs = [r.observation for r in results]
    np.testing.assert_array_equal(batches[0].state.values, batches[1].state.values)
    np.testing.assert_array_equal(batches[0].state.n, batches[1].state.n)
    np.testing.assert_array_equal(batches[0].state.crashed, batches[1].state.crashed)

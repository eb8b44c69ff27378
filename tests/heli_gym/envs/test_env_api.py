"""Gymnasium and SB3 API conformance of ``HeliCompetition-v0`` (spec/sb3_contract.md §6)."""

from __future__ import annotations

import copy
import pickle
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.env_util import make_vec_env

import heli_gym
from heli_gym.baselines import weak_baseline
from heli_gym.dynamics.state import OBSERVATION_LAYOUT, StateLayout
from heli_gym.envs.heli_competition import HeliCompetitionEnv
from heli_gym.tasks.reward import REWARD_TERMS

ENV_ID = "HeliCompetition-v0"
REPO_ROOT = Path(__file__).resolve().parents[3]
INFO_KEYS = {"world_vel", "world_pos", "rates", "quat", "noise", "wind", "crashed", "n"}


def test_registration() -> None:
    spec = gym.spec(ENV_ID)
    assert spec.max_episode_steps == 6000
    assert spec.entry_point == "heli_gym.envs.heli_competition:HeliCompetitionEnv"
    assert isinstance(gym.make(ENV_ID).unwrapped, HeliCompetitionEnv)
    gym.register_envs(heli_gym)  # the documented no-op


def test_make_in_fresh_interpreter() -> None:
    code = (
        "import sys, gymnasium as gym\n"
        "assert 'heli_gym' not in sys.modules\n"
        "env = gym.make('heli_gym:HeliCompetition-v0')\n"
        "assert 'pygame' not in sys.modules\n"
        "obs, _ = env.reset(seed=0)\n"
        "print(obs.shape, env.spec.max_episode_steps)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO_ROOT, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "(12,) 6000"


def test_import_is_light() -> None:
    code = "import sys, heli_gym; print(sorted(m for m in ('numba', 'pygame', 'PIL') if m in sys.modules))"
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO_ROOT, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_gymnasium_check_env() -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(gym.make(ENV_ID).unwrapped, skip_render_check=True)
    assert [str(w.message) for w in caught] == []


def test_sb3_check_env_only_dtype_warning() -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(gym.make(ENV_ID).unwrapped)
    messages = [str(w.message) for w in caught]
    assert len(messages) == 1 and "float64" in messages[0] and "np.float32" in messages[0], messages


def test_spaces_and_metadata() -> None:
    env = HeliCompetitionEnv()
    high = np.array([5, 5, 5, 20, 20, 20, 12.566, 12.566, 12.566, 1, 1, 1], dtype=np.float64)
    assert isinstance(env.observation_space, spaces.Box) and isinstance(env.action_space, spaces.Box)
    assert env.observation_space.dtype == np.float64 and env.action_space.dtype == np.float64
    np.testing.assert_array_equal(env.observation_space.high, high)
    np.testing.assert_array_equal(env.observation_space.low, -high)
    np.testing.assert_array_equal(env.action_space.low, -np.ones(4))
    np.testing.assert_array_equal(env.action_space.high, np.ones(4))
    assert env.metadata["render_modes"] == ["human", "rgb_array"] and env.metadata["render_fps"] == 10
    layout = env.metadata["observation_layout"]
    assert isinstance(layout, StateLayout) and layout is env.observation_layout
    assert layout == OBSERVATION_LAYOUT == HeliCompetitionEnv.metadata["observation_layout"]
    made = gym.make(ENV_ID).unwrapped
    assert isinstance(made, HeliCompetitionEnv) and made.observation_layout == layout
    unclipped = HeliCompetitionEnv(clip_obs=False)
    assert isinstance(unclipped.observation_space, spaces.Box)
    assert np.isinf(unclipped.observation_space.high).all()


def test_step_return_types_and_info() -> None:
    env = HeliCompetitionEnv()
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float64 and obs.shape == (12,) and not obs.any()
    assert set(info) == INFO_KEYS and info["n"] == 0 and info["crashed"] is False
    np.testing.assert_array_equal(info["quat"], [0, 0, 0, 1])
    np.testing.assert_array_equal(info["wind"], env.wind.at(0, 0))
    obs, reward, terminated, truncated, info = env.step(weak_baseline(obs))
    assert type(reward) is float and type(terminated) is bool and type(truncated) is bool
    assert set(info) == INFO_KEYS | set(REWARD_TERMS)
    assert info["n"] == 1 and type(info["n"]) is int and info["crashed"] is False
    for key, size in (
        ("world_vel", 3),
        ("world_pos", 3),
        ("rates", 3),
        ("quat", 4),
        ("noise", 6),
        ("wind", 2),
    ):
        assert info[key].shape == (size,) and info[key].dtype == np.float64
    assert sum(info[k] for k in REWARD_TERMS) == pytest.approx(reward, rel=1e-14)
    assert env.observation_space.contains(obs)
    np.testing.assert_array_equal(obs[6:9], info["rates"])
    np.testing.assert_array_equal(obs[9:], info["quat"][:3])


def test_wind_info_is_last_substep() -> None:
    env = HeliCompetitionEnv(mdp=3, noise=False)
    env.reset()
    for n in range(3):
        _, _, _, _, info = env.step(np.zeros(4))
        np.testing.assert_array_equal(info["wind"], env.wind.at(n, 9))


def test_info_and_obs_are_fresh() -> None:
    env = HeliCompetitionEnv()
    obs0, info0 = env.reset(seed=1)
    obs1, _, _, _, info1 = env.step(np.zeros(4))
    obs2, _, _, _, info2 = env.step(np.zeros(4))
    for a, b in ((obs0, obs1), (obs1, obs2)):
        assert not np.shares_memory(a, b)
    for key in ("world_vel", "world_pos", "quat", "noise", "wind"):
        assert not np.shares_memory(info1[key], info2[key])
        assert not np.shares_memory(info0[key], info1[key])
    before = env.state
    obs2[:] = 99.0
    info2["world_pos"][:] = 99.0
    after = env.state
    np.testing.assert_array_equal(before.values, after.values)


def test_pickle_and_deepcopy_continue_identically() -> None:
    env = HeliCompetitionEnv(mdp=2, rng="java")
    obs, _ = env.reset(seed=5)
    for _ in range(30):
        obs, *_ = env.step(weak_baseline(obs))
    clones = [pickle.loads(pickle.dumps(env)), copy.deepcopy(env)]
    for clone in clones:
        c_obs = obs
        e = copy.deepcopy(env)
        e_obs = obs
        for _ in range(50):
            c_obs, c_r, *_ = clone.step(weak_baseline(c_obs))
            e_obs, e_r, *_ = e.step(weak_baseline(e_obs))
            np.testing.assert_array_equal(c_obs, e_obs)
            assert c_r == e_r


def test_pickle_numpy_rng_env() -> None:
    env = gym.make(ENV_ID, mdp=1)
    env.reset(seed=3)
    clone = pickle.loads(pickle.dumps(env))
    a = env.step(np.full(4, 0.1))
    b = clone.step(np.full(4, 0.1))
    np.testing.assert_array_equal(a[0], b[0])


def test_make_vec_sync() -> None:
    envs = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="sync", mdp=1)
    obs, infos = envs.reset(seed=0)
    assert obs.shape == (2, 12)
    obs, rewards, terminated, truncated, infos = envs.step(weak_baseline(obs))
    assert obs.shape == (2, 12) and rewards.shape == (2,) and not terminated.any()
    envs.close()


def test_sb3_make_vec_env_terminal_observation() -> None:
    venv = make_vec_env(ENV_ID, n_envs=2, seed=0, env_kwargs={"max_steps": 5})
    obs = venv.reset()
    for _ in range(4):
        assert isinstance(obs, np.ndarray)
        obs, _, dones, _ = venv.step(weak_baseline(obs))
        assert not dones.any()
    assert isinstance(obs, np.ndarray)
    obs, _, dones, infos = venv.step(weak_baseline(obs))
    assert isinstance(obs, np.ndarray) and dones.all()
    for info in infos:
        assert info["terminal_observation"].shape == (12,) and info["TimeLimit.truncated"] is True
    assert not obs.any()  # already the first observation of the next episode
    venv.close()


def test_close_is_idempotent() -> None:
    env = HeliCompetitionEnv()
    env.close()
    env.close()


def test_render_without_mode_warns() -> None:
    env = HeliCompetitionEnv()
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None


def _shown() -> np.ndarray:
    """The pixels on the pygame display now, as an ``H x W x 3`` image (pygame stores them ``W x H``)."""
    import pygame

    return pygame.surfarray.array3d(pygame.display.get_surface()).swapaxes(0, 1)


def test_render_rgb_array() -> None:
    """A drawn 480 x 480 frame of the current state: the same until a step, different after it."""
    pytest.importorskip("PIL")  # the optional render extra; heli_gym.rendering itself imports without it
    env = HeliCompetitionEnv(render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    frame = env.render()
    assert frame is not None and frame.shape == (480, 480, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 1  # not one flat colour
    np.testing.assert_array_equal(env.render(), frame)  # rendering does not change the state
    env.step(weak_baseline(obs))
    later = env.render()
    assert later is not None and later.shape == (480, 480, 3) and not np.array_equal(later, frame)
    env.close()


def test_render_human_headless() -> None:
    """The window shows the ``rgb_array`` frame of the same state; pickling leaves the window behind."""
    pygame = pytest.importorskip("pygame")  # the optional render extra
    env = HeliCompetitionEnv(render_mode="human")
    twin = HeliCompetitionEnv(render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    twin.reset(seed=0)
    env.step(weak_baseline(obs))
    twin.step(weak_baseline(obs))
    assert env.render() is None
    np.testing.assert_array_equal(_shown(), twin.render())
    clone = pickle.loads(pickle.dumps(env))  # the window is not pickled
    clone.close()
    assert pygame.display.get_init()  # closing the clone leaves the env's window open
    env.close()
    assert not pygame.display.get_init()
    env.close()


def test_step_after_end_warns() -> None:
    env = HeliCompetitionEnv(max_steps=1)
    env.reset(seed=0)
    *_, truncated, _ = env.step(np.zeros(4))
    assert truncated
    with pytest.warns(UserWarning, match="reset"):
        env.step(np.zeros(4))


def test_max_steps_and_final_reward() -> None:
    env = HeliCompetitionEnv(noise=False, max_steps=10)
    obs, _ = env.reset()
    for step in range(1, 11):
        obs, reward, terminated, truncated, info = env.step(weak_baseline(obs))
        assert truncated == (step == 10) and not terminated
    assert reward == 0.0 and info["reward_crash"] == 0.0


def test_invalid_action_shape() -> None:
    env = HeliCompetitionEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((2, 4)))

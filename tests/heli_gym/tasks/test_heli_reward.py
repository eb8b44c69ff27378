"""Reward of spec §6: quadratic cost on the unclipped world state; terminal penalty −P·(N_MAX − n)."""

from __future__ import annotations

import numpy as np
import pytest

from heli_gym.dynamics.params import DEFAULT_PARAMS
from heli_gym.envs.heli_competition import HeliCompetitionEnv
from heli_gym.envs.simulator import HeliBatch
from heli_gym.tasks.reward import REWARD_TERMS, crash_penalty, quadratic_reward, reward_from_state


def test_quadratic_reward_terms() -> None:
    total, vel, pos, rate, att = quadratic_reward(
        (1.0, 2.0, 3.0), (0.5, 0.0, -1.0), (0.1, 0.2, 0.3), (0.1, 0.0, 0.0, 0.99)
    )
    assert vel == -14.0 and pos == -1.25 and att == pytest.approx(-0.01)
    assert rate == pytest.approx(-0.14) and total == pytest.approx(vel + pos + rate + att, rel=1e-15)


def test_crash_penalty() -> None:
    p = DEFAULT_PARAMS.crash_penalty_per_step
    assert crash_penalty(6, 6000, p) == -p * 5994
    assert crash_penalty(6000, 6000, p) == 0.0 and str(crash_penalty(6000, 6000, p)) == "0.0"
    assert crash_penalty(1, 6000, p) == pytest.approx(-1.0491e7, rel=1e-4)  # the worst reward, −P·5999


def test_numpy_reward_equals_kernel_bit_for_bit() -> None:
    rng = np.random.default_rng(0)
    batch = HeliBatch(32, version="none")
    batch.reset(seeds=[0] + [None] * 31)
    batch.state.values[:, :9] = rng.normal(0, 1.0, (32, 9))
    batch.state.n[:] = rng.integers(0, 6000, 32)
    batch.state.n[:4] = 5999
    result = batch.step(rng.uniform(-1, 1, (32, 4)))
    s = batch.state
    terminal = s.crashed | (s.n >= 6000)
    expected = reward_from_state(s.world_vel, s.world_pos, s.rates, s.quat, terminal, s.n)
    np.testing.assert_array_equal(result.reward, expected)
    assert terminal.any() and (~terminal).any()


def test_reward_uses_unclipped_world_state() -> None:
    """Far from the target the observation is clipped at 20 m, the reward is not."""
    env = HeliCompetitionEnv(version="none", noise=False, check_altitude=False)
    env.reset()
    env._batch.state.values[0, 5] = -30.0  # 30 m up: beyond the clip bound, not a crash (D is never tested)
    obs, reward, terminated, _, info = env.step(np.array([0.02, 0.0, 0.0, 0.23]))
    assert not terminated and obs[5] == -20.0
    assert reward <= -(info["world_pos"][2] ** 2) < -800.0
    assert reward == pytest.approx(sum(info[k] for k in REWARD_TERMS), rel=1e-15)
    assert info["reward_crash"] == 0.0


def test_crash_reward_terms() -> None:
    env = HeliCompetitionEnv(version="none", noise=False)
    env.reset()
    for _ in range(6):
        _, reward, terminated, _, info = env.step(np.zeros(4))
    assert terminated and info["reward_crash"] == reward
    assert all(info[k] == 0.0 for k in REWARD_TERMS[:4])


def test_info_terms_match_their_names() -> None:
    env = HeliCompetitionEnv(mdp=3)
    env.reset(seed=0)
    for _ in range(5):
        _, reward, _, _, info = env.step(np.array([0.1, -0.1, 0.05, 0.3]))
    assert info["reward_velocity"] == -float(np.sum(info["world_vel"] ** 2))
    assert info["reward_position"] == -float(np.sum(info["world_pos"] ** 2))
    assert info["reward_rate"] == -float(np.sum(info["rates"] ** 2))
    assert info["reward_attitude"] == -float(np.sum(info["quat"][:3] ** 2))

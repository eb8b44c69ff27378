"""Property tests (hypothesis): clipping, NaN rejection, quaternion norm, seeded determinism, fresh data."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from heli_gym.baselines import weak_baseline
from heli_gym.envs.heli_competition import HeliCompetitionEnv

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)
actions = st.lists(finite, min_size=4, max_size=4).map(lambda v: np.array(v, dtype=np.float64))
seeds = st.integers(min_value=0, max_value=2**31 - 1)
mdps = st.integers(min_value=0, max_value=9)
SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(action=actions, seed=seeds, mdp=mdps)
def test_out_of_range_actions_are_clipped(action: np.ndarray, seed: int, mdp: int) -> None:
    raw, clipped = HeliCompetitionEnv(mdp=mdp), HeliCompetitionEnv(mdp=mdp)
    raw.reset(seed=seed)
    clipped.reset(seed=seed)
    before = action.copy()
    a = raw.step(action)
    b = clipped.step(np.clip(action, -1.0, 1.0))
    np.testing.assert_array_equal(action, before)  # the caller's array is not modified
    np.testing.assert_array_equal(a[0], b[0])
    assert a[1:4] == b[1:4]


@SETTINGS
@given(action=actions, index=st.integers(0, 3), bad=st.sampled_from([math.nan, math.inf, -math.inf]))
def test_non_finite_action_raises(action: np.ndarray, index: int, bad: float) -> None:
    env = HeliCompetitionEnv(rng="java")
    env.reset(seed=1)
    before = env.state
    action[index] = bad
    with pytest.raises(ValueError, match="finite"):
        env.step(action)
    np.testing.assert_array_equal(env.state.values, before.values)  # nothing changed
    env.step(np.zeros(4))  # the env is still usable


@settings(max_examples=3, deadline=None)
@given(seed=seeds, mdp=mdps)
def test_quaternion_norm_over_an_episode(seed: int, mdp: int) -> None:
    """The quaternion is never renormalised (§2.1) yet stays unit to 1e-9 over 6000 steps."""
    env = HeliCompetitionEnv(mdp=mdp)
    obs, _ = env.reset(seed=seed)
    worst = 0.0
    for _ in range(6000):
        obs, _, terminated, truncated, info = env.step(weak_baseline(obs))
        worst = max(worst, abs(float(np.linalg.norm(info["quat"])) - 1.0))
        if terminated or truncated:
            break
    assert worst < 1e-9


@SETTINGS
@given(seed=seeds, mdp=mdps, rng=st.sampled_from(["numpy", "java"]), steps=st.integers(1, 40))
def test_reset_seed_is_deterministic(seed: int, mdp: int, rng: str, steps: int) -> None:
    a, b = HeliCompetitionEnv(mdp=mdp, rng=rng), HeliCompetitionEnv(mdp=mdp, rng=rng)
    b.reset(seed=seed + 1)  # a used env, with another history, ...
    for _ in range(5):
        b.step(np.zeros(4))
    obs_a, _ = a.reset(seed=seed)
    obs_b, _ = b.reset(seed=seed)  # ... is fully reset by a seeded reset
    for _ in range(steps):
        ra, rb = a.step(weak_baseline(obs_a)), b.step(weak_baseline(obs_b))
        obs_a, obs_b = ra[0], rb[0]
        np.testing.assert_array_equal(obs_a, obs_b)
        assert ra[1:4] == rb[1:4]
        np.testing.assert_array_equal(ra[4]["noise"], rb[4]["noise"])


@SETTINGS
@given(seed=seeds, action_list=st.lists(actions, min_size=2, max_size=6))
def test_observations_are_fresh_arrays(seed: int, action_list: list[np.ndarray]) -> None:
    env = HeliCompetitionEnv()
    obs, info = env.reset(seed=seed)
    returned = [(obs, info)]
    for action in action_list:
        obs, _, terminated, truncated, info = env.step(action)
        returned.append((obs, info))
        if terminated or truncated:
            returned.append(env.reset())
    for i, (obs_i, info_i) in enumerate(returned):
        for obs_j, info_j in returned[i + 1 :]:
            assert not np.shares_memory(obs_i, obs_j)
            assert info_i is not info_j
            for key in ("world_vel", "world_pos", "quat", "noise", "wind"):
                assert not np.shares_memory(info_i[key], info_j[key])

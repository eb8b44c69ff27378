"""Reference values of the original jar (spec §9.2) and the two trajectory files (tests/fixtures/heli)."""

from __future__ import annotations

import numpy as np
import pytest

from heli_gym.baselines import weak_baseline
from heli_gym.dynamics.params import DEFAULT_PARAMS
from heli_gym.envs.heli_competition import HeliCompetitionEnv
from heli_gym.envs.simulator import HeliBatch

ATOL = 1e-12  # spec §9.2: trajectories to ~1e-12 (the implementation attains exact equality)
TRIM = np.array([0.02, 0.0, 0.0, 0.23])


def _replay_env(env: HeliCompetitionEnv, ref, seed: int | None) -> tuple[float, float]:
    """Replay the reference actions through the env; return the worst obs and reward errors."""
    obs, _ = env.reset(seed=seed)
    np.testing.assert_array_equal(obs, ref.observations[0])
    obs_err = rew_err = 0.0
    for t in range(1, 201):
        obs, reward, terminated, truncated, _ = env.step(ref.actions[t])
        assert not terminated and not truncated
        obs_err = max(obs_err, float(np.abs(obs - ref.observations[t]).max()))
        rew_err = max(rew_err, abs(reward - ref.rewards[t]))
    return obs_err, rew_err


def test_nonoise_trajectory(ref_nonoise) -> None:
    obs_err, rew_err = _replay_env(HeliCompetitionEnv(mdp=0, noise=False), ref_nonoise, seed=None)
    assert obs_err <= ATOL and rew_err <= ATOL


def test_seed42_trajectory(ref_seed42) -> None:
    obs_err, rew_err = _replay_env(HeliCompetitionEnv(mdp=0, rng="java"), ref_seed42, seed=42)
    assert obs_err <= ATOL and rew_err <= ATOL


@pytest.mark.parametrize("which", ["ref_nonoise", "ref_seed42"])
def test_weak_baseline_reproduces_reference_actions(which: str, request: pytest.FixtureRequest) -> None:
    ref = request.getfixturevalue(which)
    for t in range(1, 201):
        np.testing.assert_array_equal(weak_baseline(ref.observations[t - 1]), ref.actions[t])
    np.testing.assert_array_equal(weak_baseline(ref.observations[:-1]), ref.actions[1:])


@pytest.mark.parametrize("which", ["ref_nonoise", "ref_seed42"])
def test_closed_loop_follows_reference(which: str, request: pytest.FixtureRequest) -> None:
    """The weak baseline in closed loop (not replayed actions) stays on the reference trajectory."""
    ref = request.getfixturevalue(which)
    env = HeliCompetitionEnv(mdp=0, rng="java", noise=which == "ref_seed42")
    obs, _ = env.reset(seed=42)
    for t in range(1, 201):
        obs, reward, *_ = env.step(weak_baseline(obs))
        np.testing.assert_allclose(obs, ref.observations[t], rtol=0, atol=ATOL)
        assert reward == pytest.approx(ref.rewards[t], abs=ATOL)


@pytest.mark.parametrize("which", ["ref_nonoise", "ref_seed42"])
def test_batched_core_replay(which: str, request: pytest.FixtureRequest) -> None:
    """The batched simulator with B = 2, each helicopter with its own Java stream seeded 42.

    Both files at once would need two winds: one file is replayed twice.
    """
    ref = request.getfixturevalue(which)
    batch = HeliBatch(2, mdp=0, rng="java", noise=which == "ref_seed42")
    batch.reset(seeds=[42, 42])
    for t in range(1, 201):
        result = batch.step(np.stack([ref.actions[t]] * 2))
        for b in range(2):
            np.testing.assert_allclose(result.observation[b], ref.observations[t], rtol=0, atol=ATOL)
            assert result.reward[b] == pytest.approx(ref.rewards[t], abs=ATOL)


def test_reference_sums(ref_nonoise, ref_seed42) -> None:
    """Sanity of the fixtures themselves (data/heli/README.md)."""
    assert np.sum(ref_nonoise.rewards[1:]) == pytest.approx(-724.55705542, abs=1e-7)
    assert np.sum(ref_seed42.rewards[1:]) == pytest.approx(-818.95832961, abs=1e-7)
    assert not ref_nonoise.terminal.any() and not ref_seed42.terminal.any()


# ---------------------------------------------------------------------------------- spec §9.2 figures
def test_no_wind_baseline_return_and_fixed_point(fly) -> None:
    env = HeliCompetitionEnv(version="none", noise=False)
    obs, _ = env.reset()
    obs, reward, *_ = env.step(weak_baseline(obs))
    assert reward == pytest.approx(-4.3594339454e-3, abs=1e-13)
    assert obs[1] == pytest.approx(-0.052326934199, abs=1e-12)
    assert obs[6] == pytest.approx(0.038532325845, abs=1e-12)
    assert obs[9] == pytest.approx(1.0777648209e-3, abs=1e-13)
    total, steps = reward, 1
    while True:
        obs, reward, terminated, truncated, info = env.step(weak_baseline(obs))
        total += reward
        steps += 1
        if steps == 5999:
            last_quadratic = reward
        if terminated or truncated:
            break
    assert (steps, terminated, truncated, reward) == (6000, False, True, 0.0)
    assert total == pytest.approx(-27.172593757, abs=1e-9)
    assert last_quadratic == pytest.approx(-3.8030579483e-3, abs=1e-13)
    fixed = np.array([0, 0, 0, 0, -0.0296529, 0.0465368, 0, 0, 0, 0.0275334, 0, 0])
    np.testing.assert_allclose(obs, fixed, atol=1e-7)


def test_zero_action_crashes_at_step_6(fly) -> None:
    env = HeliCompetitionEnv(version="none", noise=False)
    env.reset()
    rewards = []
    for _ in range(6):
        _, reward, terminated, truncated, info = env.step(np.zeros(4))
        rewards.append(reward)
    assert terminated and not truncated and info["crashed"] and info["n"] == 6
    assert info["world_vel"][2] > 5.0  # free fall: vD > 5
    np.testing.assert_allclose(rewards[:3], [-0.9256, -3.5529, -7.7149], atol=1e-4)
    assert rewards[5] == pytest.approx(-DEFAULT_PARAMS.crash_penalty_per_step * 5994, rel=1e-15)
    assert rewards[5] == pytest.approx(-1.0482187651e7, abs=1e-3)
    assert sum(rewards) == pytest.approx(-1.0482233467e7, abs=1e-3)
    assert fly(HeliCompetitionEnv(version="none", noise=False), lambda o: np.zeros(4)).length == 6


@pytest.mark.parametrize(
    ("version", "mdp", "steps"), [("none", 0, 78), ("2009", 0, 92), ("2009", 4, 103), ("2009", 9, 89)]
)
def test_trim_crash_step(fly, version: str, mdp: int, steps: int) -> None:
    episode = fly(HeliCompetitionEnv(version=version, mdp=mdp, noise=False), lambda o: TRIM)
    assert episode.crashed and episode.length == steps
    if version == "none":
        assert episode.ret == pytest.approx(-1.035837e7, abs=5.0)  # 7 digits printed


NO_NOISE_RETURNS_2009 = (
    -22367.073, -77058.540, -47036.970, -32620.010, -97121.896,
    -90909.742, -22632.478, -89873.372, -15132.236, -104648.435,
)  # fmt: skip


@pytest.mark.parametrize("mdp", range(10))
def test_no_noise_baseline_returns(fly, mdp: int) -> None:
    episode = fly(HeliCompetitionEnv(mdp=mdp, noise=False))
    assert not episode.crashed and episode.length == 6000
    assert episode.ret == pytest.approx(NO_NOISE_RETURNS_2009[mdp], abs=5e-4)


@pytest.mark.parametrize(("mdp", "seed", "expected"), [(0, 42, -23008.597981), (4, 7, -97933.786934)])
def test_seeded_java_returns(fly, mdp: int, seed: int, expected: float) -> None:
    episode = fly(HeliCompetitionEnv(mdp=mdp, rng="java"), seed=seed)
    assert episode.length == 6000 and not episode.crashed
    assert episode.ret == pytest.approx(expected, abs=5e-7)


def test_seeded_java_return_on_reused_env(fly) -> None:
    """A seeded reset rebuilds the simulator (disturbance 0), so a used env reproduces a fresh one."""
    env = HeliCompetitionEnv(mdp=0, rng="java")
    fly(env, seed=3)
    fly(env)  # an unseeded episode in between, carrying the disturbance over
    assert fly(env, seed=42).ret == pytest.approx(-23008.597981, abs=5e-7)

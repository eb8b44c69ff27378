"""Noisy weak-baseline statistics (spec §9.2) and the uniform-random crash length.

The reference table (§9.2) gives mean ± std of 30 episodes per MDP, measured with java.util.Random seeded
1000·k + i (k the MDP). With ``rng="java"`` those exact episodes are reproduced, so the full check
(``expensive``) compares to the printed digits; the numpy stream is checked within standard errors.
"""

from __future__ import annotations

import numpy as np
import pytest

from heli_gym.envs.heli_competition import HeliCompetitionEnv

REF = {  # (mean, std) of the return over 30 episodes
    "2009": [(-23264, 362), (-78007, 647), (-47724, 487), (-33411, 585), (-98008, 672),
             (-91997, 496), (-23572, 300), (-90724, 620), (-16096, 317), (-105599, 680)],
    "2008": [(-63598, 649), (-36299, 458), (-8547, 232), (-22815, 404), (-40373, 408),
             (-26354, 282), (-34364, 351), (-73143, 579), (-27666, 431), (-47442, 458)],
}  # fmt: skip


def _returns(fly, version: str, mdp: int, rng: str, seeds: range) -> np.ndarray:
    env = HeliCompetitionEnv(version=version, mdp=mdp, rng=rng)
    episodes = [fly(env, seed=s) for s in seeds]
    assert not any(e.crashed for e in episodes) and all(e.length == 6000 for e in episodes)
    return np.array([e.ret for e in episodes])


def _within_standard_errors(returns: np.ndarray, mean: float, std: float, z: float = 5.0) -> None:
    se = np.sqrt(std**2 / 30 + std**2 / returns.size)  # both means carry sampling error
    assert abs(returns.mean() - mean) < z * se + 0.5, (returns.mean(), mean, se)


@pytest.mark.parametrize(("version", "mdp"), [("2009", 0), ("2009", 6), ("2008", 2)])
def test_noisy_baseline_statistics_quick(fly, version: str, mdp: int) -> None:
    """A cheap version: 4 numpy-noise episodes per case, tolerance from the standard error."""
    mean, std = REF[version][mdp]
    _within_standard_errors(_returns(fly, version, mdp, "numpy", range(4)), mean, std)


@pytest.mark.expensive
@pytest.mark.parametrize("version", ["2009", "2008"])
@pytest.mark.parametrize("mdp", range(10))
def test_noisy_baseline_statistics_full(fly, version: str, mdp: int) -> None:
    mean, std = REF[version][mdp]
    exact = _returns(fly, version, mdp, "java", range(1000 * mdp, 1000 * mdp + 30))
    # The same 30 episodes: agreement to the printed integer, up to one unit (three of the 40 printed values
    # are off by 0.51-0.54, presumably rounding in the reference driver's summary).
    assert exact.mean() == pytest.approx(mean, abs=1.0)
    assert exact.std() == pytest.approx(std, abs=1.0)  # population std (ddof = 0), as printed
    _within_standard_errors(_returns(fly, version, mdp, "numpy", range(30)), mean, std)


def test_uniform_random_actions_crash_in_about_three_steps(fly) -> None:
    """§9.2: MDPs 0/4/9, 200 episodes each: mean length 3.2 steps (min 1, max 14), return ≈ −1.0487e7."""
    rng = np.random.default_rng(2009)
    episodes = []
    for mdp in (0, 4, 9):
        env = HeliCompetitionEnv(mdp=mdp)
        env.reset(seed=mdp)
        episodes += [fly(env, lambda obs: rng.uniform(-1.0, 1.0, 4)) for _ in range(200)]
    lengths = np.array([e.length for e in episodes])
    returns = np.array([e.ret for e in episodes])
    assert all(e.crashed for e in episodes) and lengths.min() >= 1 and lengths.max() <= 30
    assert abs(lengths.mean() - 3.2) < 5 * lengths.std() / np.sqrt(lengths.size) + 0.05
    assert returns.mean() == pytest.approx(-1.0487e7, rel=5e-4)

"""Shared fixtures of the ``heli_gym`` tests: the reference CSVs and an episode runner."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from heli_gym.baselines import weak_baseline
from heli_gym.envs.heli_competition import HeliCompetitionEnv

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "heli"


@dataclass(frozen=True)
class Reference:
    """One reference trajectory (tests/fixtures/heli/README.md): rows 0..200."""

    actions: np.ndarray  # (201, 4); row 0 is NaN
    rewards: np.ndarray  # (201,); row 0 is NaN
    terminal: np.ndarray  # (201,)
    observations: np.ndarray  # (201, 12)


def _load(name: str) -> Reference:
    data = np.genfromtxt(FIXTURES / name, delimiter=",", skip_header=1)
    assert data.shape == (201, 19)
    return Reference(data[:, 1:5], data[:, 5], data[:, 6], data[:, 7:19])


@pytest.fixture(scope="session")
def ref_nonoise() -> Reference:
    """MDP 0, noise off, weak baseline."""
    return _load("heli_ref_mdp0_nonoise_baseline.csv")


@pytest.fixture(scope="session")
def ref_seed42() -> Reference:
    """MDP 0, java.util.Random(42), weak baseline."""
    return _load("heli_ref_mdp0_seed42_baseline.csv")


@dataclass(frozen=True)
class Episode:
    """Outcome of one episode."""

    ret: float
    length: int
    crashed: bool


Policy = Callable[[np.ndarray], np.ndarray]


def run_episode(env: HeliCompetitionEnv, policy: Policy = weak_baseline, seed: int | None = None) -> Episode:
    """Fly one episode from ``reset(seed=seed)`` to its end."""
    obs, _ = env.reset(seed=seed)
    total, steps = 0.0, 0
    while True:
        obs, reward, terminated, truncated, _ = env.step(policy(obs))
        total += reward
        steps += 1
        if terminated or truncated:
            return Episode(total, steps, terminated)


@pytest.fixture(scope="session")
def fly() -> Callable[..., Episode]:
    """The episode runner ``fly(env, policy=weak_baseline, seed=None) -> Episode``."""
    return run_episode

"""Evaluation flights: a policy flown deterministically on fresh envs of one MDP, seeds apart from training.

Every flight gets its own freshly built env, seeded once at ``reset``. The flights of one evaluation are
stepped side by side so that the policy is queried on a batch ``(B, 12)`` per control step, which makes
SB3's per-call overhead small next to the simulator.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from benchmarks.suite.config import DT_S

#: A batched, deterministic policy: observations ``(B, 12)`` to actions ``(B, 4)``.
PredictFn = Callable[[np.ndarray], np.ndarray]

ENV_ID = "HeliCompetition-v0"


def make_env(mdp: int, env_kwargs: dict[str, Any] | None = None) -> gym.Env:
    """Build ``HeliCompetition-v0`` on 2009 training MDP ``mdp`` (importing ``heli_gym`` registers it)."""
    import heli_gym  # noqa: F401  (registers the env id)

    return gym.make(ENV_ID, mdp=mdp, **(env_kwargs or {}))


@dataclass(frozen=True)
class FlightStats:
    """Outcome of a batch of evaluation flights.

    :param returns: undiscounted return of each flight.
    :param lengths: control steps flown by each flight.
    :param crashed: whether each flight ended by a crash (``terminated``) rather than the time limit.
    """

    returns: tuple[float, ...]
    lengths: tuple[int, ...]
    crashed: tuple[bool, ...]

    @property
    def survival(self) -> float:
        """Fraction of flights that did not crash."""
        return float(np.mean([not c for c in self.crashed])) if self.crashed else 0.0

    def to_dict(self) -> dict[str, Any]:
        """Mean ± std (population std, ``ddof=0``) of return, length and flight time, plus the raw values."""
        returns = np.asarray(self.returns, dtype=float)
        lengths = np.asarray(self.lengths, dtype=float)
        return {
            "n_flights": len(self.returns),
            "return_mean": float(returns.mean()),
            "return_std": float(returns.std()),
            "length_mean": float(lengths.mean()),
            "length_std": float(lengths.std()),
            "flight_time_mean_s": float(lengths.mean() * DT_S),
            "flight_time_std_s": float(lengths.std() * DT_S),
            "survival": self.survival,
            "returns": [float(r) for r in self.returns],
            "lengths": [int(n) for n in self.lengths],
        }


def evaluate_flights(
    predict: PredictFn,
    mdp: int,
    seeds: Sequence[int],
    env_kwargs: dict[str, Any] | None = None,
    max_steps: int = 100_000,
) -> FlightStats:
    """Fly ``predict`` once per seed on fresh envs of ``mdp``; the flights are stepped as one batch.

    :param predict: batched deterministic policy, ``(B, 12) -> (B, 4)``.
    :param mdp: the MDP to fly.
    :param seeds: one ``reset`` seed per flight.
    :param env_kwargs: extra env kwargs (the same as in training).
    :param max_steps: safety cap on steps per flight, should an env never end an episode.
    :return: the returns, lengths and crash flags, in seed order.
    """
    envs = [make_env(mdp, env_kwargs) for _ in seeds]
    n = len(envs)
    first = [env.reset(seed=int(s))[0] for env, s in zip(envs, seeds, strict=True)]
    obs = np.stack([np.asarray(o, dtype=np.float64) for o in first])
    returns = np.zeros(n)
    lengths = np.zeros(n, dtype=int)
    crashed = np.zeros(n, dtype=bool)
    alive = np.ones(n, dtype=bool)
    while alive.any():
        idx = np.flatnonzero(alive)
        actions = np.asarray(predict(obs[idx]), dtype=np.float64).reshape(len(idx), -1)
        for j, i in enumerate(idx):
            next_obs, reward, terminated, truncated, _ = envs[i].step(actions[j])
            obs[i] = next_obs
            returns[i] += float(reward)
            lengths[i] += 1
            if terminated or truncated or lengths[i] >= max_steps:
                alive[i] = False
                crashed[i] = bool(terminated)
    for env in envs:
        env.close()
    return FlightStats(
        returns=tuple(float(r) for r in returns),
        lengths=tuple(int(k) for k in lengths),
        crashed=tuple(bool(c) for c in crashed),
    )


def sb3_predict_fn(model: Any, obs_normalizer: Callable[[np.ndarray], np.ndarray] | None = None) -> PredictFn:
    """Wrap an SB3-style model (SAC, PPO, PILCO) as a batched deterministic :data:`PredictFn`.

    :param model: anything with ``predict(obs, deterministic=True) -> (actions, state)``.
    :param obs_normalizer: e.g. a frozen ``VecNormalize.normalize_obs``, applied before ``predict``.
    """

    def predict(obs: np.ndarray) -> np.ndarray:
        x = obs_normalizer(obs) if obs_normalizer is not None else obs
        actions, _ = model.predict(x, deterministic=True)
        return np.asarray(actions)

    return predict


def weak_baseline_predict(obs: np.ndarray) -> np.ndarray:
    """The competition's weak baseline on a batch (``heli_gym.baselines.weak_baseline``)."""
    from heli_gym.baselines import weak_baseline

    return np.asarray(weak_baseline(obs))

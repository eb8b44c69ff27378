"""The learning loop shared by ``cartpole_swingup.py`` and ``classic_control.py``: trials until solved.

PILCO learns in its own ``learn()``; :class:`EvaluateEachTrial`, an SB3 callback, watches it. At the last
step of every trial (a flight of a learned policy) it evaluates the policy that just flew with SB3's
``evaluate_policy`` on a separate evaluation env, from the env's own reset, and stops learning once the
evaluation says the task is solved or ``max_trials`` trials have been flown. The evaluation env is seeded once
per evaluation with the same seed, so every trial is judged on the same start states, and it never touches
the training env or PILCO's data: evaluation episodes are not experience. Their wall time is measured apart
and left out of the learning wall time.

:func:`learn_until_solved` runs that loop and returns a :class:`LearningResult`; :func:`summary_dict` turns
it into the JSON summary that both scripts write (and that ``benchmarks/classic_control.py`` records).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from sb3_pilco import PILCO

__all__ = [
    "EVAL_SEED_OFFSET",
    "Evaluation",
    "EvaluateEachTrial",
    "LearningResult",
    "describe",
    "evaluate",
    "learn_until_solved",
    "make_eval_env",
    "summary_dict",
    "write_summary",
]

#: the evaluation env's seed is the run's seed + this, so its starts differ from the training starts
EVAL_SEED_OFFSET = 10_000

#: ``solved(evaluation) -> bool``: whether the evaluation of a policy says the task is solved
SolvedRule = Callable[["Evaluation"], bool]


@dataclass
class Evaluation:
    """``n`` evaluation episodes of one policy: their returns, lengths and per-step ``info`` values."""

    returns: list[float]
    lengths: list[int]
    #: for each key of ``info_keys``: one list per episode of that ``info`` entry at every step
    infos: dict[str, list[list[float]]] = field(default_factory=dict)
    seconds: float = 0.0

    @property
    def mean(self) -> float:
        return float(np.mean(self.returns)) if self.returns else math.nan

    @property
    def std(self) -> float:
        return float(np.std(self.returns)) if self.returns else math.nan


def make_eval_env(make_env: Callable[[], gym.Env]) -> VecEnv:
    """A 1-env ``DummyVecEnv`` of ``Monitor(make_env())``, the form ``evaluate_policy`` reads returns from."""
    return DummyVecEnv([lambda: Monitor(make_env())])


def evaluate(
    model: PILCO, env: VecEnv, n_episodes: int, seed: int, info_keys: tuple[str, ...] = ()
) -> Evaluation:
    """``evaluate_policy(model, env, n_eval_episodes=n_episodes)``, deterministic, from ``env``'s own reset.

    ``env`` is reseeded with ``seed`` first, so the same ``seed`` gives the same ``n_episodes`` starts.

    :param info_keys: ``info`` entries to keep at every step (e.g. the cart-pole's ``tip_distance``).
    """
    infos: dict[str, list[list[float]]] = {key: [] for key in info_keys}
    current: dict[str, list[float]] = {key: [] for key in info_keys}

    def on_step(local: dict[str, Any], _globals: dict[str, Any]) -> None:
        for key in info_keys:
            current[key].append(float(local["info"][key]))
        if local["done"]:
            for key in info_keys:
                infos[key].append(current[key])
                current[key] = []

    start = time.perf_counter()
    env.seed(seed)
    returns, lengths = evaluate_policy(
        model,
        env,
        n_eval_episodes=n_episodes,
        deterministic=True,
        return_episode_rewards=True,
        callback=on_step if info_keys else None,
    )
    assert isinstance(returns, list) and isinstance(lengths, list)
    return Evaluation(
        [float(r) for r in returns], [int(n) for n in lengths], infos, time.perf_counter() - start
    )


class EvaluateEachTrial(BaseCallback):
    """At the last step of every trial: evaluate the policy; stop when it is solved or after ``max_trials``.

    :param eval_env: the evaluation env (:func:`make_eval_env`).
    :param solved: the rule that reads an :class:`Evaluation`.
    :param max_trials: most trials (every flight of a learned policy counts).
    :param n_episodes: evaluation episodes per trial.
    :param seed: the evaluation env's seed (the same for every evaluation).
    :param info_keys: ``info`` entries the rule needs (:func:`evaluate`).
    """

    def __init__(
        self,
        eval_env: VecEnv,
        solved: SolvedRule,
        max_trials: int,
        n_episodes: int,
        seed: int,
        info_keys: tuple[str, ...] = (),
    ) -> None:
        super().__init__()
        self.eval_env, self.solved, self.max_trials = eval_env, solved, int(max_trials)
        self.n_episodes, self.seed, self.info_keys = int(n_episodes), int(seed), info_keys
        self.evaluations: list[Evaluation] = []
        self.solved_at: int | None = None  # 1-based trial whose policy was first judged solved

    def _on_step(self) -> bool:
        if self.locals.get("phase") != "trial" or not bool(self.locals["dones"][0]):
            return True
        assert isinstance(self.model, PILCO)
        trial = self.model.n_trials + 1  # n_trials counts the flight once it is stored, after this step
        evaluation = evaluate(self.model, self.eval_env, self.n_episodes, self.seed, self.info_keys)
        self.evaluations.append(evaluation)
        if self.solved(evaluation):
            self.solved_at = trial
            return False
        return trial < self.max_trials


@dataclass
class LearningResult:
    """What :func:`learn_until_solved` measured; the model holds the rest (``flight_log``, ...)."""

    model: PILCO
    evaluations: list[Evaluation]
    solved_at: int | None
    wall_s: float  # learning only: the evaluations' wall time is taken out
    cpu_s: float  # process CPU time of learning and evaluating
    eval_s: float


def learn_until_solved(
    model: PILCO,
    make_env: Callable[[], gym.Env],
    solved: SolvedRule,
    *,
    max_trials: int,
    n_eval_episodes: int,
    eval_seed: int,
    info_keys: tuple[str, ...] = (),
) -> LearningResult:
    """``model.learn`` until an evaluation after a trial says solved, or ``max_trials`` trials.

    :param make_env: builds the evaluation env (the same task as the model's env, its own reset).
    """
    eval_env = make_eval_env(make_env)
    watcher = EvaluateEachTrial(eval_env, solved, max_trials, n_eval_episodes, eval_seed, info_keys)
    start, cpu_start = time.perf_counter(), time.process_time()
    try:
        model.learn(total_timesteps=10**9, callback=watcher)
    finally:
        eval_env.close()
    elapsed, cpu_s = time.perf_counter() - start, time.process_time() - cpu_start
    eval_s = sum(e.seconds for e in watcher.evaluations)
    return LearningResult(model, watcher.evaluations, watcher.solved_at, elapsed - eval_s, cpu_s, eval_s)


def summary_dict(result: LearningResult, *, seed: int, settings: dict[str, Any]) -> dict[str, Any]:
    """The JSON summary of one run (the keys the smoke tests and the benchmark records read).

    ``experience_s`` is every real env step (the random ones included) times the env's control period
    (``PILCO.control_period``: ``env.unwrapped.dt``, else ``1 / metadata["render_fps"]``); the evaluation
    is that of the last trial's policy, the final one.
    """
    model = result.model
    dt = model.control_period
    final = result.evaluations[-1] if result.evaluations else Evaluation([], [])
    flights = model.flight_log
    return {
        "seed": seed,
        "settings": settings,
        "solved": result.solved_at is not None,
        "solved_at_trial": result.solved_at,
        "trials": int(model.n_trials),
        "env_steps": int(model.num_timesteps),
        "control_period_s": dt,
        "experience_s": None if dt is None else model.num_timesteps * dt,
        "wall_s": result.wall_s,
        "cpu_s": result.cpu_s,
        "eval_s": result.eval_s,
        "eval_episodes": len(final.returns),
        "eval_return_mean": final.mean,
        "eval_return_std": final.std,
        "eval_returns": final.returns,
        "trial_lengths": [int(f["length"]) for f in flights],
        "trial_returns": [float(f["return"]) for f in flights],
        "trial_terminated": [bool(f["terminated"]) for f in flights],
        "trial_eval_return_means": [e.mean for e in result.evaluations],
        "dataset_size": int(model.dataset_size),
    }


def describe(summary: dict[str, Any]) -> str:
    """The printed account of a run: trials, experience, wall time and the evaluation return."""
    experience = summary["experience_s"]
    seconds = "?" if experience is None else f"{experience:.1f}"
    return (
        f"{summary['trials']} trials, {seconds} s of experience ({summary['env_steps']} steps), "
        f"{summary['wall_s']:.0f} s wall time; evaluation return over {summary['eval_episodes']} episodes "
        f"{summary['eval_return_mean']:.2f} ± {summary['eval_return_std']:.2f}"
    )


def write_summary(path: Path, summary: dict[str, Any]) -> None:
    """Write ``summary`` as indented JSON (NaN allowed: an unknown figure)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(summary, indent=2, allow_nan=True) + "\n")

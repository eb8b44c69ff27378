"""Training-progress bookkeeping shared by every learner: the SB3 callback that watches training episodes,
detects the first full-length flight, evaluates the policy at checkpoints and applies the one stop rule
(:class:`StopRule`) of every benchmark run.

Training episodes are read from SB3's ``Monitor`` bookkeeping, either from the ``"episode"`` entry of the step
``infos`` (SAC, PPO, anything behind ``Monitor``/``VecMonitor``) or, for learners that do not hand their
``infos`` to the callback, by polling the ``Monitor`` wrappers directly (PILCO).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from benchmarks.suite.config import DT_S
from benchmarks.suite.evaluation import FlightStats
from sb3_pilco.pilco.callbacks import is_full_flight

#: Store every training episode up to this many; beyond it only "record" flights (a new longest) are kept.
MAX_STORED_EPISODES = 1_000


@dataclass
class TrainingLog:
    """What a run learns about its own training.

    :param episodes: finished training episodes as ``{"episode", "env_steps", "wall_s", "length", "return"}``.
    :param n_episodes: count of finished training episodes.
    :param n_trials: the episodes that are trials (all of them, except PILCO's random initial episodes).
    :param longest: longest training flight so far (steps).
    :param first_success: the episode record of the first trial that was a full flight
        (``sb3_pilco.pilco.callbacks.is_full_flight``), or ``None``; random episodes never count.
    :param curve: learning-curve checkpoints (evaluations with ``env_steps``, ``episodes``, ``wall_s``).
    """

    episodes: list[dict[str, Any]] = field(default_factory=list)
    n_episodes: int = 0
    n_trials: int = 0
    longest: int = 0
    first_success: dict[str, Any] | None = None
    curve: list[dict[str, Any]] = field(default_factory=list)

    def add_episode(
        self,
        length: int,
        ret: float,
        env_steps: int,
        wall_s: float,
        success_steps: int,
        phase: str | None = None,
    ) -> None:
        """Record one finished training episode; mark it if it is the first full-length flight.

        :param phase: the learner's phase when it ended; PILCO's ``"random"`` episodes (initial data) are not
            trials, every other episode is.
        """
        self.n_episodes += 1
        if phase != "random":
            self.n_trials += 1
        record = {
            "episode": self.n_episodes,
            "trial": self.n_trials if phase != "random" else None,
            "phase": phase,
            "env_steps": int(env_steps),
            "experience_s": float(env_steps * DT_S),
            "wall_s": float(wall_s),
            "length": int(length),
            "return": float(ret),
        }
        is_record = length > self.longest
        self.longest = max(self.longest, int(length))
        if len(self.episodes) < MAX_STORED_EPISODES or is_record:
            self.episodes.append(record)
        if self.first_success is None and phase != "random" and is_full_flight(length, success_steps):
            self.first_success = record

    def trial_end_s(self) -> list[float]:
        """The training wall time at the end of each stored trial (PILCO: ``flight_end_s``, one per trial)."""
        return [e["wall_s"] for e in self.episodes if e["trial"] is not None]

    def add_checkpoint(
        self,
        stats: FlightStats,
        env_steps: int,
        wall_s: float,
        trial: int | None,
        iteration: int | None = None,
    ) -> None:
        """Record one learning-curve evaluation."""
        point = stats.to_dict()
        point.update(
            env_steps=int(env_steps),
            experience_s=float(env_steps * DT_S),
            episodes=self.n_episodes,
            trials=self.n_trials,
            wall_s=float(wall_s),
        )
        if trial is not None:
            point["trial"] = int(trial)
        if iteration is not None:
            point["iteration"] = int(iteration)
        self.curve.append(point)


@dataclass(frozen=True)
class StopRule:
    """The one stop rule of every run, PILCO and the SB3 learners alike (the step budget aside).

    Training stops ``extra_trials`` trials after the first trial that was a full flight (with
    ``stop_on_success``; ``extra_trials=0`` stops at that flight), or after ``max_trials`` trials without
    one, or once the run's wall time passes ``max_wall_s``. A trial is a training episode of a learned policy:
    every SB3 episode, every PILCO flight but its random initial episodes (re-flights count). Replaces
    ``pilco_learn.py``'s ``FlightStopper``; the library's ``StopTrainingOnFlightLength`` is the same rule
    with ``extra_trials=0`` and no ``max_trials``.

    :param stop_on_success: stop after the first full flight (and the extra trials).
    :param extra_trials: trials after the first full flight.
    :param max_trials: give up after this many trials without a full flight (0: no limit).
    :param max_wall_s: give up after this many seconds (0: no limit).
    """

    stop_on_success: bool = False
    extra_trials: int = 0
    max_trials: int = 0
    max_wall_s: float = 0.0

    def reason(self, log: TrainingLog, wall_s: float) -> str | None:
        """Why training stops now (``"success"``, ``"max_trials"``, ``"max_wall_s"``), or ``None``: go on.

        :param log: the run's training so far.
        :param wall_s: the run's wall time so far (all its parts).
        """
        first = log.first_success
        if first is not None and self.stop_on_success and log.n_trials >= first["trial"] + self.extra_trials:
            return "success"
        if first is None and self.max_trials > 0 and log.n_trials >= self.max_trials:
            return "max_trials"
        if self.max_wall_s > 0 and wall_s > self.max_wall_s:
            return "max_wall_s"
        return None


class SuiteCallback(BaseCallback):
    """Watches training episodes, evaluates every ``eval_every`` env steps, stops by the :class:`StopRule`.

    :param evaluate: evaluates the current policy: ``() -> FlightStats`` (fresh envs, eval seeds); ``None``
        takes no checkpoints (``pilco_learn.py``: no evaluation flights).
    :param success_steps: length of a full flight (``config.FLIGHT_STEPS``, 6000).
    :param eval_every: env steps between checkpoints; ``0`` evaluates once per policy update instead
        (PILCO: one checkpoint per trial, taken at the start of the next trial).
    :param monitors: ``Monitor`` wrappers to poll; ``None`` reads the ``"episode"`` entries of ``infos``.
    :param stop: when to end training (default: never, the budget decides).
    :param label: when given, one progress line per checkpoint is printed with this prefix.
    :param on_checkpoint: called with the callback after every checkpoint (the runner writes a partial record,
        so a run that is killed still leaves its curve behind).
    :param save_resume: called with the callback at the first rollout start after each checkpoint past step 0,
        where the learner's state is whole (every collected transition stored, the update done): the SB3
        runner saves its resume state there. Its time is left out of the training wall time, as the
        evaluations are.
    """

    def __init__(
        self,
        evaluate: Callable[[], FlightStats] | None,
        success_steps: int,
        eval_every: int,
        monitors: Sequence[Any] | None = None,
        stop: StopRule | None = None,
        label: str | None = None,
        on_checkpoint: Callable[[SuiteCallback], None] | None = None,
        save_resume: Callable[[SuiteCallback], None] | None = None,
    ) -> None:
        super().__init__(verbose=0)
        self.evaluate = evaluate
        self.success_steps = success_steps
        self.eval_every = eval_every
        self.monitors = list(monitors) if monitors is not None else None
        self.stop = stop if stop is not None else StopRule()
        self.label = label
        self.on_checkpoint = on_checkpoint
        self.save_resume = save_resume
        self.log = TrainingLog()
        self._t0 = time.perf_counter()
        self.eval_s = 0.0
        self.save_s = 0.0
        self._wall_before = 0.0
        self._resumed = False
        self._resume_due = False
        self._next_eval = 0
        self._seen = [0] * len(self.monitors) if self.monitors is not None else []
        self._evaluated_updates = -1
        self.stopped_because: str | None = None

    # --- SB3 hooks -------------------------------------------------------------------------------
    def _on_training_start(self) -> None:
        self._t0 = time.perf_counter()
        if self._resumed:  # the restored curve already has this step's checkpoint, and the next one is set
            return
        self.checkpoint()
        self._next_eval = self.eval_every

    def _on_step(self) -> bool:
        self._collect_episodes()
        if self.eval_every > 0 and self.num_timesteps >= self._next_eval:
            self.checkpoint()
            while self._next_eval <= self.num_timesteps:
                self._next_eval += self.eval_every
        return self._keep_going()

    def _on_rollout_start(self) -> None:
        if self.eval_every == 0:
            # A new policy is about to fly its first trial: evaluate it (PILCO's "policy of each iteration").
            updates = int(getattr(self.model, "n_policy_optimisations", getattr(self.model, "_n_updates", 0)))
            if updates > 0 and updates != self._evaluated_updates:
                self._evaluated_updates = updates
                self.checkpoint(trial=self.log.n_trials, iteration=updates)
        if self._resume_due and self.save_resume is not None:
            self._resume_due = False
            start = time.perf_counter()
            self.save_resume(self)
            self.save_s += time.perf_counter() - start

    def _on_rollout_end(self) -> None:
        if self.monitors is not None:  # the step infos were already read in _on_step
            self._collect_episodes()

    # --- helpers ---------------------------------------------------------------------------------
    def wall_total(self) -> float:
        """Seconds since training started, evaluations included (a resumed run: over all its parts)."""
        return self._wall_before + time.perf_counter() - self._t0

    def elapsed(self) -> float:
        """Training seconds since training started, checkpoint evaluations and resume saves left out."""
        return self.wall_total() - self.eval_s - self.save_s

    def state_dict(self) -> dict[str, Any]:
        """The bookkeeping a resumed run continues from (JSON-friendly): the log, the clocks, the next
        checkpoint step and the step count."""
        return {
            "num_timesteps": int(self.num_timesteps),
            "next_eval": int(self._next_eval),
            "wall_total_s": self.wall_total(),
            "eval_s": self.eval_s,
            "save_s": self.save_s,
            "stopped_because": self.stopped_because,
            "log": dataclasses.asdict(self.log),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue from a :meth:`state_dict`: the next training start takes no checkpoint of its own."""
        self.log = TrainingLog(**state["log"])
        self.num_timesteps = int(state["num_timesteps"])
        self._next_eval = int(state["next_eval"])
        self._wall_before = float(state["wall_total_s"])
        self.eval_s = float(state["eval_s"])
        self.save_s = float(state["save_s"])
        self.stopped_because = state["stopped_because"]
        self._resumed = True

    def checkpoint(self, trial: int | None = None, iteration: int | None = None) -> None:
        """Evaluate the current policy and append the result to the learning curve (none without
        ``evaluate``).

        :param trial: trials flown before this checkpoint (PILCO).
        :param iteration: policy optimisations behind the evaluated policy (PILCO).
        """
        if self.evaluate is None:
            return
        start = time.perf_counter()
        stats = self.evaluate()
        self.eval_s += time.perf_counter() - start
        self.log.add_checkpoint(stats, self.num_timesteps, self.elapsed(), trial, iteration)
        self._resume_due = self.num_timesteps > 0
        if self.label is not None:
            print(
                f"  [{self.label}] step {self.num_timesteps}, episodes {self.log.n_episodes}, "
                f"longest training flight {self.log.longest}, eval return {np.mean(stats.returns):.4g}, "
                f"eval length {np.mean(stats.lengths):.0f}, train {self.elapsed():.0f} s",
                flush=True,
            )
        if self.on_checkpoint is not None:
            self.on_checkpoint(self)

    def _collect_episodes(self) -> None:
        phase = self.locals.get("phase") if self.locals else None
        for length, ret in self._new_episodes():
            self.log.add_episode(length, ret, self.num_timesteps, self.elapsed(), self.success_steps, phase)

    def _new_episodes(self) -> list[tuple[int, float]]:
        if self.monitors is None:
            infos = self.locals.get("infos") or []
            return [(int(i["episode"]["l"]), float(i["episode"]["r"])) for i in infos if "episode" in i]
        found: list[tuple[int, float]] = []
        for k, monitor in enumerate(self.monitors):
            lengths, rewards = monitor.get_episode_lengths(), monitor.get_episode_rewards()
            found.extend((int(lengths[j]), float(rewards[j])) for j in range(self._seen[k], len(lengths)))
            self._seen[k] = len(lengths)
        return found

    def _keep_going(self) -> bool:
        self.stopped_because = self.stop.reason(self.log, self.wall_total())
        return self.stopped_because is None

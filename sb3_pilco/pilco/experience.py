"""PILCO's real experience: SB3 step bookkeeping, random data, flights of the policy and their re-flights.

Every real env step goes through :func:`env_step` (``spec/sb3_contract.md`` §1.4, §1.5): ``num_timesteps``,
``callback.on_step``, the episode-info buffer and ``_last_obs`` are kept as SB3's own collectors keep them.
A *trial* is every flight of a learned policy, each ``ΔN_l`` re-flight included (report §4.3.3); random
episodes are not trials. What a flight adds to the data set is chosen by
:func:`~sb3_pilco.pilco.data_selection.select_transitions` (``ΔN_u``, report §4.3.3 and §4.4).

Callbacks: ``on_rollout_start`` before a rollout, ``on_step`` after every real step, and ``on_rollout_end``
once the rollout's data is in the data set, as in SB3's collectors: for a trial after :func:`add_flight` and
its ``flight_log`` entry (:func:`run_trials`), so a callback that saves the model there
(:class:`~sb3_pilco.pilco.callbacks.CheckpointEveryTrial`) saves the flight too. After a stop it is skipped,
as in SB3.

These functions are PILCO internals: like SB3's own collectors they read and write the algorithm's
bookkeeping (``_last_obs``, ``_last_episode_starts``, ``_episode_num``, ``_update_info_buffer``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal, NamedTuple

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback

from sb3_pilco.common.numerics import DTYPE
from sb3_pilco.models.data import TransitionDataset
from sb3_pilco.pilco._validation import check_finite
from sb3_pilco.pilco.data_selection import select_transitions
from sb3_pilco.pilco.diagnostics import flight_nlpd, flight_record

if TYPE_CHECKING:
    from sb3_pilco.pilco.pilco import PILCO

__all__ = [
    "Flight",
    "Step",
    "add_flight",
    "collect_random",
    "ensure_episode_start",
    "env_step",
    "fly",
    "run_trials",
]


@dataclass
class Flight:
    """One real episode of the policy (or the part of it before a callback stopped training).

    ``data`` holds its T transitions: ``x_t`` ``(T, D)``, ``u_t`` ``(T, U)``, ``x_{t+1}`` ``(T, D)`` (the
    terminal observation on the last step) and ``r_{t+1}`` ``(T,)``, the reward received on arriving there.
    """

    data: TransitionDataset
    done: bool
    terminated: bool
    stopped: bool  # a callback returned False
    wall_s: float

    @property
    def length(self) -> int:
        """T, the steps flown."""
        return len(self.data)

    @property
    def episode_return(self) -> float:
        """The sum of the env's rewards over the flight."""
        return float(self.data.rewards.sum())


class Step(NamedTuple):
    """What one real env step gives back."""

    obs: np.ndarray  # (D,) x_t
    next_obs: np.ndarray  # (D,) x_{t+1}, the terminal observation when the episode ended
    reward: float
    done: bool
    terminated: bool
    keep_going: bool  # False when a callback asked to stop


def ensure_episode_start(algo: PILCO) -> None:
    """Make the next step the first of an episode (reset if a random phase or a stop left one open)."""
    assert algo.env is not None and algo._last_episode_starts is not None
    if not bool(algo._last_episode_starts[0]):
        algo._last_obs = algo.env.reset()  # type: ignore[assignment]
        algo._last_episode_starts = np.ones((1,), dtype=bool)


def env_step(
    algo: PILCO,
    action: np.ndarray,
    callback: BaseCallback,
    phase: Literal["random", "trial"],
    episode_length: int,
) -> Step:
    """One real env step with SB3's bookkeeping (``spec/sb3_contract.md`` §1.5).

    Callbacks see ``phase`` (``"random"`` or ``"trial"``) and ``episode_length`` through ``self.locals``;
    ``episode_length`` is passed as the steps before this one and counts this step when ``on_step`` runs.
    """
    assert algo.env is not None and algo._last_obs is not None
    obs = np.asarray(algo._last_obs)[0].astype(np.float64)
    if bool(algo._last_episode_starts[0]):  # type: ignore[index]
        check_finite(obs, None, "at reset")
        algo.start_states = np.concatenate((algo.start_states, obs[None]), axis=0)
    new_obs, rewards, dones, infos = algo.env.step(action[None])
    algo.num_timesteps += algo.env.num_envs
    done = bool(dones[0])
    reward = float(rewards[0])
    last = infos[0]["terminal_observation"] if done else np.asarray(new_obs)[0]
    next_obs = np.asarray(last, dtype=np.float64)
    episode_length += 1
    check_finite(next_obs, reward, f"at step {episode_length} of an episode")
    callback.update_locals(locals())
    keep_going = bool(callback.on_step())
    algo._update_info_buffer(infos, dones)
    algo._last_obs = new_obs  # type: ignore[assignment]
    algo._last_episode_starts = dones
    terminated = done and not bool(infos[0].get("TimeLimit.truncated", False))
    if done:
        algo._episode_num += 1
    return Step(obs, next_obs, reward, done, terminated, keep_going)


class _Episode:
    """Steps of one episode, kept in lists and turned into a ``TransitionDataset`` once (O(T), not O(T²))."""

    def __init__(self) -> None:
        self.obs: list[np.ndarray] = []
        self.actions: list[np.ndarray] = []
        self.next_obs: list[np.ndarray] = []
        self.rewards: list[float] = []

    def __len__(self) -> int:
        return len(self.obs)

    def add(self, step: Step, action: np.ndarray) -> None:
        self.obs.append(step.obs)
        self.actions.append(np.asarray(action, dtype=np.float64))
        self.next_obs.append(step.next_obs)
        self.rewards.append(step.reward)

    def to_dataset(self, like: TransitionDataset) -> TransitionDataset:
        """The transitions, with the sizes and delta indices of ``like`` (episode id 0)."""
        out = TransitionDataset(like.state_dim, like.action_dim, delta_indices=like.delta_indices)
        if self.obs:
            out.append(np.array(self.obs), np.array(self.actions), np.array(self.next_obs), self.rewards)
        return out


def collect_random(algo: PILCO, callback: BaseCallback) -> bool:
    """Uniform random actions until the data set holds ``n_initial_transitions`` (reset after each crash).

    Each random episode is stored under its own episode id. :return: False if a callback asked to stop.
    """
    assert isinstance(algo.action_space, spaces.Box)
    ensure_episode_start(algo)
    callback.on_rollout_start()
    keep_going = True
    need = algo.n_initial_transitions - len(algo.dataset)
    episode, length, collected = _Episode(), 0, 0
    while collected < need and keep_going:
        action = np.asarray(algo.action_space.sample(), dtype=algo.action_space.dtype)
        step = env_step(algo, action, callback, "random", length)
        keep_going = step.keep_going
        episode.add(step, action)
        collected += 1
        length = 0 if step.done else length + 1
        if step.done or collected == need or not keep_going:
            algo.dataset.extend_episode(episode.to_dataset(algo.dataset))
            episode = _Episode()
    if keep_going:
        callback.on_rollout_end()
    return keep_going


def fly(algo: PILCO, callback: BaseCallback) -> Flight:
    """Fly the current (deterministic) policy for one episode: a trial.

    Calls ``on_rollout_start`` and ``on_step``; :func:`run_trials` calls ``on_rollout_end`` once the flight's
    data is stored.
    """
    assert isinstance(algo.action_space, spaces.Box)
    ensure_episode_start(algo)
    callback.on_rollout_start()
    start = time.perf_counter()
    episode = _Episode()
    step = None
    dtype = algo.action_space.dtype
    low, high = algo.action_space.low, algo.action_space.high
    algo.policy.set_training_mode(False)
    while step is None or not (step.done or not step.keep_going):
        current = torch.as_tensor(np.asarray(algo._last_obs)[0], dtype=DTYPE)
        with torch.no_grad():
            action = algo.policy(current).cpu().numpy()
        action = np.clip(action, low, high).astype(dtype)
        step = env_step(algo, action, callback, "trial", len(episode))
        episode.add(step, action)
    return Flight(
        data=episode.to_dataset(algo.dataset),
        done=step.done,
        terminated=step.terminated,
        stopped=not step.keep_going,
        wall_s=time.perf_counter() - start,
    )


def add_flight(algo: PILCO, flight: Flight, nlpd: np.ndarray | None) -> int:
    """Add at most ``ΔN_u`` transitions of the flight (first ones, or highest NLPD); return how many."""
    mode = algo.data_selection if nlpd is not None else "first"
    idx = select_transitions(flight.length, algo.max_new_transitions, mode=mode, nlpd=nlpd)
    algo.dataset.extend_episode(flight.data.select(idx))
    return len(idx)


def run_trials(algo: PILCO, callback: BaseCallback) -> tuple[Flight, np.ndarray | None, int, int]:
    """Fly the policy; re-fly while shorter than ``ΔN_l`` (at most ``max_reruns`` times); add the data.

    ``on_rollout_end`` follows each flight once its data is added and its ``flight_log`` entry written;
    the callback's ``locals`` then also hold ``flight``, ``accepted`` and ``n_flights``.

    :return: ``(accepted flight, its NLPD (T,) or None, flights flown, transitions added)``.
    """
    min_length = algo.min_trial_length if algo.min_trial_length is not None else algo.last_horizon
    n_flights = added = 0
    while True:
        flight = fly(algo, callback)
        algo.n_trials += 1
        n_flights += 1
        accepted = flight.length >= min_length or n_flights > algo.max_reruns or flight.stopped
        nlpd = flight_nlpd(algo, flight.data) if (accepted or algo.data_selection == "nlpd") else None
        if accepted or algo.keep_short_flights:
            added += add_flight(algo, flight, nlpd)
        algo.flight_log.append(flight_record(algo, flight, nlpd, accepted=accepted, rerun=n_flights - 1))
        if not flight.stopped:  # the flight's data is stored: end the rollout (SB3 skips it after a stop)
            callback.update_locals(locals())
            callback.on_rollout_end()
        if accepted:
            return flight, nlpd, n_flights, added

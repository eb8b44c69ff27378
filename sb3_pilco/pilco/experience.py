"""PILCO's real experience: SB3 step bookkeeping, random data, flights of the policy and their re-flights.

Every real env step goes through :func:`env_step` (``spec/sb3_contract.md`` §1.4, §1.5): ``num_timesteps``,
``callback.on_step``, the episode-info buffer and ``_last_obs`` are kept as SB3's own collectors keep them.
A *trial* is every flight of a learned policy, each ``ΔN_l`` re-flight included (report §4.3.3); random
episodes are not trials. What a flight adds to the data set is chosen by
:func:`~sb3_pilco.pilco.data_selection.select_transitions` (``ΔN_u``, report §4.3.3 and §4.4).

These functions fly and return what they flew; the loop (:class:`~sb3_pilco.pilco.pilco.PILCO`) stores it:
the data set, the start states, the trial count and the ``flight_log``. Only SB3's own step bookkeeping
(``num_timesteps``, ``_last_obs``, ``_last_episode_starts``, ``_episode_num``, ``_update_info_buffer``) is
written here, by :func:`env_step`, as SB3's collectors write it. Callbacks get ``on_step`` after every real
step from here, and ``on_rollout_start`` / ``on_rollout_end`` from the loop, ``on_rollout_end`` once the
rollout's data is stored.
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

if TYPE_CHECKING:
    from sb3_pilco.pilco.pilco import PILCO

__all__ = [
    "Flight",
    "RandomData",
    "Step",
    "collect_random",
    "ensure_episode_start",
    "env_step",
    "fly",
    "selected_transitions",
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

    @property
    def start(self) -> np.ndarray:
        """``(D,)`` its first observation, a start state (every flight begins an episode)."""
        return self.data.observations[0]


@dataclass
class RandomData:
    """The random episodes of one random-data phase; each one starts an episode.

    ``episodes`` are in order, the last one cut short when the data set was full or a callback stopped.
    """

    episodes: list[TransitionDataset]
    keep_going: bool  # False when a callback asked to stop

    @property
    def starts(self) -> np.ndarray:
        """``(K, D)`` the first observation of each episode."""
        return np.array([episode.observations[0] for episode in self.episodes])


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


def collect_random(algo: PILCO, callback: BaseCallback) -> RandomData:
    """Uniform random actions until ``n_initial_transitions`` are collected (reset after each crash).

    The phase starts at an episode start (:func:`ensure_episode_start`); each episode is one entry of the
    result, to be stored under its own episode id.
    """
    assert isinstance(algo.action_space, spaces.Box)
    keep_going = True
    need = algo.n_initial_transitions - len(algo.dataset)
    episodes: list[TransitionDataset] = []
    episode, length, collected = _Episode(), 0, 0
    while collected < need and keep_going:
        action = np.asarray(algo.action_space.sample(), dtype=algo.action_space.dtype)
        step = env_step(algo, action, callback, "random", length)
        keep_going = step.keep_going
        episode.add(step, action)
        collected += 1
        length = 0 if step.done else length + 1
        if step.done or collected == need or not keep_going:
            episodes.append(episode.to_dataset(algo.dataset))
            episode = _Episode()
    return RandomData(episodes, keep_going)


def fly(algo: PILCO, callback: BaseCallback) -> Flight:
    """Fly the current (deterministic) policy for one episode, from an episode start: a trial.

    The caller resets first (:func:`ensure_episode_start`) and calls ``on_rollout_start``; ``on_step`` runs
    after every step.
    """
    assert isinstance(algo.action_space, spaces.Box)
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


def selected_transitions(algo: PILCO, flight: Flight, nlpd: np.ndarray | None) -> TransitionDataset:
    """The at most ``ΔN_u`` transitions of the flight to add: the first ones, or those of highest NLPD."""
    mode = algo.data_selection if nlpd is not None else "first"
    idx = select_transitions(flight.length, algo.max_new_transitions, mode=mode, nlpd=nlpd)
    return flight.data.select(idx)

"""Transition data set of PILCO: stores real transitions and builds raw inputs and delta targets.

Each row i is one transition ``(x_i, u_i) → x'_i`` with the reward ``r_i`` received on arriving in ``x'_i``
(``pmediano/helicopterRL``: the reward model pairs row t+1 obs with row t+1 reward;
``spec/pilco_math.md`` §7),
and the id of the episode it came from. The raw inputs are ``[x, u]`` (``N x (D + U)``), without the sin/cos
of angle entries: PILCO's dynamics GP trains on :meth:`sb3_pilco.pilco.PILCO.gp_training_data`, which
augments them. Targets are ``x' − x`` for the delta indices (MATLAB's ``difi``, ``base/trainDynModel.m``)
and ``x'`` elsewhere, so with the default (all indices) the GP's zero prior mean says "stay where you are".
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from sb3_pilco.common.numerics import DTYPE

_KEYS = ("observations", "actions", "next_observations", "rewards", "episode_ids", "delta_indices")


def _as_array(value: Any, name: str, shape: tuple[int | None, ...]) -> np.ndarray:
    """Finite float64 copy of ``value`` with the given shape (None = any length), or ``ValueError``."""
    try:
        array = np.array(value.detach().cpu() if torch.is_tensor(value) else value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be a numeric array, got {type(value).__name__}") from err
    if array.ndim != len(shape) or any(
        want is not None and have != want for have, want in zip(array.shape, shape, strict=True)
    ):
        expected = (
            "(" + ", ".join("N" if s is None else str(s) for s in shape) + (",)" if len(shape) == 1 else ")")
        )
        raise ValueError(f"{name} must have shape {expected}, got {array.shape}")
    bad = ~np.isfinite(array)
    if bad.any():
        rows = np.flatnonzero(bad.reshape(array.shape[0], -1).any(axis=1))[:5].tolist()
        raise ValueError(f"{name} contains NaN or inf (first bad rows: {rows}); drop or repair those rows")
    return array


class TransitionDataset:
    """Real transitions for training the dynamics GP and the reward model.

    :param state_dim: D, the observation size.
    :param action_dim: U, the action size.
    :param delta_indices: state indices learnt as differences ``x' − x`` (a ``StateLayout``'s delta
        indices); default all of them. The others are learnt as ``x'``.
    :raises ValueError: non-positive sizes, or delta indices out of range or repeated.
    """

    def __init__(
        self, state_dim: int, action_dim: int, *, delta_indices: Sequence[int] | None = None
    ) -> None:
        if int(state_dim) < 1 or int(action_dim) < 1:
            raise ValueError(f"state_dim and action_dim must be >= 1, got {state_dim}, {action_dim}")
        self._state_dim = int(state_dim)
        self._action_dim = int(action_dim)
        indices = (
            tuple(range(self._state_dim)) if delta_indices is None else tuple(int(i) for i in delta_indices)
        )
        if len(set(indices)) != len(indices) or any(not 0 <= i < self._state_dim for i in indices):
            raise ValueError(
                f"delta_indices must be distinct indices in [0, {self._state_dim}), got {indices}"
            )
        self._delta_indices = tuple(sorted(indices))
        self._obs = np.zeros((0, self._state_dim))
        self._act = np.zeros((0, self._action_dim))
        self._next = np.zeros((0, self._state_dim))
        self._rew = np.zeros(0)
        self._ep = np.zeros(0, dtype=np.int64)

    # ------------------------------------------------------------------ sizes
    def __len__(self) -> int:
        return int(self._obs.shape[0])

    @property
    def state_dim(self) -> int:
        """D."""
        return self._state_dim

    @property
    def action_dim(self) -> int:
        """U."""
        return self._action_dim

    @property
    def input_dim(self) -> int:
        """D + U, the size of the raw inputs ``[x, u]`` (a GP on trig-augmented inputs has more)."""
        return self._state_dim + self._action_dim

    @property
    def delta_indices(self) -> tuple[int, ...]:
        """State indices learnt as differences (sorted)."""
        return self._delta_indices

    @property
    def num_episodes(self) -> int:
        """Number of distinct episode ids."""
        return int(np.unique(self._ep).size)

    # ------------------------------------------------------------------ stored arrays (copies)
    @property
    def observations(self) -> np.ndarray:
        """``N x D`` states x_i."""
        return self._obs.copy()

    @property
    def actions(self) -> np.ndarray:
        """``N x U`` actions u_i."""
        return self._act.copy()

    @property
    def next_observations(self) -> np.ndarray:
        """``N x D`` next states x'_i."""
        return self._next.copy()

    @property
    def rewards(self) -> np.ndarray:
        """``N`` rewards received on arriving in x'_i."""
        return self._rew.copy()

    @property
    def episode_ids(self) -> np.ndarray:
        """``N`` episode id of each transition (int64)."""
        return self._ep.copy()

    # ------------------------------------------------------------------ adding data
    def append(
        self,
        observations: Any,
        actions: Any,
        next_observations: Any,
        rewards: Any,
        *,
        episode_id: int | None = None,
    ) -> int:
        """Append T transitions of one episode.

        :param observations: ``T x D`` states.
        :param actions: ``T x U`` actions.
        :param next_observations: ``T x D`` next states.
        :param rewards: ``T`` rewards received on arriving in the next states.
        :param episode_id: id to store (default: one more than the largest so far, 0 for the first).
        :return: the episode id used.
        :raises ValueError: wrong shapes, mismatched lengths or NaN/inf.
        """
        obs = _as_array(observations, "observations", (None, self._state_dim))
        length = obs.shape[0]
        act = _as_array(actions, "actions", (length, self._action_dim))
        nxt = _as_array(next_observations, "next_observations", (length, self._state_dim))
        rew = _as_array(rewards, "rewards", (length,))
        eid = (int(self._ep.max()) + 1 if self._ep.size else 0) if episode_id is None else int(episode_id)
        self._obs = np.concatenate([self._obs, obs])
        self._act = np.concatenate([self._act, act])
        self._next = np.concatenate([self._next, nxt])
        self._rew = np.concatenate([self._rew, rew])
        self._ep = np.concatenate([self._ep, np.full(length, eid, dtype=np.int64)])
        return eid

    def add_episode(
        self, observations: Any, actions: Any, rewards: Any, *, episode_id: int | None = None
    ) -> int:
        """Append an episode given as a trajectory.

        :param observations: ``(T + 1) x D`` states x_0..x_T.
        :param actions: ``T x U`` actions u_0..u_{T−1}.
        :param rewards: ``T`` rewards r_1..r_T (received on arriving in x_1..x_T).
        :param episode_id: id to store (default: next free id).
        :return: the episode id used.
        """
        obs = _as_array(observations, "observations", (None, self._state_dim))
        if obs.shape[0] < 2:
            raise ValueError(f"an episode needs at least 2 observations (T + 1), got {obs.shape[0]}")
        return self.append(obs[:-1], actions, obs[1:], rewards, episode_id=episode_id)

    def extend(self, other: TransitionDataset) -> None:
        """Append all transitions of another data set with the same sizes and delta indices (ids kept)."""
        self._check_compatible(other)
        self._obs = np.concatenate([self._obs, other._obs])
        self._act = np.concatenate([self._act, other._act])
        self._next = np.concatenate([self._next, other._next])
        self._rew = np.concatenate([self._rew, other._rew])
        self._ep = np.concatenate([self._ep, other._ep])

    def extend_episode(self, other: TransitionDataset) -> int:
        """Append all transitions of ``other`` (same sizes and delta indices) as one new episode.

        :return: the episode id given to them (one more than the largest so far, 0 for the first).
        """
        self._check_compatible(other)
        return self.append(other._obs, other._act, other._next, other._rew)

    def _check_compatible(self, other: TransitionDataset) -> None:
        mine = (self._state_dim, self._action_dim, self._delta_indices)
        theirs = (other._state_dim, other._action_dim, other._delta_indices)
        if mine != theirs:
            raise ValueError(f"data sets differ in (D, U, delta_indices): {mine} vs {theirs}")

    # ------------------------------------------------------------------ selection
    def select(self, indices: Any) -> TransitionDataset:
        """A new data set with the rows ``indices`` (in that order; a boolean mask is also accepted).

        :param indices: integer indices in ``[−N, N)`` or an ``N`` boolean mask.
        :raises ValueError: indices out of range or a mask of the wrong length.
        """
        index = np.asarray(indices)
        if index.dtype == bool:
            if index.shape != (len(self),):
                raise ValueError(f"a boolean mask must have shape ({len(self)},), got {index.shape}")
            index = np.flatnonzero(index)
        elif index.size == 0:
            index = np.zeros(0, dtype=np.int64)
        elif not np.issubdtype(index.dtype, np.integer) or index.ndim != 1:
            raise ValueError(
                f"indices must be a 1-D integer array or boolean mask, got {index.dtype} {index.shape}"
            )
        elif index.size and (index.max() >= len(self) or index.min() < -len(self)):
            raise ValueError(f"indices out of range for a data set of {len(self)} transitions")
        out = TransitionDataset(self._state_dim, self._action_dim, delta_indices=self._delta_indices)
        out._obs, out._act, out._next = self._obs[index], self._act[index], self._next[index]
        out._rew, out._ep = self._rew[index], self._ep[index]
        return out

    def episode_indices(self, episode_id: int) -> np.ndarray:
        """Row indices of one episode, in order."""
        return np.flatnonzero(self._ep == int(episode_id))

    # ------------------------------------------------------------------ GP data
    def raw_inputs(self) -> torch.Tensor:
        """``N x (D + U)`` float64 raw inputs ``[x, u]`` (no sin/cos of angle entries)."""
        return torch.as_tensor(np.concatenate([self._obs, self._act], axis=1), dtype=DTYPE)

    def targets(self) -> torch.Tensor:
        """``N x D`` float64 GP targets: ``x' − x`` on the delta indices, ``x'`` elsewhere."""
        out = self._next.copy()
        idx = list(self._delta_indices)
        out[:, idx] -= self._obs[:, idx]
        return torch.as_tensor(out, dtype=DTYPE)

    def raw_training_data(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(raw inputs [x, u] (N, D + U), targets (N, D))``: training data of a GP on the raw state.

        No angle entry is trig-augmented; PILCO's own dynamics GP trains on
        :meth:`sb3_pilco.pilco.PILCO.gp_training_data` instead.
        """
        return self.raw_inputs(), self.targets()

    def next_state(self, state: Any, target: Any) -> torch.Tensor:
        """Invert the target construction: ``x' = x + Δ`` on the delta indices, ``x' = y`` elsewhere.

        :param state: ``B x D`` states.
        :param target: ``B x D`` GP targets (or predictions of them).
        :return: ``B x D`` next states.
        """
        x = torch.as_tensor(state, dtype=DTYPE)
        y = torch.as_tensor(target, dtype=DTYPE)
        out = y.clone()
        idx = list(self._delta_indices)
        out[..., idx] = x[..., idx] + y[..., idx]
        return out

    def reward_data(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(next_observations (N, D), rewards (N,))`` for :class:`~sb3_pilco.models.RewardModel`."""
        return torch.as_tensor(self._next, dtype=DTYPE), torch.as_tensor(self._rew, dtype=DTYPE)

    # ------------------------------------------------------------------ save / load
    def to_dict(self) -> dict[str, np.ndarray]:
        """Plain numpy arrays (``np.savez``-ready); :meth:`from_dict` inverts it exactly."""
        return {
            "observations": self._obs.copy(),
            "actions": self._act.copy(),
            "next_observations": self._next.copy(),
            "rewards": self._rew.copy(),
            "episode_ids": self._ep.copy(),
            "delta_indices": np.asarray(self._delta_indices, dtype=np.int64),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TransitionDataset:
        """Rebuild a data set from :meth:`to_dict` output (e.g. an ``np.load`` of it).

        :param data: mapping with the keys of :meth:`to_dict`.
        :raises ValueError: a missing key, wrong shapes or NaN/inf.
        """
        missing = [key for key in _KEYS if key not in data]
        if missing:
            raise ValueError(f"cannot rebuild a TransitionDataset: missing key(s) {missing}")
        obs = _as_array(data["observations"], "observations", (None, None))
        length, state_dim = obs.shape
        act = _as_array(data["actions"], "actions", (length, None))
        out = cls(
            state_dim, act.shape[1], delta_indices=np.asarray(data["delta_indices"]).reshape(-1).tolist()
        )
        nxt = _as_array(data["next_observations"], "next_observations", (length, state_dim))
        rew = _as_array(data["rewards"], "rewards", (length,))
        episode_ids = np.asarray(data["episode_ids"])
        if episode_ids.shape != (length,) or not np.issubdtype(episode_ids.dtype, np.integer):
            raise ValueError(
                f"episode_ids must be an integer array of shape ({length},), "
                f"got {episode_ids.dtype} {episode_ids.shape}"
            )
        out._obs, out._act, out._next, out._rew = obs, act, nxt, rew
        out._ep = episode_ids.astype(np.int64)
        return out

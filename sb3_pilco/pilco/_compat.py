"""Loading PILCO zips written before the data set became a ``TransitionDataset`` (sb3_pilco < 0.2).

Those zips hold four numpy arrays (``data_obs``, ``data_actions``, ``data_next_obs``, ``data_rewards``) and
the model-fit bookkeeping ``_gp_n_train``, ``_gp_kind``, ``_gp_targets``, ``_reward_n_train`` and
``_reward_targets``. :func:`upgrade_saved_state` turns them into ``dataset`` and ``_fit_state`` in place, so
an old model loads, predicts and keeps learning.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from sb3_pilco.models.data import TransitionDataset

if TYPE_CHECKING:
    from sb3_pilco.pilco.pilco import PILCO

__all__ = ["upgrade_saved_state"]

_LEGACY = ("data_obs", "data_actions", "data_next_obs", "data_rewards")


def upgrade_saved_state(algo: PILCO) -> None:
    """Convert the legacy attributes of a loaded zip (no-op for current zips)."""
    state = algo.__dict__
    if "data_obs" not in state:
        return
    obs, actions, next_obs, rewards = (np.asarray(state.pop(name), dtype=np.float64) for name in _LEGACY)
    dataset = TransitionDataset(obs.shape[1], actions.shape[1])
    if len(obs):
        dataset.append(obs, actions, next_obs, rewards)
    algo.dataset = dataset
    n_train = int(state.pop("_gp_n_train", 0))
    kind = state.pop("_gp_kind", "exact")
    targets = state.pop("_gp_targets", None)
    reward_targets = state.pop("_reward_targets", None)
    state.pop("_reward_n_train", None)
    state.pop("_known_cost", None)
    state.pop("_last_prediction", None)
    algo._fit_state = None
    if n_train > 0 and targets is not None:
        algo._fit_state = {"n_train": n_train, "sparse": kind == "sparse", "targets": np.asarray(targets)}
        if reward_targets is not None:
            algo._fit_state["reward_targets"] = np.asarray(reward_targets)
    state.setdefault("flight_log", [])
    state.setdefault("_phase_seconds", {"model_fit_s": 0.0, "policy_opt_s": 0.0, "policy_opt_evals": 0.0})

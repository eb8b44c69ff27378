"""PILCO models and arguments of older versions: zips and the deprecated names they use.

* Zips written before the data set became a ``TransitionDataset`` (sb3_pilco < 0.2) hold four numpy arrays
  (``data_obs``, ``data_actions``, ``data_next_obs``, ``data_rewards``) and the model-fit bookkeeping
  ``_gp_n_train``, ``_gp_kind``, ``_gp_targets``, ``_reward_n_train`` and ``_reward_targets``.
* Zips written before ``gradient_checkpointing`` was named so hold the attribute ``checkpoint``.
* Zips written before the setting ``rbf_centres`` existed do not hold it; their code drew the RBF centres
  from the start distribution, ``rbf_centres="start"``.

:func:`upgrade_saved_state` turns the first two into the current attributes in place, and
:func:`default_added_settings` gives the third its old value, so an old model loads, predicts and keeps
learning as it did. :func:`resolve_gradient_checkpointing` accepts the old argument
``checkpoint=`` of the constructor and of :meth:`PILCO.predict_trajectory` with a ``DeprecationWarning``.
"""

from __future__ import annotations

import warnings
from collections.abc import Collection
from typing import TYPE_CHECKING, Any

import numpy as np

from sb3_pilco.models.data import TransitionDataset

if TYPE_CHECKING:
    from sb3_pilco.pilco.pilco import PILCO

__all__ = ["default_added_settings", "resolve_gradient_checkpointing", "upgrade_saved_state"]

_LEGACY = ("data_obs", "data_actions", "data_next_obs", "data_rewards")
#: Old attribute name → current one (a zip's attributes are renamed, their values kept).
_RENAMED = {"checkpoint": "gradient_checkpointing"}
#: Settings added after zips were written → the value that does what the code that wrote such a zip did.
_ADDED = {"rbf_centres": "start", "policy_opt_stall": None, "policy_opt_precondition": False}


def resolve_gradient_checkpointing(
    gradient_checkpointing: bool | None, checkpoint: bool | None, *, where: str = "PILCO"
) -> bool:
    """A ``gradient_checkpointing`` argument, given as such or by its old name ``checkpoint``.

    :param gradient_checkpointing: the setting (None: not given, i.e. off).
    :param checkpoint: its deprecated name (None: not given); a ``DeprecationWarning`` when given.
    :param where: the call that took them, for the messages (``"PILCO"``, ``"PILCO.predict_trajectory"``).
    :raises ValueError: when both are given.
    """
    if checkpoint is None:
        return bool(gradient_checkpointing)
    if gradient_checkpointing is not None:
        raise ValueError(
            f"{where} got both gradient_checkpointing and checkpoint, the deprecated name of the same "
            "setting; pass gradient_checkpointing only"
        )
    warnings.warn(
        f"{where}(checkpoint=...) is deprecated: pass gradient_checkpointing=... (the same setting; saving "
        "the model after every trial is the CheckpointEveryTrial callback)",
        DeprecationWarning,
        stacklevel=3,
    )
    return bool(checkpoint)


def default_added_settings(algo: PILCO, saved: Collection[str]) -> None:
    """Set each setting of :data:`_ADDED` that a loaded zip does not hold to its old behaviour's value.

    A model loads with the constructor's defaults, which for a setting added later may differ from what the
    code that wrote the zip did (a model saved before its first policy optimisation would initialise its RBF
    centres differently when it goes on learning).

    :param algo: the loaded model.
    :param saved: the names of the attributes in the zip's ``data`` part.
    """
    for name, value in _ADDED.items():
        if name not in saved:
            setattr(algo, name, value)


def upgrade_saved_state(algo: PILCO) -> None:
    """Convert the legacy attributes of a loaded zip (no-op for current zips)."""
    state = algo.__dict__
    _rename_attributes(state)
    state.pop("_phase_seconds", None)  # older zips kept the last iteration's times on the model
    if "data_obs" in state:
        _upgrade_data_arrays(algo)


def _rename_attributes(state: dict[str, Any]) -> None:
    """Move each attribute of :data:`_RENAMED` to its current name (the zip's value replaces the default)."""
    for old, new in _RENAMED.items():
        if old in state:
            state[new] = state.pop(old)


def _upgrade_data_arrays(algo: PILCO) -> None:
    """The four legacy data arrays and ``_gp_*`` bookkeeping → ``dataset`` and ``_fit_state``."""
    state = algo.__dict__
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

"""Checks of PILCO's spaces, settings and env outputs: a ``ValueError`` that names the problem and the fix."""

from __future__ import annotations

import numbers
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.preprocessing import is_image_space

__all__ = [
    "check_angle_indices",
    "check_delta_indices",
    "check_env",
    "check_finite",
    "check_observation",
    "check_settings",
    "check_spaces",
    "check_start_components",
]

_POSITIVE = (
    "n_initial_transitions",
    "horizon",
    "max_horizon",
    "max_new_transitions",
    "gp_train_iters",
    "policy_opt_iters",
    "n_inducing",
)
_NON_NEGATIVE = ("horizon_increment", "max_reruns", "policy_restarts")
_CHOICES = {
    "data_selection": ("first", "nlpd"),
    "cost_transform": ("pessimistic", "optimistic"),
    "policy_opt_precondition": (True, False),
    "rbf_centres": ("data", "start"),
}


def check_spaces(observation_space: spaces.Space, action_space: spaces.Space) -> None:
    """Reject what PILCO cannot model: non-Box, image or multi-dimensional observations, unbounded actions."""
    if not isinstance(observation_space, spaces.Box):
        raise ValueError(
            f"PILCO needs a Box observation space (a real-valued state vector); got {observation_space}. "
            "Discrete, Dict, Tuple and other observation spaces are not supported: the GP models continuous "
            "states."
        )
    if is_image_space(observation_space, check_channels=False) or len(observation_space.shape) > 1:
        kind = "image" if is_image_space(observation_space, check_channels=False) else "multi-dimensional"
        raise ValueError(
            f"PILCO does not support {kind} observations (observation space {observation_space}): its GP "
            "dynamics model needs a low-dimensional flat state vector. Use a state-based observation, or "
            "flatten it with gymnasium.wrappers.FlattenObservation if it is a small array."
        )
    if len(observation_space.shape) != 1 or observation_space.shape[0] < 1:
        raise ValueError(
            f"PILCO needs a 1-D observation space with at least one entry, got {observation_space}"
        )
    if not isinstance(action_space, spaces.Box):
        raise ValueError(
            f"PILCO needs a continuous Box action space; got {action_space}. Discrete and other action "
            "spaces are not supported (the policy is a smooth squashed controller)."
        )
    if len(action_space.shape) != 1:
        raise ValueError(f"PILCO needs a 1-D Box action space, got shape {action_space.shape}")
    if not (np.all(np.isfinite(action_space.low)) and np.all(np.isfinite(action_space.high))):
        raise ValueError(
            f"PILCO squashes its actions into the action bounds, so the action space must be bounded; got "
            f"low={action_space.low}, high={action_space.high}. Wrap the env so that its action space has "
            "finite bounds (e.g. gymnasium.wrappers.RescaleAction on a bounded space, or a custom "
            "ActionWrapper)."
        )


def check_env(env: Any) -> None:
    """One env (a gymnasium env or a 1-env VecEnv) with spaces PILCO can model, or a ``ValueError``."""
    num_envs = getattr(env, "num_envs", 1)
    if isinstance(num_envs, int) and num_envs != 1:
        raise ValueError(
            f"PILCO learns from one environment, but the VecEnv has {num_envs} envs. Pass a single "
            "gymnasium env or a VecEnv with num_envs=1."
        )
    check_spaces(env.observation_space, env.action_space)


def check_settings(s: Mapping[str, Any]) -> None:
    """Validate the constructor settings ``s`` (a mapping of parameter name to value)."""
    for name in _POSITIVE:
        if int(s[name]) < 1:
            raise ValueError(f"{name} must be >= 1, got {s[name]}")
    for name in _NON_NEGATIVE:
        if int(s[name]) < 0:
            raise ValueError(f"{name} must be >= 0, got {s[name]}")
    for name, allowed in _CHOICES.items():
        if s[name] not in allowed:
            raise ValueError(f"{name} must be one of {allowed}, got {s[name]!r}")
    if s["max_horizon"] < s["horizon"]:
        raise ValueError(f"max_horizon ({s['max_horizon']}) must be >= horizon ({s['horizon']})")
    if s["min_trial_length"] is not None and int(s["min_trial_length"]) < 1:
        raise ValueError(f"min_trial_length must be None or >= 1, got {s['min_trial_length']}")
    threshold = s["sparse_threshold"]
    if not (threshold is None or threshold == "auto") and (
        isinstance(threshold, (str, bool)) or int(threshold) < 1
    ):
        raise ValueError(f"sparse_threshold must be None, 'auto' or an int >= 1, got {threshold!r}")
    cost = s["cost"]
    if (isinstance(cost, str) and cost not in ("reward_model", "saturating")) or not (
        isinstance(cost, str) or callable(cost)
    ):
        raise ValueError(f"cost must be 'reward_model', 'saturating' or a callable cost block, got {cost!r}")
    if not s["reward_scale"] > 0:
        raise ValueError(f"reward_scale (r0) must be > 0, got {s['reward_scale']}")
    if not s["start_var_floor"] > 0:
        raise ValueError(f"start_var_floor must be > 0, got {s['start_var_floor']}")


def check_stall(stall: Any) -> tuple[int, float] | None:
    """``policy_opt_stall``: None, or ``(evals, rtol)``: an integer ``evals >= 1``, a finite ``rtol >= 0``.

    :raises ValueError: naming the setting, for anything else.
    """
    if stall is None:
        return None
    message = (
        f"policy_opt_stall must be None or (evals, rtol), an int >= 1 and a finite float >= 0, got {stall!r}"
    )
    if isinstance(stall, str | bytes) or not isinstance(stall, Sequence) or len(stall) != 2:
        raise ValueError(message)
    evals, rtol = stall
    if isinstance(evals, bool) or not isinstance(evals, numbers.Integral) or int(evals) < 1:
        raise ValueError(message)
    if isinstance(rtol, bool) or not isinstance(rtol, numbers.Real) or not (0.0 <= float(rtol) < np.inf):
        raise ValueError(message)
    return int(evals), float(rtol)


def check_finite(obs: np.ndarray, reward: float | None, where: str) -> None:
    """A ``ValueError`` if the env returned a NaN/inf observation or reward (``where`` says when)."""
    if not np.all(np.isfinite(obs)):
        raise ValueError(
            f"The environment returned a non-finite observation (NaN or inf) {where}: {np.asarray(obs)}. "
            "PILCO's GP cannot learn from it; fix the environment or clip its observations."
        )
    if reward is not None and not np.isfinite(reward):
        raise ValueError(
            f"The environment returned a non-finite reward ({reward}) {where}. PILCO's reward model and "
            "cost need finite rewards; fix the environment or clip its reward."
        )


def check_observation(observation: Any) -> np.ndarray:
    """``observation`` for ``predict`` as a float64 array, or an error naming the problem (before SB3 checks).

    Real numbers of any dtype or container pass (SB3 then checks the shape); a dict, strings (even numeric
    ones), complex numbers, None, ragged nestings, integers beyond float64 and NaN/inf do not: they would
    become a NaN action or fail inside numpy or torch with a message that does not name the observation.

    :raises TypeError: for a dict or entries that are not real numbers.
    :raises ValueError: for a ragged nesting, a value too large for float64, or a NaN/inf entry.
    """
    if isinstance(observation, Mapping):
        raise TypeError("PILCO policies take a flat Box observation, not a dict")
    try:
        raw = np.asarray(observation)
    except (TypeError, ValueError, OverflowError) as e:
        raise ValueError(f"the observation must be an array of real numbers, got {observation!r}") from e
    if raw.dtype.kind == "O":
        if not all(isinstance(v, numbers.Real | np.bool_) for v in raw.flat):
            raise TypeError(f"the observation must hold real numbers, got {observation!r}")
    elif raw.dtype.kind not in "biuf":
        raise TypeError(f"the observation must hold real numbers, got dtype {raw.dtype} ({observation!r})")
    try:
        values = np.array(raw, dtype=np.float64)
    except OverflowError as e:
        raise ValueError(f"the observation has a value too large for float64: {observation!r}") from e
    if not np.all(np.isfinite(values)):
        raise ValueError(f"the observation must be finite (NaN and inf are not allowed), got {values}")
    return values


def check_angle_indices(angle_indices: Sequence[int], state_dim: int) -> tuple[int, ...]:
    """The angle entries as a tuple of ints, or a ``ValueError`` if one is outside ``[0, state_dim)``."""
    result = tuple(int(i) for i in angle_indices)
    bad = [i for i in result if not 0 <= i < state_dim]
    if bad:
        raise ValueError(f"angle_indices {bad} are outside the observation (size {state_dim})")
    return result


def check_delta_indices(layout: Any, state_dim: int) -> tuple[int, ...] | None:
    """The delta indices of an env's ``observation_layout`` (None without a layout: all entries).

    :raises ValueError: a layout for another observation size (a wrapper changed the observation), or one
        that learns some entries as absolute values: PILCO's moment-matched prediction
        (:func:`~sb3_pilco.moment_matching.propagate`) adds the GP output to every state entry.
    """
    if layout is None or getattr(layout, "delta_indices", None) is None:
        return None
    names = getattr(layout, "names", None)
    if names is not None and len(names) != state_dim:
        raise ValueError(
            f"the env's observation_layout describes {len(names)} entries but the observation has "
            f"{state_dim}; a wrapper changed the observation: update env.unwrapped.observation_layout"
        )
    indices = tuple(sorted(int(i) for i in layout.delta_indices))
    if indices != tuple(range(state_dim)):
        raise ValueError(
            f"observation_layout.delta_indices is {indices}, but PILCO learns every state entry as a "
            f"difference x' - x (its prediction adds the GP output to the whole state); use all {state_dim}"
        )
    return indices


def check_start_components(value: Any) -> int | str:
    """``start_components``: ``"auto"`` or an int ≥ 1 (the most start Gaussians planning may use)."""
    if isinstance(value, str) and value == "auto":
        return value
    if isinstance(value, numbers.Integral) and not isinstance(value, bool) and int(value) >= 1:
        return int(value)
    raise ValueError(
        'start_components must be "auto" or an int >= 1 (the most start Gaussians to plan from), '
        f"got {value!r}"
    )

"""Validators for the env options and actions: each raises an error naming the input and what is allowed."""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["as_real_array", "check_bool", "check_choice", "check_positive_int"]

_REAL_KINDS = frozenset("biuf")  # bool, signed and unsigned integers, floats: what Box(float64) can hold
_FLOAT64 = np.dtype(np.float64)


def as_real_array(value: Any, shape: tuple[int, ...], name: str = "action") -> np.ndarray:
    """``value`` as a new float64 array of ``shape``, or an error that names ``name`` and the problem.

    Real numbers of any dtype or container (array, list, tuple, object array of Python numbers) are accepted;
    strings (even numeric ones), complex numbers, None, dicts, ragged nestings and integers beyond float64
    raise: numpy would parse, truncate or fail on them with a message that does not name the input. Finiteness
    is left to the caller (NaN and inf are real float64 values).

    :param value: the input.
    :param shape: the shape it must have.
    :param name: what it is, for the messages.
    :raises TypeError: for entries that are not real numbers.
    :raises ValueError: for a ragged nesting, a wrong shape, or an integer too large for float64.
    """
    if type(value) is np.ndarray and value.shape == shape:  # the common cases, fast (a copy)
        if value.dtype is _FLOAT64:
            return value.copy()
        if value.dtype.kind in _REAL_KINDS:
            return value.astype(np.float64)
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError, OverflowError) as e:  # ragged lists, ...
        raise ValueError(f"{name} must be an array of real numbers of shape {shape}, got {value!r}") from e
    kind = raw.dtype.kind
    if kind == "O":
        if not all(isinstance(v, numbers.Real | np.bool_) for v in raw.flat):
            raise TypeError(f"{name} must hold real numbers, got {value!r}")
    elif kind not in _REAL_KINDS:
        raise TypeError(f"{name} must hold real numbers, got dtype {raw.dtype} ({value!r})")
    if raw.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {raw.shape}")
    try:
        return np.array(raw, dtype=np.float64)
    except OverflowError as e:  # Python ints beyond the float64 range
        raise ValueError(f"{name} has a value too large for float64: {value!r}") from e


def check_choice(name: str, value: Any, allowed: Sequence[Any]) -> Any:
    """Return ``value`` if it is one of ``allowed``.

    :param name: option name, for the message.
    :param value: the value given.
    :param allowed: the allowed values.
    :raises ValueError: naming the option and the allowed values.
    """
    try:
        ok = value in allowed
    except TypeError as e:  # e.g. an unhashable or array-valued input
        raise ValueError(f"{name} must be one of {list(allowed)}, got {value!r}") from e
    if not ok:
        raise ValueError(f"{name} must be one of {list(allowed)}, got {value!r}")
    return value


def check_bool(name: str, value: Any) -> bool:
    """Return ``value`` as a bool if it is ``True`` or ``False`` (Python or numpy).

    :param name: option name, for the message.
    :param value: the value given.
    :raises ValueError: if it is not a boolean.
    """
    if not isinstance(value, bool | np.bool_):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def check_positive_int(name: str, value: Any) -> int:
    """Return ``value`` as an int if it is a positive integer.

    :param name: option name, for the message.
    :param value: the value given.
    :raises ValueError: if it is not an integer ≥ 1.
    """
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or int(value) < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)

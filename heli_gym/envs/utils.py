"""Validators for the env options: each raises ``ValueError`` naming the option and its allowed values."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["check_bool", "check_choice", "check_positive_int"]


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

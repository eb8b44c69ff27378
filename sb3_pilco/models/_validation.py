"""Input checks shared by the GP models: exact, sparse and reward (private helpers, no classes)."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import torch

from sb3_pilco.common.numerics import DTYPE
from sb3_pilco.common.warnings import PILCOInputWarning


def as_float64_matrix(value: Any, name: str, *, columns: int | None = None) -> torch.Tensor:
    """Return ``value`` as a finite float64 ``N x C`` tensor (a fresh copy), or raise ``ValueError``.

    :param value: array-like ``N x C``.
    :param name: name used in the error message.
    :param columns: required ``C`` (None: any).
    :return: ``N x C`` float64 tensor, detached and owned by the caller.
    """
    try:
        tensor = torch.as_tensor(np.asarray(value) if not torch.is_tensor(value) else value)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be a numeric array, got {type(value).__name__}") from err
    if tensor.ndim != 2:
        raise ValueError(f"{name} must have shape (N, C), got shape {tuple(tensor.shape)}")
    if columns is not None and tensor.shape[1] != columns:
        raise ValueError(f"{name} must have {columns} columns, got shape {tuple(tensor.shape)}")
    if not (tensor.is_floating_point() or tensor.dtype in (torch.int32, torch.int64)):
        raise ValueError(f"{name} must be real-valued, got dtype {tensor.dtype}")
    tensor = tensor.detach().to(DTYPE).clone()
    bad = ~torch.isfinite(tensor)
    if bool(bad.any()):
        rows = torch.nonzero(bad.any(dim=1)).flatten()[:5].tolist()
        raise ValueError(f"{name} contains NaN or inf (first bad rows: {rows}); drop or repair those rows")
    return tensor


def validate_training_data(
    train_x: Any, train_y: Any, *, input_dim: int | None = None, num_outputs: int | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Check a GP training set and return float64 copies.

    :param train_x: ``N x F`` inputs.
    :param train_y: ``N x E`` targets.
    :param input_dim: required ``F`` (None: any).
    :param num_outputs: required ``E`` (None: any).
    :return: ``(x (N, F), y (N, E))`` float64 tensors.
    :raises ValueError: wrong shapes, fewer than 2 rows, or non-finite values.
    """
    x = as_float64_matrix(train_x, "train_x", columns=input_dim)
    y = as_float64_matrix(train_y, "train_y", columns=num_outputs)
    if x.shape[0] != y.shape[0]:
        raise ValueError(f"train_x has {x.shape[0]} rows but train_y has {y.shape[0]}; they must match")
    if x.shape[0] < 2:
        raise ValueError(f"a GP needs at least 2 training points, got {x.shape[0]}")
    if x.shape[1] < 1 or y.shape[1] < 1:
        raise ValueError(
            f"train_x and train_y need at least one column, got {tuple(x.shape)}, {tuple(y.shape)}"
        )
    return x, y


def safe_std(values: torch.Tensor, what: str, *, warn: bool = True) -> torch.Tensor:
    """Column standard deviations (N−1 normalised, as MATLAB ``std``) with zeros replaced by 1.

    A constant column would give ``log std = −inf`` in MATLAB's initialisation (``gp/train.m``); here it
    gets 1 and a :class:`PILCOInputWarning`.

    :param values: ``N x C`` tensor.
    :param what: name of the columns in the warning (e.g. ``"input"``).
    :param warn: emit the warning for constant columns.
    :return: ``C`` tensor of positive standard deviations.
    """
    std = values.std(dim=0)
    constant = std <= 0
    if bool(constant.any()):
        if warn:
            warnings.warn(
                f"{what} column(s) {torch.nonzero(constant).flatten().tolist()} are constant; "
                "their scale is taken as 1 for initialisation and the hypCurb penalty",
                PILCOInputWarning,
                stacklevel=3,
            )
        std = torch.where(constant, torch.ones_like(std), std)
    return std

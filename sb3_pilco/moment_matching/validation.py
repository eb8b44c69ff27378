"""Input checks at the public boundary of the moment-matching blocks (STYLE.md guideline 10).

Every public block validates its arguments (type, dtype, shape, finiteness) and its outputs
(finiteness) once per call. Inside a rollout the checks run once, before the first step, and the
per-step calls run under :func:`skip_validation`, so the hot loop pays nothing.

* Wrong type or dtype: :class:`TypeError` naming the argument and the fix.
* Wrong shape: :class:`ValueError` naming the argument and the expected shape.
* NaN or inf in an input: :class:`NonFiniteInputError` (a :class:`ValueError`) naming the argument. The
  rollout turns one raised inside its first step (where the blocks' inputs were computed by earlier blocks
  from finite start moments) into a :class:`~sb3_pilco.common.warnings.PILCONumericalError`.
* NaN or inf in an output: :class:`~sb3_pilco.common.warnings.PILCONumericalError`.

The module is public so that blocks outside this package (the costs in :mod:`sb3_pilco.costs`, the rollout in
:mod:`sb3_pilco.trajectory`, user-written blocks) check their arguments the same way and honour
:func:`skip_validation`.
"""

from __future__ import annotations

import contextlib
import contextvars
from collections.abc import Iterator, Sequence

import torch

from sb3_pilco.common.numerics import DTYPE
from sb3_pilco.common.warnings import PILCONumericalError

__all__ = [
    "NonFiniteInputError",
    "check_batch_compatible",
    "check_gaussian",
    "check_indices",
    "check_output",
    "check_positive",
    "check_symmetric",
    "check_tensor",
    "skip_validation",
    "validation_enabled",
]


class NonFiniteInputError(ValueError):
    """An argument of a block holds NaN or inf (its message names the argument)."""


_VALIDATE: contextvars.ContextVar[bool] = contextvars.ContextVar("sb3_pilco_validate", default=True)


def validation_enabled() -> bool:
    """Whether the public blocks check their arguments (False inside :func:`skip_validation`)."""
    return _VALIDATE.get()


@contextlib.contextmanager
def skip_validation() -> Iterator[None]:
    """Turn the boundary checks off, for inner loops whose inputs were validated once already."""
    token = _VALIDATE.set(False)
    try:
        yield
    finally:
        _VALIDATE.reset(token)


def _fmt(shape: Sequence[int | str]) -> str:
    return "(" + ", ".join(str(s) for s in shape) + ")"


def check_tensor(
    value: object,
    name: str,
    expected: Sequence[int | str],
    *,
    batch: bool = True,
    finite: bool = True,
) -> torch.Tensor:
    """Check that ``value`` is a float64 tensor of shape ``(..., *expected)``.

    :param value: the argument.
    :param name: its name, used in the messages.
    :param expected: the trailing shape; an ``int`` entry must match exactly, a ``str`` entry
        (a letter of the legend) only fixes the number of axes.
    :param batch: allow leading batch axes before ``expected``.
    :param finite: also reject NaN and inf.
    :return: the tensor.
    :raises TypeError: not a tensor, or not float64.
    :raises ValueError: wrong shape, or NaN/inf.
    """
    if not isinstance(value, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor of dtype float64, got {type(value).__name__}")
    if value.dtype != DTYPE:
        raise TypeError(f"{name} must have dtype torch.float64 (got {value.dtype}); convert with .double()")
    want = (["..."] if batch else []) + list(expected)
    ok = value.dim() >= len(expected) if batch else value.dim() == len(expected)
    if ok:
        tail = value.shape[value.dim() - len(expected) :]
        ok = all(isinstance(e, str) or e == t for e, t in zip(expected, tail, strict=True))
    if not ok:
        raise ValueError(f"{name} must have shape {_fmt(want)}, got {tuple(value.shape)}")
    if finite and not bool(torch.isfinite(value).all()):
        raise NonFiniteInputError(f"{name} contains NaN or inf")
    return value


def check_gaussian(mean: object, cov: object, *, dim: int | None = None) -> int:
    """Check a Gaussian input: ``mean (..., D)``, ``cov (..., D, D)`` with the same batch shape.

    The covariance must be symmetric (to 1e-8 of its largest entry) with a non-negative diagonal.

    :param dim: the expected D, or None to read it from ``mean``.
    :return: D.
    """
    mean_t = check_tensor(mean, "mean", ["D"] if dim is None else [dim])
    d = mean_t.shape[-1]
    cov_t = check_tensor(cov, "cov", [d, d])
    if cov_t.shape[:-2] != mean_t.shape[:-1]:
        raise ValueError(
            f"cov must have shape (..., {d}, {d}) with the batch shape of mean {tuple(mean_t.shape[:-1])}, "
            f"got {tuple(cov_t.shape)}"
        )
    check_symmetric(cov_t, "cov")
    if cov_t.numel():
        if bool((cov_t.diagonal(dim1=-2, dim2=-1) < 0).any()):
            raise ValueError("cov has a negative variance on its diagonal; it is not a covariance")
    return d


def check_symmetric(value: torch.Tensor, name: str, *, rtol: float = 1e-8) -> None:
    """Raise :class:`ValueError` unless ``value (..., K, K)`` is symmetric to ``rtol`` of max |value|."""
    if value.numel():
        scale = value.abs().amax().clamp_min(1e-300)
        if bool(((value - value.transpose(-1, -2)).abs().amax() > rtol * scale).item()):
            raise ValueError(f"{name} must be symmetric; symmetrise it with (A + A.mT) / 2")


def check_batch_compatible(mean: torch.Tensor, **params: tuple[torch.Tensor | None, int]) -> None:
    """Check that each parameter's leading batch shape broadcasts with the batch shape of ``mean``.

    :param params: ``name=(tensor, n_trailing_axes)``.
    """
    batch = mean.shape[:-1]
    for name, (tensor, n_tail) in params.items():
        if tensor is None:
            continue
        try:
            torch.broadcast_shapes(batch, tensor.shape[: tensor.dim() - n_tail])
        except RuntimeError as err:
            raise ValueError(
                f"the batch shape {tuple(tensor.shape[: tensor.dim() - n_tail])} of {name} does not "
                f"broadcast with the batch shape {tuple(batch)} of mean"
            ) from err


def check_indices(indices: Sequence[int], dim: int) -> list[int]:
    """Check index entries into a vector of size ``dim`` (e.g. the angle indices of the state).

    :param indices: the indices; each must be an integer in ``[0, dim)``, with no repeats.
    :param dim: the size of the indexed axis (D).
    :return: the indices as a list of ``int``.
    :raises ValueError: for a repeated or out-of-range index.
    """
    out = [int(i) for i in indices]
    if len(set(out)) != len(out) or any(i < 0 or i >= dim for i in out):
        raise ValueError(f"indices must be distinct integers in [0, {dim}), got {list(indices)}")
    return out


def check_positive(value: torch.Tensor, name: str) -> None:
    """Raise :class:`ValueError` unless every entry of ``value`` is > 0."""
    if not bool((value > 0).all()):
        raise ValueError(f"{name} must be strictly positive")


def check_output(what: str, *tensors: torch.Tensor) -> None:
    """Raise :class:`PILCONumericalError` if an output of ``what`` holds NaN or inf."""
    for tensor in tensors:
        if not bool(torch.isfinite(tensor).all()):
            raise PILCONumericalError(
                f"{what} produced NaN or inf; the input covariance may be far from PSD or the "
                "hyperparameters extreme (check lengthscales, signal variances and the input scale)"
            )

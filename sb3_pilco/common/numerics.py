"""Numerical knobs of ``sb3_pilco``, in one documented place (like ``gpytorch.settings``).

Every default below is a module-level constant, and :class:`numerics` is a context manager that
overrides them temporarily::

    with numerics(cholesky_jitter=1e-8, cholesky_max_tries=5):
        model.fit(...)

Defaults, and where the references put them (``spec/pilco_math.md`` §4 items 6-7, §3(vii)):

* ``DTYPE = torch.float64``: all PILCO maths. SNR up to 1000 gives cond(K) ~ N·1e6 (§4 item 6).
* ``cholesky_jitter = 1e-9``: first relative jitter (times mean diagonal) tried when a Cholesky fails;
  multiplied by 10 per retry, as gpytorch's ``psd_safe_cholesky``.
* ``cholesky_max_tries = 6``: retries before :class:`PILCONumericalError`.
* ``rbf_policy_jitter = 1e-6``: added to the RBF controller's predictive variance (``gp/gp2.m``).
* ``rbf_policy_noise_std = 0.01``: fixed noise std of the RBF controller (``control/congp.m``).
* ``fitc_ridge = 1e-6``: ridge on K_mm for the sparse (FITC) model (``gp/gp1.m``).
* ``min_noise_var = 1e-8``: floor on the GP likelihood noise variance.
* ``snr_threshold = 500``: SNR above which per-output noise is added to the targets
  (``base/trainDynModel.m`` warns above 500; report §4.3.1).
* ``curb_snr = 1000``, ``curb_ls = 100``, ``curb_power = 30``: hypCurb penalty (``gp/train.m``).
* ``cost_var_floor = 1e-12``: the saturating-cost variance is clipped to 0 below this (``lossSat.m``).
"""

from __future__ import annotations

import contextlib
import contextvars
import numbers
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, fields, replace

import torch

from sb3_pilco.common.warnings import PILCONumericalError, PILCONumericalWarning

DTYPE = torch.float64


@dataclass(frozen=True)
class NumericalSettings:
    """The values in force; read them through :func:`get_settings`."""

    cholesky_jitter: float = 1e-9
    cholesky_max_tries: int = 6
    rbf_policy_jitter: float = 1e-6
    rbf_policy_noise_std: float = 0.01
    fitc_ridge: float = 1e-6
    min_noise_var: float = 1e-8
    snr_threshold: float = 500.0
    curb_snr: float = 1000.0
    curb_ls: float = 100.0
    curb_power: int = 30
    cost_var_floor: float = 1e-12


_SETTINGS = NumericalSettings()


def get_settings() -> NumericalSettings:
    """Return the numerical settings currently in force."""
    return _SETTINGS


@contextlib.contextmanager
def numerics(**overrides: float) -> Iterator[NumericalSettings]:
    """Temporarily override numerical settings (names as in :class:`NumericalSettings`).

    :raises TypeError: for an unknown setting name.
    """
    global _SETTINGS
    known = {f.name for f in fields(NumericalSettings)}
    unknown = set(overrides) - known
    if unknown:
        raise TypeError(f"unknown numerical setting(s) {sorted(unknown)}; known: {sorted(known)}")
    previous = _SETTINGS
    _SETTINGS = replace(previous, **overrides)  # type: ignore[arg-type]
    try:
        yield _SETTINGS
    finally:
        _SETTINGS = previous


def symmetrize(matrix: torch.Tensor) -> torch.Tensor:
    """Return ``(A + Aᵀ)/2`` over the last two axes. Shape ``(..., K, K)`` in and out."""
    return 0.5 * (matrix + matrix.transpose(-1, -2))


def safe_cholesky(matrix: torch.Tensor, *, what: str = "matrix") -> torch.Tensor:
    """Lower Cholesky factor of a symmetric PSD ``(..., N, N)`` matrix, adding jitter on failure.

    Jitter starts at ``cholesky_jitter`` times the mean diagonal and grows ×10 per retry, for at most
    ``cholesky_max_tries`` retries. Each repair emits a :class:`PILCONumericalWarning` naming the
    jitter used; if all retries fail, :class:`PILCONumericalError` is raised. Never returns NaN.

    :param matrix: ``(..., N, N)`` symmetric matrix.
    :param what: name used in messages (e.g. ``"K + σ²I of output 3"``).
    :return: ``(..., N, N)`` lower-triangular factor L with L Lᵀ = matrix (+ jitter·I).
    """
    if not torch.isfinite(matrix).all():
        raise PILCONumericalError(f"{what} contains NaN or inf; cannot factorise it")
    chol, info = torch.linalg.cholesky_ex(matrix)
    if not bool((info != 0).any()):
        return chol
    settings = get_settings()
    diag_mean = matrix.diagonal(dim1=-2, dim2=-1).mean(-1).abs().clamp_min(1e-300)
    eye = torch.eye(matrix.shape[-1], dtype=matrix.dtype, device=matrix.device)
    jitter = settings.cholesky_jitter
    for _ in range(settings.cholesky_max_tries):
        added = (jitter * diag_mean)[..., None, None] * eye
        chol, info = torch.linalg.cholesky_ex(matrix + added)
        if not bool((info != 0).any()):
            warnings.warn(
                f"Cholesky of {what} failed; added jitter {jitter:.1e} x mean diagonal to succeed",
                PILCONumericalWarning,
                stacklevel=2,
            )
            return chol
        jitter *= 10.0
    raise PILCONumericalError(
        f"Cholesky of {what} failed even with jitter {jitter / 10:.1e} x mean diagonal; "
        "the kernel matrix is badly conditioned (try a larger noise floor or fewer duplicate points)"
    )


#: Kernel workers of ``n_threads="auto"``: two measured faster than one on the loop's objective on a 2-core VM
#: (``benchmarks/results/planning/``); more were not measured.
AUTO_THREADS = 2

_KERNEL_WORKERS: contextvars.ContextVar[int | None] = contextvars.ContextVar(
    "sb3_pilco_kernel_workers", default=None
)


def get_kernel_workers() -> int:
    """Threads that share the output pairs of the fused second-moment kernel.

    :func:`kernel_workers` if set, else torch's intra-op threads
    (:mod:`sb3_pilco.moment_matching.second_moments`).
    """
    value = _KERNEL_WORKERS.get()
    return value if value is not None else max(1, torch.get_num_threads())


@contextlib.contextmanager
def kernel_workers(n: int) -> Iterator[None]:
    """Temporarily set how many threads share the pairs of the fused second-moment kernel.

    :raises ValueError: for ``n < 1``.
    """
    if n < 1:
        raise ValueError(f"kernel workers must be >= 1, got {n}")
    token = _KERNEL_WORKERS.set(int(n))
    try:
        yield
    finally:
        _KERNEL_WORKERS.reset(token)


def resolve_threads(n_threads: int | str | None) -> int | None:
    """The thread count of a ``n_threads`` setting (None: leave torch's).

    An int ≥ 1 as it is; ``"auto"``: ``min(2, torch.get_num_threads())``, so ``OMP_NUM_THREADS=1`` or a 1-core
    machine gives 1 (inside :func:`learning_threads`, where torch has one thread, the cap is its workers).

    :raises ValueError: for anything else.
    """
    if n_threads is None:
        return None
    if isinstance(n_threads, str) and n_threads == "auto":
        return max(1, min(AUTO_THREADS, get_kernel_workers()))
    if isinstance(n_threads, numbers.Integral) and not isinstance(n_threads, bool) and int(n_threads) >= 1:
        return int(n_threads)  # numpy integers too
    raise ValueError(f"n_threads must be an int >= 1, 'auto' or None, got {n_threads!r}")


@contextlib.contextmanager
def learning_threads(n_threads: int | str | None) -> Iterator[None]:
    """Torch on one thread and the fused kernel on :func:`resolve_threads` workers; then restore both.

    Only the fused second-moment kernel, most of a learning run's time, is spread over threads, and it
    computes the same numbers with any number of workers: so what is learned does not depend on
    ``n_threads``. Torch's own threads split the many small GEMMs and reductions of a rollout poorly
    (``docs/modules/pilco.md``, *Speed*). ``None`` leaves torch's threads, and the kernel takes as many.
    """
    workers = resolve_threads(n_threads)
    if workers is None:
        yield
        return
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with kernel_workers(workers):
            yield
    finally:
        torch.set_num_threads(previous)

"""Monte-Carlo comparison of analytic moments, with tolerances from the sampling standard error.

Every entry is compared as ``|analytic − estimate| ≤ n_sigma · SE + atol``, where SE is estimated from
the same samples: ``sd(y_k)/√n`` for a mean, and ``sd((y_j − ȳ_j)(y_k − ȳ_k))/√n`` for a covariance
(likewise for input-output covariances). ``atol`` (tiny by default) only covers entries whose SE is 0,
e.g. a point mass.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from sb3_pilco.moment_matching.types import GaussianMoments


@dataclass(frozen=True)
class MCStatistics:
    """Sample moments of (x, y) and their standard errors."""

    mean: torch.Tensor  # K
    mean_se: torch.Tensor  # K
    cov: torch.Tensor  # K x K
    cov_se: torch.Tensor  # K x K
    cross_cov: torch.Tensor  # D x K, Cov[x, y]
    cross_cov_se: torch.Tensor  # D x K


def mc_statistics(x: torch.Tensor, y: torch.Tensor) -> MCStatistics:
    """Sample mean, covariance and Cov[x, y] of ``x (n x D)``, ``y (n x K)`` with their standard errors."""
    n = y.shape[0]
    yc = y - y.mean(0)
    xc = x - x.mean(0)
    prod_yy = yc[:, :, None] * yc[:, None, :]
    prod_xy = xc[:, :, None] * yc[:, None, :]
    root_n = n**0.5
    return MCStatistics(
        mean=y.mean(0),
        mean_se=y.std(0) / root_n,
        cov=prod_yy.mean(0) * n / (n - 1),
        cov_se=prod_yy.std(0) / root_n,
        cross_cov=prod_xy.mean(0) * n / (n - 1),
        cross_cov_se=prod_xy.std(0) / root_n,
    )


def _check(
    name: str, analytic: torch.Tensor, estimate: torch.Tensor, se: torch.Tensor, n_sigma: float, atol: float
):
    err = (analytic - estimate).abs()
    tol = n_sigma * se + atol
    if not bool((err <= tol).all()):
        ratio = (err - atol).clamp_min(0) / se.clamp_min(1e-300)
        worst = int(ratio.flatten().argmax())
        idx = tuple(int(i) for i in torch.unravel_index(torch.tensor(worst), err.shape))
        raise AssertionError(
            f"{name}: worst entry {idx}: analytic {analytic[idx].item():.6g}, MC {estimate[idx].item():.6g}, "
            f"error {err[idx].item():.3g} = {ratio[idx].item():.2f} standard errors (limit {n_sigma}); "
            f"{int((err > tol).sum())} of {err.numel()} entries fail"
        )


def assert_moments_close(
    analytic: GaussianMoments,
    x: torch.Tensor,
    y: torch.Tensor,
    input_cov: torch.Tensor,
    *,
    n_sigma: float = 5.0,
    atol: float = 1e-12,
    check_cross: bool = True,
) -> None:
    """Assert that a block's analytic moments agree with samples ``y = g(x)``, ``x ~ N(μ, Σ)``.

    :param analytic: the block's output (unbatched: ``mean (K,)``, ``cov (K, K)``, ``cross (D, K)``).
    :param x: ``(n, D)`` input samples.
    :param y: ``(n, K)`` output samples.
    :param input_cov: ``(D, D)`` the true Σ; the input-output term is compared as ``Σ · cross`` against
        the sample ``Cov[x, y]`` (no inversion of Σ needed, so Σ may be singular).
    """
    stats = mc_statistics(x, y)
    _check("mean", analytic.mean, stats.mean, stats.mean_se, n_sigma, atol)
    _check("cov", analytic.cov, stats.cov, stats.cov_se, n_sigma, atol)
    if check_cross:
        _check(
            "Cov[x, y] = Σ·cross",
            input_cov @ analytic.cross,
            stats.cross_cov,
            stats.cross_cov_se,
            n_sigma,
            atol,
        )


def assert_symmetric_psd(cov: torch.Tensor, *, rtol: float = 1e-12) -> None:
    """Assert ``cov (... x K x K)`` is symmetric and has no eigenvalue below ``−rtol · max|cov|``."""
    scale = cov.abs().amax().clamp_min(1e-300)
    asym = (cov - cov.transpose(-1, -2)).abs().amax()
    assert asym <= rtol * scale, f"covariance not symmetric: max |S − Sᵀ| = {asym:.3g}"
    evals = torch.linalg.eigvalsh(0.5 * (cov + cov.transpose(-1, -2)))
    assert evals.min() >= -rtol * scale * cov.shape[-1], (
        f"covariance not PSD: min eigenvalue {evals.min():.3g}"
    )


def sample_gaussian(
    mean: torch.Tensor, cov: torch.Tensor, n: int, generator: torch.Generator
) -> torch.Tensor:
    """``(n, D)`` samples of ``N(mean, cov)`` (cov PSD, possibly singular), via an eigen square root."""
    evals, evecs = torch.linalg.eigh(cov)
    root = evecs * evals.clamp_min(0).sqrt()
    z = torch.randn(n, mean.shape[-1], dtype=mean.dtype, generator=generator)
    return mean + z @ root.T


def random_gaussian(
    dim: int, generator: torch.Generator, *, batch: tuple[int, ...] = (), scale: float = 0.5
) -> tuple[torch.Tensor, torch.Tensor]:
    """A random mean ``(batch, dim)`` and SPD covariance ``(batch, dim, dim)``, entries of order ``scale``."""
    mean = torch.randn(*batch, dim, dtype=torch.float64, generator=generator)
    a = torch.randn(*batch, dim, dim, dtype=torch.float64, generator=generator) * scale / dim**0.5
    cov = a @ a.transpose(-1, -2) + 0.05 * scale**2 * torch.eye(dim, dtype=torch.float64)
    return mean, 0.5 * (cov + cov.transpose(-1, -2))


def _prefixed(name: str) -> Callable[[str], str]:
    """A ``torch.testing.assert_close`` message callback that puts ``name`` before the default message."""
    return lambda message: f"{name}: {message}"


def assert_moments_equal(
    a: GaussianMoments, b: GaussianMoments, *, rtol: float = 1e-10, atol: float = 1e-12
) -> None:
    """Assert two block outputs agree entrywise (e.g. batched vs stacked)."""
    for name in ("mean", "cov", "cross"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape, f"{name}: shapes {tuple(x.shape)} vs {tuple(y.shape)}"
        torch.testing.assert_close(x, y, rtol=rtol, atol=atol, msg=_prefixed(name))

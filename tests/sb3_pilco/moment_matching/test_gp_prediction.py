"""gp_moments (gp0 / gp2): Monte Carlo, product-of-Gaussians oracle, gradcheck, batch, validation."""

from __future__ import annotations

import pytest
import torch

from sb3_pilco.common.warnings import PILCONumericalError
from sb3_pilco.moment_matching import GaussianMoments, gp_moments, gp_posterior_moments
from sb3_pilco.moment_matching.second_moments import block_elements
from tests.support import (
    assert_moments_close,
    assert_moments_equal,
    assert_symmetric_psd,
    random_gaussian,
    sample_gaussian,
)
from tests.support.gp import RandomGP, gp_moments_oracle

F64 = torch.float64


@pytest.fixture
def gen() -> torch.Generator:
    return torch.Generator().manual_seed(1234)


def _mc_gp(gp: RandomGP, mean, cov, n: int, gen: torch.Generator, *, deterministic: bool):
    """x̃ ~ N(μ, Σ), then f | x̃ from the GP posterior (mean + latent variance), or the mean only (gp2)."""
    x = sample_gaussian(mean, cov, n, gen)
    f_mean, f_var = gp.predict(x)
    if deterministic:
        return x, f_mean
    return x, f_mean + f_var.sqrt() * torch.randn(f_mean.shape, dtype=F64, generator=gen)


@pytest.mark.parametrize("deterministic", [False, True], ids=["gp0", "gp2"])
def test_matches_monte_carlo(gen, deterministic):
    gp = RandomGP.draw(15, 3, 3, gen)
    mean, cov = random_gaussian(3, gen, scale=0.8)
    out = gp_moments(mean, cov, **gp.kwargs(deterministic=deterministic))
    x, f = _mc_gp(gp, mean, cov, 100_000, gen, deterministic=deterministic)
    assert_moments_close(out, x, f, cov)


@pytest.mark.expensive
@pytest.mark.parametrize("deterministic", [False, True], ids=["gp0", "gp2"])
def test_matches_monte_carlo_1e6(gen, deterministic):
    gp = RandomGP.draw(30, 4, 4, gen)
    mean, cov = random_gaussian(4, gen, scale=1.0)
    out = gp_moments(mean, cov, **gp.kwargs(deterministic=deterministic))
    xs, fs = zip(
        *(_mc_gp(gp, mean, cov, 200_000, gen, deterministic=deterministic) for _ in range(5)), strict=True
    )
    assert_moments_close(out, torch.cat(xs), torch.cat(fs), cov)


@pytest.mark.parametrize("deterministic", [False, True], ids=["gp0", "gp2"])
@pytest.mark.parametrize("block", [1 << 18, 7], ids=["default-blocks", "tiny-blocks"])
def test_matches_product_of_gaussians_oracle(gen, deterministic, block):
    gp = RandomGP.draw(12, 3, 4, gen)
    mean, cov = random_gaussian(3, gen, scale=1.0)
    with block_elements(block):
        out = gp_moments(mean, cov, **gp.kwargs(deterministic=deterministic))
    m, s, v = gp_moments_oracle(mean, cov, **gp.kwargs(deterministic=deterministic))
    torch.testing.assert_close(out.mean, m, rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(out.cov, s, rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(out.cross, v, rtol=1e-10, atol=1e-12)


def test_output_symmetric_psd(gen):
    gp = RandomGP.draw(20, 4, 5, gen)
    for _ in range(5):
        mean, cov = random_gaussian(4, gen, scale=1.5)
        assert_symmetric_psd(gp_moments(mean, cov, **gp.kwargs()).cov)
        assert_symmetric_psd(gp_moments(mean, cov, **gp.kwargs(deterministic=True)).cov)


def test_point_mass_is_posterior_at_the_mean(gen):
    # Σ = 0: M = posterior mean, S = diag(latent variance) (gp0) or 0 (gp2), V = ∇ posterior mean.
    gp = RandomGP.draw(10, 3, 2, gen)
    x = torch.randn(3, dtype=F64, generator=gen)
    zero = torch.zeros(3, 3, dtype=F64)
    out = gp_moments(x, zero, **gp.kwargs())
    f_mean, f_var = gp.predict(x[None])
    torch.testing.assert_close(out.mean, f_mean[0], rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(out.cov, torch.diag(f_var[0]), rtol=1e-9, atol=1e-12)
    jac = torch.autograd.functional.jacobian(lambda z: gp.predict(z[None])[0][0], x)  # E x F
    torch.testing.assert_close(out.cross, jac.T, rtol=1e-10, atol=1e-12)
    out2 = gp_moments(x, zero, **gp.kwargs(deterministic=True))
    torch.testing.assert_close(out2.cov, torch.zeros(2, 2, dtype=F64), rtol=0, atol=1e-12)


def test_singular_input_covariance(gen):
    # A rank-1 Σ (e.g. an action that is a deterministic function of the state) is fine: B, R ≥ I.
    gp = RandomGP.draw(10, 3, 2, gen)
    direction = torch.randn(3, 1, dtype=F64, generator=gen)
    mean = torch.randn(3, dtype=F64, generator=gen)
    cov = direction @ direction.T
    out = gp_moments(mean, cov, **gp.kwargs())
    m, s, v = gp_moments_oracle(mean, cov + 1e-12 * torch.eye(3, dtype=F64), **gp.kwargs())
    torch.testing.assert_close(out.mean, m, rtol=1e-8, atol=1e-10)
    torch.testing.assert_close(out.cov, s, rtol=1e-8, atol=1e-10)
    x = sample_gaussian(mean, cov, 50_000, gen)
    f_mean, f_var = gp.predict(x)
    f = f_mean + f_var.sqrt() * torch.randn(f_mean.shape, dtype=F64, generator=gen)
    assert_moments_close(out, x, f, cov)


@pytest.mark.parametrize("deterministic", [False, True], ids=["gp0", "gp2"])
def test_batch_equals_stack(gen, deterministic):
    gp = RandomGP.draw(9, 3, 3, gen)
    mean, cov = random_gaussian(3, gen, batch=(2, 3))
    batched = gp_moments(mean, cov, **gp.kwargs(deterministic=deterministic))
    for i in range(2):
        for j in range(3):
            single = gp_moments(mean[i, j], cov[i, j], **gp.kwargs(deterministic=deterministic))
            assert_moments_equal(
                GaussianMoments(batched.mean[i, j], batched.cov[i, j], batched.cross[i, j]), single
            )


def test_batched_parameters_equal_stack(gen):
    # Several GPs (e.g. policies) at once: every parameter with a leading batch axis.
    gps = [RandomGP.draw(8, 2, 2, gen) for _ in range(3)]
    mean, cov = random_gaussian(2, gen, batch=(3,))
    names = ("inputs", "beta", "k_inv", "lengthscales", "signal_var")
    stacked = {n: torch.stack([getattr(g, n) for g in gps]) for n in names}
    batched = gp_moments(mean, cov, **stacked)
    for i, g in enumerate(gps):
        single = gp_moments(mean[i], cov[i], **g.kwargs())
        assert_moments_equal(GaussianMoments(batched.mean[i], batched.cov[i], batched.cross[i]), single)


@pytest.mark.parametrize("deterministic", [False, True], ids=["gp0", "gp2"])
def test_gradcheck_all_arguments(gen, deterministic):
    gp = RandomGP.draw(4, 2, 2, gen)
    mean, cov = random_gaussian(2, gen)
    args = [mean, cov, gp.inputs, gp.beta, gp.lengthscales, gp.signal_var]
    if not deterministic:
        args.append(gp.k_inv)
    args = [a.clone().requires_grad_() for a in args]

    def fn(m, s, x, b, ls, sf, k=None):
        sym = lambda a: 0.5 * (a + a.mT)  # noqa: E731
        out = gp_moments(
            m, sym(s), inputs=x, beta=b, k_inv=None if k is None else sym(k), lengthscales=ls, signal_var=sf
        )
        return out.mean, out.cov, out.cross

    assert torch.autograd.gradcheck(fn, tuple(args))
    with block_elements(3):  # row-blocked kernel path
        assert torch.autograd.gradcheck(fn, tuple(args))


def test_posterior_adds_mean_constant(gen):
    gp = RandomGP.draw(6, 2, 2, gen)
    mean, cov = random_gaussian(2, gen)
    const = torch.tensor([0.3, -1.2], dtype=F64)
    base = gp_moments(mean, cov, **gp.kwargs())
    out = gp_posterior_moments(mean, cov, gp.posterior(const))
    assert_moments_equal(out, GaussianMoments(base.mean + const, base.cov, base.cross), rtol=0, atol=0)


def test_validation_errors(gen):
    gp = RandomGP.draw(5, 2, 2, gen)
    mean, cov = random_gaussian(2, gen)
    kw = gp.kwargs()
    with pytest.raises(ValueError, match=r"inputs must have shape \(\.\.\., N, 2\)"):
        gp_moments(mean, cov, **{**kw, "inputs": gp.inputs[:, :1]})
    with pytest.raises(ValueError, match=r"beta must have shape \(\.\.\., E, 5\)"):
        gp_moments(mean, cov, **{**kw, "beta": gp.beta[:, :4]})
    with pytest.raises(ValueError, match="k_inv must have shape"):
        gp_moments(mean, cov, **{**kw, "k_inv": gp.k_inv[:1]})
    with pytest.raises(ValueError, match="lengthscales must have shape"):
        gp_moments(mean, cov, **{**kw, "lengthscales": gp.lengthscales[:, :1]})
    with pytest.raises(ValueError, match="lengthscales must be strictly positive"):
        gp_moments(mean, cov, **{**kw, "lengthscales": -gp.lengthscales})
    with pytest.raises(ValueError, match="cov must have shape"):
        gp_moments(mean, cov[:1], **kw)
    with pytest.raises(ValueError, match="mean contains NaN"):
        gp_moments(torch.full_like(mean, float("nan")), cov, **kw)
    with pytest.raises(ValueError, match="beta contains NaN or inf"):
        gp_moments(mean, cov, **{**kw, "beta": gp.beta * float("inf")})
    with pytest.raises(ValueError, match="cov must be symmetric"):
        gp_moments(mean, cov + torch.tensor([[0.0, 1.0], [0.0, 0.0]], dtype=F64), **kw)
    with pytest.raises(ValueError, match="k_inv must be symmetric"):
        gp_moments(mean, cov, **{**kw, "k_inv": gp.k_inv + torch.triu(torch.ones(5, 5, dtype=F64), 1)})
    with pytest.raises(TypeError, match="float64"):
        gp_moments(mean.float(), cov, **kw)
    with pytest.raises(ValueError, match="does not broadcast"):
        gp_moments(mean.expand(3, 2), cov.expand(3, 2, 2), **{**kw, "beta": gp.beta.expand(2, 2, 5)})


def test_non_psd_covariance_raises_package_error(gen):
    gp = RandomGP.draw(5, 2, 2, gen)
    mean = torch.zeros(2, dtype=F64)
    cov = torch.tensor([[1.0, 3.0], [3.0, 1.0]], dtype=F64) * 50  # indefinite
    with pytest.raises(PILCONumericalError):
        gp_moments(mean, cov, **gp.kwargs())

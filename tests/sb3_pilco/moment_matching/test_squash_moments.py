"""sin_squash_moments (gSat, gSin): Monte Carlo, point mass, bounds, gradcheck, batch."""

from __future__ import annotations

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_pilco.moment_matching import GaussianMoments, sin_squash, sin_squash_moments
from tests.support import (
    assert_moments_close,
    assert_moments_equal,
    assert_symmetric_psd,
    random_gaussian,
    sample_gaussian,
)

F64 = torch.float64


@pytest.mark.parametrize("trapezoid", [True, False], ids=["gSat", "gSin"])
@pytest.mark.parametrize("scale", [0.3, 1.5])
def test_matches_monte_carlo(trapezoid, scale):
    gen = torch.Generator().manual_seed(0)
    mean, cov = random_gaussian(3, gen, scale=scale)
    e = torch.tensor([1.0, 2.0, 0.5], dtype=F64)
    out = sin_squash_moments(mean, cov, scale=e, trapezoid=trapezoid)
    x = sample_gaussian(mean, cov, 100_000, gen)
    assert_moments_close(out, x, sin_squash(x, e, trapezoid=trapezoid), cov)
    assert_symmetric_psd(out.cov)


@pytest.mark.parametrize("trapezoid", [True, False], ids=["gSat", "gSin"])
def test_point_mass_equals_function(trapezoid):
    x = torch.linspace(-4, 4, 9, dtype=F64)
    e = torch.linspace(0.5, 2, 9, dtype=F64)
    out = sin_squash_moments(x, torch.zeros(9, 9, dtype=F64), scale=e, trapezoid=trapezoid)
    torch.testing.assert_close(out.mean, sin_squash(x, e, trapezoid=trapezoid), rtol=0, atol=1e-15)
    assert bool((out.cov == 0).all())
    deriv = torch.func.vmap(torch.func.grad(lambda z, s: sin_squash(z, s, trapezoid=trapezoid)))(x, e)
    torch.testing.assert_close(out.cross, torch.diag(deriv), rtol=0, atol=1e-14)


def test_trapezoid_is_a_saturation():
    # 9 sin x + sin 3x peaks at ±8 (x = ±π/2): the squashed range is exactly [-e, e].
    x = torch.linspace(-10, 10, 20001, dtype=F64)
    y = sin_squash(x, torch.tensor(2.0, dtype=F64))
    assert y.abs().max() <= 2.0
    torch.testing.assert_close(y.max(), torch.tensor(2.0, dtype=F64), rtol=0, atol=1e-7)


@settings(max_examples=30, deadline=None)
@given(st.floats(-5, 5), st.floats(0, 5), st.floats(0.1, 3))
def test_mean_within_bounds_and_variance_bounded(m, v, e):
    out = sin_squash_moments(
        torch.tensor([m], dtype=F64), torch.tensor([[v]], dtype=F64), scale=torch.tensor([e], dtype=F64)
    )
    assert abs(out.mean.item()) <= e
    assert 0 <= out.cov.item() <= e**2 + 1e-12


@pytest.mark.parametrize("trapezoid", [True, False], ids=["gSat", "gSin"])
def test_gradcheck(trapezoid):
    gen = torch.Generator().manual_seed(1)
    mean, cov = random_gaussian(2, gen)
    e = torch.tensor([1.0, 0.7], dtype=F64)
    args = tuple(a.requires_grad_() for a in (mean, cov, e))

    def fn(m, s, sc):
        out = sin_squash_moments(m, 0.5 * (s + s.mT), scale=sc, trapezoid=trapezoid)
        return out.mean, out.cov, out.cross

    assert torch.autograd.gradcheck(fn, args)


def test_batch_equals_stack():
    gen = torch.Generator().manual_seed(2)
    mean, cov = random_gaussian(2, gen, batch=(3,))
    e = torch.tensor([1.0, 0.7], dtype=F64)
    batched = sin_squash_moments(mean, cov, scale=e)
    for i in range(3):
        single = sin_squash_moments(mean[i], cov[i], scale=e)
        assert_moments_equal(GaussianMoments(batched.mean[i], batched.cov[i], batched.cross[i]), single)

"""linear_moments (conlin): exact, so Monte Carlo must agree within the sampling error."""

from __future__ import annotations

import pytest
import torch

from sb3_pilco.moment_matching import GaussianMoments, linear_moments
from tests.support import (
    assert_moments_close,
    assert_moments_equal,
    assert_symmetric_psd,
    random_gaussian,
    sample_gaussian,
)

F64 = torch.float64


def test_matches_monte_carlo():
    gen = torch.Generator().manual_seed(0)
    mean, cov = random_gaussian(4, gen)
    weight = torch.randn(2, 4, dtype=F64, generator=gen)
    bias = torch.randn(2, dtype=F64, generator=gen)
    out = linear_moments(mean, cov, weight=weight, bias=bias)
    x = sample_gaussian(mean, cov, 100_000, gen)
    assert_moments_close(out, x, x @ weight.T + bias, cov)
    assert_symmetric_psd(out.cov)
    torch.testing.assert_close(out.cross, weight.T, rtol=0, atol=0)


def test_batch_and_batched_weights():
    gen = torch.Generator().manual_seed(1)
    mean, cov = random_gaussian(3, gen, batch=(4,))
    weight = torch.randn(4, 2, 3, dtype=F64, generator=gen)
    bias = torch.randn(4, 2, dtype=F64, generator=gen)
    batched = linear_moments(mean, cov, weight=weight, bias=bias)
    for i in range(4):
        single = linear_moments(mean[i], cov[i], weight=weight[i], bias=bias[i])
        assert_moments_equal(GaussianMoments(batched.mean[i], batched.cov[i], batched.cross[i]), single)


def test_gradcheck():
    gen = torch.Generator().manual_seed(2)
    mean, cov = random_gaussian(3, gen)
    weight = torch.randn(2, 3, dtype=F64, generator=gen)
    bias = torch.randn(2, dtype=F64, generator=gen)
    args = tuple(a.requires_grad_() for a in (mean, cov, weight, bias))

    def fn(m, s, w, b):
        out = linear_moments(m, 0.5 * (s + s.mT), weight=w, bias=b)
        return out.mean, out.cov, out.cross

    assert torch.autograd.gradcheck(fn, args)


def test_validation():
    mean, cov = random_gaussian(3, torch.Generator().manual_seed(3))
    with pytest.raises(ValueError, match=r"weight must have shape \(\.\.\., U, 3\)"):
        linear_moments(mean, cov, weight=torch.zeros(2, 4, dtype=F64), bias=torch.zeros(2, dtype=F64))
    with pytest.raises(ValueError, match=r"bias must have shape \(\.\.\., 2\)"):
        linear_moments(mean, cov, weight=torch.zeros(2, 3, dtype=F64), bias=torch.zeros(3, dtype=F64))

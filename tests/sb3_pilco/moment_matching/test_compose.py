"""chain (conCat) and append_block (fillIn): cross-covariances against Monte Carlo of the joint."""

from __future__ import annotations

import torch

from sb3_pilco.moment_matching import (
    GaussianMoments,
    append_block,
    as_block,
    chain,
    linear_moments,
    sin_squash,
    sin_squash_moments,
    trig_moments,
)
from tests.support import (
    assert_moments_close,
    assert_symmetric_psd,
    mc_statistics,
    random_gaussian,
    sample_gaussian,
)

F64 = torch.float64


def _linear(weight, bias):
    return lambda m, s: linear_moments(m, s, weight=weight, bias=bias)


def test_chain_linear_then_squash_matches_monte_carlo():
    # Exact: the linear output is Gaussian, so the squash moments and V = V_lin V_sq are exact (conCat).
    gen = torch.Generator().manual_seed(0)
    mean, cov = random_gaussian(3, gen)
    weight = torch.randn(2, 3, dtype=F64, generator=gen)
    bias = torch.randn(2, dtype=F64, generator=gen)
    scale = torch.tensor([1.5, 0.5], dtype=F64)
    out = chain(mean, cov, _linear(weight, bias), lambda m, s: sin_squash_moments(m, s, scale=scale))
    x = sample_gaussian(mean, cov, 100_000, gen)
    assert_moments_close(out, x, sin_squash(x @ weight.T + bias, scale), cov)


def _assert_joint_close(joint_mean, joint_cov, samples, n_sigma=5.0):
    stats = mc_statistics(samples, samples)
    err_m = (joint_mean - stats.mean).abs()
    err_s = (joint_cov - stats.cov).abs()
    assert bool((err_m <= n_sigma * stats.mean_se + 1e-12).all()), (err_m / stats.mean_se).max()
    assert bool((err_s <= n_sigma * stats.cov_se + 1e-12).all()), (err_s / stats.cov_se).max()


def test_append_trig_then_linear_joint_matches_monte_carlo():
    # [x; sin/cos(x_I); W trig + b]: trig is exact, and a linear block is exact on any input, so the whole
    # joint (with every cross-covariance filled by Cov[z, in] V) must agree with MC.
    gen = torch.Generator().manual_seed(1)
    mean, cov = random_gaussian(3, gen, scale=1.0)
    indices = [0, 2]
    weight = torch.randn(2, 4, dtype=F64, generator=gen)
    bias = torch.randn(2, dtype=F64, generator=gen)
    m, s = append_block(mean, cov, lambda a, b: trig_moments(a, b, indices=indices), [0, 1, 2])
    m, s = append_block(m, s, _linear(weight, bias), [3, 4, 5, 6])
    assert m.shape == (9,) and s.shape == (9, 9)
    assert_symmetric_psd(s, rtol=1e-10)
    x = sample_gaussian(mean, cov, 100_000, gen)
    trig = torch.stack([torch.sin(x[:, indices]), torch.cos(x[:, indices])], -1).flatten(-2)
    _assert_joint_close(m, s, torch.cat([x, trig, trig @ weight.T + bias], -1))


def test_append_block_batched():
    gen = torch.Generator().manual_seed(2)
    mean, cov = random_gaussian(3, gen, batch=(4,))
    block = lambda a, b: trig_moments(a, b, indices=[1])  # noqa: E731
    m, s = append_block(mean, cov, block, [0, 1])
    for i in range(4):
        mi, si = append_block(mean[i], cov[i], block, [0, 1])
        torch.testing.assert_close(m[i], mi, rtol=1e-12, atol=1e-14)
        torch.testing.assert_close(s[i], si, rtol=1e-12, atol=1e-14)


def test_as_block_dispatch():
    class WithMoments:
        def moments(self, m, s):
            return GaussianMoments(m, s, torch.eye(m.shape[-1], dtype=F64))

    class WithFn(WithMoments):
        def moments_fn(self):
            return "prepared"

    def fn(m, s):
        return None

    assert as_block(WithFn()) == "prepared"
    obj = WithMoments()
    assert as_block(obj) == obj.moments
    assert as_block(fn) is fn
    try:
        as_block(3)
    except TypeError:
        pass
    else:  # pragma: no cover
        raise AssertionError("as_block(3) should raise TypeError")

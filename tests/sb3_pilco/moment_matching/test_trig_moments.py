"""trig_moments (gTrig) and trig_augment: Monte Carlo, point mass, gradcheck, layout."""

from __future__ import annotations

import pytest
import torch

from sb3_pilco.moment_matching import GaussianMoments, trig_augment, trig_moments
from tests.support import (
    assert_moments_close,
    assert_moments_equal,
    assert_symmetric_psd,
    random_gaussian,
    sample_gaussian,
)

F64 = torch.float64


def _trig(x, indices):
    return torch.stack([torch.sin(x[..., indices]), torch.cos(x[..., indices])], -1).flatten(-2)


@pytest.mark.parametrize("indices", [[1], [0, 2], [2, 0, 3]])
def test_matches_monte_carlo(indices):
    gen = torch.Generator().manual_seed(0)
    mean, cov = random_gaussian(4, gen, scale=1.0)
    out = trig_moments(mean, cov, indices=indices)
    x = sample_gaussian(mean, cov, 100_000, gen)
    assert_moments_close(out, x, _trig(x, indices), cov)
    assert_symmetric_psd(out.cov)


def test_point_mass_and_augment_layout():
    x = torch.tensor([0.3, -1.0, 2.0], dtype=F64)
    out = trig_moments(x, torch.zeros(3, 3, dtype=F64), indices=[1])
    torch.testing.assert_close(out.mean, torch.stack([torch.sin(x[1]), torch.cos(x[1])]), rtol=0, atol=1e-15)
    assert bool((out.cov.abs() < 1e-16).all())
    aug = trig_augment(x, [1])
    torch.testing.assert_close(aug, torch.tensor([0.3, 2.0, torch.sin(x[1]), torch.cos(x[1])], dtype=F64))
    assert trig_augment(x, []) is x


def test_gradcheck():
    gen = torch.Generator().manual_seed(1)
    mean, cov = random_gaussian(3, gen)
    args = tuple(a.requires_grad_() for a in (mean, cov))

    def fn(m, s):
        out = trig_moments(m, 0.5 * (s + s.mT), indices=[2, 0])
        return out.mean, out.cov, out.cross

    assert torch.autograd.gradcheck(fn, args)


def test_batch_equals_stack():
    gen = torch.Generator().manual_seed(2)
    mean, cov = random_gaussian(3, gen, batch=(4,))
    batched = trig_moments(mean, cov, indices=[0, 2])
    for i in range(4):
        single = trig_moments(mean[i], cov[i], indices=[0, 2])
        assert_moments_equal(GaussianMoments(batched.mean[i], batched.cov[i], batched.cross[i]), single)


def test_bad_indices():
    mean, cov = random_gaussian(3, torch.Generator().manual_seed(3))
    with pytest.raises(ValueError, match="indices must be distinct"):
        trig_moments(mean, cov, indices=[0, 0])
    with pytest.raises(ValueError, match="indices must be distinct"):
        trig_moments(mean, cov, indices=[3])

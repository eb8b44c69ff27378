"""SparseDynamicsGP (FITC): equals the exact GP at M = N, same interface, trainable."""

from __future__ import annotations

import math

import pytest
import torch
from conftest import smooth_function

from sb3_pilco.common.numerics import numerics
from sb3_pilco.common.warnings import PILCONumericalWarning
from sb3_pilco.models import DynamicsGP, SparseDynamicsGP, se_ard_kernel, train_gp

DTYPE = torch.float64


@pytest.fixture
def spread_data(generator):
    """30 well-separated points in [-3, 3]², E = 2, so K_mm is well conditioned at M = N."""
    x = torch.rand(30, 2, generator=generator, dtype=DTYPE) * 6.0 - 3.0
    y = torch.stack([torch.sin(x[:, 0]), torch.cos(x[:, 1])], 1) + 0.05 * torch.randn(
        30, 2, generator=generator, dtype=DTYPE
    )
    x_test = torch.rand(50, 2, generator=generator, dtype=DTYPE) * 8.0 - 4.0
    exact = DynamicsGP(x, y)
    exact.set_hyperparameters(
        lengthscales=[[1.0, 1.3], [0.8, 1.1]], signal_var=[1.0, 0.7], noise_var=[0.01, 0.02]
    )
    return {"x": x, "y": y, "x_test": x_test, "exact": exact}


def test_fitc_equals_exact_at_m_equals_n(spread_data):
    exact, x_test = spread_data["exact"], spread_data["x_test"]
    with numerics(fitc_ridge=1e-12):
        sparse = SparseDynamicsGP.from_exact(exact, num_inducing=30)
        assert torch.equal(sparse.inducing_inputs.detach(), spread_data["x"])  # M = N: inducing = X, in order
        mean_s, var_s = sparse.predict(x_test)
        nlml_s = sparse.negative_log_marginal_likelihood().detach()
    mean_e, var_e = exact.predict(x_test)
    torch.testing.assert_close(mean_s, mean_e, atol=1e-8, rtol=0)
    torch.testing.assert_close(var_s, var_e, atol=1e-8, rtol=0)
    torch.testing.assert_close(nlml_s, exact.negative_log_marginal_likelihood().detach(), atol=1e-8, rtol=0)
    # with the default ridge (1e-6 σ_f²) the agreement is at the ridge's level
    sparse = SparseDynamicsGP.from_exact(exact, num_inducing=30)
    mean_s, var_s = sparse.predict(x_test)
    torch.testing.assert_close(mean_s, mean_e, atol=1e-3, rtol=0)
    torch.testing.assert_close(var_s, var_e, atol=1e-3, rtol=0)


def test_posterior_layout_and_consistency(spread_data):
    gen = torch.Generator().manual_seed(0)
    sparse = SparseDynamicsGP.from_exact(spread_data["exact"], num_inducing=12, generator=gen)
    post = sparse.posterior()
    assert post.inputs.shape == (12, 2) and post.beta.shape == (2, 12) and post.k_inv.shape == (2, 12, 12)
    assert not post.inputs.requires_grad and not post.beta.requires_grad
    assert torch.equal(post.k_inv, post.k_inv.transpose(-1, -2))
    assert sparse.posterior() is post
    # the inducing inputs are a subset of the training inputs
    exact = "donot_use_mm_for_euclid_dist"  # the matmul form rounds a zero distance to ~1e-8
    dists = torch.cdist(post.inputs, spread_data["x"], compute_mode=exact).min(dim=1).values
    assert float(dists.max()) == 0.0
    # mean = k(x*, Z) β and var = σ_f² − k*ᵀ (K_mm⁻¹ − B⁻¹) k*, as gp1.m uses them
    x_test = spread_data["x_test"]
    kstar = se_ard_kernel(post.inputs, x_test, post.lengthscales, post.signal_var)
    mean, var = sparse.predict(x_test)
    torch.testing.assert_close(mean, torch.einsum("em,emb->be", post.beta, kstar), atol=1e-10, rtol=0)
    expected_var = post.signal_var - torch.einsum("emb,emk,ekb->be", kstar, post.k_inv, kstar)
    torch.testing.assert_close(var, expected_var.clamp_min(0), atol=1e-8, rtol=0)
    # FITC formulas written densely
    ls, sv, nv = sparse.lengthscales, sparse.signal_var, sparse.noise_var
    z, x, y = post.inputs, spread_data["x"], spread_data["y"]
    k_mm = se_ard_kernel(z, z, ls, sv) + 1e-6 * sv[:, None, None] * torch.eye(12, dtype=DTYPE)
    k_mn = se_ard_kernel(z, x, ls, sv)
    q_diag = torch.einsum("emn,emk,ekn->en", k_mn, torch.linalg.inv(k_mm), k_mn)
    lam = sv[:, None] - q_diag + nv[:, None]
    b = k_mm + k_mn @ (k_mn / lam[:, None, :]).transpose(-1, -2)
    beta = torch.linalg.solve(b, (k_mn @ (y.T / lam).unsqueeze(-1))).squeeze(-1)
    torch.testing.assert_close(post.beta, beta, atol=1e-7, rtol=1e-7)
    torch.testing.assert_close(post.k_inv, torch.linalg.inv(k_mm) - torch.linalg.inv(b), atol=1e-6, rtol=1e-6)


def test_fitc_nlml_matches_dense_formula(spread_data):
    sparse = SparseDynamicsGP.from_exact(
        spread_data["exact"], num_inducing=10, generator=torch.Generator().manual_seed(3)
    )
    ls, sv, nv = sparse.lengthscales, sparse.signal_var, sparse.noise_var
    z, x, y = sparse.inducing_inputs.detach(), spread_data["x"], spread_data["y"]
    k_mm = se_ard_kernel(z, z, ls, sv) + 1e-6 * sv[:, None, None] * torch.eye(10, dtype=DTYPE)
    k_mn = se_ard_kernel(z, x, ls, sv)
    q = k_mn.transpose(-1, -2) @ torch.linalg.solve(k_mm, k_mn)
    cov = q + torch.diag_embed(sv[:, None] - q.diagonal(dim1=-2, dim2=-1) + nv[:, None])
    expected = -torch.distributions.MultivariateNormal(torch.zeros(2, 30, dtype=DTYPE), cov).log_prob(y.T)
    torch.testing.assert_close(
        sparse.negative_log_marginal_likelihood().detach(), expected, atol=1e-8, rtol=1e-10
    )


def test_training_sparse_directly(generator):
    x = torch.rand(400, 2, generator=generator, dtype=DTYPE) * 4.0 - 2.0
    y = smooth_function(x) + 0.01 * torch.randn(400, 2, generator=generator, dtype=DTYPE)
    sparse = SparseDynamicsGP(x, y, num_inducing=40, generator=torch.Generator().manual_seed(0))
    z0 = sparse.inducing_inputs.detach().clone()
    before = sparse.negative_log_marginal_likelihood().detach()
    report = train_gp(sparse, max_iter=60, generator=generator)
    assert bool((torch.as_tensor(report.nlml) < before).all())
    assert not torch.equal(sparse.inducing_inputs.detach(), z0)  # learnt inducing inputs
    x_test = torch.rand(200, 2, generator=generator, dtype=DTYPE) * 3.6 - 1.8
    rmse = (sparse.predict(x_test)[0] - smooth_function(x_test)).square().mean(0).sqrt()
    assert bool((rmse < 0.03).all()), rmse


def test_matlab_route_inducing_only(spread_data):
    exact = spread_data["exact"]
    sparse = SparseDynamicsGP.from_exact(exact, num_inducing=8, generator=torch.Generator().manual_seed(1))
    before = sparse.negative_log_marginal_likelihood().detach().sum()
    report = train_gp(sparse, train_hyperparameters=False, max_iter=30)
    torch.testing.assert_close(sparse.lengthscales, exact.lengthscales, rtol=0, atol=0)  # hyps fixed
    assert float(report.nlml.sum()) < float(before)


def test_seeded_inducing_and_growth(generator):
    x = torch.rand(50, 2, generator=generator, dtype=DTYPE)
    y = x.sum(1, keepdim=True)
    a = SparseDynamicsGP(x, y, num_inducing=20, generator=torch.Generator().manual_seed(9))
    b = SparseDynamicsGP(x, y, num_inducing=20, generator=torch.Generator().manual_seed(9))
    assert torch.equal(a.inducing_inputs, b.inducing_inputs)
    small = SparseDynamicsGP(x[:10], y[:10], num_inducing=20, generator=torch.Generator().manual_seed(9))
    assert small.num_inducing == 10
    first = small.posterior()
    small.set_data(x, y)  # more data: inducing inputs grow to min(20, N), the old ones kept
    assert small.num_inducing == 20 and torch.equal(small.inducing_inputs[:10].detach(), x[:10])
    assert small.posterior() is not first and small.posterior().inputs.shape == (20, 2)
    small.resample_inducing(torch.Generator().manual_seed(2))
    assert small.num_inducing == 20


def test_cache_invalidated_by_inducing_inputs(spread_data):
    sparse = SparseDynamicsGP.from_exact(
        spread_data["exact"], num_inducing=10, generator=torch.Generator().manual_seed(0)
    )
    first = sparse.posterior()
    sparse.inducing_inputs.data[0] += 0.5
    second = sparse.posterior()
    assert second is not first and not torch.equal(second.inputs, first.inputs)


def test_snr_retrain_keeps_shared_inducing(generator):
    x = torch.rand(120, 2, generator=generator, dtype=DTYPE) * 4.0 - 2.0
    sparse = SparseDynamicsGP(
        x, smooth_function(x), num_inducing=30, generator=torch.Generator().manual_seed(0)
    )
    # noise-free targets: the SNR control must add noise (and say so) for every output
    with pytest.warns(PILCONumericalWarning, match=r"SNR \S+ > 500; added noise") as record:
        report = train_gp(sparse, max_iter=40, generator=generator)
    noise_warnings = [
        w for w in record if issubclass(w.category, PILCONumericalWarning) and "added noise" in str(w.message)
    ]
    assert len(noise_warnings) == sparse.num_outputs  # one per output
    assert bool((report.snr <= 500).all()) and report.noise_added.all()
    assert sparse.num_inducing == 30 and math.isfinite(float(report.nlml.sum()))

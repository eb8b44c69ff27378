"""DynamicsGP: recovery of a known function, the moment-matching cache, predictions and failure paths."""

from __future__ import annotations

import math
import warnings

import gpytorch
import pytest
import torch
from conftest import smooth_function

from sb3_pilco.common.warnings import PILCOInputWarning, PILCONumericalWarning
from sb3_pilco.models import DynamicsGP, se_ard_kernel, train_gp
from sb3_pilco.moment_matching.types import GPPosterior

DTYPE = torch.float64


def gpytorch_predict(model: DynamicsGP, x_test: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """gpytorch's own exact predictive mean and latent variance, ``(B, E)`` each (fresh prediction cache)."""
    model.train()  # clears gpytorch's prediction cache
    model.eval()
    with (
        torch.no_grad(),
        gpytorch.settings.fast_pred_var(False),
        gpytorch.settings.max_cholesky_size(1_000_000),
    ):
        out = model(x_test.expand(model.num_outputs, *x_test.shape))
    model.train()
    return out.mean.T, out.variance.T


def direct_posterior(model: DynamicsGP) -> tuple[torch.Tensor, torch.Tensor]:
    """β and K̃⁻¹ by a plain dense solve from the public hyperparameters."""
    x, y = model.inputs, model.targets
    k = se_ard_kernel(x, x, model.lengthscales, model.signal_var)
    k_noisy = k + model.noise_var[:, None, None] * torch.eye(x.shape[0], dtype=DTYPE)
    beta = torch.linalg.solve(k_noisy, (y - model.mean_const).T.unsqueeze(-1)).squeeze(-1)
    return beta, torch.linalg.inv(k_noisy)


def test_recovers_known_smooth_function(smooth_data, generator):
    model = DynamicsGP(smooth_data["x"], smooth_data["y"])
    report = train_gp(model, generator=generator)
    mean, var = model.predict(smooth_data["x_test"])
    rmse = (mean - smooth_data["y_test"]).square().mean(0).sqrt()
    assert mean.shape == (200, 2) and var.shape == (200, 2)
    assert bool((rmse < 0.02).all()), rmse
    # the learnt noise std is close to the true 0.01
    assert torch.allclose(model.noise_var.sqrt(), torch.full((2,), 0.01, dtype=DTYPE), rtol=0.3)
    # calibrated: most errors within 3 predictive std (latent + noise)
    z = (mean - smooth_data["y_test"]).abs() / (var + model.noise_var).sqrt()
    assert float((z < 3).double().mean()) > 0.95
    assert report.nlml.shape == (2,) and bool((report.iterations > 0).all())
    assert not report.noise_added.any()


def test_structure_and_initialisation(small_model_data):
    x, y = small_model_data["x"], small_model_data["y"]
    model = DynamicsGP(x, y)
    assert (model.num_outputs, model.input_dim, model.num_data) == (2, 3, 40)
    assert model.covar_module.batch_shape == torch.Size([2])
    assert model.likelihood.noise_covar.raw_noise.shape == (2, 1)
    assert all(p.dtype == DTYPE for p in model.parameters())
    # MATLAB initialisation (gp/train.m)
    assert torch.allclose(model.lengthscales, x.std(0).expand(2, 3))
    assert torch.allclose(model.signal_var, y.std(0) ** 2)
    assert torch.allclose(model.noise_var, (y.std(0) / 10) ** 2)
    assert torch.allclose(model.snr, torch.full((2,), 10.0, dtype=DTYPE))
    assert float(model.likelihood.noise_covar.raw_noise_constraint.lower_bound) == model.noise_floor == 1e-8


def test_posterior_matches_gpytorch_predictions(small_model_data):
    model = DynamicsGP(small_model_data["x"], small_model_data["y"])
    model.set_hyperparameters(
        lengthscales=torch.tensor([[1.0, 1.5, 2.0], [0.7, 1.2, 3.0]]),
        signal_var=[1.3, 0.8],
        noise_var=[0.01, 0.02],
    )
    x_test = small_model_data["x_test"]
    post = model.posterior()
    assert isinstance(post, GPPosterior)
    assert post.inputs.shape == (40, 3) and post.beta.shape == (2, 40) and post.k_inv.shape == (2, 40, 40)
    assert (
        post.lengthscales.shape == (2, 3) and post.signal_var.shape == (2,) and post.noise_var.shape == (2,)
    )
    assert torch.equal(post.mean_const, torch.zeros(2, dtype=DTYPE))
    assert not post.beta.requires_grad and not post.k_inv.requires_grad
    ref_mean, ref_var = gpytorch_predict(model, x_test)
    kstar = se_ard_kernel(post.inputs, x_test, post.lengthscales, post.signal_var)  # (E, N, B)
    mean_from_beta = torch.einsum("en,enb->be", post.beta, kstar)
    var_from_kinv = post.signal_var - torch.einsum("enb,enm,emb->be", kstar, post.k_inv, kstar)
    torch.testing.assert_close(mean_from_beta, ref_mean, atol=1e-10, rtol=0)
    torch.testing.assert_close(var_from_kinv, ref_var, atol=1e-10, rtol=0)
    mean, var = model.predict(x_test)
    torch.testing.assert_close(mean, ref_mean, atol=1e-10, rtol=0)
    torch.testing.assert_close(var, ref_var, atol=1e-10, rtol=0)
    beta, k_inv = direct_posterior(model)
    torch.testing.assert_close(post.beta, beta, atol=1e-9, rtol=1e-9)
    torch.testing.assert_close(post.k_inv, k_inv, atol=1e-8, rtol=1e-8)
    assert torch.equal(post.k_inv, post.k_inv.transpose(-1, -2))


def test_cache_reused_until_something_changes(small_model_data):
    x, y = small_model_data["x"], small_model_data["y"]
    model = DynamicsGP(x, y)
    first = model.posterior()
    assert model.posterior() is first
    model.predict(small_model_data["x_test"])
    assert model.posterior() is first


def test_cache_invalidated_by_same_size_data(small_model_data):
    """The gp0.m bug (cache keyed on N only): same N, different values must give a new posterior."""
    x, y = small_model_data["x"], small_model_data["y"]
    model = DynamicsGP(x, y)
    first = model.posterior()
    before = model.predict(small_model_data["x_test"])[0]
    model.set_data(x + 0.3, y.flip(0))
    second = model.posterior()
    assert second is not first
    assert torch.equal(second.inputs, x + 0.3)
    beta, _ = direct_posterior(model)
    torch.testing.assert_close(second.beta, beta, atol=1e-9, rtol=1e-9)
    ref_mean, _ = gpytorch_predict(model, small_model_data["x_test"])
    after = model.predict(small_model_data["x_test"])[0]
    torch.testing.assert_close(after, ref_mean, atol=1e-10, rtol=0)
    assert not torch.allclose(before, after)
    # also when the new values are identical (every set_data invalidates)
    model.set_data(x + 0.3, y.flip(0))
    assert model.posterior() is not second


def test_cache_invalidated_by_hyperparameters(small_model_data):
    model = DynamicsGP(small_model_data["x"], small_model_data["y"])
    first = model.posterior()
    model.set_hyperparameters(signal_var=[2.0, 3.0])
    second = model.posterior()
    assert second is not first and torch.allclose(second.signal_var, torch.tensor([2.0, 3.0], dtype=DTYPE))
    # a change that bypasses autograd's version counter (.data) is still caught by the snapshot
    model.covar_module.base_kernel.raw_lengthscale.data += 0.1
    third = model.posterior()
    assert third is not second
    torch.testing.assert_close(third.lengthscales, second.lengthscales * math.exp(0.1))
    ref_mean, ref_var = gpytorch_predict(model, small_model_data["x_test"])
    mean, var = model.predict(small_model_data["x_test"])
    torch.testing.assert_close(mean, ref_mean, atol=1e-10, rtol=0)
    torch.testing.assert_close(var, ref_var, atol=1e-10, rtol=0)
    # an optimiser step (in-place update) too
    opt = torch.optim.SGD(model.per_output_parameters(), lr=1e-2)
    model.negative_log_marginal_likelihood().sum().backward()
    opt.step()
    assert model.posterior() is not third


def test_posterior_with_autograd(small_model_data):
    model = DynamicsGP(small_model_data["x"], small_model_data["y"])
    post = model.posterior(requires_grad=True)
    assert post.beta.requires_grad and post.k_inv.requires_grad
    post.beta.sum().backward()
    raw = model.covar_module.base_kernel.raw_lengthscale
    assert raw.grad is not None and bool(torch.isfinite(raw.grad).all())
    cached = model.posterior()
    torch.testing.assert_close(cached.beta, post.beta.detach(), atol=1e-12, rtol=0)


def test_set_data_keeps_hyperparameters_and_validates(small_model_data):
    x, y = small_model_data["x"], small_model_data["y"]
    model = DynamicsGP(x, y)
    model.set_hyperparameters(lengthscales=2.0)
    model.set_data(torch.cat([x, x + 1]), torch.cat([y, y]))
    assert model.num_data == 80 and torch.allclose(model.lengthscales, torch.full((2, 3), 2.0, dtype=DTYPE))
    with pytest.raises(ValueError, match="3 columns"):
        model.set_data(x[:, :2], y)
    with pytest.raises(ValueError, match="2 columns"):
        model.set_data(x, y[:, :1])
    with pytest.raises(ValueError, match="rows"):
        model.set_data(x, y[:10])
    bad = x.clone()
    bad[3, 1] = float("nan")
    with pytest.raises(ValueError, match="NaN or inf"):
        model.set_data(bad, y)
    with pytest.raises(ValueError, match="shape"):
        DynamicsGP(x[0], y)
    with pytest.raises(ValueError, match="> 0"):
        model.set_hyperparameters(signal_var=-1.0)


def test_inputs_are_copied(small_model_data):
    x, y = small_model_data["x"].clone(), small_model_data["y"]
    model = DynamicsGP(x, y)
    first = model.posterior()
    x += 100.0  # mutating the caller's tensor must not affect the model
    assert torch.equal(model.posterior().inputs, small_model_data["x"]) and model.posterior() is first


def test_nlpd_matches_direct_gaussian_density(small_model_data):
    model = DynamicsGP(small_model_data["x"], small_model_data["y"])
    x_test = small_model_data["x_test"]
    y_test = torch.randn(25, 2, generator=torch.Generator().manual_seed(5), dtype=DTYPE)
    mean, var = model.predict(x_test)
    density = torch.distributions.Normal(mean, (var + model.noise_var).sqrt())
    expected = -density.log_prob(y_test).sum(-1)
    torch.testing.assert_close(model.nlpd(x_test, y_test), expected, atol=1e-12, rtol=1e-12)
    assert model.nlpd(x_test, y_test).shape == (25,)
    with pytest.raises(ValueError):
        model.nlpd(x_test, y_test[:3])


def test_cholesky_failure_warns_with_jitter_not_nan():
    """Duplicated inputs with (almost) zero noise: K̃ is singular; safe_cholesky adds jitter and warns."""
    gen = torch.Generator().manual_seed(7)
    base = torch.randn(5, 2, generator=gen, dtype=DTYPE)
    x = base.repeat(20, 1)
    y = torch.sin(x).sum(1, keepdim=True)
    model = DynamicsGP(x, y, noise_floor=0.0)
    model.set_hyperparameters(noise_var=0.0)
    with pytest.warns(PILCONumericalWarning, match="jitter"):
        post = model.posterior()
    assert bool(torch.isfinite(post.beta).all()) and bool(torch.isfinite(post.k_inv).all())
    mean, var = model.predict(base)
    assert bool(torch.isfinite(mean).all()) and bool(torch.isfinite(var).all())
    torch.testing.assert_close(mean, torch.sin(base).sum(1, keepdim=True), atol=1e-4, rtol=0)


def test_output_subset_and_assign(small_model_data):
    model = DynamicsGP(small_model_data["x"], small_model_data["y"])
    model.set_hyperparameters(signal_var=[1.0, 2.0], noise_var=[0.1, 0.2])
    sub = model.output_subset([1])
    assert sub.num_outputs == 1 and torch.equal(sub.targets, model.targets[:, 1:])
    torch.testing.assert_close(sub.signal_var, torch.tensor([2.0], dtype=DTYPE))
    sub.set_hyperparameters(signal_var=5.0)
    model.assign_outputs([1], sub)
    torch.testing.assert_close(model.signal_var, torch.tensor([1.0, 5.0], dtype=DTYPE))
    with pytest.raises(ValueError, match="out of range"):
        model.output_subset([2])


def test_sanity_warnings(small_model_data):
    model = DynamicsGP(small_model_data["x"], small_model_data["y"])
    assert model.sanity_messages() == []
    model.set_hyperparameters(lengthscales=torch.tensor([1e4, 1.0, 1.0]), signal_var=[1e4, 1.0])
    with pytest.warns(PILCOInputWarning) as record:
        messages = model.warn_if_doubtful()
    text = " ".join(messages)
    assert len(record) == len(messages) >= 2
    assert "signal std" in text and "exceed 100 x" in text


def test_constant_input_column_warns():
    gen = torch.Generator().manual_seed(3)
    x = torch.cat([torch.randn(20, 1, generator=gen, dtype=DTYPE), torch.ones(20, 1, dtype=DTYPE)], dim=1)
    y = torch.sin(x[:, :1])
    with pytest.warns(PILCOInputWarning, match="constant"):
        model = DynamicsGP(x, y)
    assert bool(torch.isfinite(model.lengthscales).all())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mean, _ = model.predict(x)
    assert bool(torch.isfinite(mean).all())


def test_smooth_function_helper_shape():
    assert smooth_function(torch.zeros(4, 2, dtype=DTYPE)).shape == (4, 2)


@pytest.mark.parametrize("with_mean", [False, True])
def test_fast_nlml_matches_gpytorch_value_and_gradient(small_model_data, with_mean):
    from sb3_pilco.models import RewardModel

    if with_mean:
        model = RewardModel(small_model_data["x"], -small_model_data["y"][:, 0].abs(), prior_mean="target")
    else:
        model = DynamicsGP(small_model_data["x"], small_model_data["y"])
        model.set_hyperparameters(lengthscales=[[1.0, 1.5, 2.0], [0.7, 1.2, 3.0]], noise_var=[0.01, 0.3])
    grads = []
    values = []
    for via in (False, True):
        for p in model.per_output_parameters():
            p.grad = None
        value = model.negative_log_marginal_likelihood(via_gpytorch=via)
        (value * torch.arange(1.0, value.shape[0] + 1, dtype=DTYPE)).sum().backward()
        values.append(value.detach())
        grads.append(torch.cat([p.grad.flatten() for p in model.per_output_parameters()]))
    torch.testing.assert_close(values[0], values[1], atol=1e-9, rtol=1e-12)
    torch.testing.assert_close(grads[0], grads[1], atol=1e-9, rtol=1e-9)


def test_fast_nlml_gradcheck(small_model_data):
    from sb3_pilco.models._exact_nlml import ExactNLML

    x = small_model_data["x"][:12]
    r = small_model_data["y"][:12].T
    ls = torch.tensor([[1.0, 1.5, 2.0], [0.7, 1.2, 3.0]], dtype=DTYPE, requires_grad=True)
    sv = torch.tensor([1.3, 0.8], dtype=DTYPE, requires_grad=True)
    nv = torch.tensor([0.05, 0.1], dtype=DTYPE, requires_grad=True)
    assert torch.autograd.gradcheck(lambda a, b, c: ExactNLML.apply(x, r, a, b, c), (ls, sv, nv))


def test_state_dict_and_deepcopy_round_trip(small_model_data):
    import copy

    model = DynamicsGP(small_model_data["x"], small_model_data["y"])
    model.set_hyperparameters(lengthscales=[[1.0, 1.5, 2.0], [0.7, 1.2, 3.0]], signal_var=[1.3, 0.8])
    x_test = small_model_data["x_test"]
    expected = model.predict(x_test)
    fresh = DynamicsGP(small_model_data["x"], small_model_data["y"])
    fresh.posterior()
    fresh.load_state_dict(model.state_dict())
    torch.testing.assert_close(fresh.predict(x_test), expected, atol=0, rtol=0)  # the cache noticed the load
    torch.testing.assert_close(copy.deepcopy(model).predict(x_test), expected, atol=0, rtol=0)

"""train_gp: hypCurb penalty, SNR control, warm start, fallback, per-output vs joint."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import torch
from conftest import smooth_function

import sb3_pilco.models.training as training
from sb3_pilco.common.numerics import get_settings, numerics
from sb3_pilco.common.warnings import PILCONumericalWarning
from sb3_pilco.models import DynamicsGP, GPTrainingReport, hyp_curb_penalty, train_gp

DTYPE = torch.float64


# ---------------------------------------------------------------------------------------------- hypCurb
def test_hyp_curb_flat_inside_wall_outside():
    std = torch.tensor([2.0, 0.5], dtype=DTYPE)
    inside = hyp_curb_penalty(
        std[None] * torch.tensor([[3.0, 0.2]], dtype=DTYPE), torch.tensor([1.0]), torch.tensor([1e-3]), std
    )
    assert float(inside) < 1e-8  # SNR 30, lengthscales within a factor 5 of the input std
    ls_wall = hyp_curb_penalty(
        std[None] * torch.tensor([[1e4, 1.0]], dtype=DTYPE), torch.tensor([1.0]), torch.tensor([1e-2]), std
    )
    assert float(ls_wall) == pytest.approx(2.0**30, rel=1e-9)  # log(1e4)/log(100) = 2
    small_ls = hyp_curb_penalty(
        std[None] * torch.tensor([[1.0, 1e-4]], dtype=DTYPE), torch.tensor([1.0]), torch.tensor([1e-2]), std
    )
    assert float(small_ls) == pytest.approx(2.0**30, rel=1e-9)  # p even: also curbs tiny lengthscales
    snr_wall = hyp_curb_penalty(std[None], torch.tensor([1.0]), torch.tensor([1e-12]), std)
    assert float(snr_wall) == pytest.approx(2.0**30, rel=1e-9)  # SNR 1e6 = 1000²
    # just inside vs just outside the box: a jump of many orders of magnitude
    at_0_9 = hyp_curb_penalty(std[None], torch.tensor([1.0]), torch.tensor([1000.0 ** (-2 * 0.9)]), std)
    at_1_1 = hyp_curb_penalty(std[None], torch.tensor([1.0]), torch.tensor([1000.0 ** (-2 * 1.1)]), std)
    assert float(at_0_9) < 0.05 and float(at_1_1) > 10.0


def test_hyp_curb_gradient_matches_analytic():
    settings = get_settings()
    p, ls, snr = settings.curb_power, settings.curb_ls, settings.curb_snr
    std = torch.tensor([2.0, 0.5, 1.0], dtype=DTYPE)
    log_ls = torch.log(std) + torch.tensor([[1.3 * math.log(ls), -0.7 * math.log(ls), 0.1]], dtype=DTYPE)
    log_ls.requires_grad_(True)
    log_sf = torch.tensor([0.2], dtype=DTYPE, requires_grad=True)
    log_sn = torch.tensor([0.2 - 1.2 * math.log(snr)], dtype=DTYPE, requires_grad=True)
    value = hyp_curb_penalty(log_ls.exp(), (2 * log_sf).exp(), (2 * log_sn).exp(), std)
    value.sum().backward()
    u = (log_ls.detach() - std.log()) / math.log(ls)
    expected_ls = p * (log_ls.detach() - std.log()) ** (p - 1) / math.log(ls) ** p
    expected_sf = p * (log_sf.detach() - log_sn.detach()) ** (p - 1) / math.log(snr) ** p
    torch.testing.assert_close(log_ls.grad, expected_ls, rtol=1e-10, atol=0)
    torch.testing.assert_close(log_sf.grad, expected_sf, rtol=1e-10, atol=0)
    torch.testing.assert_close(log_sn.grad, -expected_sf, rtol=1e-10, atol=0)  # opposite sign on log σ_ε
    torch.testing.assert_close(value, (u**p).sum(-1) + ((log_sf - log_sn).detach() / math.log(snr)) ** p)
    assert torch.autograd.gradcheck(
        lambda a: hyp_curb_penalty(a.exp(), (2 * log_sf.detach()).exp(), (2 * log_sn.detach()).exp(), std),
        (log_ls.detach().clone().requires_grad_(True),),
    )


def test_hyp_curb_settings_and_validation():
    std = torch.ones(1, dtype=DTYPE)
    with numerics(curb_snr=10.0):
        value = hyp_curb_penalty(torch.ones(1, 1), torch.tensor([1.0]), torch.tensor([1e-4]), std)
    assert float(value) == pytest.approx(2.0**30, rel=1e-9)  # SNR 100 = 10²
    with pytest.raises(ValueError, match="exceed 1"):
        hyp_curb_penalty(torch.ones(1, 1), torch.ones(1), torch.ones(1), std, ls=1.0)


# ---------------------------------------------------------------------------------------------- SNR control
def test_snr_control_brings_every_output_under_threshold(smooth_data, generator):
    clean = smooth_function(smooth_data["x"])  # noise-free targets: SNR explodes
    model = DynamicsGP(smooth_data["x"], clean)
    with pytest.warns(PILCONumericalWarning, match="added noise") as record:
        report = train_gp(model, generator=generator)
    threshold = get_settings().snr_threshold
    assert bool((report.snr_before_noise > threshold).all())
    assert bool((report.snr <= threshold).all()) and bool((model.snr <= threshold).all())
    np.testing.assert_allclose(report.snr, model.snr.numpy(), rtol=1e-12)
    assert report.noise_added.all() and report.outputs_with_noise == (0, 1)
    assert len([w for w in record if issubclass(w.category, PILCONumericalWarning)]) >= 2
    target_std = clean.std(0).numpy()
    np.testing.assert_allclose(report.noise_fraction, 0.01 * 2.0 ** (report.noise_rounds - 1))
    np.testing.assert_allclose(report.noise_std, report.noise_fraction * target_std, rtol=1e-12)
    # the noisy targets are what the model now holds; the noise has the reported size
    residual = (model.targets - clean).std(0).numpy()
    np.testing.assert_allclose(residual, report.noise_std, rtol=0.25)
    assert any("added noise" in m for m in report.messages)


def test_snr_control_iterates_and_retrains_only_high_outputs(smooth_data, generator):
    y = smooth_function(smooth_data["x"])
    y[:, 1] += 0.05 * torch.randn(150, generator=generator, dtype=DTYPE)  # output 1 is noisy: SNR fine
    model = DynamicsGP(smooth_data["x"], y)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PILCONumericalWarning)
        report = train_gp(model, noise_fraction=1e-3, generator=generator)
    assert report.outputs_with_noise == (0,)
    assert report.noise_rounds[0] >= 2  # 0.1 % noise leaves SNR near the hypCurb wall (1000): doubled
    assert report.snr[0] <= 500
    torch.testing.assert_close(model.targets[:, 1], y[:, 1], rtol=0, atol=0)  # untouched


def test_snr_control_can_be_disabled(smooth_data, generator):
    model = DynamicsGP(smooth_data["x"], smooth_function(smooth_data["x"]))
    report = train_gp(model, snr_threshold=math.inf, generator=generator, warn=False)
    assert not report.noise_added.any() and bool((report.snr > 500).all())


def test_snr_control_reports_failure(smooth_data, generator):
    model = DynamicsGP(smooth_data["x"], smooth_function(smooth_data["x"]))
    with pytest.warns(PILCONumericalWarning, match="still above"):
        report = train_gp(model, noise_fraction=1e-6, max_noise_rounds=1, generator=generator)
    assert bool((report.snr > 500).all())


# ---------------------------------------------------------------------------------------------- optimiser
def test_report_contents_and_log_dict(small_model_data, generator):
    model = DynamicsGP(small_model_data["x"], small_model_data["y"])
    report = train_gp(model, generator=generator)
    assert isinstance(report, GPTrainingReport) and report.num_outputs == 2
    for name in ("nlml", "penalty", "snr", "signal_var", "noise_var", "iterations", "seconds", "fallback"):
        assert getattr(report, name).shape == (2,)
    assert report.lengthscales.shape == (2, 3)
    np.testing.assert_allclose(report.nlml, model.negative_log_marginal_likelihood().detach().numpy())
    assert report.total_seconds >= report.seconds.max() > 0
    logged = report.log_dict()
    assert logged["train/gp_neg_log_marglik"] == pytest.approx(report.nlml.sum())
    assert "train/gp_nlml_d1" in logged and all(len(k) <= 36 for k in logged)


def test_training_decreases_penalised_objective(small_model_data, generator):
    model = DynamicsGP(small_model_data["x"], small_model_data["y"])
    std = model.inputs.std(0)
    before = (
        model.negative_log_marginal_likelihood()
        + hyp_curb_penalty(model.lengthscales, model.signal_var, model.noise_var, std)
    ).detach()
    report = train_gp(model, generator=generator)
    after = torch.as_tensor(report.nlml + report.penalty)
    assert bool((after < before - 1.0).all())
    # at the optimum the gradient of the (N-normalised) objective is small
    for p in model.per_output_parameters():
        p.grad = None
    (training._objective(model, std)).sum().backward()
    grads = torch.cat([p.grad.flatten() for p in model.per_output_parameters()])
    assert float(grads.abs().max()) < 1e-4


def test_per_output_equals_joint(smooth_data, generator):
    """The objective separates over outputs, so both modes reach the same optimum (unimodal data here)."""
    a = DynamicsGP(smooth_data["x"], smooth_data["y"])
    b = DynamicsGP(smooth_data["x"], smooth_data["y"])
    ra = train_gp(a, per_output=True, generator=generator)
    rb = train_gp(b, per_output=False, generator=generator)
    np.testing.assert_allclose(ra.nlml + ra.penalty, rb.nlml + rb.penalty, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(ra.lengthscales, rb.lengthscales, rtol=1e-3)
    assert rb.iterations[0] == rb.iterations[1]  # joint mode: one shared optimisation


def test_warm_start_needs_fewer_iterations(smooth_data, generator):
    x, y = smooth_data["x"], smooth_data["y"]
    model = DynamicsGP(x[:100], y[:100])
    train_gp(model, generator=generator)
    model.set_data(x, y)
    warm = train_gp(model, generator=generator)
    cold = train_gp(DynamicsGP(x, y), generator=generator)
    assert warm.iterations.sum() < cold.iterations.sum()
    np.testing.assert_allclose(warm.nlml, cold.nlml, rtol=1e-4)


def test_reinitialize(small_model_data, generator):
    model = DynamicsGP(small_model_data["x"], small_model_data["y"])
    model.set_hyperparameters(lengthscales=50.0)
    train_gp(model, max_iter=1, reinitialize=True, generator=generator)
    assert bool((model.lengthscales < 20).all())


def test_adam_fallback_when_lbfgs_fails(small_model_data, generator, monkeypatch):
    def failing_lbfgs(*args, **kwargs):
        return 0, 1, "NonFiniteObjective: the GP objective = nan"  # as if the first evaluation had been NaN

    monkeypatch.setattr(training, "_run_lbfgs", failing_lbfgs)
    model = DynamicsGP(small_model_data["x"], small_model_data["y"])
    start = model.negative_log_marginal_likelihood().detach()
    # a failure is warned with its cause even when the caller asked for no warnings
    with pytest.warns(
        PILCONumericalWarning, match=r"output 0: .*1x NonFiniteObjective: the GP objective = nan"
    ):
        report = train_gp(model, adam_steps=150, generator=generator, warn=False)
    assert report.fallback.all() and bool((report.evaluations >= 150).all())
    assert bool((torch.as_tensor(report.nlml) < start).all())
    assert report.log_dict()["train/gp_n_fallback"] == model.num_outputs
    assert sum("hyperparameter search stopped" in m for m in report.messages) == model.num_outputs


def test_a_fit_without_failures_warns_nothing_of_them(small_model_data, generator):
    model = DynamicsGP(small_model_data["x"], small_model_data["y"])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        report = train_gp(model, generator=generator)
    assert not report.fallback.any() and report.log_dict()["train/gp_n_fallback"] == 0
    assert not [w for w in caught if "hyperparameter search stopped" in str(w.message)]


def test_lbfgs_stops_on_nan_and_restores_best_point(small_model_data, monkeypatch):
    model = DynamicsGP(small_model_data["x"], small_model_data["y"])
    std = model.inputs.std(0)
    calls = {"n": 0}
    original = training._objective

    def flaky_objective(m, s):
        calls["n"] += 1
        value = original(m, s)
        return value * float("nan") if calls["n"] == 4 else value

    monkeypatch.setattr(training, "_objective", flaky_objective)
    params = model.per_output_parameters()
    iterations, evaluations, failure = training._run_lbfgs(model, params, std, 50)
    assert failure == "NonFiniteObjective: the GP objective = nan" and evaluations == 4
    monkeypatch.setattr(training, "_objective", original)
    value = training._objective(model, std)
    assert bool(torch.isfinite(value).all())
    assert bool(torch.isfinite(torch.cat([p.detach().flatten() for p in params])).all())


def test_restarts_keep_the_best(small_model_data):
    plain = DynamicsGP(small_model_data["x"], small_model_data["y"])
    restarted = DynamicsGP(small_model_data["x"], small_model_data["y"])
    r0 = train_gp(plain, generator=torch.Generator().manual_seed(0))
    r2 = train_gp(restarted, n_restarts=2, generator=torch.Generator().manual_seed(0))
    assert bool((r2.nlml + r2.penalty <= r0.nlml + r0.penalty + 1e-6).all())
    assert bool((r2.iterations > r0.iterations).all())


def test_argument_validation(small_model_data):
    model = DynamicsGP(small_model_data["x"], small_model_data["y"])
    with pytest.raises(ValueError, match="max_iter"):
        train_gp(model, max_iter=0)
    with pytest.raises(ValueError, match="noise_fraction"):
        train_gp(model, noise_fraction=0.0)

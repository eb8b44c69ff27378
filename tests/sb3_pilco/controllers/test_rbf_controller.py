"""RBFController (congp / gp2) against the controller contract, plus its specific choices."""

from __future__ import annotations

import pytest
import torch

from sb3_pilco.common.numerics import get_settings, numerics
from sb3_pilco.controllers import RBFController
from sb3_pilco.moment_matching import gp_moments
from tests.support.contracts import ControllerContract

F64 = torch.float64


class TestRBFController(ControllerContract):
    state_dim = 3
    action_dim = 2
    cov_jitter = get_settings().rbf_policy_jitter  # gp2.m's 1e-6 on the diagonal

    def make_controller(self, generator):
        ctrl = RBFController(self.state_dim, self.action_dim, n_basis=6, generator=generator)
        with torch.no_grad():
            ctrl.pseudo_targets.mul_(10.0)  # O(1) actions, so the MC check is not trivially small
            ctrl.log_lengthscales.uniform_(-0.3, 0.3, generator=generator)
        return ctrl


def test_beta_solves_the_pseudo_data_system():
    ctrl = RBFController(2, 1, n_basis=5, generator=torch.Generator().manual_seed(0))
    beta = ctrl.beta()
    diff = (ctrl.pseudo_inputs[:, None] - ctrl.pseudo_inputs[None]) / ctrl.lengthscales[0]
    gram = torch.exp(-0.5 * diff.square().sum(-1)) + 0.01**2 * torch.eye(5, dtype=F64)
    torch.testing.assert_close(gram @ beta[0], ctrl.pseudo_targets[:, 0], rtol=1e-10, atol=1e-12)
    with numerics(rbf_policy_noise_std=0.1):
        assert not torch.allclose(ctrl.beta(), beta)


def test_moments_are_gp2_plus_jitter():
    ctrl = RBFController(2, 2, n_basis=4, generator=torch.Generator().manual_seed(1))
    mean = torch.tensor([0.1, -0.2], dtype=F64)
    cov = torch.tensor([[0.3, 0.05], [0.05, 0.2]], dtype=F64)
    ref = gp_moments(
        mean,
        cov,
        inputs=ctrl.pseudo_inputs,
        beta=ctrl.beta(),
        k_inv=None,
        lengthscales=ctrl.lengthscales,
        signal_var=torch.ones(2, dtype=F64),
    )
    out = ctrl.moments(mean, cov)
    torch.testing.assert_close(out.cov - ref.cov, 1e-6 * torch.eye(2, dtype=F64), rtol=0, atol=1e-15)
    torch.testing.assert_close(out.mean, ref.mean, rtol=0, atol=0)


def test_init_draws_centres_from_the_start_distribution():
    mean = torch.tensor([5.0, -3.0], dtype=F64)
    cov = torch.tensor([[0.04, 0.0], [0.0, 0.0]], dtype=F64)  # singular is fine
    ctrl = RBFController(
        2, 1, n_basis=2000, init_mean=mean, init_cov=cov, generator=torch.Generator().manual_seed(2)
    )
    x = ctrl.pseudo_inputs.detach()
    se = 0.2 / 2000**0.5
    assert abs(x[:, 0].mean().item() - 5.0) < 5 * se
    assert bool((x[:, 1] == -3.0).all())
    assert abs(ctrl.pseudo_targets.std().item() - 0.1) < 0.01
    assert bool((ctrl.log_lengthscales == 0).all())


def test_rejects_bad_init():
    with pytest.raises(ValueError, match="init_mean"):
        RBFController(2, 1, init_mean=[0.0])
    with pytest.raises(ValueError, match="positive semi-definite"):
        RBFController(2, 1, init_cov=[[1.0, 0.0], [0.0, -1.0]])


def test_given_inputs_and_lengthscales_are_used_and_the_targets_drawn_as_before():
    inputs = torch.tensor([[0.0, 1.0], [2.0, -1.0], [0.5, 0.5]], dtype=F64)
    lengthscales = torch.tensor([0.5, 3.0], dtype=F64)
    ctrl = RBFController(
        2,
        2,
        n_basis=3,
        init_inputs=inputs,
        init_lengthscales=lengthscales,
        generator=torch.Generator().manual_seed(4),
    )
    torch.testing.assert_close(ctrl.pseudo_inputs.detach(), inputs, rtol=0, atol=0)
    torch.testing.assert_close(ctrl.lengthscales.detach(), lengthscales.expand(2, 2), rtol=1e-15, atol=0)
    # the targets are the draw after the centres' draw of the default path: only those are not drawn
    gen = torch.Generator().manual_seed(4)
    expected = 0.1 * torch.randn(3, 2, dtype=F64, generator=gen)
    torch.testing.assert_close(ctrl.pseudo_targets.detach(), expected, rtol=0, atol=0)
    inputs[0, 0] = 9.0  # a copy, not a view of the caller's tensor
    assert ctrl.pseudo_inputs[0, 0].item() == 0.0
    clone = RBFController(**ctrl.init_kwargs())
    torch.testing.assert_close(clone.pseudo_inputs, ctrl.pseudo_inputs, rtol=0, atol=0)
    torch.testing.assert_close(clone.log_lengthscales, ctrl.log_lengthscales, rtol=0, atol=0)


def test_without_given_inputs_the_draws_are_unchanged():
    a = RBFController(3, 1, n_basis=4, generator=torch.Generator().manual_seed(6))
    gen = torch.Generator().manual_seed(6)
    inputs = torch.randn(4, 3, dtype=F64, generator=gen)  # mean 0, cov I
    targets = 0.1 * torch.randn(4, 1, dtype=F64, generator=gen)
    torch.testing.assert_close(a.pseudo_inputs.detach(), inputs, rtol=0, atol=0)
    torch.testing.assert_close(a.pseudo_targets.detach(), targets, rtol=0, atol=0)
    assert bool((a.log_lengthscales == 0).all())
    assert "init_inputs" not in a.init_kwargs() and "init_lengthscales" not in a.init_kwargs()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(init_inputs=torch.zeros(2, 2)), r"init_inputs must have shape \(3, 2\)"),
        (dict(init_inputs=[[0.0, 0.0], [1.0, float("nan")], [0.0, 1.0]]), "init_inputs must be finite"),
        (dict(init_lengthscales=[1.0]), r"init_lengthscales must have shape \(2,\)"),
        (dict(init_lengthscales=[1.0, float("inf")]), "init_lengthscales must be finite"),
        (dict(init_lengthscales=[1.0, 0.0]), "init_lengthscales must be > 0"),
    ],
)
def test_rejects_bad_given_inputs_and_lengthscales(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RBFController(2, 1, n_basis=3, **kwargs)

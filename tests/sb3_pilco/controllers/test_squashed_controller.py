"""SquashedController (conCat of a controller and gSat/gSin) against the controller contract."""

from __future__ import annotations

import pytest
import torch

from sb3_pilco.controllers import LinearController, RBFController, SquashedController
from tests.support.contracts import ControllerContract

F64 = torch.float64
LOW, HIGH = [-2.0, 0.0], [1.0, 0.5]


class TestSquashedLinear(ControllerContract):
    state_dim = 3
    action_dim = 2
    bounds = (LOW, HIGH)

    def make_controller(self, generator):
        return SquashedController(LinearController(3, 2, init_std=0.8, generator=generator), LOW, HIGH)


class TestSquashedLinearSin(TestSquashedLinear):
    def make_controller(self, generator):
        return SquashedController(
            LinearController(3, 2, init_std=0.8, generator=generator), LOW, HIGH, trapezoid=False
        )


class TestSquashedRBF(ControllerContract):
    state_dim = 3
    action_dim = 2
    bounds = (LOW, HIGH)
    moments_exact = False  # the RBF output is not Gaussian, so squashing it is the usual approximation
    # Its error here is below 1e-4 (mean 4e-5, cov 4e-5, Σ·cross 7e-5 against 2e6 samples; at most 3e-4 over
    # nine seeds), against actions of scale 0.5, covariances of 0.01 and Σ·cross of 0.03.
    approx_atol = 5e-4
    point_atol = 1e-5  # moments carry the RBF policy's 1e-6 variance jitter into the squash

    def make_controller(self, generator):
        return SquashedController(RBFController(3, 2, n_basis=5, generator=generator), LOW, HIGH)


def test_point_action_is_centre_plus_half_range_times_gsat():
    inner = LinearController(2, 2, generator=torch.Generator().manual_seed(0))
    ctrl = SquashedController(inner, LOW, HIGH)
    x = torch.randn(2, dtype=F64)
    v = inner(x)
    expected = (
        torch.tensor([-0.5, 0.25], dtype=F64)
        + torch.tensor([1.5, 0.25], dtype=F64) * (9 * torch.sin(v) + torch.sin(3 * v)) / 8
    )
    torch.testing.assert_close(ctrl(x), expected, rtol=0, atol=1e-15)


def test_rebuild_from_init_kwargs_and_validation():
    ctrl = SquashedController(RBFController(2, 1, n_basis=3), [-1.0], [1.0])
    kwargs = ctrl.init_kwargs()
    assert isinstance(kwargs["controller"], RBFController) and kwargs["controller"] is not ctrl.controller
    clone = SquashedController(**kwargs)
    with torch.no_grad():
        clone.controller.pseudo_inputs.add_(1.0)  # changing the rebuilt one leaves the original alone
    assert not torch.equal(clone.controller.pseudo_inputs, ctrl.controller.pseudo_inputs)
    with pytest.raises(TypeError, match="controller must be a Controller, got dict"):
        SquashedController({"state_dim": 2, "action_dim": 1}, [-1.0], [1.0])  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="high must be > low"):
        SquashedController(LinearController(2, 1), [1.0], [1.0])
    with pytest.raises(ValueError, match=r"low must have shape \(1,\)"):
        SquashedController(LinearController(2, 1), [0.0, 0.0], [1.0])

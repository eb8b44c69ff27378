"""Contract-test mixins for controllers and costs (after gpytorch's ``base_kernel_test_case.py``).

A concrete test class inherits a mixin and implements the factory (``make_controller`` / ``make_cost``);
the mixin supplies the tests every implementation must pass: shapes, float64 parameters, symmetric PSD
covariance, Monte-Carlo agreement (to ``approx_atol`` where the block is approximate), point-mass
consistency, batch = stack, the ``moments_fn`` block (equal to ``moments``, fresh after a parameter change,
and against Monte Carlo), gradcheck, bounds, save/load via ``init_kwargs``. A check that does not apply
(no bounds; approximate moments without a stated tolerance) is reported as skipped, never passed silently.
"""

from __future__ import annotations

from typing import Protocol

import pytest
import torch
from torch.func import functional_call

from sb3_pilco.controllers import Controller
from sb3_pilco.moment_matching.types import GaussianMoments
from tests.support.moments import (
    assert_moments_close,
    assert_moments_equal,
    assert_symmetric_psd,
    random_gaussian,
    sample_gaussian,
)

N_MC = 100_000
#: absolute tolerance of the Monte-Carlo check of exact moments (for entries with zero sampling error)
EXACT_ATOL = 1e-12


def _architecture(ctrl: Controller) -> tuple[type, dict]:
    """``(class, init_kwargs)`` with every nested controller (a wrapper's inner one) expanded the same way."""
    kwargs = {k: _architecture(v) if isinstance(v, Controller) else v for k, v in ctrl.init_kwargs().items()}
    return type(ctrl), kwargs


def _monte_carlo_atol(case: ControllerContract | CostContract) -> float:
    """The ``atol`` of the Monte-Carlo check of ``case``; skips the test when an approximation has none."""
    if case.moments_exact:
        return EXACT_ATOL
    if case.approx_atol is None:
        pytest.skip(f"{type(case).__name__}: approximate moments, and no approx_atol for a Monte-Carlo check")
    return case.approx_atol


class _MomentsOf(torch.nn.Module):
    """Module wrapper so ``functional_call`` can substitute a controller's parameters in ``moments``."""

    def __init__(self, inner: Controller) -> None:
        super().__init__()
        self.inner = inner

    def forward(self, mean: torch.Tensor, cov: torch.Tensor) -> tuple[torch.Tensor, ...]:
        out = self.inner.moments(mean, cov)
        return out.mean, out.cov, out.cross


class ControllerContract:
    """Mixin: every :class:`Controller` must pass these. Set the class attributes in the subclass."""

    state_dim: int = 3
    action_dim: int = 2
    #: whether ``moments`` is the exact mean/covariance
    moments_exact: bool = True
    #: for ``moments_exact = False``: absolute error allowed for the approximation in the Monte-Carlo check,
    #: on top of the sampling error; None skips that check (with the reason in the report)
    approx_atol: float | None = None
    #: constant added to the diagonal of the action covariance (the RBF policy jitter)
    cov_jitter: float = 0.0
    #: tolerance of ``moments(x, 0).mean`` vs ``forward(x)``
    point_atol: float = 1e-12
    #: action bounds ``(low, high)``, or None
    bounds: tuple[list[float], list[float]] | None = None

    def make_controller(self, generator: torch.Generator) -> Controller:
        raise NotImplementedError

    def _controller(self, seed: int = 0) -> Controller:
        return self.make_controller(torch.Generator().manual_seed(seed))

    def test_parameters_are_float64(self) -> None:
        ctrl = self._controller()
        params = list(ctrl.parameters())
        assert params, "a controller must have trainable parameters"
        assert all(isinstance(p, torch.nn.Parameter) and p.dtype == torch.float64 for p in params)

    def test_dims_and_forward_shape(self) -> None:
        ctrl = self._controller()
        assert (ctrl.state_dim, ctrl.action_dim) == (self.state_dim, self.action_dim)
        x = torch.randn(5, 4, self.state_dim, dtype=torch.float64)
        assert ctrl(x).shape == (5, 4, self.action_dim)
        assert ctrl(x[0, 0]).shape == (self.action_dim,)

    def test_moments_shapes_symmetric_psd(self) -> None:
        ctrl = self._controller()
        mean, cov = random_gaussian(self.state_dim, torch.Generator().manual_seed(1))
        out = ctrl.moments(mean, cov)
        assert isinstance(out, GaussianMoments)
        assert out.mean.shape == (self.action_dim,)
        assert out.cov.shape == (self.action_dim, self.action_dim)
        assert out.cross.shape == (self.state_dim, self.action_dim)
        assert_symmetric_psd(out.cov)

    def test_point_mass_equals_forward(self) -> None:
        ctrl = self._controller()
        x = torch.randn(self.state_dim, dtype=torch.float64)
        out = ctrl.moments(x, torch.zeros(self.state_dim, self.state_dim, dtype=torch.float64))
        torch.testing.assert_close(out.mean, ctrl(x), rtol=0, atol=self.point_atol)

    def test_cross_at_point_mass_is_jacobian(self) -> None:
        # Stein: V = E[∂u/∂x]ᵀ, which at a point mass is the Jacobian of forward (up to the policy jitter).
        ctrl = self._controller()
        x = torch.randn(self.state_dim, dtype=torch.float64)
        out = ctrl.moments(x, torch.zeros(self.state_dim, self.state_dim, dtype=torch.float64))
        jac = torch.autograd.functional.jacobian(lambda s: ctrl(s), x)
        torch.testing.assert_close(out.cross, jac.T, rtol=0, atol=max(self.point_atol, 1e-10))

    def _assert_matches_monte_carlo(
        self,
        ctrl: Controller,
        out: GaussianMoments,
        mean: torch.Tensor,
        cov: torch.Tensor,
        generator: torch.Generator,
    ) -> None:
        """Assert ``out`` (less the policy jitter) agrees with samples ``ctrl(x)``, ``x ~ N(mean, cov)``."""
        atol = _monte_carlo_atol(self)
        out = GaussianMoments(
            out.mean, out.cov - self.cov_jitter * torch.eye(self.action_dim, dtype=torch.float64), out.cross
        )
        x = sample_gaussian(mean, cov, N_MC, generator)
        with torch.no_grad():
            y = ctrl(x)
        assert_moments_close(out, x, y, cov, atol=atol)

    def test_moments_match_monte_carlo(self) -> None:
        gen = torch.Generator().manual_seed(2)
        ctrl = self._controller()
        mean, cov = random_gaussian(self.state_dim, gen)
        self._assert_matches_monte_carlo(ctrl, ctrl.moments(mean, cov), mean, cov, gen)

    def test_batch_equals_stack(self) -> None:
        ctrl = self._controller()
        mean, cov = random_gaussian(self.state_dim, torch.Generator().manual_seed(3), batch=(4,))
        batched = ctrl.moments(mean, cov)
        parts = [ctrl.moments(mean[i], cov[i]) for i in range(4)]
        stacked = GaussianMoments(
            *(torch.stack([getattr(p, n) for p in parts]) for n in ("mean", "cov", "cross"))
        )
        assert_moments_equal(batched, stacked)

    def _change_parameters(self, ctrl: Controller) -> None:
        """Set every parameter of ``ctrl``, in place, to another seeded controller's (an optimiser step).

        The new values come from the same factory, so the Monte-Carlo tolerances stated for the class hold.
        """
        ctrl.load_state_dict(self._controller(seed=1).state_dict())

    def test_moments_fn_equals_moments(self) -> None:
        """The block equals ``moments`` at every input it is reused for, and again after a parameter change.

        ``Controller.moments_fn``: "call it again after the parameters change", so the block formed after
        the change must give the new moments (nothing cached across calls); what the block formed before
        the change gives afterwards is not promised, and not checked.
        """
        ctrl = self._controller()
        gen = torch.Generator().manual_seed(4)
        inputs = [random_gaussian(self.state_dim, gen) for _ in range(2)]  # one block, two time steps
        block = ctrl.moments_fn()
        before = [ctrl.moments(mean, cov) for mean, cov in inputs]
        for (mean, cov), expected in zip(inputs, before, strict=True):
            assert_moments_equal(block(mean, cov), expected, rtol=0, atol=0)
        self._change_parameters(ctrl)
        block = ctrl.moments_fn()
        for (mean, cov), old in zip(inputs, before, strict=True):
            new = ctrl.moments(mean, cov)
            assert not torch.allclose(new.mean, old.mean), "the parameter change must move the moments"
            assert_moments_equal(block(mean, cov), new, rtol=0, atol=0)

    def test_moments_fn_matches_monte_carlo(self) -> None:
        """The block formed after a parameter change agrees with Monte Carlo of ``forward`` (independent of
        ``moments``, which the block could otherwise share a mistake with)."""
        ctrl = self._controller()
        ctrl.moments_fn()  # a block of the old parameters, discarded as the docstring says
        self._change_parameters(ctrl)
        gen = torch.Generator().manual_seed(6)
        mean, cov = random_gaussian(self.state_dim, gen)
        self._assert_matches_monte_carlo(ctrl, ctrl.moments_fn()(mean, cov), mean, cov, gen)

    def test_gradcheck_parameters_and_input(self) -> None:
        ctrl = self._controller()
        wrapper = _MomentsOf(ctrl)
        names = [n for n, _ in wrapper.named_parameters()]
        values = tuple(p.detach().clone().requires_grad_() for p in wrapper.parameters())
        mean, cov = random_gaussian(self.state_dim, torch.Generator().manual_seed(5))
        mean.requires_grad_()
        cov.requires_grad_()

        def fn(m: torch.Tensor, s: torch.Tensor, *params: torch.Tensor) -> tuple[torch.Tensor, ...]:
            return functional_call(wrapper, dict(zip(names, params, strict=True)), (m, 0.5 * (s + s.mT)))

        assert torch.autograd.gradcheck(fn, (mean, cov, *values))

    def test_init_kwargs_rebuild(self) -> None:
        ctrl = self._controller()
        clone = type(ctrl)(**ctrl.init_kwargs())
        clone.load_state_dict(ctrl.state_dict())
        x = torch.randn(6, self.state_dim, dtype=torch.float64)
        torch.testing.assert_close(clone(x), ctrl(x), rtol=0, atol=0)
        assert _architecture(clone) == _architecture(ctrl)
        own = {id(p) for p in ctrl.parameters()}
        assert not any(id(p) in own for p in clone.parameters())  # a rebuild, not a view of ctrl

    def test_seeded_init_is_reproducible(self) -> None:
        a, b, c = self._controller(7), self._controller(7), self._controller(8)
        for pa, pb in zip(a.parameters(), b.parameters(), strict=True):
            torch.testing.assert_close(pa, pb, rtol=0, atol=0)
        assert any(not torch.equal(pa, pc) for pa, pc in zip(a.parameters(), c.parameters(), strict=True))

    def test_bounds(self) -> None:
        if self.bounds is None:
            pytest.skip(f"{type(self).__name__}: the controller has no action bounds to check")
        low = torch.tensor(self.bounds[0], dtype=torch.float64)
        high = torch.tensor(self.bounds[1], dtype=torch.float64)
        ctrl = self._controller()
        x = 30.0 * torch.randn(2000, self.state_dim, dtype=torch.float64)
        u = ctrl(x)
        assert bool(((u >= low) & (u <= high)).all())
        mean, cov = random_gaussian(self.state_dim, torch.Generator().manual_seed(9), batch=(50,), scale=5.0)
        m = ctrl.moments(10.0 * mean, cov).mean
        assert bool(((m >= low) & (m <= high)).all())


class MomentCost(Protocol):
    """What :class:`CostContract` tests (a cost module): a point value and a moment-matching block."""

    def __call__(self, state: torch.Tensor) -> torch.Tensor: ...

    def moments(self, mean: torch.Tensor, cov: torch.Tensor) -> GaussianMoments: ...


class _CostMoments(torch.nn.Module):
    def __init__(self, inner: MomentCost) -> None:
        super().__init__()
        self.inner = inner

    def forward(self, mean: torch.Tensor, cov: torch.Tensor) -> tuple[torch.Tensor, ...]:
        out = self.inner.moments(mean, cov)
        return out.mean, out.cov, out.cross


class CostContract:
    """Mixin for costs: a point value ``forward(x) -> (...)`` and a block ``moments`` with K = 1."""

    state_dim: int = 3
    #: whether ``moments`` is exact (mean and variance of c(x) for Gaussian x)
    moments_exact: bool = True
    #: for ``moments_exact = False``: absolute error allowed for the approximation in the Monte-Carlo check,
    #: on top of the sampling error; None skips that check (with the reason in the report)
    approx_atol: float | None = None

    def make_cost(self) -> MomentCost:
        raise NotImplementedError

    def test_shapes_and_bounds(self) -> None:
        cost = self.make_cost()
        mean, cov = random_gaussian(self.state_dim, torch.Generator().manual_seed(0), batch=(7,))
        out = cost.moments(mean, cov)
        assert (
            out.mean.shape == (7, 1)
            and out.cov.shape == (7, 1, 1)
            and out.cross.shape == (7, self.state_dim, 1)
        )
        assert bool(((out.mean >= 0) & (out.mean <= 1)).all())
        assert bool((out.cov >= 0).all())
        assert cost(mean).shape == (7,)

    def test_point_mass(self) -> None:
        cost = self.make_cost()
        x = torch.randn(self.state_dim, dtype=torch.float64)
        out = cost.moments(x, torch.zeros(self.state_dim, self.state_dim, dtype=torch.float64))
        torch.testing.assert_close(out.mean[0], cost(x), rtol=0, atol=1e-14)
        assert out.cov.item() == 0.0
        jac = torch.autograd.functional.jacobian(cost, x)
        torch.testing.assert_close(out.cross[:, 0], jac, rtol=0, atol=1e-12)

    def test_moments_match_monte_carlo(self) -> None:
        atol = _monte_carlo_atol(self)
        gen = torch.Generator().manual_seed(1)
        cost = self.make_cost()
        mean, cov = random_gaussian(self.state_dim, gen)
        out = cost.moments(mean, cov)
        x = sample_gaussian(mean, cov, N_MC, gen)
        with torch.no_grad():
            y = cost(x)[:, None]
        assert_moments_close(out, x, y, cov, atol=atol)

    def test_batch_equals_stack(self) -> None:
        cost = self.make_cost()
        mean, cov = random_gaussian(self.state_dim, torch.Generator().manual_seed(2), batch=(3,))
        batched = cost.moments(mean, cov)
        parts = [cost.moments(mean[i], cov[i]) for i in range(3)]
        stacked = GaussianMoments(
            *(torch.stack([getattr(p, n) for p in parts]) for n in ("mean", "cov", "cross"))
        )
        assert_moments_equal(batched, stacked)

    def test_gradcheck(self) -> None:
        cost = _CostMoments(self.make_cost())
        mean, cov = random_gaussian(self.state_dim, torch.Generator().manual_seed(3))
        mean.requires_grad_()
        cov.requires_grad_()
        assert torch.autograd.gradcheck(lambda m, s: cost(m, 0.5 * (s + s.mT)), (mean, cov))

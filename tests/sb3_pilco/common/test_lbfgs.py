"""GuardedLBFGS: stops or backs off on failures, keeps the best point and counts evaluations."""

from __future__ import annotations

import math

import pytest
import torch

from sb3_pilco.common.lbfgs import (
    GuardedLBFGS,
    NonFiniteObjective,
    failure_cause,
    stall_point,
    stall_reached,
)
from sb3_pilco.common.warnings import PILCONumericalError

F64 = torch.float64


def quadratic(w: torch.Tensor, target: float = 3.0) -> torch.Tensor:
    return ((w - target) ** 2).sum()


def test_converges_on_a_quadratic():
    w = torch.zeros(2, dtype=F64, requires_grad=True)
    lbfgs = GuardedLBFGS(lambda: quadratic(w), [w])
    run = lbfgs.run(max_iter=20, max_eval=40)
    assert run.failure is None and run.iterations >= 1
    torch.testing.assert_close(w.detach(), torch.full((2,), 3.0, dtype=F64))
    assert lbfgs.initial_value == 18.0 and lbfgs.best_value < 1e-12
    assert lbfgs.attempts == lbfgs.evaluations and lbfgs.failed_evaluations == 0


def test_vector_objective_is_summed():
    w = torch.zeros(2, dtype=F64, requires_grad=True)
    lbfgs = GuardedLBFGS(lambda: (w - torch.tensor([1.0, 2.0], dtype=F64)) ** 2, [w])
    lbfgs.run(max_iter=20, max_eval=40)
    torch.testing.assert_close(w.detach(), torch.tensor([1.0, 2.0], dtype=F64))


@pytest.mark.parametrize("failure", ["nan", "raise"])
def test_stops_at_a_failure_without_back_off(failure):
    w = torch.zeros(1, dtype=F64, requires_grad=True)
    calls = {"n": 0}

    def objective() -> torch.Tensor:
        calls["n"] += 1
        if calls["n"] == 3:
            if failure == "raise":
                raise PILCONumericalError("Cholesky failed")
            return quadratic(w) * math.nan
        return quadratic(w)

    lbfgs = GuardedLBFGS(objective, [w])
    run = lbfgs.run(max_iter=20, max_eval=40)
    assert isinstance(run.failure, NonFiniteObjective)
    assert lbfgs.attempts == 3 and lbfgs.evaluations == 2 and lbfgs.failed_evaluations == 0
    lbfgs.restore_best()
    assert float(quadratic(w).detach()) == lbfgs.best_value < lbfgs.initial_value


def test_other_exceptions_propagate():
    w = torch.zeros(1, dtype=F64, requires_grad=True)

    def objective() -> torch.Tensor:
        raise KeyError("a bug, not a numerical failure")

    with pytest.raises(KeyError):
        GuardedLBFGS(objective, [w]).run(max_iter=5, max_eval=10)


def test_backs_off_from_failed_trial_points():
    w = torch.zeros(1, dtype=F64, requires_grad=True)

    def objective() -> torch.Tensor:
        if float(w.detach()) > 1.5:  # the "diverged" region, between the start and the minimum at 3
            raise PILCONumericalError("diverged")
        return quadratic(w)

    lbfgs = GuardedLBFGS(objective, [w], back_off=True, name="J")
    run = lbfgs.run(max_iter=20, max_eval=40)
    assert run.failure is None and lbfgs.failed_evaluations >= 1
    assert lbfgs.failure_causes == {"PILCONumericalError: diverged": lbfgs.failed_evaluations}
    lbfgs.restore_best()
    assert 0.0 < float(w.detach()) <= 1.5 and lbfgs.best_value < lbfgs.initial_value == 9.0


def test_the_cause_of_a_failure_is_the_original_exception():
    assert (
        failure_cause(PILCONumericalError("Cholesky of S failed\nmore"))
        == "PILCONumericalError: Cholesky of S failed"
    )
    assert failure_cause(NonFiniteObjective("J = nan")) == "NonFiniteObjective: J = nan"
    try:
        raise NonFiniteObjective("wrapped") from torch.linalg.LinAlgError("not positive-definite")
    except NonFiniteObjective as err:
        assert failure_cause(err).endswith("LinAlgError: not positive-definite")  # torch: _LinAlgError
    assert failure_cause(ValueError("")) == "ValueError"
    assert len(failure_cause(ValueError("x" * 500))) == len("ValueError: ") + 200


def test_back_off_still_stops_before_any_finite_point():
    w = torch.zeros(1, dtype=F64, requires_grad=True)
    lbfgs = GuardedLBFGS(lambda: quadratic(w) * math.inf, [w], back_off=True, name="J")
    run = lbfgs.run(max_iter=5, max_eval=10)
    assert isinstance(run.failure, NonFiniteObjective) and "J = " in str(run.failure)
    assert math.isinf(lbfgs.best_value) and math.isnan(lbfgs.initial_value)


def test_non_finite_gradient_is_a_failure():
    w = torch.zeros(1, dtype=F64, requires_grad=True)
    lbfgs = GuardedLBFGS(lambda: w.abs().sqrt().sum(), [w], name="J")  # d/dw sqrt|w| at 0 is inf/nan
    run = lbfgs.run(max_iter=5, max_eval=10)
    assert isinstance(run.failure, NonFiniteObjective) and "gradient of J" in str(run.failure)


def test_needs_parameters():
    with pytest.raises(ValueError, match="at least one parameter"):
        GuardedLBFGS(lambda: torch.zeros((), dtype=F64), [])


def rosenbrock(w: torch.Tensor) -> torch.Tensor:
    """A curved valley: L-BFGS improves J at almost every evaluation for dozens of them (as PILCO's J)."""
    return 100.0 * (w[1:] - w[:-1] ** 2).square().sum() + (1.0 - w[:-1]).square().sum() - 5.0


def test_values_are_every_finite_evaluation_in_order():
    w = torch.full((4,), -1.0, dtype=F64, requires_grad=True)
    lbfgs = GuardedLBFGS(lambda: rosenbrock(w), [w])
    lbfgs.run(max_iter=10, max_eval=15)
    assert len(lbfgs.values) == lbfgs.evaluations and lbfgs.values[0] == lbfgs.initial_value
    assert min(lbfgs.values) == lbfgs.best_value


def test_stall_rule_ends_a_converged_run_early():
    # a quartic bowl: the gains shrink geometrically and torch's own tolerances are switched off
    w = torch.ones(3, dtype=F64, requires_grad=True)
    lbfgs = GuardedLBFGS(
        lambda: (w**4).sum() - 1.0,
        [w],
        stall_evals=3,
        stall_rtol=1e-6,
        tolerance_grad=0.0,
        tolerance_change=0.0,
    )
    run = lbfgs.run(max_iter=500, max_eval=1000)
    assert run.stalled and run.failure is None
    assert lbfgs.evaluations < 200
    assert lbfgs.best_value == pytest.approx(-1.0, abs=1e-5)
    # the rule fired on the evaluations it names: no more than stall_rtol·|best| gained over the last 3
    assert min(lbfgs.values[:-3]) - lbfgs.best_value <= 1e-6 * abs(lbfgs.best_value)
    assert not GuardedLBFGS(lambda: quadratic(w), [w], stall_evals=3).stalled()  # nothing seen yet


def test_stall_rule_lets_a_falling_objective_run():
    w = torch.full((4,), -1.0, dtype=F64, requires_grad=True)
    lbfgs = GuardedLBFGS(lambda: rosenbrock(w), [w], stall_evals=5, stall_rtol=1e-3)
    run = lbfgs.run(max_iter=20, max_eval=25)
    assert not run.stalled
    assert lbfgs.evaluations >= 20


def test_stall_reached_compares_the_best_before_the_window_with_the_best():
    values = [-1.0, -5.0, -9.0, -10.0, -10.005, -10.006]
    assert not stall_reached(values[:2], 2, 1.0)  # not more values than the window
    assert not stall_reached(values[:4], 2, 1e-3)  # -5 -> -10 over the last two
    assert stall_reached(values[:6], 2, 1e-3)  # -10 -> -10.006: 6e-4 of |best|
    assert not stall_reached(values[:6], 2, 1e-4)
    assert not stall_reached(values[:6], 3, 1e-3)  # -9 -> -10.006 over the last three


def test_stall_point_replays_the_rule_on_a_trace():
    values = [-1.0, -5.0, -9.0, -10.0, -10.005, -10.006, -20.0]
    assert stall_point(values, 2, 1e-3) == 6  # fires at the sixth value, before the drop to -20
    assert stall_point(values, 2, 1e-5) == len(values)  # never fires: the whole trace
    # the optimiser's own rule ends at the same evaluation as the replay of its recorded values
    w = torch.ones(3, dtype=F64, requires_grad=True)
    lbfgs = GuardedLBFGS(lambda: (w**4).sum() - 1.0, [w], stall_evals=3, stall_rtol=1e-4)
    lbfgs.run(max_iter=500, max_eval=1000)
    assert lbfgs.stalled() and stall_point(lbfgs.values, 3, 1e-4) == lbfgs.evaluations


@pytest.mark.parametrize("evals, rtol", [(0, 1e-3), (3, -1.0), (3, math.nan)])
def test_stall_rule_rejects_bad_settings(evals, rtol):
    w = torch.zeros(1, dtype=F64, requires_grad=True)
    with pytest.raises(ValueError, match="stall"):
        GuardedLBFGS(lambda: quadratic(w), [w], stall_evals=evals, stall_rtol=rtol)


# ------------------------------------------------------------------------------------------------ scales
def badly_scaled(w: torch.Tensor) -> torch.Tensor:
    """A quadratic whose curvatures differ by 1e6: ``θ · (1e3, 1)`` is well conditioned."""
    return ((w * torch.tensor([1e3, 1.0], dtype=F64) - torch.tensor([1.0, 2.0], dtype=F64)) ** 2).sum()


def test_unit_scales_change_nothing():
    """Scales of 1 give the same evaluations, bit for bit, as no scales."""
    values = []
    for scales in (None, [torch.ones(2, dtype=F64)]):
        w = torch.tensor([0.3, -0.2], dtype=F64, requires_grad=True)
        lbfgs = GuardedLBFGS(lambda w=w: badly_scaled(w) + w.prod().sin(), [w], scales=scales)
        lbfgs.run(max_iter=15, max_eval=20)
        values.append(lbfgs.values)
    assert values[0] == values[1]


def test_scales_precondition_the_search():
    """With the scales that whiten the curvature the minimum is found in fewer evaluations, at θ itself."""
    evaluations = {}
    for name, scales in (("plain", None), ("scaled", [torch.tensor([1e3, 1.0], dtype=F64)])):
        w = torch.zeros(2, dtype=F64, requires_grad=True)
        lbfgs = GuardedLBFGS(lambda w=w: badly_scaled(w), [w], scales=scales)
        lbfgs.run(max_iter=100, max_eval=200)
        lbfgs.restore_best()
        torch.testing.assert_close(w.detach(), torch.tensor([1e-3, 2.0], dtype=F64), rtol=1e-6, atol=1e-9)
        evaluations[name] = lbfgs.evaluations
    assert evaluations["scaled"] < evaluations["plain"]


def test_scaled_search_evaluates_at_theta_and_reports_its_gradient():
    """The objective sees θ = z / scale, and grad_norm is the gradient of θ, not of z."""
    w = torch.tensor([0.1, 1 / 3], dtype=F64, requires_grad=True)  # not exact in binary: θ·s/s could round
    seen = []

    def objective():
        seen.append(w.detach().clone())
        return (w**2).sum()

    lbfgs = GuardedLBFGS(objective, [w], scales=[torch.tensor([10.0, 0.3], dtype=F64)])
    assert torch.equal(lbfgs.scales[0], torch.tensor([8.0, 0.25], dtype=F64))  # powers of two
    lbfgs.run(max_iter=2, max_eval=3)
    assert torch.equal(seen[0], torch.tensor([0.1, 1 / 3], dtype=F64))  # the start itself
    assert lbfgs.values == [float((x**2).sum()) for x in seen]
    torch.testing.assert_close(w.grad, 2 * seen[-1])
    assert lbfgs.grad_norm == pytest.approx(float((2 * lbfgs.best_params[0]).norm()))


def test_a_failure_backs_off_in_scaled_coordinates():
    """A NaN at a trial point is backed off from as without scales, and the best point is kept."""
    w = torch.tensor([0.5], dtype=F64, requires_grad=True)
    lbfgs = GuardedLBFGS(
        lambda: torch.where(w.abs() > 2, torch.nan, (w - 1.5) ** 2).sum(),
        [w],
        back_off=True,
        scales=[torch.tensor([0.1], dtype=F64)],  # the first step in z overshoots into the NaN region
    )
    run = lbfgs.run(max_iter=20, max_eval=40)
    lbfgs.restore_best()
    assert run.failure is None and lbfgs.failed_evaluations >= 1
    assert abs(float(w.detach()) - 1.5) < 1e-6


@pytest.mark.parametrize(
    "scales, message",
    [
        ([], "one tensor per parameter"),
        ([torch.ones(3, dtype=F64)], "does not broadcast"),
        ([torch.ones(2, 2, dtype=F64)], "does not broadcast"),
        ([torch.tensor([1.0, 0.0], dtype=F64)], "positive and finite"),
        ([torch.tensor([1.0, math.inf], dtype=F64)], "positive and finite"),
        ([torch.tensor([1.0, -2.0], dtype=F64)], "positive and finite"),
    ],
)
def test_bad_scales_are_refused(scales, message):
    w = torch.zeros(2, dtype=F64, requires_grad=True)
    with pytest.raises(ValueError, match=message):
        GuardedLBFGS(lambda: quadratic(w), [w], scales=scales)

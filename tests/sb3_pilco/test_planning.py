"""The planning step: the problem formed once per optimisation, and an optimisation that lowers J."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import torch

from sb3_pilco import PILCO
from sb3_pilco.moment_matching import gp_posterior_moments
from sb3_pilco.pilco import planning
from sb3_pilco.pilco.optimise import minimise_lbfgs
from tests.support.pilco_envs import pendulum, tiny_pilco

pytestmark = pytest.mark.filterwarnings("ignore::sb3_pilco.common.warnings.PILCOWarning")


@pytest.fixture(scope="module", params=["reward_model", "saturating"])
def fitted(request) -> PILCO:
    """A tiny model after two iterations (fitted GPs, a learned policy), in each cost mode.

    Its search is the plain one (the parameters' own units, the whole budget), which the tests below compare
    with ``minimise_lbfgs`` and switch to the preconditioned search or the stall rule themselves.
    """
    cost = None if request.param == "reward_model" else "saturating"
    plain: dict[str, Any] = {"policy_opt_precondition": False, "policy_opt_stall": None}
    kwargs = tiny_pilco(**plain) if cost is None else tiny_pilco(cost=cost, **plain)
    model = PILCO("LinearPolicy", pendulum(), **kwargs)
    model.learn(total_timesteps=70)
    assert model.dynamics is not None and model.n_policy_optimisations >= 1
    return model


def perturbed(model: PILCO, scale: float, seed: int) -> None:
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in model.policy.parameters():
            p.add_(scale * torch.randn(p.shape, dtype=p.dtype, generator=gen))


def test_the_problem_does_not_depend_on_the_policy(fitted):
    """A problem formed at θ₁ predicts J(θ₂) as a problem formed at θ₂ does (it holds no θ)."""
    saved = {k: v.clone() for k, v in fitted.policy.state_dict().items()}
    try:
        problem = planning.planning_problem(fitted, 4)
        before = problem.trajectory(fitted.policy).total.item()
        perturbed(fitted, 0.3, seed=1)
        after_kept = problem.trajectory(fitted.policy).total.item()
        after_fresh = planning.predict_trajectory(fitted, 4).total.item()
    finally:
        fitted.policy.load_state_dict(saved)
    assert after_kept == pytest.approx(after_fresh, rel=1e-12, abs=1e-12)
    assert after_kept != pytest.approx(before, rel=1e-6)  # the perturbation changed J: the test can fail


def random_gaussians(
    n: int, dim: int, *, seed: int, scale: float, floor: float = 0.0
) -> tuple[torch.Tensor, torch.Tensor]:
    """``n`` seeded Gaussian states: means ``(n, dim)``, PSD covariances ``(n, dim, dim)`` + ``floor·I``."""
    gen = torch.Generator().manual_seed(seed)
    mean = torch.randn(n, dim, dtype=torch.float64, generator=gen)
    root = scale * torch.randn(n, dim, dim, dtype=torch.float64, generator=gen)
    return mean, root @ root.mT + floor * torch.eye(dim, dtype=torch.float64)


@pytest.mark.parametrize("fitted", ["reward_model"], indirect=True)
def test_reward_cost_block_equals_cost_moments(fitted):
    mean, cov = random_gaussians(5, fitted.observation_space.shape[0], seed=0, scale=0.1, floor=1e-3)
    block = fitted.reward_model.cost_block()(mean, cov)
    # the moments from a posterior computed afresh (not the cache that the block read); the two posteriors
    # come from separate Cholesky factorisations, and the variance E[c²] − E[c]² loses digits to cancellation
    fresh = gp_posterior_moments(mean, cov, fitted.reward_model.posterior(requires_grad=True))
    for name in ("mean", "cov", "cross"):
        torch.testing.assert_close(getattr(block, name), getattr(fresh, name).detach(), rtol=1e-7, atol=1e-10)
    shifted = gp_posterior_moments(mean + 0.1, cov, fitted.reward_model.posterior())
    assert not torch.allclose(block.mean, shifted.mean, rtol=1e-7, atol=1e-10)  # the tolerance can fail


@pytest.mark.parametrize("fitted", ["reward_model"], indirect=True)
def test_the_mean_only_cost_block_gives_the_same_means_bit_for_bit(fitted):
    mean, cov = random_gaussians(4, fitted.observation_space.shape[0], seed=3, scale=0.2)
    full = fitted.reward_model.cost_block()(mean, cov)
    only = fitted.reward_model.cost_block(mean_only=True)(mean, cov)
    assert torch.equal(only.mean, full.mean) and torch.equal(only.cross, full.cross)
    assert only.cov.shape == full.cov.shape and bool(only.cov.isnan().all())  # not computed, and says so


def test_the_objective_is_the_trajectory_total_bit_for_bit_with_its_gradient(fitted):
    """J through the objective's cost block (mean only for the reward GP) equals the full rollout's total."""
    problem = planning.planning_problem(fitted, 5)
    assert (problem.objective_cost is not None) == (fitted.cost == "reward_model")
    params = [p for p in fitted.policy.parameters() if p.requires_grad]

    def value_and_grad(compute):
        for p in params:
            p.grad = None
        value = compute()
        value.backward()
        return value.detach().clone(), [p.grad.clone() for p in params]

    j, grads = value_and_grad(lambda: problem.objective(fitted.policy))
    total, total_grads = value_and_grad(lambda: problem.trajectory(fitted.policy).total)
    assert torch.equal(j, total)
    for g, h in zip(grads, total_grads, strict=True):
        assert torch.equal(g, h)


def test_optimise_policy_lowers_j_and_reports_every_evaluation(fitted):
    saved = {k: v.clone() for k, v in fitted.policy.state_dict().items()}
    try:
        perturbed(fitted, 0.5, seed=2)  # away from the optimum found in learn(): room to improve
        start_j = planning.predict_trajectory(fitted, 4).total.item()
        result = fitted._optimise_policy(4)
        end_j = planning.predict_trajectory(fitted, 4).total.item()
    finally:
        fitted.policy.load_state_dict(saved)
    assert result.evaluations == len(result.values) >= 2
    assert result.values[0] == pytest.approx(start_j, rel=1e-12)
    assert result.best_value == pytest.approx(min(result.values), rel=1e-12)
    assert end_j == pytest.approx(result.best_value, rel=1e-9)  # the policy is left at the best point
    assert end_j < start_j - 1e-6
    assert result.seconds > 0


def test_flight_log_counts_the_evaluations(fitted):
    entries = [f for f in fitted.flight_log if f["rerun"] == 0]
    assert entries and all(f["policy_opt_evals"] >= 1 for f in entries)
    assert np.all(
        np.array([f["policy_opt_evals"] for f in entries]) <= max(1, int(1.25 * fitted.policy_opt_iters))
    )


def plain_minimise(fitted, start, scales=None):
    """minimise_lbfgs of a rollout formed afresh at each evaluation, with optimise_policy's settings, from
    the policy parameters ``start``."""
    fitted.policy.load_state_dict(start)
    return minimise_lbfgs(
        lambda: planning.predict_trajectory(fitted, 4).total,
        fitted.policy,
        lr=float(fitted.lr_schedule(fitted._current_progress_remaining)),
        max_iter=fitted.policy_opt_iters,
        max_evals=fitted.policy_opt_max_evals,
        max_restarts=fitted.policy_restarts,
        scales=scales,
    )


def test_optimise_policy_is_the_plain_optimisation_of_the_rollout(fitted):
    """The problem formed once gives the J, at every evaluation, of a rollout formed afresh each time."""
    saved = {k: v.clone() for k, v in fitted.policy.state_dict().items()}
    try:
        perturbed(fitted, 0.5, seed=3)
        start = {k: v.clone() for k, v in fitted.policy.state_dict().items()}
        result = fitted._optimise_policy(4)
        fitted.policy.set_training_mode(True)
        plain = plain_minimise(fitted, start)
    finally:
        fitted.policy.set_training_mode(False)
        fitted.policy.load_state_dict(saved)
    assert not fitted.policy_opt_precondition  # the fixture's plain search
    assert result.values == plain.values  # exactly


def test_policy_opt_precondition_searches_in_scaled_coordinates(fitted):
    """Off, the optimisation is minimise_lbfgs without scales; on, with the policy's scales: another search
    from the same start."""
    saved = {k: v.clone() for k, v in fitted.policy.state_dict().items()}
    results = {}
    try:
        perturbed(fitted, 0.5, seed=5)
        start = {k: v.clone() for k, v in fitted.policy.state_dict().items()}
        for on in (True, False):
            fitted.policy_opt_precondition = on
            fitted.policy.load_state_dict(start)
            results[on] = fitted._optimise_policy(4)
        fitted.policy.set_training_mode(True)
        plain = plain_minimise(fitted, start)
        scales = fitted.policy.optimisation_scales(torch.as_tensor(fitted.dataset.observations))
        scaled = plain_minimise(fitted, start, scales)
    finally:
        fitted.policy_opt_precondition = False
        fitted.policy.set_training_mode(False)
        fitted.policy.load_state_dict(saved)
    assert results[False].values == plain.values
    assert results[True].values == scaled.values
    assert results[True].values[0] == results[False].values[0]  # the same start
    assert results[True].values != results[False].values  # another search
    for result in results.values():
        assert result.best_value < result.initial_value


def test_policy_opt_stall_ends_the_optimisation_at_its_best_point(fitted):
    """With a budget of 25, ``(2, 1.0)`` (any gain under |J| over 2 evaluations) ends it at the third."""
    saved = {k: v.clone() for k, v in fitted.policy.state_dict().items()}
    iters = fitted.policy_opt_iters
    try:
        fitted.policy_opt_iters = 20
        perturbed(fitted, 0.5, seed=4)
        full = fitted._optimise_policy(4)
        fitted.policy.load_state_dict(saved)
        perturbed(fitted, 0.5, seed=4)
        fitted.policy_opt_stall = (2, 1.0)
        result = fitted._optimise_policy(4)
        end_j = planning.predict_trajectory(fitted, 4).total.item()
    finally:
        fitted.policy_opt_stall, fitted.policy_opt_iters = None, iters
        fitted.policy.load_state_dict(saved)
    assert full.evaluations > 3 and not full.stalled  # without the rule it goes on
    assert result.stalled and result.evaluations == 3
    assert end_j == pytest.approx(result.best_value, rel=1e-12)  # left at the best point, not the last


@pytest.mark.parametrize(
    "stall", [(0, 1e-3), (5, -1.0), (5, float("nan")), (5, float("inf")), (2.5, 1e-3), (5,), "5,1e-3", 5]
)
def test_policy_opt_stall_rejects_bad_settings(stall):
    with pytest.raises(ValueError, match="policy_opt_stall"):
        PILCO("LinearPolicy", pendulum(), policy_opt_stall=stall, **tiny_pilco())


def test_a_policy_without_a_finite_j_is_flown_without_a_prediction(fitted, monkeypatch):
    """Every rollout fails (a Cholesky of an extreme covariance), for a fresh controller too: that fresh
    controller is flown, its prediction is NaN with a warning, and ``learn()`` is not ended by the error."""
    from sb3_pilco.common.warnings import PILCONumericalError, PILCONumericalWarning

    def failing(self, policy, cost, gradient_checkpointing):
        raise PILCONumericalError("Cholesky of B failed (injected)")

    saved = {k: v.clone() for k, v in fitted.policy.state_dict().items()}
    monkeypatch.setattr(planning.PlanningProblem, "_rollout", failing)  # J and the prediction both fail
    try:
        with torch.no_grad():
            fitted.policy.controller.controller.weight.fill_(5.0)
        with (
            pytest.warns(PILCONumericalWarning, match="freshly initialised controller"),
            pytest.warns(PILCONumericalWarning, match="flown without a prediction"),
        ):
            result = fitted._optimise_policy(4)
        weight = fitted.policy.controller.controller.weight.detach().clone()
        bias = fitted.policy.controller.controller.bias.detach().clone()
    finally:
        fitted.policy.load_state_dict(saved)
    assert result.evaluations == 0 and result.best_value == np.inf
    assert float(weight.abs().max()) < 0.1 and not bias.any()  # W ~ 0.01 N(0, 1), b = 0: a fresh controller
    assert fitted.last_prediction["cost_mean"].shape == (4,)
    assert np.isnan(fitted.last_prediction["cost_mean"]).all()
    assert np.isnan(fitted.last_prediction["cost_var"]).all()


def test_a_policy_without_a_finite_j_is_replaced_by_a_fresh_controller(fitted, monkeypatch):
    """J fails wherever a gain is large (an extreme predicted covariance): from a policy with large gains,
    whose perturbations fail too, the optimisation starts again from a freshly initialised controller."""
    from sb3_pilco.common.warnings import PILCONumericalError, PILCONumericalWarning

    real = planning.PlanningProblem._rollout

    def fails_for_large_gains(self, policy, cost, gradient_checkpointing):
        if max(float(p.detach().abs().max()) for p in policy.parameters()) > 2.0:
            raise PILCONumericalError("Cholesky of B failed (injected)")
        return real(self, policy, cost, gradient_checkpointing)

    saved = {k: v.clone() for k, v in fitted.policy.state_dict().items()}
    monkeypatch.setattr(planning.PlanningProblem, "_rollout", fails_for_large_gains)
    try:
        with torch.no_grad():
            fitted.policy.controller.controller.weight.fill_(5.0)
        with pytest.warns(PILCONumericalWarning, match="freshly initialised controller"):
            result = fitted._optimise_policy(4)
        weight = fitted.policy.controller.controller.weight.detach().clone()
    finally:
        fitted.policy.load_state_dict(saved)
    assert result.evaluations >= 2 and np.isfinite(result.best_value)
    assert result.best_value <= result.initial_value
    assert float(weight.abs().max()) <= 2.0
    assert np.isfinite(fitted.last_prediction["cost_mean"]).all()

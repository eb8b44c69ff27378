"""Planning from a mixture of start Gaussians (``start_components``): the clusters, the mixture J, the loop.

``J = Σ_k w_k J(μ_k, Σ_k)`` over K components clustered from the observed starts; one component is today's
single Gaussian, bit for bit.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
import torch

from sb3_pilco import PILCO
from sb3_pilco.common.warnings import PILCOInputWarning
from sb3_pilco.pilco import planning
from sb3_pilco.pilco.start_state import (
    AUTO_MAX_COMPONENTS,
    estimate_start_distribution,
    start_mixture,
)
from tests.support.pilco_envs import pendulum, tiny_pilco

FLOOR = 1e-4


def _ring(n: int = 40, seed: int = 0) -> np.ndarray:
    """``(n, 3)`` pendulum-like starts ``[cos θ, sin θ, θ̇]`` with θ uniform: a wide, ring-shaped start."""
    rng = np.random.default_rng(seed)
    theta = rng.uniform(-np.pi, np.pi, n)
    return np.stack([np.cos(theta), np.sin(theta), rng.uniform(-1, 1, n)], axis=1)


def test_the_mixture_keeps_the_starts_mean_and_population_covariance():
    states = _ring()
    mixture = start_mixture(states, 5, var_floor=FLOOR)
    assert mixture.n_components == 5
    assert mixture.weights.sum() == pytest.approx(1.0, abs=1e-15)
    mean = mixture.weights @ mixture.means
    np.testing.assert_allclose(mean, states.mean(0), rtol=0, atol=1e-14)
    second = np.einsum(
        "k,kij->ij", mixture.weights, mixture.covs + np.einsum("ki,kj->kij", *[mixture.means] * 2)
    )
    cov = second - np.outer(mean, mean)
    expected = np.cov(states, rowvar=False, ddof=0) + FLOOR * np.eye(3)
    np.testing.assert_allclose(cov, expected, rtol=0, atol=1e-13)
    for c in mixture.covs:
        assert np.linalg.eigvalsh(c).min() >= FLOOR * (1 - 1e-9)


def test_separated_clusters_are_found_and_the_result_is_deterministic():
    rng = np.random.default_rng(1)
    centres = np.array([[0.0, 0.0], [5.0, 5.0], [-5.0, 5.0]])
    states = np.concatenate([c + 0.05 * rng.normal(size=(7, 2)) for c in centres])
    mixture = start_mixture(states, 3, var_floor=FLOOR)
    np.testing.assert_allclose(mixture.weights, [1 / 3] * 3)
    np.testing.assert_allclose(mixture.means, centres, atol=0.1)  # in the order of their first start
    again = start_mixture(states, 3, var_floor=FLOOR)
    np.testing.assert_array_equal(again.means, mixture.means)


def test_no_more_components_than_distinct_starts():
    states = np.array([[0.0, 1.0], [0.0, 1.0], [2.0, 1.0]])
    mixture = start_mixture(states, 8, var_floor=FLOOR)
    assert mixture.n_components == 2
    np.testing.assert_allclose(mixture.weights, [2 / 3, 1 / 3])
    np.testing.assert_allclose(mixture.covs[0], FLOOR * np.eye(2))  # two identical starts: the floor only


def test_auto_uses_a_mixture_only_for_wide_starts():
    ring = _ring()
    wide = estimate_start_distribution(ring, reference_std=np.full(3, 0.5), components="auto", warn=False)
    assert wide.components is not None and wide.components.n_components == AUTO_MAX_COMPONENTS
    fixed = np.zeros((6, 3)) + 1e-5 * np.arange(18).reshape(6, 3)
    narrow = estimate_start_distribution(fixed, reference_std=np.ones(3), components="auto")
    assert narrow.components is None


def test_one_component_is_todays_single_gaussian_and_warns_about_wide_starts():
    ring = _ring()
    with pytest.warns(PILCOInputWarning, match='start_components="auto"'):
        single = estimate_start_distribution(ring, reference_std=np.full(3, 0.5), components=1)
    assert single.components is None
    np.testing.assert_array_equal(single.mean, ring.mean(0))
    np.testing.assert_array_equal(single.cov, np.cov(ring, rowvar=False) + FLOOR * np.eye(3))
    with warnings.catch_warnings():
        warnings.simplefilter("error", PILCOInputWarning)  # the mixture handles the wide start: no warning
        estimate_start_distribution(ring, reference_std=np.full(3, 0.5), components=4)


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "many", None])
def test_bad_start_components_are_refused(bad):
    with pytest.raises(ValueError, match="start_components"):
        PILCO("LinearPolicy", pendulum(), start_components=bad)
    with pytest.raises(ValueError, match="start_components"):
        estimate_start_distribution(_ring(), components=bad)


@pytest.fixture(scope="module")
def fitted() -> PILCO:
    model = PILCO("RBFPolicy", pendulum(), **tiny_pilco("RBFPolicy", start_components=3))
    model.learn(total_timesteps=60)
    assert model.dynamics is not None and model.start_states.shape[0] >= 3
    return model


def test_the_mixture_j_is_the_weighted_mean_of_separate_rollouts(fitted):
    start = fitted.start_distribution()
    mixture = start.components
    assert mixture is not None and mixture.n_components >= 2
    # unequal weights, so that a plain mean of the components would not pass
    weights = np.arange(1.0, mixture.n_components + 1) / np.arange(1.0, mixture.n_components + 1).sum()
    problem = dataclasses.replace(
        planning.planning_problem(fitted, 4, start), weights=torch.as_tensor(weights)
    )
    params = [p for p in fitted.policy.parameters() if p.requires_grad]
    j = problem.objective(fitted.policy)
    grads = torch.autograd.grad(j, params)
    separate = []
    for k in range(mixture.n_components):
        one = dataclasses.replace(
            problem,
            mean0=torch.as_tensor(mixture.means[k]),
            cov0=torch.as_tensor(mixture.covs[k]),
            weights=None,
        )
        separate.append(one.objective(fitted.policy))
    expected = sum(w * jk for w, jk in zip(weights, separate, strict=True))
    torch.testing.assert_close(j, expected, rtol=1e-12, atol=0)
    for got, want in zip(grads, torch.autograd.grad(expected, params), strict=True):
        torch.testing.assert_close(got, want, rtol=1e-10, atol=1e-14)


def test_the_mixture_cost_moments_are_those_of_the_mixture(fitted):
    problem = planning.planning_problem(fitted, 4)
    assert problem.weights is not None
    with torch.no_grad():
        traj = problem.trajectory(fitted.policy)
        mean, var = problem.cost_moments(traj)
    w = problem.weights.numpy()
    m = traj.cost_mean.reshape(4, -1).numpy()
    v = traj.cost_var.reshape(4, -1).numpy()
    np.testing.assert_allclose(mean.numpy(), m @ w, rtol=1e-13)
    law_of_total_variance = v @ w + ((m - (m @ w)[:, None]) ** 2) @ w
    np.testing.assert_allclose(var.numpy(), law_of_total_variance, rtol=1e-10, atol=1e-15)
    # the objective runs with autograd on (the fused kernel forms Jacobians): equal to rounding
    assert mean.sum().item() == pytest.approx(problem.objective(fitted.policy).item(), rel=1e-9)


def test_learning_plans_from_the_mixture(fitted):
    assert fitted.start_components == 3
    entry = fitted.flight_log[-1]
    assert np.isfinite(entry["predicted_cost"])
    assert fitted.last_prediction is not None and fitted.last_prediction["cost_mean"].shape == (
        int(entry["horizon"]),
    )


def test_start_components_one_gives_todays_numbers():
    """The default (1) builds today's problem: the unbatched start, no weights."""
    model = PILCO("LinearPolicy", pendulum(), **tiny_pilco())
    model.learn(total_timesteps=30)
    problem = planning.planning_problem(model, 3)
    start = model.start_distribution()
    assert problem.weights is None and start.components is None
    np.testing.assert_array_equal(problem.mean0.numpy(), start.mean)
    assert problem.objective(model.policy).item() == problem.trajectory(model.policy).total.item()

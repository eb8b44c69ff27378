"""PILCO's planning step: the cost block, the predicted trajectory and the policy optimisation.

``J(θ) = Σ_{t=1..H} E[c(x_t)]`` (report eq. 20, MATLAB's index convention) is predicted by moment matching
from the start distribution (:func:`~sb3_pilco.trajectory.rollout`) and minimised with L-BFGS and autograd,
warm-started from the last policy (``base/learnPolicy.m``, ``base/value.m``).

What J depends on besides θ (the start distribution, the fitted dynamics GP's posterior, the cost block with
the reward GP's posterior) is formed once per optimisation, as a :class:`PlanningProblem`: an evaluation of J
then runs the rollout alone (``pilco_math.md`` §4: cache what depends only on the fitted model).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from sb3_pilco.common.numerics import DTYPE
from sb3_pilco.common.warnings import PILCONumericalError, PILCONumericalWarning
from sb3_pilco.costs import SaturatingCost
from sb3_pilco.moment_matching.types import GaussianMoments, GPPosterior
from sb3_pilco.pilco.optimise import OptimisationResult, minimise_lbfgs
from sb3_pilco.pilco.start_state import StartDistribution, estimate_start_distribution
from sb3_pilco.trajectory import Trajectory, rollout

if TYPE_CHECKING:
    from sb3_pilco.models.data import TransitionDataset
    from sb3_pilco.pilco.pilco import PILCO

__all__ = [
    "CostBlock",
    "PlanningProblem",
    "PolicyOptimisation",
    "cost_block",
    "cost_over_horizon",
    "objective_cost_block",
    "optimise_policy",
    "planning_problem",
    "predict_trajectory",
    "real_cost",
    "saturating_cost",
    "start_distribution",
]

#: ``(mean (..., D), cov (..., D, D)) -> GaussianMoments`` of the immediate cost (K = 1).
CostBlock = Callable[[torch.Tensor, torch.Tensor], GaussianMoments]


def saturating_cost(dim: int, cost_kwargs: dict[str, Any]) -> CostBlock:
    """``1 − exp(−‖x − target‖²_W/(2 width²))`` (report eq. 28, ``loss/lossSat.m``) from ``cost_kwargs``."""
    target = torch.as_tensor(cost_kwargs.get("target", np.zeros(dim)), dtype=DTYPE).reshape(dim)
    weight = cost_kwargs.get("weight")
    weight = None if weight is None else torch.as_tensor(weight, dtype=DTYPE)
    return SaturatingCost(target, weight, width=float(cost_kwargs.get("width", 1.0))).moments


def cost_block(algo: PILCO) -> CostBlock:
    """The cost block used in planning: the reward GP's, the saturating cost, or the user's block.

    The reward GP's block reads its posterior as it is now (:meth:`~sb3_pilco.models.RewardModel.cost_block`):
    form it again after a refit.
    """
    if algo.uses_reward_model:
        assert algo.reward_model is not None, "the reward model is fitted before planning"
        return algo.reward_model.cost_block()
    if isinstance(algo.cost, str):
        return saturating_cost(algo.observation_space.shape[0], algo.cost_kwargs)  # type: ignore[index]
    return algo.cost


def objective_cost_block(algo: PILCO) -> CostBlock | None:
    """The cost block of the objective when it can skip :func:`cost_block`'s covariances, else None.

    ``J = Σ_t E[c(x_t)]`` reads only the means. For the reward GP the covariance is an ``N x N`` second
    moment per step, the cost block's whole price; its mean-only block gives the same means bit for bit.
    The saturating cost's covariance is cheap, and a user's block is kept as it is.
    """
    if not algo.uses_reward_model:
        return None
    assert algo.reward_model is not None, "the reward model is fitted before planning"
    return algo.reward_model.cost_block(mean_only=True)


def real_cost(algo: PILCO, data: TransitionDataset) -> np.ndarray:
    """``(T,)`` cost of each observed state ``x_1..x_T`` of a flight, with the cost that planning predicts."""
    if len(data) == 0:
        return np.zeros(0)
    if algo.uses_reward_model:
        assert algo.reward_model is not None
        return algo.reward_model.transform(data.rewards).detach().cpu().numpy().astype(np.float64)
    states = torch.as_tensor(data.next_observations, dtype=DTYPE)
    dim = states.shape[-1]
    with torch.no_grad():
        moments = cost_block(algo)(states, torch.zeros(states.shape[0], dim, dim, dtype=DTYPE))
    return moments.mean.reshape(-1).cpu().numpy().astype(np.float64)


def cost_over_horizon(cost: np.ndarray, horizon: int) -> np.ndarray:
    """``(H,)`` real cost comparable with the prediction: a flight shorter than H keeps its last cost."""
    padded = np.full(horizon, cost[-1] if cost.size else np.nan)
    padded[: min(horizon, cost.size)] = cost[:horizon]
    return padded


def start_distribution(algo: PILCO, *, warn: bool = False) -> StartDistribution:
    """``N(μ_0, Σ_0)`` from the observed first observations, with the variance floor (``start_state``)."""
    if algo.start_states.shape[0] == 0:
        raise RuntimeError("no episode has started yet; call learn() first")
    ref = algo.dataset.next_observations.std(axis=0) if algo.dataset_size > 1 else None
    return estimate_start_distribution(
        algo.start_states,
        var_floor=algo.start_var_floor,
        reference_std=ref,
        warn=warn,
        components=algo.start_components,
    )


@dataclass(frozen=True)
class PlanningProblem:
    """What ``J(θ)`` depends on besides the policy parameters, formed once per policy optimisation.

    :param mean0: ``(D,)`` start mean μ_0, or ``(K, D)`` the means of K start components.
    :param cov0: ``(D, D)`` start covariance Σ_0, or ``(K, D, D)`` the components' covariances.
    :param dynamics: the fitted dynamics GP's posterior (detached: planning treats the GP as fixed).
    :param cost: the cost block (the reward GP's with its posterior, the saturating cost, or the user's).
    :param horizon: H, the predicted steps.
    :param angle_indices: angle entries of the state (trig-augmented GP inputs).
    :param weights: ``(K,)`` the components' weights (summing to 1), or None for one start Gaussian; then
        ``J = Σ_k w_k J_k``, the K rollouts batched through the same blocks.
    :param objective_cost: the cost block of :meth:`objective`, which reads only the expected costs: one that
        gives ``cost``'s means bit for bit without computing its covariance (the reward GP's
        ``cost_block(mean_only=True)``), or None: ``cost``. :meth:`trajectory` always uses ``cost``.
    """

    mean0: torch.Tensor
    cov0: torch.Tensor
    dynamics: GPPosterior
    cost: CostBlock
    horizon: int
    angle_indices: Sequence[int] = ()
    weights: torch.Tensor | None = None
    objective_cost: CostBlock | None = None

    def objective(self, policy: object, *, gradient_checkpointing: bool = False) -> torch.Tensor:
        """``J``, a scalar: the trajectory's total, or the weighted mean of the components' totals.

        The rollout uses :attr:`objective_cost` when there is one: its cost variances are not computed.
        """
        cost = self.cost if self.objective_cost is None else self.objective_cost
        total = self._rollout(policy, cost, gradient_checkpointing).total
        return total if self.weights is None else (self.weights * total).sum()

    def cost_moments(self, traj: Trajectory) -> tuple[torch.Tensor, torch.Tensor]:
        """``(H,)`` mean and variance of the cost at each step, over the start mixture when there is one.

        Mixture moments: ``m_t = Σ_k w_k m_tk`` and ``v_t = Σ_k w_k (v_tk + m_tk²) − m_t²``.
        """
        mean = traj.cost_mean.reshape(self.horizon, -1)
        var = traj.cost_var.reshape(self.horizon, -1)
        if self.weights is None:
            return mean[:, 0], var[:, 0]
        mixed = mean @ self.weights
        return mixed, (var + mean**2) @ self.weights - mixed**2

    def trajectory(self, policy: object, *, gradient_checkpointing: bool = False) -> Trajectory:
        """Moment-matched prediction of ``policy`` over the horizon (:func:`sb3_pilco.trajectory.rollout`)."""
        return self._rollout(policy, self.cost, gradient_checkpointing)

    def _rollout(self, policy: object, cost: CostBlock, gradient_checkpointing: bool) -> Trajectory:
        return rollout(
            self.mean0,
            self.cov0,
            policy=policy,
            dynamics=self.dynamics,
            cost=cost,
            horizon=self.horizon,
            checkpoint=gradient_checkpointing,
            angle_indices=self.angle_indices,
        )


def planning_problem(algo: PILCO, horizon: int, start: StartDistribution | None = None) -> PlanningProblem:
    """The :class:`PlanningProblem` of the fitted models and the observed starts, over ``horizon`` steps.

    :param start: the start distribution (default: :func:`start_distribution` of ``algo``).
    :raises RuntimeError: before the dynamics GP is fitted.
    """
    if algo.dynamics is None:
        raise RuntimeError("the dynamics GP has not been fitted yet; call learn() first")
    start = start_distribution(algo) if start is None else start
    mixture = start.components
    return PlanningProblem(
        mean0=torch.as_tensor(start.mean if mixture is None else mixture.means, dtype=DTYPE),
        cov0=torch.as_tensor(start.cov if mixture is None else mixture.covs, dtype=DTYPE),
        dynamics=algo.dynamics.posterior(),
        cost=cost_block(algo),
        horizon=int(horizon),
        objective_cost=objective_cost_block(algo),
        angle_indices=tuple(algo.angle_indices),
        weights=None if mixture is None else torch.as_tensor(mixture.weights, dtype=DTYPE),
    )


def predict_trajectory(algo: PILCO, horizon: int, *, gradient_checkpointing: bool = False) -> Trajectory:
    """Moment-matched prediction of the policy over ``horizon`` steps from the start distribution.

    With a start mixture the trajectory has the batch shape ``(K,)`` of its components.
    """
    problem = planning_problem(algo, horizon)
    return problem.trajectory(algo.policy, gradient_checkpointing=gradient_checkpointing)


def predicted_cost(problem: PlanningProblem, policy: object, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """``(H,)`` predicted mean and variance of the cost of ``policy``, NaN where they cannot be computed.

    The policy to be flown is the best one the optimisation found, or a fresh controller when no evaluation
    of ``J`` was finite even from there (every one failed, e.g. a Cholesky of an extreme predicted
    covariance). It is flown either way, since its flight brings the data that the next model fit needs; only
    its prediction is then missing, and a :class:`~sb3_pilco.common.warnings.PILCONumericalWarning` says so.
    """
    try:
        with torch.no_grad():
            traj = problem.trajectory(policy)
    except PILCONumericalError as err:
        warnings.warn(
            f"the predicted trajectory of the policy to be flown could not be computed ({err}); it is flown "
            "without a prediction (its predicted cost is NaN in the logs and the flight log)",
            PILCONumericalWarning,
            stacklevel=3,
        )
        return np.full(horizon, np.nan), np.full(horizon, np.nan)
    mean, var = problem.cost_moments(traj)
    cost_mean = mean.detach().cpu().numpy().astype(np.float64)
    return cost_mean, np.maximum(var.detach().cpu().numpy().astype(np.float64), 0)


def stall_settings(algo: PILCO) -> dict[str, Any]:
    """``minimise_lbfgs``'s stall rule from ``policy_opt_stall`` (none when it is None)."""
    stall = algo.policy_opt_stall
    return {} if stall is None else {"stall_evals": stall[0], "stall_rtol": stall[1]}


@dataclass(frozen=True)
class PolicyOptimisation:
    """What one policy optimisation gives the loop: the optimiser's account and the flown policy's prediction.

    :param result: what the optimiser did (J at every evaluation, the seconds it took, ...).
    :param cost_mean: ``(H,)`` predicted mean cost of the optimised policy at each step (NaN if unknown).
    :param cost_var: ``(H,)`` its predicted variance.
    :param lr: the learning rate (L-BFGS's first step scale) of this optimisation.
    """

    result: OptimisationResult
    cost_mean: np.ndarray
    cost_var: np.ndarray
    lr: float

    @property
    def prediction(self) -> dict[str, np.ndarray]:
        """``{"cost_mean": (H,), "cost_var": (H,)}``, as :attr:`PILCO.last_prediction` keeps it."""
        return {"cost_mean": self.cost_mean, "cost_var": self.cost_var}


def optimise_policy(algo: PILCO, horizon: int, start: StartDistribution) -> PolicyOptimisation:
    """Minimise ``J(θ)`` over ``horizon`` steps from ``start`` with L-BFGS (strong Wolfe), warm-started.

    Only ``algo.policy``'s parameters change (they end at the best ``J`` found). The caller initialises the
    controller before the first optimisation, counts the optimisation, chooses the horizon, and keeps and
    logs what is returned (:meth:`PILCO._optimise_policy`).
    """
    lr = float(algo.lr_schedule(algo._current_progress_remaining))
    problem = planning_problem(algo, horizon, start)
    scales = None
    if algo.policy_opt_precondition:
        scales = algo.policy.optimisation_scales(torch.as_tensor(algo.dataset.observations, dtype=DTYPE))
    algo.policy.set_training_mode(True)

    def minimise() -> OptimisationResult:
        return minimise_lbfgs(
            lambda: problem.objective(algo.policy, gradient_checkpointing=algo.gradient_checkpointing),
            algo.policy,
            lr=lr,
            max_iter=algo.policy_opt_iters,
            max_evals=algo.policy_opt_max_evals,
            max_restarts=algo.policy_restarts,
            scales=scales,
            **stall_settings(algo),
        )

    result = minimise()
    if result.evaluations == 0:
        # J was not finite at the previous policy, nor at its perturbations: that policy would be flown
        # again and again. Start once more from a fresh controller, as the first optimisation of a run does
        # (MC-PILCO re-initialises the policy "in case of NaN cost").
        warnings.warn(
            "no finite J at the previous policy or its perturbations; optimising a freshly initialised "
            "controller instead",
            PILCONumericalWarning,
            stacklevel=2,
        )
        algo.policy.reset_controller(start.mean, start.cov)
        algo.policy.set_training_mode(True)
        result = minimise()
    algo.policy.set_training_mode(False)
    cost_mean, cost_var = predicted_cost(problem, algo.policy, horizon)
    return PolicyOptimisation(result, cost_mean, cost_var, lr)

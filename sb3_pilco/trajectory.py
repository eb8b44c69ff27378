"""H-step moment-matched prediction and expected cumulative cost.

Sources: pilco-matlab ``base/pred.m``, ``base/value.m``; ``pilco_math.md`` §3(v) "Objective", §4 speed-up 5.
"""

from __future__ import annotations

import contextlib
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch.utils.checkpoint import checkpoint as torch_checkpoint

from sb3_pilco.common.warnings import PILCONumericalError
from sb3_pilco.moment_matching import validation as val
from sb3_pilco.moment_matching.compose import Block, as_block
from sb3_pilco.moment_matching.propagate import propagate
from sb3_pilco.moment_matching.second_moments import dense_weight, jacobians_skipped
from sb3_pilco.moment_matching.types import GPPosterior


@dataclass(frozen=True)
class Trajectory:
    """Result of :func:`rollout` (``...`` is the batch shape of the start distribution).

    * ``means`` ``(H+1, ..., D)``: μ_0 .. μ_H.
    * ``covs`` ``(H+1, ..., D, D)``: Σ_0 .. Σ_H.
    * ``cost_mean`` ``(H, ...)``: E[c(x_t)], t = 1..H.
    * ``cost_var`` ``(H, ...)``: Var[c(x_t)], t = 1..H.
    * ``total`` ``(...)``: J = Σ_{t=1..H} E[c(x_t)].
    """

    means: torch.Tensor
    covs: torch.Tensor
    cost_mean: torch.Tensor
    cost_var: torch.Tensor
    total: torch.Tensor


def _checkpoint_contexts() -> tuple[contextlib.AbstractContextManager, contextlib.AbstractContextManager]:
    # The first pass of a non-reentrant checkpoint region discards what it saves, so the fused kernel
    # computes values only there; the recomputation in backward forms the Jacobians (second_moments.py).
    return jacobians_skipped(), contextlib.nullcontext()


def _step(
    mean: torch.Tensor,
    cov: torch.Tensor,
    policy: Block,
    dynamics: GPPosterior,
    cost: Block,
    angle_indices: Sequence[int],
    validate: bool,
    dense_w: torch.Tensor | None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """One step: (μ_t, Σ_t) -> (μ_{t+1}, Σ_{t+1}, E[c(x_{t+1})], Var[c(x_{t+1})])."""
    if validate:
        next_mean, next_cov = propagate(
            mean, cov, policy=policy, dynamics=dynamics, angle_indices=angle_indices
        )
        cost_out = cost(next_mean, next_cov)
    else:
        with val.skip_validation():
            next_mean, next_cov = propagate(
                mean, cov, policy=policy, dynamics=dynamics, angle_indices=angle_indices, dense_weight=dense_w
            )
            cost_out = cost(next_mean, next_cov)
    return next_mean, next_cov, cost_out.mean[..., 0], cost_out.cov[..., 0, 0]


def rollout(
    mean0: torch.Tensor,
    cov0: torch.Tensor,
    *,
    policy: object,
    dynamics: GPPosterior,
    cost: object,
    horizon: int,
    checkpoint: bool = True,
    angle_indices: Sequence[int] = (),
) -> Trajectory:
    r"""Predict ``p(x_1), ..., p(x_H)`` by moment matching and the expected cumulative cost (pred, value).

    .. math::

        (\mu_{t+1}, \Sigma_{t+1}) = \mathrm{propagate}(\mu_t, \Sigma_t), \qquad
        J = \sum_{t=1}^{H} \mathbb E[c(x_t)] \quad (\text{MATLAB convention: } x_0 \text{ not counted}).

    =================  ==============  ==============================================================
    input              shape           meaning
    =================  ==============  ==============================================================
    ``mean0``          ``... x D``     start mean μ_0
    ``cov0``           ``... x D x D`` start covariance Σ_0
    ``policy``         block           a controller or a block (:func:`~sb3_pilco.moment_matching.as_block`;
                                       a controller's ``moments_fn()`` is called once, here)
    ``dynamics``       GPPosterior     the delta-target dynamics GP (E = D), see
                                       :func:`~sb3_pilco.moment_matching.propagate`
    ``cost``           block           a cost object with ``moments`` or a block with K = 1
    ``horizon``        int             H ≥ 1
    ``checkpoint``     bool            ``torch.utils.checkpoint`` per step: what backward keeps drops
                                       from O(H E N F) to one step's, at the price of one more
                                       (value-only) forward pass, about 1.5x the J+∇J time; ignored when
                                       no graph is built. The fused kernel already stores little
                                       (helicopter, N = 1000, H = 40: ~0.8 GB peak RSS without it)
    ``angle_indices``  ``A``           angle entries of the state (trig-augmented inputs)
    =================  ==============  ==============================================================

    Output: a :class:`Trajectory`. Arguments are validated once, in the first step; later steps skip
    the checks. The result is checked for NaN/inf once at the end.

    :raises PILCONumericalError: the predicted moments or costs are not finite (names the first bad step),
        also when a block inside a step gets NaN/inf from the blocks before it.
    """
    if not isinstance(horizon, int) or isinstance(horizon, bool) or horizon < 1:
        raise ValueError(f"horizon must be an int >= 1, got {horizon!r}")
    if val.validation_enabled():
        val.check_indices(angle_indices, val.check_gaussian(mean0, cov0))
    angles = [int(i) for i in angle_indices]
    policy_block = as_block(policy)
    cost_block = as_block(cost)
    use_checkpoint = checkpoint and torch.is_grad_enabled()
    validate = val.validation_enabled()

    means, covs, cost_means, cost_vars = [mean0], [cov0], [], []
    mean, cov = mean0, cov0
    # W = β βᵀ − K̃⁻¹ of the dynamics GP is state-independent: formed once, after step 1's checks.
    dense_w = None
    for t in range(horizon):
        if t == 1 and isinstance(dynamics, GPPosterior) and dynamics.k_inv is not None:
            dense_w = dense_weight(dynamics.beta, dynamics.k_inv)
        args = (mean, cov, policy_block, dynamics, cost_block, angles, validate and t == 0, dense_w)
        try:
            if use_checkpoint:
                mean, cov, c_mean, c_var = torch_checkpoint(
                    _step, *args, use_reentrant=False, context_fn=_checkpoint_contexts
                )
            else:
                mean, cov, c_mean, c_var = _step(*args)
        except val.NonFiniteInputError as err:
            # μ_0, Σ_0 were checked above: a NaN/inf inside a step came from the blocks before it
            raise PILCONumericalError(
                f"rollout produced NaN or inf in step {t + 1} of {horizon} ({err}); the state distribution "
                "diverged: check the dynamics GP hyperparameters, the policy scale and the horizon"
            ) from err
        means.append(mean)
        covs.append(cov)
        cost_means.append(c_mean)
        cost_vars.append(c_var)
    traj = Trajectory(
        torch.stack(means),
        torch.stack(covs),
        torch.stack(cost_means),
        torch.stack(cost_vars),
        torch.stack(cost_means).sum(0),
    )
    if not bool(torch.isfinite(traj.total).all() and torch.isfinite(traj.covs).all()):
        bad = ~torch.isfinite(traj.covs.flatten(1)).all(-1) | ~torch.isfinite(traj.means.flatten(1)).all(-1)
        first = int(bad.nonzero()[0, 0]) if bool(bad.any()) else horizon
        raise PILCONumericalError(
            f"rollout produced NaN or inf (first at step {first} of {horizon}); the state distribution "
            "diverged: check the dynamics GP hyperparameters, the policy scale and the horizon"
        )
    return traj

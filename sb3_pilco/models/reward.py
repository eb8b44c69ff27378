r"""Reward model: a GP from the state to a transformed reward, used as PILCO's cost (report §4.1).

The helicopter reward r ≤ 0 is mapped to a bounded, decreasing cost C(r) and a GP learns ``s ↦ C(r(s))``;
its moment-matched mean at a Gaussian state is the expected cost (``spec/pilco_math.md`` §7,
``pmediano/helicopterRL`` ``trainRewardModel.m``). Two transforms (r₀ > 0 is the reward scale):

* :func:`pessimistic_transform` ``C(r) = −exp(r/r₀) ∈ [−1, 0)`` (report eq. 26; ``reward2loss``). With a
  zero prior mean, unvisited states get the *worst* cost 0: the report's pessimistic agent.
* :func:`optimistic_transform` ``C(r) = 1 − exp(r/r₀) ∈ [0, 1)`` (``pmediano``'s earlier
  ``1 − exp(r/10)``, ``spec/pilco_math.md`` §7). The report prints eq. 25 as ``1 − exp(−r/r₀)``, which for
  r ≤ 0 is unbounded and *increasing* in r, against its own requirements (bounded image, negative
  derivative), so the sign is taken as a typo. With a zero prior mean unvisited states get the *best* cost 0.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any, Literal

import numpy as np
import torch
from gpytorch.means import ConstantMean, Mean, ZeroMean

from sb3_pilco.common.numerics import DTYPE
from sb3_pilco.common.warnings import PILCOInputWarning
from sb3_pilco.models._validation import as_float64_matrix
from sb3_pilco.models.gp import DynamicsGP
from sb3_pilco.moment_matching.gp_prediction import gp_posterior_mean_only, gp_posterior_moments

#: Reward scale r₀ used by the report (§4.1, figures 12 and 15: ``r_0 = 10``).
DEFAULT_R0 = 10.0

ArrayLike = Any


def _warn_positive_rewards(rewards: torch.Tensor, transform_name: str) -> None:
    """Warn once per call site when a built-in transform meets r > 0, where it is no longer bounded."""
    if transform_name not in _TRANSFORMS or not bool((rewards > 0).any()):
        return
    warnings.warn(
        f"the reward model got rewards > 0 (max {float(rewards.max()):.3g}); the {transform_name} cost "
        "C(r) is bounded only for r <= 0 ([-1, 0) or [0, 1)), so these states get costs outside that range "
        "and the pessimistic/optimistic meaning of the GP's prior mean 0 is lost. Shift the rewards so that "
        "they are <= 0 (e.g. a gymnasium TransformReward wrapper subtracting the largest reward).",
        PILCOInputWarning,
        stacklevel=4,
    )


def _check_r0(r0: float) -> float:
    if not (np.isfinite(r0) and r0 > 0):
        raise ValueError(f"the reward scale r0 must be a positive number, got {r0}")
    return float(r0)


def pessimistic_transform(r: ArrayLike, r0: float = DEFAULT_R0) -> ArrayLike:
    """``C(r) = −exp(r/r₀)`` (report eq. 26): bounded in ``[−1, 0)`` for r ≤ 0, decreasing in r.

    :param r: rewards, any shape (torch tensor or array-like; the result has the same kind).
    :param r0: positive reward scale.
    :return: costs, same shape.
    """
    r0 = _check_r0(r0)
    if torch.is_tensor(r):
        return -torch.exp(r / r0)
    return -np.exp(np.asarray(r, dtype=np.float64) / r0)


def optimistic_transform(r: ArrayLike, r0: float = DEFAULT_R0) -> ArrayLike:
    """``C(r) = 1 − exp(r/r₀)``: bounded in ``[0, 1)`` for r ≤ 0, decreasing in r (see the module notes).

    :param r: rewards, any shape (torch tensor or array-like; the result has the same kind).
    :param r0: positive reward scale.
    :return: costs, same shape.
    """
    return 1.0 + pessimistic_transform(r, r0)  # 1 − exp(r/r₀), bit for bit (a − b is a + (−b) in IEEE)


_TRANSFORMS: dict[str, Callable[[ArrayLike, float], ArrayLike]] = {
    "pessimistic": pessimistic_transform,
    "optimistic": optimistic_transform,
}


class RewardModel(DynamicsGP):
    """GP from the state ``(N, D)`` to the transformed reward ``(N, 1)``; its posterior is a cost model.

    Train it with :func:`~sb3_pilco.models.train_gp` like the dynamics GP (E = 1). :meth:`posterior` gives
    the :class:`~sb3_pilco.moment_matching.types.GPPosterior` whose moment-matched mean at a Gaussian state
    is the expected cost; :meth:`cost_moments` is that cost block ``(mean, cov) -> GaussianMoments``.

    Pair each state with the reward received on *arriving* in it (``pmediano/helicopterRL``: row t+1 obs →
    row t+1 reward; :meth:`~sb3_pilco.models.TransitionDataset.reward_data`).

    :param states: ``N x D`` states.
    :param rewards: ``N`` rewards (or ``N x 1``).
    :param r0: reward scale r₀ > 0 (10 in the report).
    :param transform: ``"pessimistic"`` (default, report eq. 26), ``"optimistic"``, or a callable
        ``(r, r0) -> cost`` on tensors.
    :param prior_mean: ``"zero"`` (default: the report's choice, which makes unvisited states cost 0 —
        the worst cost under the pessimistic transform), or ``"target"``: a constant prior mean equal to the
        mean transformed reward (then unvisited states get the average cost), handled as ``mean_const`` with
        ``β = K̃⁻¹(y − c)``.
    :param noise_floor: lower bound on σ_ε² (default ``min_noise_var``).
    """

    def __init__(
        self,
        states: ArrayLike,
        rewards: ArrayLike,
        *,
        r0: float = DEFAULT_R0,
        transform: str | Callable[[torch.Tensor, float], torch.Tensor] = "pessimistic",
        prior_mean: Literal["zero", "target"] = "zero",
        noise_floor: float | None = None,
    ) -> None:
        if prior_mean not in ("zero", "target"):
            raise ValueError(f"prior_mean must be 'zero' or 'target', got {prior_mean!r}")
        transform_name: str
        if isinstance(transform, str):
            if transform not in _TRANSFORMS:
                raise ValueError(
                    f"transform must be one of {sorted(_TRANSFORMS)} or a callable, got {transform!r}"
                )
            transform_fn, transform_name = _TRANSFORMS[transform], transform
        elif callable(transform):
            transform_fn, transform_name = transform, getattr(transform, "__name__", "custom")
        else:
            raise ValueError(f"transform must be a name or a callable, got {type(transform).__name__}")
        self._prior_mean_kind = prior_mean
        r0 = _check_r0(r0)
        reward_tensor = self._check_rewards(rewards)
        _warn_positive_rewards(reward_tensor, transform_name)
        targets = transform_fn(reward_tensor, r0).reshape(-1, 1)
        super().__init__(states, targets, noise_floor=noise_floor)
        self._r0 = r0
        self._transform_fn = transform_fn
        self._transform_name = transform_name
        self._rewards = reward_tensor
        self._on_data_changed()

    @staticmethod
    def _check_rewards(rewards: ArrayLike) -> torch.Tensor:
        column = as_float64_matrix(
            torch.as_tensor(np.asarray(rewards) if not torch.is_tensor(rewards) else rewards).reshape(-1, 1),
            "rewards",
            columns=1,
        )
        return column.reshape(-1)

    def _build_mean(self, batch: torch.Size) -> Mean:
        if self._prior_mean_kind == "zero":
            return ZeroMean(batch_shape=batch)
        mean = ConstantMean(batch_shape=batch)
        mean.raw_constant.requires_grad_(False)
        return mean

    def _on_data_changed(self) -> None:
        if self._prior_mean_kind == "target":
            with torch.no_grad():
                self.mean_module.raw_constant.copy_(self._y.mean(0).to(self.mean_module.raw_constant.dtype))

    @property
    def mean_const(self) -> torch.Tensor:
        """``(1,)`` constant prior mean: 0, or the mean transformed reward for ``prior_mean="target"``."""
        if self._prior_mean_kind == "zero":
            return torch.zeros(1, dtype=DTYPE)
        return self.mean_module.constant.detach().reshape(1).to(DTYPE).clone()

    @property
    def r0(self) -> float:
        """Reward scale r₀."""
        return self._r0

    @property
    def transform_name(self) -> str:
        """Name of the reward-to-cost transform."""
        return self._transform_name

    @property
    def prior_mean(self) -> str:
        """``"zero"`` or ``"target"``."""
        return self._prior_mean_kind

    @property
    def rewards(self) -> torch.Tensor:
        """``N`` raw rewards given at construction or to the last :meth:`set_rewards` (a copy)."""
        return self._rewards.clone()

    def transform(self, rewards: ArrayLike) -> torch.Tensor:
        """Apply this model's reward-to-cost transform.

        :param rewards: rewards, any shape.
        :return: float64 costs, same shape.
        """
        return self._transform_fn(torch.as_tensor(rewards, dtype=DTYPE), self._r0)

    def set_rewards(self, states: ArrayLike, rewards: ArrayLike) -> None:
        """Replace the training set by states and *raw* rewards (transformed here); hyperparameters are kept.

        :param states: ``N' x D`` states.
        :param rewards: ``N'`` rewards.
        """
        reward_tensor = self._check_rewards(rewards)
        _warn_positive_rewards(reward_tensor, self._transform_name)
        self.set_data(states, self._transform_fn(reward_tensor, self._r0).reshape(-1, 1))
        self._rewards = reward_tensor

    def output_subset(self, indices: Any) -> DynamicsGP:
        """Not needed for E = 1 (training works in place); raises ``NotImplementedError``."""
        raise NotImplementedError("RewardModel has a single output; train it in place")

    def cost_moments(self, mean: torch.Tensor, cov: torch.Tensor) -> Any:
        """Cost block for PILCO's rollout: moments of the GP output at the Gaussian state ``N(mean, cov)``.

        Delegates to :func:`sb3_pilco.moment_matching.gp_posterior_moments` with :meth:`posterior` (gp0).

        :param mean: ``... x D`` state mean.
        :param cov: ``... x D x D`` state covariance.
        :return: ``GaussianMoments`` with mean ``(..., 1)`` (expected cost), cov ``(..., 1, 1)``,
            cross ``(..., D, 1)``.
        """
        return self.cost_block()(mean, cov)

    def cost_block(self, *, mean_only: bool = False) -> Callable[[torch.Tensor, torch.Tensor], Any]:
        """:meth:`cost_moments` with the posterior read once, now (one policy optimisation's cost block).

        The block maps ``mean (... x D)``, ``cov (... x D x D)`` to ``GaussianMoments`` with mean
        ``(..., 1)``, cov ``(..., 1, 1)`` and cross ``(..., D, 1)``. It keeps the posterior of the current
        hyperparameters and data: form a new one after a refit.

        :param mean_only: the block of PILCO's objective, which reads only the expected cost: the same mean
            and cross, bit for bit, with the cov NaN (not computed: it is the ``N x N`` second moment,
            :func:`~sb3_pilco.moment_matching.gp_posterior_mean_only`).
        """
        posterior = self.posterior()
        moments = gp_posterior_mean_only if mean_only else gp_posterior_moments

        def block(mean: torch.Tensor, cov: torch.Tensor) -> Any:
            return moments(mean, cov, posterior)

        return block

"""Bounded actions: a controller followed by the sine squash.

Sources: pilco-matlab ``control/conCat.m`` with ``util/gSat.m``; ``pilco_math.md`` §3(iv), §3(vi).
"""

from __future__ import annotations

import copy
from typing import Any

import torch

from sb3_pilco.common.numerics import DTYPE
from sb3_pilco.controllers.base import Controller
from sb3_pilco.moment_matching.compose import Block
from sb3_pilco.moment_matching.squash import sin_squash, sin_squash_moments
from sb3_pilco.moment_matching.types import GaussianMoments
from sb3_pilco.moment_matching.validation import skip_validation


class SquashedController(Controller):
    """``u = c + h · σ(π̃(x))`` with ``c = (high + low)/2``, ``h = (high − low)/2`` and the sine squash σ.

    σ is gSat, ``(9 sin v + sin 3v)/8`` (``trapezoid=True``, every pilco-matlab scenario) or gSin,
    ``sin v``; both map onto ``[−1, 1]``, so ``u ∈ [low, high]``. ``forward`` is the squashed action at
    a point (what ``rollout.m`` applies); ``moments`` is conCat: the inner controller's moments, then
    :func:`~sb3_pilco.moment_matching.sin_squash_moments` with scale ``h``, shifted by ``c``, with
    ``cross = V_π V_σ`` (exact when the inner controller is linear).

    :param controller: the unsquashed :class:`Controller`.
    :param low: ``(U,)`` lower action bounds.
    :param high: ``(U,)`` upper action bounds (> low).
    :param trapezoid: gSat (True) or gSin (False).
    """

    controller: Controller
    low: torch.Tensor
    high: torch.Tensor

    def __init__(self, controller: Controller, low: Any, high: Any, trapezoid: bool = True) -> None:
        if not isinstance(controller, Controller):
            raise TypeError(f"controller must be a Controller, got {type(controller).__name__}")
        super().__init__(controller.state_dim, controller.action_dim)
        low_t = torch.as_tensor(low, dtype=DTYPE).clone()
        high_t = torch.as_tensor(high, dtype=DTYPE).clone()
        for name, bound in (("low", low_t), ("high", high_t)):
            if bound.shape != (controller.action_dim,):
                raise ValueError(
                    f"{name} must have shape ({controller.action_dim},), got {tuple(bound.shape)}"
                )
            if not bool(torch.isfinite(bound).all()):
                raise ValueError(f"{name} must be finite")
        if not bool((high_t > low_t).all()):
            raise ValueError("high must be > low in every action dimension")
        self.controller = controller
        self.trapezoid = bool(trapezoid)
        self.register_buffer("low", low_t)
        self.register_buffer("high", high_t)

    @property
    def centre(self) -> torch.Tensor:
        """``(U,)`` midpoint of the action box."""
        return 0.5 * (self.high + self.low)

    @property
    def half_range(self) -> torch.Tensor:
        """``(U,)`` half-width of the action box (gSat's scale e, MATLAB's ``maxU``)."""
        return 0.5 * (self.high - self.low)

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        """Squashed action at a point: ``(... x D) -> (... x U)`` in ``[low, high]``."""
        return self.centre + sin_squash(self.controller(state), self.half_range, trapezoid=self.trapezoid)

    def _squash(self, inner: GaussianMoments) -> GaussianMoments:
        # The inner moments come from the inner controller, not from the caller: no boundary checks here
        # (a NaN must reach the rollout's check as PILCONumericalError, not stop here as a ValueError).
        with skip_validation():
            out = sin_squash_moments(inner.mean, inner.cov, scale=self.half_range, trapezoid=self.trapezoid)
        return GaussianMoments(out.mean + self.centre, out.cov, inner.cross @ out.cross)

    def moments(self, mean: torch.Tensor, cov: torch.Tensor) -> GaussianMoments:
        """Squashed moments: ``mean (... x U)``, ``cov (... x U x U)``, ``cross (... x D x U)``."""
        return self._squash(self.controller.moments(mean, cov))

    def moments_fn(self) -> Block:
        """The squashed block around the inner controller's :meth:`Controller.moments_fn`."""
        inner = self.controller.moments_fn()
        return lambda mean, cov: self._squash(inner(mean, cov))

    def parameter_scales(self, input_scale: torch.Tensor) -> dict[str, torch.Tensor]:
        """The inner controller's scales (the squash has no parameters)."""
        return {f"controller.{k}": v for k, v in self.controller.parameter_scales(input_scale).items()}

    def init_kwargs(self) -> dict[str, Any]:
        """Constructor arguments: a copy of the inner controller, and the bounds as plain lists.

        The copy keeps a rebuilt controller from sharing parameters with this one; see
        :meth:`Controller.init_kwargs`.
        """
        return {
            "controller": copy.deepcopy(self.controller),
            "low": self.low.tolist(),
            "high": self.high.tolist(),
            "trapezoid": self.trapezoid,
        }

"""Linear controller ``u = W x + b`` (pilco-matlab ``control/conlin.m``; ``pilco_math.md`` §3(ii))."""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from sb3_pilco.common.numerics import DTYPE
from sb3_pilco.controllers.base import Controller
from sb3_pilco.moment_matching.linear import linear_moments
from sb3_pilco.moment_matching.types import GaussianMoments


class LinearController(Controller):
    """Affine policy ``u = W x + b``; exact moments (:func:`~sb3_pilco.moment_matching.linear_moments`).

    Initialisation as the helicopter agent (``pilco_math.md`` §7): ``W ~ init_std · N(0, 1)``, ``b = 0``.

    :param state_dim: D.
    :param action_dim: U.
    :param init_std: standard deviation of the initial weights (default 0.01).
    :param generator: optional ``torch.Generator`` for a seeded initialisation.

    Parameters: ``weight`` ``(U, D)``, ``bias`` ``(U,)``, float64.
    """

    def __init__(
        self,
        state_dim: int,
        action_dim: int,
        *,
        init_std: float = 0.01,
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__(state_dim, action_dim)
        if init_std < 0:
            raise ValueError(f"init_std must be >= 0, got {init_std}")
        self.init_std = float(init_std)
        weight = self.init_std * torch.randn(action_dim, state_dim, dtype=DTYPE, generator=generator)
        self.weight = nn.Parameter(weight)
        self.bias = nn.Parameter(torch.zeros(action_dim, dtype=DTYPE))

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        """``u = W x + b``: ``(... x D) -> (... x U)``."""
        return state @ self.weight.T + self.bias

    def moments(self, mean: torch.Tensor, cov: torch.Tensor) -> GaussianMoments:
        """Exact moments: ``mean (... x U)``, ``cov (... x U x U)``, ``cross = Wᵀ (... x D x U)``."""
        return linear_moments(mean, cov, weight=self.weight, bias=self.bias)

    def parameter_scales(self, input_scale: torch.Tensor) -> dict[str, torch.Tensor]:
        """``W`` in action units per input spread (``W · s``); ``b`` keeps its units."""
        return {"weight": input_scale.reshape(1, self.state_dim)}

    def init_kwargs(self) -> dict[str, Any]:
        """Constructor arguments (plain Python values); see :meth:`Controller.init_kwargs`."""
        return {"state_dim": self.state_dim, "action_dim": self.action_dim, "init_std": self.init_std}

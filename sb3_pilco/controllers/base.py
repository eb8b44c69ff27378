"""Base class of the PILCO controllers (policies as blocks; pilco_math §3(ii)-(iii))."""

from __future__ import annotations

import abc
from typing import Any

import torch
from torch import nn

from sb3_pilco.moment_matching.compose import Block
from sb3_pilco.moment_matching.types import GaussianMoments


class Controller(nn.Module, abc.ABC):
    """A policy ``u = π(x)`` with a point evaluation and a moment-matching block.

    Subclasses hold float64 ``nn.Parameter`` s and implement:

    * ``forward(state (... x D)) -> (... x U)``: the action at a point;
    * ``moments(mean (... x D), cov (... x D x D)) -> GaussianMoments`` with ``mean (... x U)``,
      ``cov (... x U x U)``, ``cross (... x D x U)``;
    * ``init_kwargs() -> dict``: constructor arguments, so ``type(c)(**c.init_kwargs())`` rebuilds the
      architecture (then ``load_state_dict`` restores the parameters).

    The plain controllers (linear, RBF) are *unsquashed*; :class:`SquashedController` wraps one into an
    action bounded by ``[low, high]``.

    :param state_dim: D, the size of the policy input.
    :param action_dim: U, the size of the action.
    """

    def __init__(self, state_dim: int, action_dim: int) -> None:
        super().__init__()
        if int(state_dim) < 1 or int(action_dim) < 1:
            raise ValueError(f"state_dim and action_dim must be >= 1, got {state_dim}, {action_dim}")
        self.state_dim = int(state_dim)
        self.action_dim = int(action_dim)

    @abc.abstractmethod
    def forward(self, state: torch.Tensor) -> torch.Tensor:
        """Action at a point: ``(... x D) -> (... x U)``."""

    @abc.abstractmethod
    def moments(self, mean: torch.Tensor, cov: torch.Tensor) -> GaussianMoments:
        """Moments of the action for a Gaussian state."""

    @abc.abstractmethod
    def init_kwargs(self) -> dict[str, Any]:
        """Constructor keyword arguments that rebuild this controller's architecture.

        Plain Python values; a wrapper's inner controller is a copy (so the rebuilt wrapper shares no
        parameters with this one).
        """

    def moments_fn(self) -> Block:
        """A block equal to :meth:`moments`, with the work that depends only on the parameters done now.

        Call it once per objective evaluation (e.g. at the start of a rollout) and reuse the block for
        every time step; call it again after the parameters change.
        """
        return self.moments

    def parameter_scales(self, input_scale: torch.Tensor) -> dict[str, torch.Tensor]:
        """Per-parameter scales that make the parameters comparable, for the policy optimisation.

        The optimiser searches over ``z = θ · scale`` (:class:`~sb3_pilco.common.lbfgs.GuardedLBFGS`), so a
        parameter measured in input units gets ``1 / input_scale`` and one per input unit gets
        ``input_scale``. The base class has none (every parameter keeps its own units).

        :param input_scale: ``(D,)`` positive spread of each controller input (e.g. its std over the data).
        :return: ``{name: scale}`` for some of :meth:`named_parameters`, each broadcastable to its parameter;
            the others keep scale 1.
        """
        return {}

    def extra_repr(self) -> str:
        """Dimensions, for ``repr``."""
        return f"state_dim={self.state_dim}, action_dim={self.action_dim}"

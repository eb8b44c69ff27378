"""PILCO controllers: float64 ``nn.Module`` policies with a point value and a moment-matching block."""

from sb3_pilco.controllers.base import Controller
from sb3_pilco.controllers.linear import LinearController
from sb3_pilco.controllers.rbf import RBFController
from sb3_pilco.controllers.squash import SquashedController

__all__ = ["Controller", "LinearController", "RBFController", "SquashedController"]

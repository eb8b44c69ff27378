"""Costs of ``sb3_pilco``: each has a point value and a moment-matching block (K = 1)."""

from sb3_pilco.costs.saturating import SaturatingCost, saturating_cost_moments

__all__ = ["SaturatingCost", "saturating_cost_moments"]

"""Exact analytic moment matching (PILCO's numerical core), float64, differentiated by autograd.

Every *block* maps a Gaussian input ``x ~ N(mean, cov)`` to :class:`GaussianMoments` ``(mean, cov,
cross)`` of its output y, with ``cross = Σ⁻¹ Cov[x, y]`` (pilco-matlab's ``C``/``V``), so blocks compose
(:func:`chain`, :func:`append_block`). Maths: ``pilco_math.md`` §3; costs and speed-ups: §4.

Letter legend (shapes are written ``... x N x D``; ``...`` is an optional leading batch shape, e.g.
several start distributions or several policies):

======  =====================================================================
letter  meaning
======  =====================================================================
``B``   batch
``N``   training (or inducing) points
``D``   state
``U``   action
``F``   GP input, ``F = D (− A + 2A with A angles) + U``
``E``   GP outputs
``H``   horizon
``P``   policy parameters
``K``   generic block output size
======  =====================================================================

Public blocks validate their arguments (``TypeError``/``ValueError`` naming the argument) and raise
:class:`~sb3_pilco.common.warnings.PILCONumericalError` rather than return NaN; rollouts validate once
(the checks and :func:`~sb3_pilco.moment_matching.validation.skip_validation` are in
:mod:`sb3_pilco.moment_matching.validation`). The costs, blocks with K = 1, live in :mod:`sb3_pilco.costs`.
"""

from sb3_pilco.moment_matching.compose import Block, append_block, as_block, chain
from sb3_pilco.moment_matching.gp_prediction import gp_moments, gp_posterior_mean_only, gp_posterior_moments
from sb3_pilco.moment_matching.linear import linear_moments
from sb3_pilco.moment_matching.propagate import policy_input_indices, propagate
from sb3_pilco.moment_matching.second_moments import pair_second_moments
from sb3_pilco.moment_matching.squash import sin_squash, sin_squash_moments
from sb3_pilco.moment_matching.trig import trig_augment, trig_moments
from sb3_pilco.moment_matching.types import GaussianMoments, GPPosterior

__all__ = [
    "Block",
    "GPPosterior",
    "GaussianMoments",
    "append_block",
    "as_block",
    "chain",
    "gp_moments",
    "gp_posterior_mean_only",
    "gp_posterior_moments",
    "linear_moments",
    "pair_second_moments",
    "policy_input_indices",
    "propagate",
    "sin_squash",
    "sin_squash_moments",
    "trig_augment",
    "trig_moments",
]

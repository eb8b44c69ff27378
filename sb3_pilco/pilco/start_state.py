"""The start-state distribution ``p(x_0) = N(μ_0, Σ_0)`` that PILCO plans from.

PILCO predicts a trajectory from one Gaussian start distribution (``spec/pilco_math.md`` §3(viii): one start
state, ``mu0Sim``/``S0Sim``). It is estimated from the observed first observations of all real episodes, with
a variance floor so that a deterministic start (the helicopter starts at the origin, ``μ_0 = 0``) still gives
a
proper Gaussian: pmediano/helicopterRL uses ``Σ_0 = 1e-4·I`` (``spec/pilco_math.md`` §7).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from sb3_pilco.common.warnings import PILCOInputWarning

__all__ = ["StartDistribution", "estimate_start_distribution"]


@dataclass(frozen=True)
class StartDistribution:
    """``N(mean, cov)`` of the first observation; ``mean (D,)``, ``cov (D, D)``, float64."""

    mean: np.ndarray
    cov: np.ndarray
    n_episodes: int


def estimate_start_distribution(
    start_states: np.ndarray,
    *,
    var_floor: float = 1e-4,
    reference_std: np.ndarray | None = None,
    wide_ratio: float = 0.1,
    warn: bool = True,
) -> StartDistribution:
    """Estimate ``N(μ_0, Σ_0)`` from the observed first observations.

    ``μ_0`` is their mean and ``Σ_0`` their (unbiased) sample covariance plus ``var_floor·I``; with a single
    start state, or identical ones, ``Σ_0 = var_floor·I``.

    A :class:`~sb3_pilco.common.warnings.PILCOInputWarning` is emitted when the start states vary a lot: when
    some entry's start std exceeds both ``10·sqrt(var_floor)`` and ``wide_ratio`` times that entry's std over
    all visited states (``reference_std``). PILCO then plans for the *average* start: the predicted
    trajectories are wide, the expected cost is flat in the policy parameters, and learning needs more trials
    (the gym-Pendulum effect of nrontsis/PILCO PR#23).

    :param start_states: ``(K, D)`` first observations of K episodes (K ≥ 1).
    :param var_floor: variance added to every diagonal entry of ``Σ_0``.
    :param reference_std: ``(D,)`` std of all visited states, the scale of "a lot"; None skips the warning.
    :param wide_ratio: the ratio above which the start is called wide.
    :param warn: emit the warning (set False when re-estimating silently).
    :return: the start distribution.
    :raises ValueError: if ``start_states`` is empty or not 2-D.
    """
    states = np.asarray(start_states, dtype=np.float64)
    if states.ndim != 2 or states.shape[0] == 0:
        raise ValueError(f"start_states must be a non-empty (K, D) array, got shape {states.shape}")
    n_episodes, dim = states.shape
    mean = states.mean(axis=0)
    if n_episodes > 1:
        cov = np.atleast_2d(np.cov(states, rowvar=False))
    else:
        cov = np.zeros((dim, dim))
    cov = 0.5 * (cov + cov.T) + var_floor * np.eye(dim)
    if warn and reference_std is not None and n_episodes > 1:
        start_std = states.std(axis=0)
        ref = np.asarray(reference_std, dtype=np.float64)
        wide = (start_std > 10.0 * np.sqrt(var_floor)) & (start_std > wide_ratio * ref)
        if wide.any():
            idx = np.flatnonzero(wide)
            detail = ", ".join(
                f"x[{i}]: start std {start_std[i]:.3g} vs state std {ref[i]:.3g}" for i in idx[:5]
            )
            warnings.warn(
                f"The environment's initial observations vary a lot ({detail}). PILCO plans from one "
                "Gaussian "
                "start distribution N(mu0, Sigma0) fitted to them, so the predicted trajectories start "
                "wide, the "
                "expected cost becomes flat in the policy parameters and learning needs more trials. If you "
                "can, "
                "make the start state (nearly) fixed, e.g. through reset options.",
                PILCOInputWarning,
                stacklevel=3,
            )
    return StartDistribution(mean=mean, cov=cov, n_episodes=n_episodes)

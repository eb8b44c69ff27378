"""The start-state distribution ``p(x_0) = N(μ_0, Σ_0)`` that PILCO plans from.

PILCO predicts a trajectory from one Gaussian start distribution (``spec/pilco_math.md`` §3(viii): one start
state, ``mu0Sim``/``S0Sim``). It is estimated from the observed first observations of all real episodes, with
a variance floor so that a deterministic start (the helicopter starts at the origin, ``μ_0 = 0``) still gives
a proper Gaussian: pmediano/helicopterRL uses ``Σ_0 = 1e-4·I`` (``spec/pilco_math.md`` §7).

When the starts are wide (``Pendulum-v1``'s uniform reset), one Gaussian plans for the average start: its
predicted trajectories are wide and ``J`` is flat in the policy (nrontsis/PILCO#21). PILCO can then plan
from a mixture of K Gaussians instead, ``J = Σ_k w_k J(μ_k, Σ_k)`` (:class:`StartMixture`,
``start_components``). The components are clusters of the observed starts (:func:`start_mixture`): K-means
in standardised coordinates from a farthest-point start, so no random draw; each cluster gives
``w_k = n_k / n``, its mean and its (population) covariance plus the variance floor. The mixture has the
starts' mean and population covariance plus the floor, so one component is the single Gaussian up to the
sample-covariance factor ``n / (n − 1)``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from sb3_pilco.common.warnings import PILCOInputWarning
from sb3_pilco.pilco._validation import check_start_components

__all__ = [
    "AUTO_MAX_COMPONENTS",
    "StartDistribution",
    "StartMixture",
    "estimate_start_distribution",
    "start_mixture",
    "wide_entries",
]

#: Components of the start mixture with ``start_components="auto"`` when the starts are wide. Each one costs a
#: rollout per evaluation of J; 8 cover a 1-D ring of starts (the pendulum's angle) in 45° arcs.
AUTO_MAX_COMPONENTS = 8


@dataclass(frozen=True)
class StartMixture:
    """K Gaussian start components: ``weights (K,)`` (summing to 1), ``means (K, D)``, ``covs (K, D, D)``."""

    weights: np.ndarray
    means: np.ndarray
    covs: np.ndarray

    @property
    def n_components(self) -> int:
        """K."""
        return int(self.weights.shape[0])


@dataclass(frozen=True)
class StartDistribution:
    """``N(mean, cov)`` of the first observation; ``mean (D,)``, ``cov (D, D)``, float64.

    ``components``: the mixture that planning uses instead, when there is one (None: plan from
    ``N(mean, cov)``). ``mean`` and ``cov`` stay the single Gaussian's (with ``rbf_centres="start"`` the RBF
    centres are drawn from it).
    """

    mean: np.ndarray
    cov: np.ndarray
    n_episodes: int
    components: StartMixture | None = None


def wide_entries(
    states: np.ndarray, *, var_floor: float, reference_std: np.ndarray, wide_ratio: float = 0.1
) -> np.ndarray:
    """``(D,)`` bool: the entries where the starts "vary a lot".

    That is, where the start std exceeds both ``10·sqrt(var_floor)`` and ``wide_ratio`` times the entry's std
    over all visited states.

    :param states: ``(K, D)`` start states.
    :param reference_std: ``(D,)`` std of all visited states.
    """
    start_std = np.asarray(states, dtype=np.float64).std(axis=0)
    ref = np.asarray(reference_std, dtype=np.float64)
    return (start_std > 10.0 * np.sqrt(var_floor)) & (start_std > wide_ratio * ref)


def _farthest_point_centres(z: np.ndarray, k: int) -> np.ndarray:
    """``(k,)`` row indices of ``z (n, D)``, spread out: the row nearest the origin first.

    Then each time the row farthest from the centres chosen so far (the lowest index on ties). ``z`` has at
    least ``k`` distinct rows.
    """
    chosen = [int(np.argmin((z**2).sum(-1)))]
    nearest = ((z - z[chosen[0]]) ** 2).sum(-1)
    while len(chosen) < k:
        nxt = int(np.argmax(nearest))
        chosen.append(nxt)
        nearest = np.minimum(nearest, ((z - z[nxt]) ** 2).sum(-1))
    return np.array(chosen)


def _nearest(z: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """``(n,)`` index of the nearest of ``centres (k, D)`` for each row of ``z (n, D)``."""
    return ((z[:, None, :] - centres[None]) ** 2).sum(-1).argmin(-1)


def start_mixture(
    states: np.ndarray, n_components: int, *, var_floor: float, max_iter: int = 100
) -> StartMixture:
    """Cluster the observed starts into at most ``n_components`` Gaussians (see the module notes).

    K-means (Lloyd) on the starts standardised per entry (std over the starts; entries that do not vary are
    left as they are), initialised by :func:`_farthest_point_centres`. K is at most the number of distinct
    starts; a cluster that empties is dropped.

    :param states: ``(n, D)`` start states, n ≥ 1.
    :param n_components: the largest K, ≥ 1.
    :param var_floor: variance added to the diagonal of every component covariance.
    :return: the mixture, components in the order of their first start.
    """
    x = np.asarray(states, dtype=np.float64)
    if x.ndim != 2 or x.shape[0] == 0:
        raise ValueError(f"states must be a non-empty (n, D) array, got shape {x.shape}")
    if int(n_components) < 1:
        raise ValueError(f"n_components must be >= 1, got {n_components}")
    n, dim = x.shape
    scale = x.std(axis=0)
    z = (x - x.mean(axis=0)) / np.where(scale > 0, scale, 1.0)
    k = min(int(n_components), np.unique(z, axis=0).shape[0])
    centres = z[_farthest_point_centres(z, k)]
    labels = _nearest(z, centres)
    for _ in range(max_iter):
        centres = np.stack([z[labels == c].mean(0) for c in np.unique(labels)])
        new = _nearest(z, centres)
        if np.array_equal(new, labels):
            break
        labels = new
    order = [int(c) for c in dict.fromkeys(labels.tolist())]  # clusters by their first start
    weights, means, covs = [], [], []
    for c in order:
        members = x[labels == c]
        centred = members - members.mean(0)
        weights.append(members.shape[0] / n)
        means.append(members.mean(0))
        covs.append(centred.T @ centred / members.shape[0] + var_floor * np.eye(dim))
    return StartMixture(np.array(weights), np.stack(means), np.stack(covs))


def estimate_start_distribution(
    start_states: np.ndarray,
    *,
    var_floor: float = 1e-4,
    reference_std: np.ndarray | None = None,
    wide_ratio: float = 0.1,
    warn: bool = True,
    components: int | str = 1,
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
    :param components: plan from a mixture of at most this many components (:func:`start_mixture`; 1: the
        single Gaussian), or ``"auto"``: :data:`AUTO_MAX_COMPONENTS` when the starts are wide
        (:func:`wide_entries`, needs ``reference_std``), else 1. The warning is given only for a single
        Gaussian.
    :return: the start distribution.
    :raises ValueError: if ``start_states`` is empty or not 2-D, or ``components`` is not ``"auto"`` or ≥ 1.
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
    wide = np.zeros(dim, dtype=bool)
    if reference_std is not None and n_episodes > 1:
        wide = wide_entries(states, var_floor=var_floor, reference_std=reference_std, wide_ratio=wide_ratio)
    n_components = _resolve_components(components, bool(wide.any()))
    mixture = None
    if n_components > 1 and n_episodes > 1:
        mixture = start_mixture(states, n_components, var_floor=var_floor)
        mixture = mixture if mixture.n_components > 1 else None
    if warn and mixture is None and wide.any():
        start_std = states.std(axis=0)
        ref = np.asarray(reference_std, dtype=np.float64)
        detail = ", ".join(
            f"x[{i}]: start std {start_std[i]:.3g} vs state std {ref[i]:.3g}"
            for i in np.flatnonzero(wide)[:5]
        )
        warnings.warn(
            f"The environment's initial observations vary a lot ({detail}). PILCO plans from one Gaussian "
            "start distribution N(mu0, Sigma0) fitted to them, so the predicted trajectories start wide, the "
            "expected cost becomes flat in the policy parameters and learning needs more trials. If you can, "
            "make the start state (nearly) fixed, e.g. through reset options, or plan from a mixture of "
            'start Gaussians (start_components="auto").',
            PILCOInputWarning,
            stacklevel=3,
        )
    return StartDistribution(mean=mean, cov=cov, n_episodes=n_episodes, components=mixture)


def _resolve_components(components: int | str, wide: bool) -> int:
    """K from ``components`` (an int ≥ 1, or ``"auto"``) and whether the starts are wide."""
    checked = check_start_components(components)
    if isinstance(checked, str):
        return AUTO_MAX_COMPONENTS if wide else 1
    return checked

"""Which transitions of a real flight PILCO adds to its data set (report §4.3.3 and §4.4).

* ``ΔN_u`` (``max_new_transitions``): at most this many transitions of one flight are added, so that a
  long-but-failing flight does not blow up the GP's ``O(N³)`` training (report §4.3.3, "adding too many").
* ``"nlpd"`` selection (PILCO's default ``data_selection="nlpd"``; report §4.4): the ``ΔN_u`` transitions
  where the dynamics GP's negative log predictive density is highest, i.e. where the model is too uncertain
  or too wrong (report eq. 31).
* ``"first"`` selection (pmediano/helicopterRL ``max_last_size``): the first ``ΔN_u`` transitions of the
  flight.

The NLPD of one observed transition under the GP's predictive ``N(μ, Σ)`` with E independent outputs
(``Σ = diag(σ²_latent + σ²_noise)``) is ``½ log|2πΣ| + ½ (y − μ)ᵀ Σ⁻¹ (y − μ)``. If the model were right,
``y``
would be a sample of ``N(μ, Σ)`` and the NLPD would be ``½ log|2πΣ| + ½ χ²_E``: its mean ("optimal NLPD",
report Fig. 24) is ``½ log|2πΣ| + E/2`` and its std ``sqrt(E/2)``; the report estimates the same two numbers
by
sampling.
"""

from __future__ import annotations

import numpy as np

__all__ = ["optimal_nlpd", "select_transitions"]


def optimal_nlpd(predictive_var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and std of the NLPD of a sample drawn from the predictive distribution itself.

    :param predictive_var: ``(T, E)`` predictive variances (latent + noise) of E independent outputs.
    :return: ``(mean (T,), std (T,))``: ``½ Σ_e log(2π σ²_e) + E/2`` and ``sqrt(E/2)``.
    """
    var = np.asarray(predictive_var, dtype=np.float64)
    n_out = var.shape[-1]
    mean = 0.5 * np.log(2.0 * np.pi * var).sum(axis=-1) + 0.5 * n_out
    std = np.full(mean.shape, np.sqrt(0.5 * n_out))
    return mean, std


def select_transitions(
    length: int, max_new: int, *, mode: str = "first", nlpd: np.ndarray | None = None
) -> np.ndarray:
    """Indices (sorted, into the flight) of the transitions to add.

    :param length: number of transitions T of the flight.
    :param max_new: ``ΔN_u``; a flight with ``T ≤ ΔN_u`` is added whole.
    :param mode: ``"first"`` or ``"nlpd"``.
    :param nlpd: ``(T,)`` NLPD per transition, required for ``"nlpd"``.
    :return: ``(min(T, ΔN_u),)`` int64 indices in increasing order.
    :raises ValueError: for an unknown mode or a missing/mis-sized ``nlpd``.
    """
    if mode not in ("first", "nlpd"):
        raise ValueError(f"data selection mode must be 'first' or 'nlpd', got {mode!r}")
    if length <= max_new:
        return np.arange(length, dtype=np.int64)
    if mode == "first":
        return np.arange(max_new, dtype=np.int64)
    if nlpd is None or len(nlpd) != length:
        raise ValueError(
            f"'nlpd' selection needs one NLPD value per transition ({length}), got "
            f"{'none' if nlpd is None else len(nlpd)}"
        )
    values = np.nan_to_num(np.asarray(nlpd, dtype=np.float64), nan=np.inf, posinf=np.inf)
    # stable sort on -NLPD: ties keep the earlier transition (deterministic)
    order = np.argsort(-values, kind="stable")[:max_new]
    return np.sort(order).astype(np.int64)

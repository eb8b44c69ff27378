"""Data types shared by every moment-matching block.

Letter legend (see ``sb3_pilco.moment_matching``): ``B`` batch, ``N`` training points, ``D`` state,
``U`` action, ``F`` GP input, ``E`` GP outputs, ``H`` horizon, ``K`` generic block output.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class GaussianMoments:
    """Output of a moment-matching block for a Gaussian input x ~ N(m, S) of size D.

    Attributes (``...`` is an optional leading batch shape):

    * ``mean``  ``(..., K)``: E[y].
    * ``cov``   ``(..., K, K)``: Cov[y], symmetric PSD.
    * ``cross`` ``(..., D, K)``: S⁻¹ Cov[x, y] (pilco-matlab's ``C``/``V``; by Stein's lemma E[∂y/∂x]ᵀ).
    """

    mean: torch.Tensor
    cov: torch.Tensor
    cross: torch.Tensor


@dataclass(frozen=True)
class GPPosterior:
    """What moment matching needs from a trained GP with E outputs (exact or sparse).

    For a sparse (FITC) model ``inputs`` are the M shared inducing inputs and ``N`` reads ``M``.

    * ``inputs``       ``(N, F)``: training (or inducing) inputs.
    * ``beta``         ``(E, N)``: K̃⁻¹ (y − mean) per output.
    * ``k_inv``        ``(E, N, N)`` or None: K̃⁻¹ (for FITC: K_mm⁻¹ − B⁻¹); None gives gp2 (mean only).
    * ``lengthscales`` ``(E, F)``.
    * ``signal_var``   ``(E,)``: σ_f².
    * ``noise_var``    ``(E,)``: σ_ε² (not added to predictions; kept for NLPD and reporting).
    * ``mean_const``   ``(E,)``: constant prior mean added to the predictive mean (0 for delta targets).
    """

    inputs: torch.Tensor
    beta: torch.Tensor
    k_inv: torch.Tensor | None
    lengthscales: torch.Tensor
    signal_var: torch.Tensor
    noise_var: torch.Tensor
    mean_const: torch.Tensor

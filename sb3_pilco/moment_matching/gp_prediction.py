"""Exact prediction of E independent SE-ARD GPs at a Gaussian input (pilco-matlab ``gp/gp0.m``, ``gp/gp2.m``).

Source of every equation: ``pilco_math.md`` §3(i) (gp0) and §3(iii) (gp2); the speed-ups follow §4.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import torch

from sb3_pilco.common.warnings import PILCONumericalError
from sb3_pilco.moment_matching import validation as val
from sb3_pilco.moment_matching.second_moments import dense_weight, pair_second_moments
from sb3_pilco.moment_matching.types import GaussianMoments, GPPosterior


@functools.lru_cache(maxsize=64)
def _pairs(n_out: int) -> tuple[tuple[int, ...], tuple[int, ...], tuple[tuple[int, ...], ...]]:
    """Output pairs a ≤ b, the E diagonal pairs first; and the ``E x E`` map from (a, b) to the pair index."""
    first = list(range(n_out))
    second = list(range(n_out))
    for a in range(n_out):
        for b in range(a + 1, n_out):
            first.append(a)
            second.append(b)
    index = [[0] * n_out for _ in range(n_out)]
    for p, (a, b) in enumerate(zip(first, second, strict=True)):
        index[a][b] = index[b][a] = p
    return tuple(first), tuple(second), tuple(tuple(row) for row in index)


def _cholesky(matrix: torch.Tensor, what: str) -> torch.Tensor:
    try:
        return torch.linalg.cholesky(matrix)
    except RuntimeError as err:  # torch.linalg.LinAlgError is a RuntimeError
        raise PILCONumericalError(
            f"Cholesky of {what} failed although it is I + (PSD); the input covariance is not PSD "
            "or holds extreme values"
        ) from err


@dataclass(frozen=True)
class _FirstMoments:
    """Steps 1 and 2 of gp0 (:func:`_first_moments`), and what step 3 reuses of them."""

    mean: torch.Tensor  # ... x F, μ broadcast to the joint batch shape
    cov: torch.Tensor  # ... x F x F, Σ likewise
    inv_ls: torch.Tensor  # (...) x E x F, 1/ℓ
    nu_s: torch.Tensor  # ... x E x N x F, ν̃ = Λ_a^{-1/2} (x_i − μ)
    log_sf2: torch.Tensor  # (...) x E, log σ_f²
    out_mean: torch.Tensor  # ... x E, M (without the prior mean's constant)
    cross: torch.Tensor  # ... x F x E, V


def _first_moments(
    mean: torch.Tensor,
    cov: torch.Tensor,
    inputs: torch.Tensor,
    beta: torch.Tensor,
    lengthscales: torch.Tensor,
    signal_var: torch.Tensor,
    k_inv: torch.Tensor | None = None,
) -> _FirstMoments:
    """The mean M and the input-output term V of gp0 (``pilco_math.md`` §3(i) "Mean", "Input-output term").

    ``O(E N F²)``: no ``N x N`` term. ``k_inv`` only joins the batch shape (it does not enter M or V).
    """
    # Broadcast the input to the joint batch shape of all arguments (several policies at once).
    batch = torch.broadcast_shapes(
        mean.shape[:-1],
        cov.shape[:-2],
        inputs.shape[:-2],
        beta.shape[:-2],
        lengthscales.shape[:-2],
        signal_var.shape[:-1],
        () if k_inv is None else k_inv.shape[:-3],
    )
    mean = mean.expand(batch + mean.shape[-1:])
    cov = cov.expand(batch + cov.shape[-2:])
    eye = torch.eye(lengthscales.shape[-1], dtype=mean.dtype, device=mean.device)

    # 1. ν_i = x_i − μ (... x N x F); ν̃ = Λ_a^{-1/2} ν per output (... x E x N x F).
    inv_ls = lengthscales.reciprocal()
    nu = inputs - mean[..., None, :]
    nu_s = nu[..., None, :, :] * inv_ls[..., :, None, :]
    log_sf2 = signal_var.log()

    # 2. Mean and V (§3(i) "Mean", "Input-output term"): B_a = Λ^{-1/2} Σ Λ^{-1/2} + I, t = B⁻¹ ν̃.
    scaled_cov = cov[..., None, :, :] * inv_ls[..., :, :, None] * inv_ls[..., :, None, :]
    chol_b = _cholesky(scaled_cov + eye, "B = Λ^{-1/2} Σ Λ^{-1/2} + I (gp0 mean)")
    t = torch.cholesky_solve(nu_s.transpose(-1, -2), chol_b).transpose(-1, -2)
    half_logdet_b = chol_b.diagonal(dim1=-2, dim2=-1).log().sum(-1)
    log_q = log_sf2[..., None] - half_logdet_b[..., None] - 0.5 * (nu_s * t).sum(-1)
    beta_q = beta * log_q.exp()  # ... x E x N
    out_mean = beta_q.sum(-1)
    cross = (inv_ls * (beta_q[..., None] * t).sum(-2)).transpose(-1, -2)  # ... x F x E
    return _FirstMoments(mean, cov, inv_ls, nu_s, log_sf2, out_mean, cross)


def _gp_moments(
    mean: torch.Tensor,
    cov: torch.Tensor,
    inputs: torch.Tensor,
    beta: torch.Tensor,
    k_inv: torch.Tensor | None,
    lengthscales: torch.Tensor,
    signal_var: torch.Tensor,
    dense_w: torch.Tensor | None = None,
) -> GaussianMoments:
    """:func:`gp_moments` without the argument checks (for inner loops).

    ``dense_w`` optionally passes :func:`~sb3_pilco.moment_matching.second_moments.dense_weight` of
    ``(beta, k_inv)``, precomputed once per rollout.
    """
    # High-level steps (gp0.m): 1) centred, scaled inputs; 2) mean and input-output term per output
    # (:func:`_first_moments`); 3) second moments per pair a <= b (fused kernel); 4) assemble the covariance.
    n_out, n_in = lengthscales.shape[-2:]
    first, second, index = _pairs(n_out)
    f = _first_moments(mean, cov, inputs, beta, lengthscales, signal_var, k_inv)
    mean, cov, inv_ls, nu_s, log_sf2 = f.mean, f.cov, f.inv_ls, f.nu_s, f.log_sf2
    out_mean, cross = f.out_mean, f.cross
    device = mean.device
    pa = torch.tensor(first, device=device)
    pb = torch.tensor(second, device=device)
    eye = torch.eye(n_in, dtype=mean.dtype, device=device)

    # 3. Second moments (§3(i) "Second moments"), pairs a <= b. With s = (Λ_a⁻¹ + Λ_b⁻¹)^{1/2} and
    #    A = s Σ s: |R| = |A + I| and T = R⁻¹Σ = s⁻¹ (A + I)⁻¹ A s⁻¹ (symmetric, fine for singular Σ).
    #    The fused kernel forms log Q = −½log|R| + h_a,i + h_b,j + ½ (ζ_a,i + ζ_b,j)ᵀ T (ζ_a,i + ζ_b,j)
    #    blockwise (one GEMM per block) and reduces Σ_ij (β_a β_bᵀ − δ_ab K̃_a⁻¹) ⊙ Q (gp0.m step 3).
    sq = inv_ls.square()
    s = (sq[..., pa, :] + sq[..., pb, :]).sqrt()  # ... x P x F
    scaled = cov[..., None, :, :] * s[..., :, :, None] * s[..., :, None, :]
    chol_r = _cholesky(scaled + eye, "R = Σ (Λ_a⁻¹ + Λ_b⁻¹) + I (gp0 second moments)")
    t_mat = torch.cholesky_solve(scaled, chol_r) / (s[..., :, :, None] * s[..., :, None, :])
    t_mat = 0.5 * (t_mat + t_mat.transpose(-1, -2))
    half_logdet_r = chol_r.diagonal(dim1=-2, dim2=-1).log().sum(-1)  # ... x P
    log_k_mean = log_sf2[..., None] - 0.5 * nu_s.square().sum(-1)  # h_a,i = log k_a(x_i, μ), ... x E x N
    if k_inv is not None and dense_w is None:
        dense_w = dense_weight(beta, k_inv)  # W_a = β_a β_aᵀ − K̃_a⁻¹
    second_moment = pair_second_moments(
        inputs,
        mean,
        sq,
        log_k_mean,
        t_mat,
        -half_logdet_r,
        beta,
        None if k_inv is None else dense_w,
        (first, second),
    )  # ... x P

    # 4. S_ab = E[f_a f_b] − M_a M_b, plus σ_f,a² on the diagonal for gp0 (expected posterior variance).
    out_cov = second_moment[..., torch.tensor(index, device=device)]
    if k_inv is not None:
        out_cov = out_cov + torch.diag_embed(signal_var).expand_as(out_cov)
    out_cov = out_cov - out_mean[..., :, None] * out_mean[..., None, :]
    return GaussianMoments(out_mean, out_cov, cross)


def gp_moments(
    mean: torch.Tensor,
    cov: torch.Tensor,
    *,
    inputs: torch.Tensor,
    beta: torch.Tensor,
    k_inv: torch.Tensor | None,
    lengthscales: torch.Tensor,
    signal_var: torch.Tensor,
) -> GaussianMoments:
    r"""Exact moments of E independent SE-ARD GPs at a Gaussian input (gp0; gp2 when ``k_inv`` is None).

    For output a with kernel :math:`k_a(x, x') = \sigma_{f,a}^2 \exp(-\tfrac12 (x-x')^\top
    \Lambda_a^{-1} (x-x'))`, :math:`\Lambda_a = \mathrm{diag}(\ell_a^2)`, and input
    :math:`\tilde x \sim \mathcal N(\mu, \Sigma)` (``pilco_math.md`` §3(i)):

    .. math::

        M_a &= \beta_a^\top q_a, \quad q_{a,i} = \sigma_{f,a}^2 |B_a|^{-1/2}
               \exp(-\tfrac12 \tilde\nu_{a,i}^\top B_a^{-1} \tilde\nu_{a,i}),
               \quad B_a = \Lambda_a^{-1/2} \Sigma \Lambda_a^{-1/2} + I, \\
        V_a &= \Sigma^{-1} \mathrm{Cov}[\tilde x, f_a] = (\Sigma + \Lambda_a)^{-1}
               \textstyle\sum_i \beta_{a,i} q_{a,i} (x_i - \mu), \\
        S_{ab} &= \beta_a^\top Q^{ab} \beta_b
                 + \delta_{ab} \big(\sigma_{f,a}^2 - \mathrm{tr}(\tilde K_a^{-1} Q^{aa})\big) - M_a M_b.

    The variance is *latent* (no σ_ε², as ``gp0.m``). With ``k_inv=None`` the terms in δ_ab are dropped:
    the exact moments of the deterministic function :math:`x \mapsto \sum_i \beta_{a,i} k_a(x_i, x)`
    (``gp2.m``). ``gp2.m`` also adds 1e-6 to the diagonal of S; that regularisation is *not* applied here,
    so this function stays the exact expectation for both modes: the RBF controller adds
    ``numerics.rbf_policy_jitter`` itself (:class:`sb3_pilco.controllers.RBFController`).

    ==================  =========================  =========================================
    input               shape                      meaning
    ==================  =========================  =========================================
    ``mean``            ``... x F``                input mean μ
    ``cov``             ``... x F x F``            input covariance Σ (PSD, may be singular)
    ``inputs``          ``(...) x N x F``          training (or inducing) inputs x_i
    ``beta``            ``(...) x E x N``          K̃⁻¹ (y − m) per output
    ``k_inv``           ``(...) x E x N x N``      K̃⁻¹ per output, or None (gp2)
    ``lengthscales``    ``(...) x E x F``          ℓ per output (> 0)
    ``signal_var``      ``(...) x E``              σ_f² per output (> 0)
    ==================  =========================  =========================================

    ==================  =========================  =========================================
    output              shape                      meaning
    ==================  =========================  =========================================
    ``mean``            ``... x E``                M
    ``cov``             ``... x E x E``            S (symmetric)
    ``cross``           ``... x F x E``            V = Σ⁻¹ Cov[x̃, f]
    ==================  =========================  =========================================

    GP parameters may carry leading batch axes that broadcast with those of ``mean`` (several
    policies at once). Memory is ``O(E² N F)`` per call: the ``E(E+1)/2`` matrices ``Q`` of size
    ``N x N`` are never stored (:mod:`sb3_pilco.moment_matching.second_moments`).

    :raises TypeError: an argument is not a float64 tensor.
    :raises ValueError: wrong shapes, NaN/inf, non-positive lengthscales or signal variances.
    :raises PILCONumericalError: the result is not finite.
    """
    if val.validation_enabled():
        n_in = val.check_gaussian(mean, cov)
        val.check_tensor(inputs, "inputs", ["N", n_in])
        n_pts = inputs.shape[-2]
        val.check_tensor(beta, "beta", ["E", n_pts])
        n_out = beta.shape[-2]
        if k_inv is not None:
            val.check_tensor(k_inv, "k_inv", [n_out, n_pts, n_pts])
            val.check_symmetric(k_inv, "k_inv")
        val.check_tensor(lengthscales, "lengthscales", [n_out, n_in])
        val.check_tensor(signal_var, "signal_var", [n_out])
        val.check_positive(lengthscales, "lengthscales")
        val.check_positive(signal_var, "signal_var")
        val.check_batch_compatible(
            mean,
            inputs=(inputs, 2),
            beta=(beta, 2),
            k_inv=(k_inv, 3),
            lengthscales=(lengthscales, 2),
            signal_var=(signal_var, 1),
        )
    result = _gp_moments(mean, cov, inputs, beta, k_inv, lengthscales, signal_var)
    if val.validation_enabled():
        val.check_output("gp_moments", result.mean, result.cov, result.cross)
    return result


def _gp_posterior_moments(
    mean: torch.Tensor, cov: torch.Tensor, posterior: GPPosterior, dense_w: torch.Tensor | None = None
) -> GaussianMoments:
    """The unchecked :func:`gp_posterior_moments`, optionally with a precomputed dense weight."""
    result = _gp_moments(
        mean,
        cov,
        posterior.inputs,
        posterior.beta,
        posterior.k_inv,
        posterior.lengthscales,
        posterior.signal_var,
        dense_w,
    )
    return GaussianMoments(result.mean + posterior.mean_const, result.cov, result.cross)


def gp_posterior_moments(mean: torch.Tensor, cov: torch.Tensor, posterior: GPPosterior) -> GaussianMoments:
    """:func:`gp_moments` reading a :class:`GPPosterior`, adding its constant prior mean ``mean_const``.

    With a constant mean c_a, M_a = c_a + β_aᵀ q_a where β_a = K̃⁻¹(y_a − c_a); S and V are unchanged
    (``pilco_math.md`` §3(i), "Delta targets, mean function"). Shapes as :func:`gp_moments`; output
    ``mean (... x E)``, ``cov (... x E x E)``, ``cross (... x F x E)``.
    """
    result = gp_moments(
        mean,
        cov,
        inputs=posterior.inputs,
        beta=posterior.beta,
        k_inv=posterior.k_inv,
        lengthscales=posterior.lengthscales,
        signal_var=posterior.signal_var,
    )
    if val.validation_enabled():
        val.check_tensor(posterior.mean_const, "posterior.mean_const", [result.mean.shape[-1]])
    return GaussianMoments(result.mean + posterior.mean_const, result.cov, result.cross)


def gp_posterior_mean_only(mean: torch.Tensor, cov: torch.Tensor, posterior: GPPosterior) -> GaussianMoments:
    """:func:`gp_posterior_moments` without the output covariance: ``O(E N F²)`` instead of ``O(E² N² F)``.

    ``mean`` and ``cross`` are those of :func:`gp_posterior_moments`, bit for bit (the same operations);
    ``cov`` is **NaN** (not computed). For a block whose covariance nothing reads: PILCO's objective
    ``J = Σ_t E[c(x_t)]`` needs only the mean of the reward GP's cost, whose covariance costs an ``N x N``
    second moment per step (:meth:`sb3_pilco.models.RewardModel.cost_block`). Shapes as
    :func:`gp_posterior_moments`; unchecked (for inner loops).
    """
    f = _first_moments(
        mean, cov, posterior.inputs, posterior.beta, posterior.lengthscales, posterior.signal_var
    )
    n_out = f.out_mean.shape[-1]
    not_computed = f.out_mean.new_full(f.out_mean.shape + (n_out,), float("nan"))
    return GaussianMoments(f.out_mean + posterior.mean_const, not_computed, f.cross)

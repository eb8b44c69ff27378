"""Fused, memory-light second moments of pairs of SE kernels: the O(E² N²) core of gp0 / gp2.

For every output pair p = (a, b) of a GP at a Gaussian input, ``pilco_math.md`` §3(i) needs

.. math::

    s_p = \\sum_{ij} W^p_{ij} \\, Q^p_{ij}, \\qquad
    Q^p_{ij} = \\exp\\big(\\ell_{p,i}^\\top r_{p,j}\\big), \\qquad
    W^p = \\beta^l_p \\beta^{r\\top}_p - [p < P_d] \\, \\tilde K^{-1}_p,

where the exponent of ``gp0.m``'s Q matrix is written as one GEMM with inner dimension ``F + 2``
(``l = [ζ_a T, u, 1]``, ``r = [ζ_b, 1, w]``, see :mod:`sb3_pilco.moment_matching.gp_prediction`),
``β_aᵀ Q β_b`` is the cross moment and, for the diagonal pairs, ``Σ(K̃⁻¹ ⊙ Q)`` the trace term.

Why a custom :class:`torch.autograd.Function` (``pilco_math.md`` §4, speed-ups 2 and 5): plain
autograd keeps every ``N x N`` matrix ``Q`` (and the exponent) of every pair and every time step,
``O(H E² N²)`` memory. Each ``s_p`` is a *scalar*, so its gradient with respect to ``l_p`` and
``r_p`` (``N x (F+2)`` each) is cheap to form while ``Q`` is hot in cache:

.. math::

    \\partial s_p / \\partial l_{p,i} = \\sum_j W^p_{ij} Q^p_{ij} r_{p,j}, \\qquad
    \\partial s_p / \\partial r_{p,j} = \\sum_i W^p_{ij} Q^p_{ij} l_{p,i},

and ``∂s/∂β^l = Q β^r``, ``∂s/∂β^r = Qᵀ β^l``, ``∂s/∂K̃⁻¹ = −Q``. The forward pass therefore computes
``Q`` block by block (blocks of about :data:`DEFAULT_BLOCK_ELEMENTS` entries, which stay in cache),
reduces it at once into the value and these Jacobians, and never stores ``Q``; backward is a scaling.
Jacobians are skipped when no gradient is wanted (under ``torch.no_grad``) and inside the discarded
first pass of a ``torch.utils.checkpoint`` region (:func:`jacobians_skipped`). Only the gradient
with respect to the dense matrices (``K̃⁻¹``) needs ``Q`` itself; its blocks are then kept.

Double backward is not supported (``once_differentiable``).
"""

from __future__ import annotations

import contextlib
import contextvars
import math
from collections.abc import Iterator

import torch
from torch.autograd.function import once_differentiable

#: Entries of Q computed per block (2**18 float64 = 2 MiB, about one core's L2 cache).
DEFAULT_BLOCK_ELEMENTS = 1 << 18

_BLOCK_ELEMENTS: contextvars.ContextVar[int] = contextvars.ContextVar(
    "sb3_pilco_block_elements", default=DEFAULT_BLOCK_ELEMENTS
)
_SKIP_JACOBIANS: contextvars.ContextVar[bool] = contextvars.ContextVar(
    "sb3_pilco_skip_jacobians", default=False
)


@contextlib.contextmanager
def block_elements(n: int) -> Iterator[None]:
    """Temporarily set how many entries of ``Q`` are computed per block (tests, tuning)."""
    if n < 1:
        raise ValueError(f"block size must be >= 1, got {n}")
    token = _BLOCK_ELEMENTS.set(int(n))
    try:
        yield
    finally:
        _BLOCK_ELEMENTS.reset(token)


@contextlib.contextmanager
def jacobians_skipped() -> Iterator[None]:
    """Compute values only; the saved Jacobians are uninitialised placeholders of the right shape.

    Only for the first pass of a non-reentrant ``torch.utils.checkpoint`` region, whose saved tensors
    are discarded and recomputed before backward (it is the ``context_fn`` forward context used by
    :func:`sb3_pilco.trajectory.rollout`). Anywhere else it would give wrong gradients.
    """
    token = _SKIP_JACOBIANS.set(True)
    try:
        yield
    finally:
        _SKIP_JACOBIANS.reset(token)


def _plan(n_pairs: int, first: int, n_rows: int, budget: int) -> list[tuple[int, int, int, int]]:
    """Blocks ``(p0, p1, r0, r1)`` covering pairs ``first..n_pairs-1`` and all rows."""
    blocks: list[tuple[int, int, int, int]] = []
    per_pair = n_rows * n_rows
    if per_pair <= budget:
        step = max(1, budget // per_pair)
        for p0 in range(first, n_pairs, step):
            blocks.append((p0, min(n_pairs, p0 + step), 0, n_rows))
    else:
        rows = max(1, budget // n_rows)
        for p in range(first, n_pairs):
            for r0 in range(0, n_rows, rows):
                blocks.append((p, p + 1, r0, min(n_rows, r0 + rows)))
    return blocks


class _FusedPairMoments(torch.autograd.Function):
    """``s = Σ_ij W ⊙ exp(l rᵀ)`` per pair; see the module docstring. Canonical shapes only."""

    @staticmethod
    def forward(  # type: ignore[override]
        ctx: torch.autograd.function.FunctionCtx,
        lhs: torch.Tensor,  # (B, P, N, K)
        rhs: torch.Tensor,  # (B, P, N, K)
        beta_l: torch.Tensor,  # (B, P, N)
        beta_r: torch.Tensor,  # (B, P, N)
        dense: torch.Tensor | None,  # (Bd, Pd, N, N), Bd in {1, B}
        grad_enabled: bool,
        symmetric: bool,
    ) -> torch.Tensor:
        n_batch, n_pairs, n_rows, k = lhs.shape
        n_dense = 0 if dense is None else dense.shape[1]
        dense_batched = dense is not None and dense.shape[0] > 1
        needs = ctx.needs_input_grad
        skip = _SKIP_JACOBIANS.get()
        want_l = grad_enabled and (needs[0] or needs[2])
        want_r = grad_enabled and (needs[1] or needs[3])
        want_q = grad_enabled and dense is not None and needs[4]
        compute_l, compute_r, compute_q = (want_l, want_r, want_q) if not skip else (False, False, False)

        alloc = torch.empty if skip else torch.zeros
        jac_l = alloc(n_batch, n_pairs, n_rows, k + 1, dtype=lhs.dtype, device=lhs.device) if want_l else None
        jac_r = alloc(n_batch, n_pairs, n_rows, k + 1, dtype=lhs.dtype, device=lhs.device) if want_r else None
        q_blocks: list[torch.Tensor] = []
        out = torch.zeros(n_batch, n_pairs, dtype=lhs.dtype, device=lhs.device)

        # Weighted right/left factors [β ⊙ r, β], so one GEMM gives both Q(β⊙r) and Qβ.
        rhs_w = torch.cat([rhs * beta_r[..., None], beta_r[..., None]], -1) if compute_l else None
        lhs_w = torch.cat([lhs * beta_l[..., None], beta_l[..., None]], -1) if compute_r else None
        both = symmetric and compute_l and compute_r
        if compute_l or compute_r:
            if n_dense and both:
                side = torch.cat([rhs[:, :n_dense], lhs[:, :n_dense]], -1)  # (B, Pd, N, 2K)
                side_beta = torch.stack([beta_r[:, :n_dense], beta_l[:, :n_dense]], -1)  # (B, Pd, N, 2)

        budget = _BLOCK_ELEMENTS.get()
        plan = [(blk, True) for blk in _plan(n_dense, 0, n_rows, budget)]
        plan += [(blk, False) for blk in _plan(n_pairs, n_dense, n_rows, budget)]
        for b in range(n_batch):
            bd = b if dense_batched else 0
            for (p0, p1, r0, r1), is_dense in plan:
                # 1. Q block: exponent as one GEMM (inner dimension K = F + 2), exponentiated in place.
                q = torch.bmm(lhs[b, p0:p1, r0:r1], rhs[b, p0:p1].transpose(1, 2))
                q.exp_()
                if compute_q and is_dense:
                    q_blocks.append(q)
                elif want_q and is_dense:
                    q_blocks.append(torch.empty_like(q))
                if is_dense:
                    assert dense is not None
                    # 2a. Diagonal pairs: P = Q ⊙ (β βᵀ − K̃⁻¹), value = Σ P (gp0.m step 3-4).
                    weighted = torch.baddbmm(
                        dense[bd, p0:p1, r0:r1], beta_l[b, p0:p1, r0:r1, None], beta_r[b, p0:p1, None, :],
                        beta=-1.0,
                    ).mul_(q)
                    out[b, p0:p1] += weighted.sum((-1, -2))
                    if not (compute_l or compute_r):
                        continue
                    if both:
                        # P and Q are symmetric: row blocks give rows of both Jacobians.
                        prod = torch.bmm(weighted, side[b, p0:p1])
                        qb = torch.bmm(q, side_beta[b, p0:p1])
                        jac_l[b, p0:p1, r0:r1, :k] = prod[..., :k]  # type: ignore[index]
                        jac_r[b, p0:p1, r0:r1, :k] = prod[..., k:]  # type: ignore[index]
                        jac_l[b, p0:p1, r0:r1, k] = qb[..., 0]  # type: ignore[index]
                        jac_r[b, p0:p1, r0:r1, k] = qb[..., 1]  # type: ignore[index]
                        continue
                    if compute_l:
                        assert jac_l is not None and rhs_w is not None
                        jac_l[b, p0:p1, r0:r1, :k] = torch.bmm(weighted, rhs[b, p0:p1])
                        jac_l[b, p0:p1, r0:r1, k] = torch.bmm(q, beta_r[b, p0:p1, :, None])[..., 0]
                    if compute_r:
                        assert jac_r is not None
                        jac_r[b, p0:p1, :, :k].baddbmm_(weighted.transpose(1, 2), lhs[b, p0:p1, r0:r1])
                        jac_r[b, p0:p1, :, k] += torch.bmm(
                            q.transpose(1, 2), beta_l[b, p0:p1, r0:r1, None]
                        )[..., 0]
                    continue
                # 2b. Off-diagonal pairs: value β_aᵀ Q β_b; Jacobians from two GEMMs on the Q block.
                if compute_l:
                    assert jac_l is not None and rhs_w is not None
                    prod = torch.bmm(q, rhs_w[b, p0:p1])  # (c, r, K+1): [Q(β⊙r), Qβ]
                    q_beta = prod[..., k]
                    jac_l[b, p0:p1, r0:r1, :k] = prod[..., :k] * beta_l[b, p0:p1, r0:r1, None]
                    jac_l[b, p0:p1, r0:r1, k] = q_beta
                else:
                    q_beta = torch.bmm(q, beta_r[b, p0:p1, :, None])[..., 0]
                out[b, p0:p1] += (q_beta * beta_l[b, p0:p1, r0:r1]).sum(-1)
                if compute_r:
                    assert jac_r is not None and lhs_w is not None
                    jac_r[b, p0:p1].baddbmm_(q.transpose(1, 2), lhs_w[b, p0:p1, r0:r1])
        if compute_r and n_dense < n_pairs:
            assert jac_r is not None
            jac_r[:, n_dense:, :, :k] *= beta_r[:, n_dense:, :, None]

        ctx.shape = (n_batch, n_pairs, n_rows, k, n_dense, dense_batched)
        ctx.plan = [blk for blk, is_dense in plan if is_dense]
        ctx.save_for_backward(jac_l, jac_r, *q_blocks)
        return out

    @staticmethod
    @once_differentiable
    def backward(ctx: torch.autograd.function.FunctionCtx, grad: torch.Tensor):  # type: ignore[override]
        n_batch, n_pairs, n_rows, k, n_dense, dense_batched = ctx.shape
        jac_l, jac_r, *q_blocks = ctx.saved_tensors
        needs = ctx.needs_input_grad
        g = grad[..., None, None]
        grad_lhs = g * jac_l[..., :k] if needs[0] else None
        grad_beta_l = g[..., 0] * jac_l[..., k] if needs[2] else None
        grad_rhs = g * jac_r[..., :k] if needs[1] else None
        grad_beta_r = g[..., 0] * jac_r[..., k] if needs[3] else None
        grad_dense = None
        if needs[4]:
            n_dense_batch = n_batch if dense_batched else 1
            grad_dense = grad.new_zeros(n_dense_batch, n_dense, n_rows, n_rows)
            blocks = iter(q_blocks)
            for b in range(n_batch):
                bd = b if dense_batched else 0
                for p0, p1, r0, r1 in ctx.plan:
                    q = next(blocks)
                    grad_dense[bd, p0:p1, r0:r1] -= grad[b, p0:p1, None, None] * q
        return grad_lhs, grad_rhs, grad_beta_l, grad_beta_r, grad_dense, None, None


def pair_kernel_moments(
    lhs: torch.Tensor,
    rhs: torch.Tensor,
    beta_lhs: torch.Tensor,
    beta_rhs: torch.Tensor,
    dense: torch.Tensor | None = None,
    *,
    dense_symmetric: bool = False,
) -> torch.Tensor:
    """Weighted sums of exponentiated GEMM exponents, one per pair, without storing any ``N x N`` matrix.

    .. math::

        s_p = \\sum_{ij} \\big(\\beta^l_{p,i} \\beta^r_{p,j} - [p < P_d] D_{p,ij}\\big)
              \\exp\\big(\\textstyle\\sum_k L_{p,ik} R_{p,jk}\\big)

    ===============  ===================  ===================================================
    input            shape                meaning
    ===============  ===================  ===================================================
    ``lhs``          ``... x P x N x K``  left exponent factors ``[ζ_a T, u, 1]``
    ``rhs``          ``... x P x N x K``  right exponent factors ``[ζ_b, 1, w]``
    ``beta_lhs``     ``... x P x N``      β of the pair's first output
    ``beta_rhs``     ``... x P x N``      β of the pair's second output
    ``dense``        ``... x Pd x N x N`` dense weights (K̃⁻¹) of the first ``Pd ≤ P`` pairs, or None
    ===============  ===================  ===================================================

    Output ``... x P``. Batch axes broadcast (``dense`` may have none). ``dense_symmetric=True``
    promises that ``Q`` and ``D`` of the dense pairs are symmetric (diagonal pairs of gp0), which
    halves their Jacobian work. Differentiable (once) with respect to every tensor argument.
    """
    batch = torch.broadcast_shapes(lhs.shape[:-3], rhs.shape[:-3], beta_lhs.shape[:-2], beta_rhs.shape[:-2])
    n_pairs, n_rows, k = lhs.shape[-3:]
    n_batch = math.prod(batch)

    def canon(t: torch.Tensor, tail: tuple[int, ...]) -> torch.Tensor:
        return t.expand(batch + tail).reshape((n_batch,) + tail)

    lhs_c = canon(lhs, (n_pairs, n_rows, k))
    rhs_c = canon(rhs, (n_pairs, n_rows, k))
    bl_c = canon(beta_lhs, (n_pairs, n_rows))
    br_c = canon(beta_rhs, (n_pairs, n_rows))
    dense_c = None
    if dense is not None:
        tail = tuple(dense.shape[-3:])
        if dense.dim() == 3 or math.prod(dense.shape[:-3]) == 1:
            dense_c = dense.reshape((1,) + tail)
        else:
            dense_c = canon(dense, tail)
        if tail[0] > n_pairs or tail[1:] != (n_rows, n_rows):
            raise ValueError(f"dense must have shape (..., Pd<={n_pairs}, {n_rows}, {n_rows}), got {tuple(dense.shape)}")
        dense_c = dense_c.contiguous()
    out = _FusedPairMoments.apply(
        lhs_c.contiguous(),
        rhs_c.contiguous(),
        bl_c.contiguous(),
        br_c.contiguous(),
        dense_c,
        torch.is_grad_enabled(),
        dense_symmetric,
    )
    return out.reshape(batch + (n_pairs,))

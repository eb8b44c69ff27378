r"""Fused, memory-light second moments of pairs of SE kernels: the O(E² N²) core of gp0 / gp2.

For every output pair p = (a, b), a ≤ b, of a GP at a Gaussian input, ``pilco_math.md`` §3(i) needs

.. math::

    s_p = \sum_{ij} \big(\beta_{a,i}\beta_{b,j} - \delta_{ab}\,\tilde K^{-1}_{a,ij}\big) Q^{ab}_{ij},
    \qquad \log Q^{ab}_{ij} = o_p + h_{a,i} + h_{b,j} + \tfrac12 \zeta_{a,i}^\top T_p \zeta_{a,i}
    + \tfrac12 \zeta_{b,j}^\top T_p \zeta_{b,j} + \zeta_{a,i}^\top T_p \zeta_{b,j},

with ``ζ_a,i = Λ_a⁻¹ (x_i − μ)``, ``h_a,i = log k_a(x_i, μ)``, ``T_p = R_p⁻¹ Σ`` and ``o_p = −½ log|R_p|``
(the exponent of ``gp0.m``'s Q matrix, written as one GEMM with inner dimension ``F + 2``: ``[ζ_a T, u, 1]``
times ``[ζ_b, 1, w]``). ``β_aᵀ Q β_b`` is the cross moment and, for a = b, ``Σ(K̃⁻¹ ⊙ Q)`` the trace term.

Why a custom :class:`torch.autograd.Function` (``pilco_math.md`` §4, speed-ups 2 and 5): plain autograd
keeps every ``N x N`` matrix of every pair and time step, ``O(H E² N²)`` memory, and its backward costs
three GEMMs per pair. Here ``Q`` is computed in blocks of about :data:`DEFAULT_BLOCK_ELEMENTS` entries
(cache-sized), reduced at once and never stored. With ``P = W ⊙ Q``, ``r = P 1`` and ``c = Pᵀ 1``,

.. math::

    \partial s/\partial h_a = r, \quad \partial s/\partial h_b = c, \quad \partial s/\partial o = s,
    \quad \partial s/\partial T = \tfrac12 \zeta_a^\top \mathrm{diag}(r) \zeta_a
    + \tfrac12 \zeta_b^\top \mathrm{diag}(c) \zeta_b + \zeta_a^\top P \zeta_b, \\
    \partial s/\partial \mu = -\Lambda_a^{-1}\big(\bar T \zeta_a^\top r + T \zeta_b^\top c\big)
    - \Lambda_b^{-1}\big(\bar T \zeta_b^\top c + T^\top \zeta_a^\top r\big),
    \quad \bar T = \tfrac12 (T + T^\top),

so the gradient with respect to the input mean and covariance needs one GEMM per pair (``P ζ_b``) besides
the exponent GEMM; the per-point gradients (training inputs, lengthscales: e.g. the RBF policy's
pseudo-inputs) add a second one (``Pᵀ ζ_a``) only when those require grad. All of it is formed in the
forward pass while ``Q`` is in cache; what is stored is ``O(P (N + F²))`` and backward is a scaling.
Jacobians are skipped under ``torch.no_grad`` and inside the discarded first pass of a
``torch.utils.checkpoint`` region (:func:`jacobians_skipped`). ``∂s/∂W = Q`` (for the diagonal pairs' dense
weight ``W = β βᵀ − K̃⁻¹``) is the only gradient that needs ``Q`` itself; its blocks are kept only when ``W``
requires grad.

Double backward is not supported (``once_differentiable``).
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import contextvars
import math
import os
import threading
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import torch
from torch.autograd.function import once_differentiable

from sb3_pilco.common.numerics import get_kernel_workers

#: Entries of Q computed per block (2**17 float64 = 1 MiB: the block, its exponent factors and the
#: Jacobian rows stay in a 2 MiB L2 cache; 2**16-2**18 measured within noise of each other at N = 300-1000).
DEFAULT_BLOCK_ELEMENTS = 1 << 17

_BLOCK_ELEMENTS: contextvars.ContextVar[int | None] = contextvars.ContextVar(
    "sb3_pilco_block_elements", default=None
)
_SKIP_JACOBIANS: contextvars.ContextVar[bool] = contextvars.ContextVar(
    "sb3_pilco_skip_jacobians", default=False
)


def _block_budget(workers: int) -> int:
    """Entries of Q per block: :func:`block_elements` if set, else the default per thread that shares a block.

    With several kernel workers each computes its blocks alone; with one, torch's intra-op threads share
    each block (every core has its own L2, and fewer, larger blocks mean fewer parallel regions).
    """
    value = _BLOCK_ELEMENTS.get()
    if value is not None:
        return value
    return DEFAULT_BLOCK_ELEMENTS * (1 if workers > 1 else max(1, torch.get_num_threads()))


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

    Only for the first pass of a non-reentrant ``torch.utils.checkpoint`` region, whose saved tensors are
    discarded and recomputed before backward (the ``context_fn`` forward context of
    :func:`sb3_pilco.trajectory.rollout`). Anywhere else it would give wrong gradients.
    """
    token = _SKIP_JACOBIANS.set(True)
    try:
        yield
    finally:
        _SKIP_JACOBIANS.reset(token)


_POOL: concurrent.futures.ThreadPoolExecutor | None = None
_POOL_PID = -1
_POOL_LOCK = threading.Lock()
_LOCAL = threading.local()


def _pool(n: int) -> concurrent.futures.ThreadPoolExecutor:
    """A process-wide pool of at least ``n`` helper threads (kept between calls: starting threads costs).

    A forked child does not inherit the parent's threads, so it gets a pool of its own.
    """
    global _POOL, _POOL_PID
    with _POOL_LOCK:
        if _POOL is None or _POOL._max_workers < n or _POOL_PID != os.getpid():
            if _POOL is not None and _POOL_PID == os.getpid():
                _POOL.shutdown(wait=False)
            _POOL = concurrent.futures.ThreadPoolExecutor(n, thread_name_prefix="sb3_pilco_kernel")
            _POOL_PID = os.getpid()
        return _POOL


def _workspace(n: int, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """The calling thread's scratch buffer of at least ``n`` entries (fresh large ones cost page faults)."""
    buf = getattr(_LOCAL, "workspace", None)
    if buf is None or buf.numel() < n or buf.dtype != dtype or buf.device != device:
        buf = torch.empty(n, dtype=dtype, device=device)
        _LOCAL.workspace = buf
    return buf


def _run_tasks(
    run: Callable[[int, int, torch.Tensor | None], None],
    tasks: list[tuple[int, int]],
    block_max: int,
    dtype: torch.dtype,
    device: torch.device,
    *,
    workers: int,
    keep_q: bool,
) -> None:
    """Run ``run(b, group, workspace)`` for every task, on ``workers`` threads of one intra-op thread each.

    The tasks write disjoint slices of the outputs, and each computes exactly what it computes alone, so
    the result does not depend on ``workers``. Torch's own threading splits the small per-pair GEMMs and
    reductions of this kernel poorly (two threads took 0.76 of one thread's time on the loop's objective,
    ``docs/modules/pilco.md``, *Speed*); whole pair groups per thread do not synchronise until the end.
    With ``keep_q`` the Q blocks are kept in order, so the tasks run in turn.
    """
    if keep_q:
        for b, group in tasks:
            run(b, group, None)
        return
    workers = min(workers, len(tasks))
    if workers <= 1 or device.type != "cpu":
        workspace = _workspace(block_max, dtype, device)
        for b, group in tasks:
            run(b, group, workspace)
        return
    pending = iter(tasks)
    lock = threading.Lock()
    failed = threading.Event()  # a worker raised: the others take no new task

    def drain() -> None:
        workspace = _workspace(block_max, dtype, device)
        try:
            with torch.no_grad():
                while not failed.is_set():
                    with lock:
                        task = next(pending, None)
                    if task is None:
                        return
                    run(task[0], task[1], workspace)
        except BaseException:
            failed.set()
            raise

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # each worker computes its groups alone
    try:
        pool = _pool(workers - 1)
        futures = [pool.submit(drain) for _ in range(workers - 1)]
        try:
            drain()
        finally:
            # every helper is done before the outputs are read or torch's threads are restored
            concurrent.futures.wait(futures)
        for future in futures:
            future.result()  # re-raises a helper's exception
    finally:
        torch.set_num_threads(threads)


def _plan(first: int, stop: int, n_rows: int, budget: int) -> list[tuple[int, int, list[tuple[int, int]]]]:
    """Pair groups ``(p0, p1, row_blocks)`` over pairs ``first..stop-1``; blocks of ≈ ``budget`` entries."""
    per_pair = n_rows * n_rows
    if per_pair <= budget:
        step = max(1, budget // per_pair)
        return [(p0, min(stop, p0 + step), [(0, n_rows)]) for p0 in range(first, stop, step)]
    rows = max(1, budget // n_rows)
    blocks = [(r0, min(n_rows, r0 + rows)) for r0 in range(0, n_rows, rows)]
    return [(p, p + 1, blocks) for p in range(first, stop)]


#: Entries of one pair-level factor (G pairs x N x (F + 2)) per outer group: about 0.5 MiB, so the few
#: such factors of a group stay in L2 next to the Q block.
OUTER_GROUP_ELEMENTS = 1 << 16


def _outer_groups(
    n_dense: int, n_pairs: int, n_rows: int, n_in: int, min_groups: int = 1
) -> list[tuple[int, int]]:
    """Contiguous pair ranges ``(q0, q1)``, never mixing diagonal (``< n_dense``) and off-diagonal pairs.

    At least about ``min_groups`` of them (work for several kernel workers), as far as the pairs allow.
    """
    step = max(1, OUTER_GROUP_ELEMENTS // (n_rows * (n_in + 2)))
    step = max(1, min(step, -(-n_pairs // min_groups)))
    groups = [(q0, min(n_dense, q0 + step)) for q0 in range(0, n_dense, step)]
    return groups + [(q0, min(n_pairs, q0 + step)) for q0 in range(n_dense, n_pairs, step)]


def _pick(t: torch.Tensor, b: int) -> torch.Tensor:
    """Batch element ``b`` of a canonical tensor whose batch axis has size 1 or B."""
    return t[b if t.shape[0] > 1 else 0]


class _PairMoments(torch.autograd.Function):
    """See the module docstring. Canonical shapes; batch axes of size 1 broadcast."""

    @staticmethod
    def forward(  # type: ignore[override]
        ctx: Any,
        inputs: torch.Tensor,  # (Bx, N, F)
        mean: torch.Tensor,  # (B, F)
        inv_sq_ls: torch.Tensor,  # (Bl, E, F): Λ⁻¹ diagonals
        log_k: torch.Tensor,  # (B, E, N): h = log k(x_i, μ)
        t_mat: torch.Tensor,  # (B, P, F, F)
        offset: torch.Tensor,  # (B, P): −½ log|R|
        beta: torch.Tensor,  # (Bb, E, N)
        dense: torch.Tensor | None,  # (Bd, E, N, N): W_a = β_a β_aᵀ − K̃_a⁻¹ of the diagonal pairs 0..E-1
        first: tuple[int, ...],
        second: tuple[int, ...],
        grad_enabled: bool,
    ) -> torch.Tensor:
        n_batch, n_in = mean.shape
        n_pairs = t_mat.shape[1]
        n_out, n_rows = log_k.shape[1:]
        n_dense = 0 if dense is None else n_out
        need = ctx.needs_input_grad
        want = grad_enabled and any(need[:8])
        per_point = want and (need[0] or need[2])  # training inputs or lengthscales need grad
        want_beta = want and need[6]
        want_q = want and dense is not None and need[7]
        compute = want and not _SKIP_JACOBIANS.get()
        dtype, device = mean.dtype, mean.device
        new = torch.zeros if compute else torch.empty
        out = torch.zeros(n_batch, n_pairs, dtype=dtype, device=device)
        if want:
            d_t = new(n_batch, n_pairs, n_in, n_in, dtype=dtype, device=device)
            d_mean = new(n_batch, n_pairs, n_in, dtype=dtype, device=device)
            rows_sum = new(n_batch, n_pairs, n_rows, dtype=dtype, device=device)
            cols_sum = new(n_batch, n_pairs, n_rows, dtype=dtype, device=device)
            d_beta = new(n_batch, n_pairs, 2, n_rows, dtype=dtype, device=device) if want_beta else None
            d_zeta = new(n_batch, n_pairs, 2, n_rows, n_in, dtype=dtype, device=device) if per_point else None
        q_blocks: list[torch.Tensor] = []
        dense_blocks: list[tuple[int, int, int, int, int]] = []  # (b, p0, p1, r0, r1) of each kept Q block
        pa_all = torch.tensor(first, device=device)
        pb_all = torch.tensor(second, device=device)
        workers = 1 if want_q else get_kernel_workers()
        budget = _block_budget(workers)
        outer = _outer_groups(n_dense, n_pairs, n_rows, n_in, min_groups=4 * workers if workers > 1 else 1)
        plans = [_plan(q0, q1, n_rows, budget) for q0, q1 in outer]
        # One workspace for the Q blocks: a fresh large allocation per block costs page faults.
        block_max = max(
            (p1 - p0) * (r1 - r0) * n_rows for plan in plans for p0, p1, rows in plan for r0, r1 in rows
        )

        def batch_bases(b: int) -> tuple[Any, ...]:
            # 1. ζ_a = Λ_a⁻¹ (x_i − μ) per output (E x N x F).
            zeta = _pick(inv_sq_ls, b)[:, None, :] * (_pick(inputs, b) - mean[b])
            beta_b = _pick(beta, b)
            # Per-output bases [ζ, 1, 0] and [β ζ, β]: gathering them per pair saves a pass over N x F.
            ones_e = torch.ones_like(zeta[..., :1])
            base_r = torch.cat([zeta, ones_e, torch.zeros_like(ones_e)], -1)  # E x N x (F + 2)
            base_beta = torch.cat([zeta, ones_e], -1) * beta_b[..., None] if compute else None
            dense_w = None if dense is None else _pick(dense, b)
            ils = _pick(inv_sq_ls, b)
            return zeta, beta_b, base_r, base_beta, dense_w, ils

        bases = [batch_bases(b) for b in range(n_batch)]

        def run_group(b: int, group: int, workspace: torch.Tensor | None) -> None:
            """Pairs ``outer[group]`` of batch element ``b``: writes only their slices of the outputs."""
            zeta, beta_b, base_r, base_beta, dense_w, ils = bases[b]
            (q0, q1), plan = outer[group], plans[group]
            # Outer groups of pairs sized so that their N x (F + 2) factors stay in cache.
            is_dense = q0 < n_dense
            pa, pb = pa_all[q0:q1], pb_all[q0:q1]
            # 2. Exponent factors [ζ_a T, u, 1] and [ζ_b, 1, w] (gp0.m step 3, GEMM form of util/maha.m).
            rhs = base_r[pb]  # [ζ_b, 1, w] once w is written
            za, zb = zeta[pa], rhs[..., :n_in]  # G x N x F
            tm = t_mat[b, q0:q1]  # G x F x F
            za_t = za @ tm
            u = log_k[b, pa] + 0.5 * (za_t * za).sum(-1) + offset[b, q0:q1, None]
            rhs[..., n_in + 1] = log_k[b, pb] + 0.5 * ((zb @ tm.transpose(-1, -2)) * zb).sum(-1)
            ones = torch.ones_like(u)[..., None]
            lhs = torch.cat([za_t, u[..., None], ones], -1)
            ba, bb = beta_b[pa], beta_b[pb]  # G x N
            if compute:
                # right GEMM factor: [ζ_b, 1] (a = b, times P) or [β_b ζ_b, β_b] (a < b, times Q)
                assert base_beta is not None
                right = rhs[..., : n_in + 1] if is_dense else base_beta[pb]
                prod = torch.empty_like(right)  # rows: [P ζ_b, P 1] (a = b) or [Q(β_b ζ_b), Q β_b] (a < b)
                col = torch.zeros_like(u)  # β_aᵀ Q (a < b)
                per_pair_point = per_point and not is_dense
                h_acc = torch.zeros_like(right) if per_pair_point else None  # [Qᵀ(β_a ζ_a), Qᵀ β_a]
                left = torch.cat([za, ones], -1) * ba[..., None] if per_pair_point else None
            for p0, p1, row_blocks in plan:
                g0, g1 = p0 - q0, p1 - q0  # indices inside the outer group
                for r0, r1 in row_blocks:
                    # 3. Q block: one GEMM, exponentiated in place.
                    shape = (g1 - g0, r1 - r0, n_rows)
                    q = (
                        torch.empty(shape, dtype=dtype, device=device)
                        if workspace is None
                        else workspace[: math.prod(shape)].view(shape)
                    )
                    torch.bmm(lhs[g0:g1, r0:r1], rhs[g0:g1].transpose(1, 2), out=q)
                    q.exp_()
                    if is_dense:
                        assert dense_w is not None
                        if want_q:
                            q_blocks.append(q if compute else torch.empty_like(q))
                            dense_blocks.append((b, p0, p1, r0, r1))
                        # 4a. a = b: P = Q ⊙ W, W = β βᵀ − K̃⁻¹; value Σ P (cross moment minus trace term).
                        block_w = dense_w[p0:p1, r0:r1]
                        weighted = q * block_w if want_q else q.mul_(block_w)
                        if compute:
                            torch.bmm(weighted, right[g0:g1], out=prod[g0:g1, r0:r1])
                        else:
                            out[b, p0:p1] += weighted.sum((-1, -2))
                        continue
                    # 4b. a < b: value β_aᵀ Q β_b, and P = diag(β_a) Q diag(β_b) enters through β.
                    if not compute:
                        q_b = torch.bmm(q, bb[g0:g1, :, None])[..., 0]
                        out[b, p0:p1] += (q_b * ba[g0:g1, r0:r1]).sum(-1)
                        continue
                    torch.bmm(q, right[g0:g1], out=prod[g0:g1, r0:r1])
                    if h_acc is not None:
                        h_acc[g0:g1].baddbmm_(q.transpose(1, 2), left[g0:g1, r0:r1])  # type: ignore[index]
                    else:
                        col[g0:g1] += torch.bmm(ba[g0:g1, None, r0:r1], q)[:, 0]
            if not compute:
                return
            # 5. Reductions of the group into the Jacobians of the module docstring.
            g_mat = prod[..., :n_in]  # P ζ_b
            r_vec = prod[..., n_in]  # P 1
            if is_dense:
                c_vec = r_vec  # Pᵀ 1 = P 1 (P symmetric)
            else:
                if want_beta:
                    assert d_beta is not None
                    d_beta[b, q0:q1, 0] = r_vec  # Q β_b
                    d_beta[b, q0:q1, 1] = col if h_acc is None else h_acc[..., n_in]  # Qᵀ β_a
                g_mat = g_mat * ba[..., None]
                r_vec = r_vec * ba
                c_vec = (col if h_acc is None else h_acc[..., n_in]) * bb
            out[b, q0:q1] = r_vec.sum(-1)
            rows_sum[b, q0:q1] = r_vec
            cols_sum[b, q0:q1] = c_vec
            za_tr, zb_tr = za.transpose(1, 2), zb.transpose(1, 2)
            za_r = za_tr @ r_vec[..., None]  # ζ_aᵀ r, G x F x 1
            zb_c = zb_tr @ c_vec[..., None]  # ζ_bᵀ c
            d_t[b, q0:q1] = za_tr @ (g_mat + (0.5 * r_vec)[..., None] * za) + zb_tr @ (
                (0.5 * c_vec)[..., None] * zb
            )
            t_sym = 0.5 * (tm + tm.transpose(-1, -2))
            d_mean[b, q0:q1] = -(
                ils[pa] * (t_sym @ za_r + tm @ zb_c)[..., 0]
                + ils[pb] * (t_sym @ zb_c + tm.transpose(-1, -2) @ za_r)[..., 0]
            )
            if want_beta and is_dense:
                assert d_beta is not None
                d_beta[b, q0:q1] = 0.0  # β of the diagonal pairs enters through W (autograd outside)
            if per_point:
                assert d_zeta is not None
                # P symmetric and ζ_a = ζ_b for a = b, so Pᵀ ζ_a = P ζ_b there.
                h_mat = g_mat if h_acc is None else h_acc[..., :n_in] * bb[..., None]
                d_zeta[b, q0:q1, 0] = r_vec[..., None] * (za @ t_sym) + g_mat @ tm.transpose(-1, -2)
                d_zeta[b, q0:q1, 1] = c_vec[..., None] * (zb @ t_sym) + h_mat @ tm

        tasks = [(b, group) for b in range(n_batch) for group in range(len(outer))]
        _run_tasks(run_group, tasks, block_max, dtype, device, workers=workers, keep_q=want_q)

        ctx.meta = (
            n_batch,
            n_pairs,
            n_dense,
            first,
            second,
            dense_blocks,
            want,
            per_point,
            want_beta,
            want_q,
        )
        ctx.batched = (
            inputs.shape[0] > 1,
            inv_sq_ls.shape[0] > 1,
            beta.shape[0] > 1,
            dense is not None and dense.shape[0] > 1,
        )
        if want:
            ctx.save_for_backward(  # None entries are allowed
                inputs, mean, inv_sq_ls, out, d_t, d_mean, rows_sum, cols_sum, d_beta, d_zeta, *q_blocks
            )
        return out

    @staticmethod
    @once_differentiable
    def backward(ctx: Any, grad: torch.Tensor) -> tuple[torch.Tensor | None, ...]:  # type: ignore[override]
        n_batch, n_pairs, n_dense, first, second, dense_blocks, want, per_point, want_beta, want_q = ctx.meta
        need = ctx.needs_input_grad
        grads: list[torch.Tensor | None] = [None] * 11
        if not want:
            return tuple(grads)
        inputs, mean, inv_sq_ls, out, d_t, d_mean, rows_sum, cols_sum, d_beta, d_zeta, *q_blocks = (
            ctx.saved_tensors
        )
        pa = torch.tensor(first, device=grad.device)
        pb = torch.tensor(second, device=grad.device)
        n_out = inv_sq_ls.shape[1]
        g = grad[..., None]
        if need[1]:
            grads[1] = (g * d_mean).sum(1)
        if need[3]:
            g_log_k = torch.zeros(n_batch, n_out, rows_sum.shape[-1], dtype=grad.dtype, device=grad.device)
            g_log_k.index_add_(1, pa, g * rows_sum)
            g_log_k.index_add_(1, pb, g * cols_sum)
            grads[3] = g_log_k
        if need[4]:
            grads[4] = g[..., None] * d_t
        if need[5]:
            grads[5] = grad * out
        if need[6]:
            gb = torch.zeros(n_batch, n_out, rows_sum.shape[-1], dtype=grad.dtype, device=grad.device)
            gb.index_add_(1, pa, g * d_beta[:, :, 0])
            gb.index_add_(1, pb, g * d_beta[:, :, 1])
            grads[6] = gb if ctx.batched[2] else gb.sum(0, keepdim=True)
        if per_point and (need[0] or need[2]):
            gz = g[..., None, None] * d_zeta  # B x P x 2 x N x F
            g_zeta = torch.zeros(n_batch, n_out, *gz.shape[-2:], dtype=grad.dtype, device=grad.device)
            g_zeta.index_add_(1, pa, gz[:, :, 0])
            g_zeta.index_add_(1, pb, gz[:, :, 1])  # ∂s/∂ζ per output: B x E x N x F
            ils = inv_sq_ls.expand(n_batch, *inv_sq_ls.shape[1:])
            if need[0]:
                gx = (ils[:, :, None, :] * g_zeta).sum(1)  # ζ = Λ⁻¹ (x − μ)
                grads[0] = gx if ctx.batched[0] else gx.sum(0, keepdim=True)
            if need[2]:
                nu = inputs - mean[:, None, :]  # B x N x F
                gl = (g_zeta * nu[:, None]).sum(2)
                grads[2] = gl if ctx.batched[1] else gl.sum(0, keepdim=True)
        if want_q and need[7]:
            k_batched = ctx.batched[3]
            g_k = torch.zeros(
                n_batch if k_batched else 1,
                n_out,
                rows_sum.shape[-1],
                rows_sum.shape[-1],
                dtype=grad.dtype,
                device=grad.device,
            )
            for (b, p0, p1, r0, r1), q in zip(dense_blocks, q_blocks, strict=True):
                g_k[b if k_batched else 0, p0:p1, r0:r1] += grad[b, p0:p1, None, None] * q
            grads[7] = g_k
        return tuple(grads)


def dense_weight(beta: torch.Tensor, k_inv: torch.Tensor) -> torch.Tensor:
    """``W_a = β_a β_aᵀ − K̃_a⁻¹`` (``... x E x N x N``, contiguous): the weight of the diagonal pairs of gp0.

    It depends on the GP only, not on the input distribution, so a rollout forms it once
    (:func:`sb3_pilco.trajectory.rollout`) instead of at every step.
    """
    return (beta[..., :, None] * beta[..., None, :] - k_inv).contiguous()


def pair_second_moments(
    inputs: torch.Tensor,
    mean: torch.Tensor,
    inv_sq_lengthscales: torch.Tensor,
    log_k_mean: torch.Tensor,
    t_mat: torch.Tensor,
    offset: torch.Tensor,
    beta: torch.Tensor,
    dense_weight: torch.Tensor | None,
    pairs: tuple[Sequence[int], Sequence[int]],
) -> torch.Tensor:
    r"""``s_p = Σ_ij (β_a,i β_b,j − δ_ab K̃⁻¹_a,ij) Q^{ab}_ij`` for the output pairs, without storing Q.

    See the module docstring for Q. Differentiable (once) with respect to every tensor argument.

    ========================  =======================  ===================================================
    input                     shape                    meaning
    ========================  =======================  ===================================================
    ``inputs``                ``(...) x N x F``        training (or inducing) inputs x_i
    ``mean``                  ``... x F``              input mean μ
    ``inv_sq_lengthscales``   ``(...) x E x F``        diagonal of Λ_a⁻¹ = 1/ℓ_a²
    ``log_k_mean``            ``... x E x N``          h_a,i = log k_a(x_i, μ)
    ``t_mat``                 ``... x P x F x F``      T_p = R_p⁻¹ Σ (symmetric)
    ``offset``                ``... x P``              o_p = −½ log|R_p|
    ``beta``                  ``(...) x E x N``        β_a (used by the pairs a < b, and by all pairs
                                                       when ``dense_weight`` is None)
    ``dense_weight``          ``(...) x E x N x N``    W_a = β_a β_aᵀ − K̃⁻¹_a of the diagonal pairs (gp0,
                                                       :func:`dense_weight`), or None (gp2: W_a = β_a β_aᵀ)
    ``pairs``                 two sequences of ``P``   (a_p, b_p) with a_p ≤ b_p; with ``dense_weight`` the
                                                       first E pairs must be (0, 0), ..., (E−1, E−1)
    ========================  =======================  ===================================================

    Output ``... x P``; ``(...)`` marks batch axes that may be absent (shared over the batch).
    """
    first, second = tuple(int(a) for a in pairs[0]), tuple(int(b) for b in pairs[1])
    n_out = log_k_mean.shape[-2]
    if dense_weight is not None and (
        first[:n_out] != tuple(range(n_out)) or second[:n_out] != tuple(range(n_out))
    ):
        raise ValueError(
            "with dense_weight, the first E pairs must be the diagonal pairs (0, 0), ..., (E-1, E-1)"
        )
    batch = mean.shape[:-1]
    n_batch = math.prod(batch)

    def canon(t: torch.Tensor, n_tail: int) -> torch.Tensor:
        tail = t.shape[t.dim() - n_tail :]
        if t.dim() == n_tail or math.prod(t.shape[: t.dim() - n_tail]) == 1:
            return t.reshape((1,) + tail)
        return t.expand(batch + tail).reshape((n_batch,) + tail)

    out = _PairMoments.apply(
        canon(inputs, 2).contiguous(),
        mean.reshape(n_batch, mean.shape[-1]),
        canon(inv_sq_lengthscales, 2).contiguous(),
        log_k_mean.expand(batch + log_k_mean.shape[-2:]).reshape((n_batch,) + log_k_mean.shape[-2:]),
        t_mat.expand(batch + t_mat.shape[-3:]).reshape((n_batch,) + t_mat.shape[-3:]).contiguous(),
        offset.expand(batch + offset.shape[-1:]).reshape(n_batch, offset.shape[-1]),
        canon(beta, 2).contiguous(),
        None if dense_weight is None else canon(dense_weight, 3).contiguous(),
        first,
        second,
        torch.is_grad_enabled(),
    )
    return out.reshape(batch + (len(first),))

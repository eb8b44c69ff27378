"""The fused pair kernel: value and gradients vs a dense reference, for every blocking and batch layout."""

from __future__ import annotations

import os
import signal
import time

import pytest
import torch

from sb3_pilco.common.numerics import kernel_workers
from sb3_pilco.moment_matching import second_moments
from sb3_pilco.moment_matching.gp_prediction import _pairs
from sb3_pilco.moment_matching.second_moments import block_elements, jacobians_skipped, pair_second_moments

F64 = torch.float64


def _reference(inputs, mean, inv_sq, log_k, t_mat, offset, beta, dense, pairs):
    """Dense Q of every pair (what plain autograd would build), then the weighted sums."""
    pa, pb = (torch.tensor(p) for p in pairs)
    zeta = inv_sq[..., :, None, :] * (inputs - mean[..., None, :])[..., None, :, :]  # ... x E x N x F
    za, zb = zeta[..., pa, :, :], zeta[..., pb, :, :]
    zs = za[..., :, None, :] + zb[..., None, :, :]  # ... x P x N x N x F
    quad = 0.5 * ((zs @ t_mat[..., None, :, :]) * zs).sum(-1)
    log_q = offset[..., None, None] + log_k[..., pa, :, None] + log_k[..., pb, None, :] + quad
    weight = beta[..., pa, :, None] * beta[..., pb, None, :]
    if dense is not None:  # the diagonal pairs use the dense weight W instead of β βᵀ
        n_out = dense.shape[-3]
        weight = torch.cat(
            [dense.expand(weight.shape[:-3] + dense.shape[-3:]), weight[..., n_out:, :, :]], -3
        )
    return (weight * log_q.exp()).sum((-1, -2))


def _args(gen, batch, n_out, n_rows, n_in, *, dense, shared):
    """Random arguments; ``shared`` leaves the GP parameters without batch axes."""
    rnd = lambda *s: torch.randn(*s, dtype=F64, generator=gen)  # noqa: E731
    pbatch = () if shared else batch
    n_pairs = n_out * (n_out + 1) // 2
    a = rnd(*batch, n_pairs, n_in, n_in) * 0.3
    args = [
        rnd(*pbatch, n_rows, n_in),
        rnd(*batch, n_in) * 0.5,
        0.3 + torch.rand(*pbatch, n_out, n_in, dtype=F64, generator=gen),
        -0.5 * torch.rand(*batch, n_out, n_rows, dtype=F64, generator=gen),
        a @ a.mT + 0.1 * torch.eye(n_in, dtype=F64),
        -0.2 * torch.rand(*batch, n_pairs, dtype=F64, generator=gen),
        rnd(*pbatch, n_out, n_rows),
    ]
    weight = None
    if dense:
        k = rnd(*pbatch, n_out, n_rows, n_rows)
        weight = 0.5 * (k + k.mT)
    return [x.requires_grad_() for x in args] + [None if weight is None else weight.requires_grad_()]


def _fn(pairs, sym):
    def fn(x, m, il, h, t, o, b, k=None):
        t = 0.5 * (t + t.mT)
        return pair_second_moments(x, m, il, h, t, o, b, None if k is None else 0.5 * (k + k.mT), pairs)

    return fn if sym else (lambda *a: pair_second_moments(*a[:7], a[7] if len(a) > 7 else None, pairs))


@pytest.mark.parametrize(
    "batch,shared", [((), True), ((2,), True), ((2,), False)], ids=["single", "shared", "batched"]
)
@pytest.mark.parametrize("dense", [False, True], ids=["gp2", "gp0"])
@pytest.mark.parametrize("block", [3, 16, 40, 1 << 18], ids=["rows3", "rows16", "pair", "default"])
def test_value_and_gradcheck(batch, shared, dense, block):
    # Blocks of 3 and 16 entries split each pair's rows; 40 holds one pair (N = 5); the default all pairs.
    gen = torch.Generator().manual_seed(0)
    n_out = 2
    first, second, _ = _pairs(n_out)
    args = _args(gen, batch, n_out, 5, 2, dense=dense, shared=shared)
    if not dense:
        args = args[:7] + [None]
    with block_elements(block):
        value = pair_second_moments(*args, (first, second))
        torch.testing.assert_close(value, _reference(*args, (first, second)), rtol=1e-12, atol=1e-12)
        inputs = tuple(a for a in args if a is not None)
        fast = block < 40 or bool(batch)  # random-projection gradcheck keeps the Python block loops cheap
        assert torch.autograd.gradcheck(_fn((first, second), True), inputs, fast_mode=fast)


@pytest.mark.parametrize("dense", [False, True], ids=["gp2", "gp0"])
def test_mean_covariance_only_path_matches_reference_gradients(dense):
    # The hot path (dynamics GP): no gradient for inputs / lengthscales / β / K̃⁻¹, so one GEMM per pair.
    gen = torch.Generator().manual_seed(1)
    first, second, _ = _pairs(3)
    args = _args(gen, (), 3, 7, 3, dense=dense, shared=True)
    if not dense:
        args[7] = None
    for i in (0, 2, 6, 7):
        if args[i] is not None:
            args[i] = args[i].detach()
    grad_args = [args[i] for i in (1, 3, 4, 5)]
    with block_elements(20):
        value = pair_second_moments(*args, (first, second))
        grads = torch.autograd.grad(value.sum(), grad_args)
    ref = _reference(*args, (first, second))
    ref_grads = torch.autograd.grad(ref.sum(), grad_args)
    torch.testing.assert_close(value, ref, rtol=1e-12, atol=1e-12)
    sym = lambda a: 0.5 * (a + a.mT)  # noqa: E731  (T is symmetric: only its symmetric gradient is defined)
    grads = (grads[0], grads[1], sym(grads[2]), grads[3])
    ref_grads = (ref_grads[0], ref_grads[1], sym(ref_grads[2]), ref_grads[3])
    for g, r in zip(grads, ref_grads, strict=True):
        torch.testing.assert_close(g, r, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("dense", [False, True], ids=["gp2", "gp0"])
@pytest.mark.parametrize("grad_of", ["moments", "points"])
def test_workers_compute_exactly_what_one_thread_computes(monkeypatch, dense, grad_of):
    # The pair groups run on several threads, each on one intra-op thread: bit for bit the same numbers.
    gen = torch.Generator().manual_seed(4)
    first, second, _ = _pairs(5)
    args = _args(gen, (2,), 5, 40, 4, dense=dense, shared=False)
    if dense:
        args[7] = args[7].detach()  # a weight that needs its gradient keeps Q in order: one thread
    else:
        args[7] = None
    wrt = [1, 3, 4, 5] + ([0, 2, 6] if grad_of == "points" else [])
    for i in set(range(7)) - set(wrt):
        args[i] = args[i].detach()
    submitted = []
    pool = second_moments._pool

    def counting_pool(n):
        submitted.append(n)
        return pool(n)

    monkeypatch.setattr(second_moments, "_pool", counting_pool)
    results = {}
    for workers in (1, 2, 3):
        with kernel_workers(workers), block_elements(300):  # 300: several row blocks per pair
            value = pair_second_moments(*args, (first, second))
            results[workers] = (value, torch.autograd.grad(value.square().sum(), [args[i] for i in wrt]))
    assert submitted == [1, 2]  # workers - 1 helpers, in the forward pass only
    for workers in (2, 3):
        assert torch.equal(results[workers][0], results[1][0])
        for g, ref in zip(results[workers][1], results[1][1], strict=True):
            assert torch.equal(g, ref)
    torch.testing.assert_close(results[1][0], _reference(*args, (first, second)), rtol=1e-12, atol=1e-12)


def test_a_failing_worker_raises():
    gen = torch.Generator().manual_seed(5)
    first, second, _ = _pairs(3)
    args = _args(gen, (), 3, 6, 2, dense=False, shared=True)[:7] + [None]

    def boom(*_):
        raise RuntimeError("worker failed")

    with kernel_workers(2), pytest.raises(RuntimeError, match="worker failed"):
        second_moments._run_tasks(
            boom, [(0, 0), (0, 1)], 4, F64, torch.device("cpu"), workers=2, keep_q=False
        )
    value = pair_second_moments(*args, (first, second))  # the pool still works afterwards
    with kernel_workers(2):
        assert torch.equal(pair_second_moments(*args, (first, second)), value)


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")
def test_a_forked_child_gets_a_pool_of_its_own():
    # the parent's helper threads do not exist in a forked child: reusing its pool would hang
    gen = torch.Generator().manual_seed(6)
    first, second, _ = _pairs(3)
    args = _args(gen, (), 3, 6, 2, dense=False, shared=True)[:7] + [None]
    with kernel_workers(2):
        value = pair_second_moments(*args, (first, second)).detach()
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: compute with two workers again, report, and leave at once
        ok = False
        try:
            torch.set_num_threads(1)  # no OpenMP region in the child: libgomp is not fork-safe
            with kernel_workers(2):
                ok = torch.equal(pair_second_moments(*args, (first, second)).detach(), value)
        finally:
            os.write(write, b"1" if ok else b"0")
            os._exit(0)
    os.close(write)
    deadline = time.monotonic() + 60
    while os.waitpid(pid, os.WNOHANG) == (0, 0):
        if time.monotonic() > deadline:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            pytest.fail("the forked child hung in the kernel")
        time.sleep(0.05)
    assert os.read(read, 1) == b"1"


def test_no_grad_and_skipped_jacobians_give_the_same_value():
    gen = torch.Generator().manual_seed(2)
    first, second, _ = _pairs(3)
    args = _args(gen, (), 3, 6, 2, dense=True, shared=True) + [(first, second)]
    ref = pair_second_moments(*args)
    with torch.no_grad():
        torch.testing.assert_close(pair_second_moments(*args), ref, rtol=1e-13, atol=0)
    with jacobians_skipped():
        torch.testing.assert_close(pair_second_moments(*args).detach(), ref.detach(), rtol=1e-13, atol=0)


def test_argument_errors():
    gen = torch.Generator().manual_seed(3)
    args = _args(gen, (), 2, 4, 2, dense=True, shared=True)
    with pytest.raises(ValueError, match="first E pairs must be the diagonal"):
        pair_second_moments(*args, ((0, 0, 1), (1, 0, 1)))
    with pytest.raises(ValueError, match="block size"), block_elements(0):
        pass

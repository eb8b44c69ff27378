"""The fused pair kernel: value and gradients vs a dense reference, for every blocking and batch layout."""

from __future__ import annotations

import pytest
import torch

from sb3_pilco.moment_matching.second_moments import block_elements, jacobians_skipped, pair_kernel_moments

F64 = torch.float64


def _dense_reference(lhs, rhs, beta_l, beta_r, dense):
    q = torch.exp(lhs @ rhs.mT)
    weight = beta_l[..., :, None] * beta_r[..., None, :]
    if dense is not None:
        n_dense = dense.shape[-3]
        pad = torch.zeros(weight.shape[:-3] + (weight.shape[-3] - n_dense,) + weight.shape[-2:], dtype=F64)
        weight = weight - torch.cat([dense.expand(weight.shape[:-3] + dense.shape[-3:]), pad], -3)
    return (weight * q).sum((-1, -2))


def _args(gen, batch, n_pairs, n_dense, n_rows, k, dense_batched):
    rnd = lambda *s: torch.randn(*s, dtype=F64, generator=gen)  # noqa: E731
    args = [0.4 * rnd(*batch, n_pairs, n_rows, k), 0.4 * rnd(*batch, n_pairs, n_rows, k),
            rnd(*batch, n_pairs, n_rows), rnd(*batch, n_pairs, n_rows)]
    dense = rnd(*(batch if dense_batched else ()), n_dense, n_rows, n_rows) if n_dense else None
    return [a.requires_grad_() for a in args] + [None if dense is None else dense.requires_grad_()]


@pytest.mark.parametrize("batch", [(), (3,)], ids=["unbatched", "batched"])
@pytest.mark.parametrize("n_dense,dense_batched", [(0, False), (2, False), (2, True)], ids=["rank1", "dense", "dense-b"])
@pytest.mark.parametrize("block", [2, 10, 40, 1 << 18], ids=["rows2", "rows10", "pairs", "default"])
def test_value_and_gradcheck(batch, n_dense, dense_batched, block):
    # Blocks of 2 and 10 entries split each pair's rows; 40 holds one pair; the default all pairs.
    gen = torch.Generator().manual_seed(0)
    args = _args(gen, batch, 4, n_dense, 5, 3, dense_batched)
    with block_elements(block):
        torch.testing.assert_close(pair_kernel_moments(*args), _dense_reference(*args), rtol=1e-12, atol=1e-12)
        # fast_mode (random projections) keeps the Python block loops cheap; full mode for one batch element.
        assert torch.autograd.gradcheck(lambda *a: pair_kernel_moments(*a), tuple(args), fast_mode=block < 40 or bool(batch))


@pytest.mark.parametrize("block", [3, 1 << 18])
def test_symmetric_dense_pairs(block):
    # Diagonal pairs of gp0: Q and K̃⁻¹ symmetric and β_l = β_r; the shortcut must give the same gradients.
    gen = torch.Generator().manual_seed(1)
    n_out, n_rows, f = 3, 6, 2
    zeta = 0.5 * torch.randn(n_out, n_rows, f, dtype=F64, generator=gen)
    t_mat = torch.tensor([[0.5, 0.1], [0.1, 0.3]], dtype=F64)
    w = 0.1 * torch.randn(n_out, n_rows, dtype=F64, generator=gen)
    ones = torch.ones(n_out, n_rows, 1, dtype=F64)
    lhs = torch.cat([zeta @ t_mat, (w - 0.2)[..., None], ones], -1).requires_grad_()
    rhs = torch.cat([zeta, ones, w[..., None]], -1).requires_grad_()
    beta = torch.randn(n_out, n_rows, dtype=F64, generator=gen)
    beta_l, beta_r = beta.clone().requires_grad_(), beta.clone().requires_grad_()
    a = torch.randn(n_out, n_rows, n_rows, dtype=F64, generator=gen)
    dense = (a + a.mT).requires_grad_()
    args = (lhs, rhs, beta_l, beta_r, dense)
    with block_elements(block):
        value = pair_kernel_moments(*args, dense_symmetric=True)
        grads = torch.autograd.grad(value.sum(), args)
    ref = _dense_reference(*args)
    ref_grads = torch.autograd.grad(ref.sum(), args)
    torch.testing.assert_close(value, ref, rtol=1e-12, atol=1e-12)
    for g, r in zip(grads, ref_grads, strict=True):
        torch.testing.assert_close(g, r, rtol=1e-10, atol=1e-12)


def test_no_grad_and_skipped_jacobians_give_the_same_value():
    gen = torch.Generator().manual_seed(2)
    args = _args(gen, (), 5, 2, 7, 4, False)
    ref = pair_kernel_moments(*args)
    with torch.no_grad():
        torch.testing.assert_close(pair_kernel_moments(*args), ref, rtol=0, atol=0)
    with jacobians_skipped():
        torch.testing.assert_close(pair_kernel_moments(*args).detach(), ref.detach(), rtol=0, atol=0)


def test_block_size_must_be_positive():
    with pytest.raises(ValueError, match="block size"), block_elements(0):
        pass

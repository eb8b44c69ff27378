"""Shared helper: moments of sin and cos of a Gaussian vector (``pilco_math.md`` §3(iv)).

Used by the squashing functions (gSin, gSat) and by gTrig; not a block itself.
"""

from __future__ import annotations

from typing import NamedTuple

import torch


class SinCosMoments(NamedTuple):
    """Moments of ``sin z`` and ``cos z`` for ``z ~ N(m, v)`` of size K (all ``...`` batched).

    * ``sin_mean``, ``cos_mean`` ``(... x K)``: E sin z_i, E cos z_i.
    * ``sin_sin``, ``cos_cos``, ``sin_cos`` ``(... x K x K)``: Cov(sin z_i, sin z_j),
      Cov(cos z_i, cos z_j), Cov(sin z_i, cos z_j).
    """

    sin_mean: torch.Tensor
    cos_mean: torch.Tensor
    sin_sin: torch.Tensor
    cos_cos: torch.Tensor
    sin_cos: torch.Tensor


def sin_cos_moments(mean: torch.Tensor, cov: torch.Tensor, *, need_cos: bool = True) -> SinCosMoments:
    r"""Exact moments of ``sin z``, ``cos z`` (gSin.m, gTrig.m), from E cos w = exp(−Var w / 2) cos E w.

    .. math::

        \mathrm{Cov}(\sin z_i, \sin z_j) = \tfrac12 q_{ij}\big[(e^{v_{ij}} - 1)\cos(m_i - m_j)
                                               - (e^{-v_{ij}} - 1)\cos(m_i + m_j)\big],
        \quad q_{ij} = e^{-(v_{ii} + v_{jj})/2},

    and likewise for cos-cos (``+`` sign) and sin-cos (sin of the sum and difference). ``expm1`` keeps the
    small-variance case (Σ₀ = 1e-4 I for the helicopter) accurate, and gives exactly 0 at Σ = 0.
    ``need_cos=False`` skips the cos-cos and sin-cos blocks (returned as None-like empty tensors).
    """
    var = cov.diagonal(dim1=-2, dim2=-1)
    decay = torch.exp(-0.5 * var)
    sin_m, cos_m = torch.sin(mean), torch.cos(mean)
    q = decay[..., :, None] * decay[..., None, :]
    plus = 0.5 * q * torch.expm1(cov)  # ½ q (e^{v_ij} − 1)
    minus = 0.5 * q * torch.expm1(-cov)  # ½ q (e^{−v_ij} − 1)
    diff = mean[..., :, None] - mean[..., None, :]
    summ = mean[..., :, None] + mean[..., None, :]
    cos_diff, cos_sum = torch.cos(diff), torch.cos(summ)
    sin_sin = plus * cos_diff - minus * cos_sum
    if not need_cos:
        empty = sin_sin.new_empty(0)
        return SinCosMoments(decay * sin_m, decay * cos_m, sin_sin, empty, empty)
    cos_cos = plus * cos_diff + minus * cos_sum
    sin_cos = plus * torch.sin(diff) + minus * torch.sin(summ)
    return SinCosMoments(decay * sin_m, decay * cos_m, sin_sin, cos_cos, sin_cos)

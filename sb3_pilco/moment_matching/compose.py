"""Composition of moment-matching blocks.

Sources: pilco-matlab ``control/conCat.m`` and the ``fillIn`` pattern of ``base/propagated.m``;
``pilco_math.md`` §3(vi).

A *block* is any callable ``(mean (... x D), cov (... x D x D)) -> GaussianMoments`` whose ``cross`` is
``Σ⁻¹ Cov[x, y]`` (``... x D x K``). By Stein's lemma (``pilco_math.md`` §3, key identity) the cross term
of a chain is the product of the cross terms, and any variable z jointly Gaussian with the block input has
``Cov[z, y] = Cov[z, x] V``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch

from sb3_pilco.moment_matching.types import GaussianMoments

Block = Callable[[torch.Tensor, torch.Tensor], GaussianMoments]


def as_block(obj: Any) -> Block:
    """Turn a policy or cost object into a block.

    * an object with ``moments_fn()`` (every :class:`sb3_pilco.controllers.Controller`): its result, a
      block with the parameter-only work (e.g. the RBF solve for β) done once, now;
    * else an object with a ``moments(mean, cov)`` method (e.g. :class:`sb3_pilco.costs.SaturatingCost`);
    * else the callable itself.

    :raises TypeError: for anything else.
    """
    if hasattr(obj, "moments_fn"):
        return obj.moments_fn()
    if hasattr(obj, "moments"):
        return obj.moments
    if callable(obj):
        return obj
    raise TypeError(
        f"expected a block (callable (mean, cov) -> GaussianMoments) or a controller, got {obj!r}"
    )


def chain(mean: torch.Tensor, cov: torch.Tensor, first: Block, second: Block) -> GaussianMoments:
    r"""Moments of ``second(first(x))`` for ``x ~ N(mean, cov)`` under the Gaussian approximation (conCat).

    .. math::

        (M_v, S_v, V_v) = \mathrm{first}(\mu, \Sigma), \quad (M, S, V_u) = \mathrm{second}(M_v, S_v),
        \quad V = V_v V_u.

    Shapes: ``mean (... x D)``, ``cov (... x D x D)``; output ``mean (... x K)``, ``cov (... x K x K)``,
    ``cross (... x D x K)``. Exact when ``first`` is affine (its output is then Gaussian).
    """
    inner = first(mean, cov)
    outer = second(inner.mean, inner.cov)
    return GaussianMoments(outer.mean, outer.cov, inner.cross @ outer.cross)


def append_block(
    joint_mean: torch.Tensor,
    joint_cov: torch.Tensor,
    block: Block,
    input_indices: Sequence[int] | torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    r"""Append a block's output y to a joint Gaussian over z, with all cross-covariances (fillIn).

    The block reads the entries ``input_indices`` of z (x = z_in); then

    .. math::

        \mathrm{Cov}[z, y] = \Sigma_{z, \mathrm{in}} V, \qquad
        \begin{bmatrix} \mu \\ M \end{bmatrix}, \quad
        \begin{bmatrix} \Sigma & \Sigma_{z,\mathrm{in}} V \\ V^\top \Sigma_{\mathrm{in}, z} & S
        \end{bmatrix}.

    ===================  ===================  ============================
    input                shape                meaning
    ===================  ===================  ============================
    ``joint_mean``       ``... x J``          mean of z
    ``joint_cov``        ``... x J x J``      covariance of z
    ``input_indices``    ``D``                entries of z fed to the block
    ===================  ===================  ============================

    Output: the new joint ``(mean (... x J+K), cov (... x J+K x J+K))``; y occupies the last K entries.
    """
    idx = torch.as_tensor(input_indices, dtype=torch.long, device=joint_mean.device)
    cov_z_in = joint_cov.index_select(-1, idx)  # ... x J x D
    out = block(joint_mean.index_select(-1, idx), cov_z_in.index_select(-2, idx))
    cov_zy = cov_z_in @ out.cross  # ... x J x K
    mean = torch.cat([joint_mean, out.mean], -1)
    top = torch.cat([joint_cov, cov_zy], -1)
    bottom = torch.cat([cov_zy.transpose(-1, -2), out.cov], -1)
    return mean, torch.cat([top, bottom], -2)

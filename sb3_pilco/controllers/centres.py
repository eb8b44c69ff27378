"""Farthest-point (max-min distance) selection of a spread-out subset of points.

Used to place the RBF controller's centres at visited states
(:meth:`~sb3_pilco.pilco.policies.PILCOPolicy.reset_controller_from_states`): a random subset of the states
of a random-action flight mostly repeats the region around the start, where such a flight spends most of its
steps, while the farthest-point subset covers the whole visited region with a fixed, reproducible choice.
"""

from __future__ import annotations

import torch

__all__ = ["farthest_point_subset"]


def farthest_point_subset(points: torch.Tensor, k: int) -> torch.Tensor:
    r"""Indices of up to ``k`` distinct points chosen greedily to maximise their smallest distance.

    The first point is the one nearest (Euclidean) to the mean of ``points``; each next one is the point
    farthest from those already chosen,

    .. math::

        i_{j+1} = \arg\max_i \min_{l \le j} \lVert p_i - p_{i_l} \rVert,

    ties going to the lowest index, so the result is a deterministic function of ``points`` (no random
    draws). The selection stops early when every remaining point equals a chosen one: the result never holds
    two equal points, and it has fewer than ``k`` entries when ``points`` has fewer than ``k`` distinct
    rows. Scale the columns first (e.g. divide by their std) if they are in different units.

    :param points: ``(N, D)`` finite points, N ≥ 1.
    :param k: how many to choose, ≥ 1.
    :return: ``(min(k, M),)`` int64 indices into ``points`` in the order chosen, M the number of distinct
        rows.
    :raises ValueError: for ``points`` that are not a non-empty finite ``(N, D)`` array, or ``k < 1``.
    """
    if isinstance(k, bool) or int(k) != k or int(k) < 1:
        raise ValueError(f"k must be an int >= 1, got {k!r}")
    if points.ndim != 2 or points.shape[0] < 1 or points.shape[1] < 1:
        raise ValueError(f"points must have shape (N, D) with N, D >= 1, got {tuple(points.shape)}")
    if not bool(torch.isfinite(points).all()):
        raise ValueError("points must be finite (no NaN or inf)")
    # 1. start at the point nearest the mean
    first = int(torch.argmin((points - points.mean(0)).square().sum(-1)))
    chosen = [first]
    # 2. squared distance of every point to its nearest chosen point, updated after each choice
    nearest = (points - points[first]).square().sum(-1)
    # 3. add the farthest point until k are chosen or only duplicates of chosen points remain
    while len(chosen) < int(k):
        candidate = int(torch.argmax(nearest))
        if not float(nearest[candidate]) > 0.0:
            break
        chosen.append(candidate)
        nearest = torch.minimum(nearest, (points - points[candidate]).square().sum(-1))
    return torch.tensor(chosen, dtype=torch.int64)

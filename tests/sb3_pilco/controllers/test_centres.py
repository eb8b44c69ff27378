"""``farthest_point_subset``: the max-min selection of the RBF centres (``controllers/centres.py``)."""

from __future__ import annotations

import itertools

import pytest
import torch

from sb3_pilco.controllers.centres import farthest_point_subset

F64 = torch.float64


def _min_pairwise(points: torch.Tensor) -> float:
    """Smallest distance between two rows of ``points`` ``(k, D)``."""
    dist = torch.cdist(points, points) + torch.diag(torch.full((points.shape[0],), torch.inf, dtype=F64))
    return float(dist.min())


def test_a_line_starts_at_the_middle_then_takes_the_ends():
    points = torch.arange(11, dtype=F64)[:, None]  # 0..10, mean 5
    assert farthest_point_subset(points, 3).tolist() == [5, 0, 10]  # 0 and 10 tie: the lower index first
    assert farthest_point_subset(points, 5).tolist() == [5, 0, 10, 2, 7]


def test_the_first_point_is_the_one_nearest_the_mean():
    gen = torch.Generator().manual_seed(0)
    points = torch.randn(50, 3, dtype=F64, generator=gen) * torch.tensor([1.0, 5.0, 0.1], dtype=F64)
    nearest = int(torch.argmin((points - points.mean(0)).norm(dim=-1)))
    assert int(farthest_point_subset(points, 4)[0]) == nearest


@pytest.mark.parametrize("seed", range(5))
def test_every_step_takes_the_point_farthest_from_those_chosen_brute_force(seed):
    gen = torch.Generator().manual_seed(seed)
    points = torch.randn(9, 2, dtype=F64, generator=gen)
    chosen = farthest_point_subset(points, 5).tolist()
    for j in range(1, 5):
        previous = points[chosen[:j]]
        score = [float(torch.cdist(points[i : i + 1], previous).min()) for i in range(9)]
        assert score[chosen[j]] == max(score)
    # the greedy max-min subset is within a factor 2 of the best subset's smallest distance (Gonzalez 1985)
    best = max(_min_pairwise(points[list(s)]) for s in itertools.combinations(range(9), 5))
    assert _min_pairwise(points[chosen]) >= 0.5 * best
    assert _min_pairwise(points[chosen]) > _min_pairwise(points[:5])  # better than the first five here


def test_the_chosen_points_are_distinct_even_with_repeated_rows():
    base = torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]], dtype=F64)
    points = base.repeat(4, 1)  # 12 rows, 3 distinct
    chosen = farthest_point_subset(points, 10)
    assert chosen.shape == (3,)
    assert {tuple(points[i].tolist()) for i in chosen.tolist()} == {tuple(r) for r in base.tolist()}


def test_k_larger_than_n_returns_every_point_once():
    points = torch.tensor([[0.0], [3.0], [1.0], [-2.0]], dtype=F64)
    chosen = farthest_point_subset(points, 7)
    assert chosen.dtype == torch.int64
    assert sorted(chosen.tolist()) == [0, 1, 2, 3]
    assert farthest_point_subset(points[:1], 3).tolist() == [0]


def test_deterministic_and_draws_nothing():
    gen = torch.Generator().manual_seed(3)
    points = torch.randn(40, 4, dtype=F64, generator=gen)
    state = torch.get_rng_state()
    first = farthest_point_subset(points, 10)
    assert torch.equal(torch.get_rng_state(), state)  # no random draw
    assert torch.equal(farthest_point_subset(points.clone(), 10), first)
    assert len(set(first.tolist())) == 10


@pytest.mark.parametrize(
    "points, k, match",
    [
        (torch.zeros(3, 2, dtype=F64), 0, "k must be"),
        (torch.zeros(3, 2, dtype=F64), 1.5, "k must be"),
        (torch.zeros(3, dtype=F64), 2, r"shape \(N, D\)"),
        (torch.zeros(0, 2, dtype=F64), 2, r"shape \(N, D\)"),
        (torch.tensor([[0.0], [float("nan")]], dtype=F64), 1, "finite"),
    ],
)
def test_bad_input_is_a_value_error(points, k, match):
    with pytest.raises(ValueError, match=match):
        farthest_point_subset(points, k)

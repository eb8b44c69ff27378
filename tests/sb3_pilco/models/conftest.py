"""Fixtures of the GP-model tests: seeded inside each fixture, float64."""

from __future__ import annotations

import pytest
import torch

DTYPE = torch.float64


def smooth_function(x: torch.Tensor) -> torch.Tensor:
    """Known smooth E = 2 function of 2-D inputs: ``[sin x0 cos x1, sin(x0 + x1)/2]``."""
    return torch.stack([torch.sin(x[:, 0]) * torch.cos(x[:, 1]), 0.5 * torch.sin(x[:, 0] + x[:, 1])], dim=1)


@pytest.fixture
def generator() -> torch.Generator:
    return torch.Generator().manual_seed(1234)


@pytest.fixture
def smooth_data(generator: torch.Generator) -> dict[str, torch.Tensor]:
    """150 noisy training points (noise std 0.01) and 200 clean test points of :func:`smooth_function`."""
    x = torch.rand(150, 2, generator=generator, dtype=DTYPE) * 4.0 - 2.0
    y = smooth_function(x) + 0.01 * torch.randn(150, 2, generator=generator, dtype=DTYPE)
    x_test = torch.rand(200, 2, generator=generator, dtype=DTYPE) * 3.6 - 1.8
    return {"x": x, "y": y, "x_test": x_test, "y_test": smooth_function(x_test)}


@pytest.fixture
def small_model_data(generator: torch.Generator) -> dict[str, torch.Tensor]:
    """40 points, F = 3, E = 2, and 25 test points: well conditioned for exact comparisons."""
    x = torch.rand(40, 3, generator=generator, dtype=DTYPE) * 4.0 - 2.0
    y = torch.stack([torch.sin(x[:, 0]) + x[:, 2], torch.cos(x[:, 1]) * x[:, 0]], dim=1)
    y = y + 0.05 * torch.randn(40, 2, generator=generator, dtype=DTYPE)
    x_test = torch.rand(25, 3, generator=generator, dtype=DTYPE) * 5.0 - 2.5
    return {"x": x, "y": y, "x_test": x_test}

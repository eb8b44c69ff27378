"""Shared pytest configuration: torch's AVX2 kernels, and seeded Python, numpy, torch."""

from __future__ import annotations

import os
import random

# Before torch picks its kernels. Some tests pin what a seeded run learns, to the step; learning is chaotic,
# so a last-bit change in a float64 sum changes the flights, and torch chooses its vector kernels (and so the
# order of their sums) by the CPU: AVX2 ones wherever they run, as on the machines the pins were made on.
# MKL's reproducible mode (MKL_CBWR) is not set: its results depend on MKL's thread count, which tests and
# PILCO's kernel workers change (docs/modules/pilco.md, *Reproducibility across machines*). A value set
# outside the tests is kept.
os.environ.setdefault("ATEN_CPU_CAPABILITY", "avx2")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

# Headless rendering for the pygame "human" mode tests.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")


@pytest.fixture(autouse=True)
def _seed_everything() -> None:
    """Seed Python, numpy and torch before every test, so no test depends on test order."""
    random.seed(0)
    np.random.seed(0)
    torch.manual_seed(0)

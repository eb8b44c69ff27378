"""Shared pytest configuration: one float code path on every x86 CPU, and seeded Python, numpy, torch."""

from __future__ import annotations

import os
import random

# Before torch loads MKL and picks its kernels. Some tests pin what a seeded run learns, to the step; learning
# is chaotic, so a last-bit change in a float64 sum changes the flights. MKL and torch choose their kernels,
# and with them the order of their sums, by the CPU: the same seed learned other flights on two x86 machines.
# MKL's conditional numerical reproducibility (``MKL_CBWR``, its AVX2 branch, STRICT: whatever the alignment)
# and torch's AVX2 kernels give the same bits on every CPU with AVX2 (docs/modules/pilco.md, *Reproducibility
# across machines*). MKL's reproducible results also depend on its own thread count, which differs between
# the main thread and the kernel workers of ``n_threads`` unless it is fixed, so MKL runs one thread (the
# kernel workers are PILCO's parallelism). A value set outside the tests is kept.
os.environ.setdefault("MKL_CBWR", "AVX2,STRICT")
os.environ.setdefault("MKL_NUM_THREADS", "1")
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

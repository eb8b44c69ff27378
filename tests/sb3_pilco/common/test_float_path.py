"""``float_path_fingerprint``: stable where the kernels are the same, different where MKL picks others."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import torch

from sb3_pilco.common.float_path import float_path_fingerprint

REPO = Path(__file__).resolve().parents[3]


def fingerprint_in_fresh_process(**env: str) -> str:
    """The fingerprint of a new Python process with ``env`` added to this one's environment."""
    code = "from sb3_pilco.common.float_path import float_path_fingerprint as f; print(f())"
    result = subprocess.run(
        [sys.executable, "-c", code],
        env={**os.environ, "PYTHONPATH": str(REPO), **env},
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    )
    return result.stdout.strip()


def test_the_same_in_one_process_and_threads_restored():
    threads = torch.get_num_threads()
    first = float_path_fingerprint()
    assert len(first) == 16 and int(first, 16) >= 0
    assert float_path_fingerprint() == first
    assert torch.get_num_threads() == threads


def test_the_same_in_a_fresh_process_whatever_torch_threads_it_has():
    here = float_path_fingerprint()
    assert fingerprint_in_fresh_process() == here
    assert fingerprint_in_fresh_process(OMP_NUM_THREADS="2") == here  # it runs on one thread anyway


def test_it_sees_mkl_choose_other_kernels():
    """MKL's SSE2 code path (``MKL_CBWR=COMPATIBLE``), which no modern CPU picks by itself, sums otherwise."""
    assert fingerprint_in_fresh_process(MKL_CBWR="COMPATIBLE") != fingerprint_in_fresh_process()

"""The float path: a fingerprint of the float64 kernels this process's torch and MKL run.

A seeded PILCO run repeats itself bit for bit on one machine, but learning is chaotic, and MKL (torch's
BLAS and LAPACK) chooses its kernels, and so the order of its float64 sums, by the CPU it runs on: the same
seed can learn other flights on another CPU (``docs/modules/pilco.md``, *Reproducibility across machines*).
:func:`float_path_fingerprint` hashes the bits of a few such kernels at the shapes PILCO's planning uses, run
as ``learn()`` runs them (one torch thread, and in a worker thread as the fused kernel's workers do). Two
processes with different fingerprints run different kernels, and a seeded run's flights recorded in one need
not repeat in the other; equal fingerprints make a repeat likely, not certain (the fingerprint samples a few
kernels, not all).

The learning records store it (``machine.float_path``) and the tests that pin a learning run's flights compare
it with the fingerprint of the machine that made the pins.
"""

from __future__ import annotations

import hashlib
import threading

import torch

#: The planning shapes the kernels run at: N = 283 transitions (MDP 0 seed 0 before its trial 7, the exact
#: GP), D + F = 17 GP inputs (the helicopter's 12 state entries after the angle expansion, and 4 actions),
#: 78 output pairs (12 · 13 / 2, the second moments), H = 60 steps.
N, INPUTS, PAIRS, HORIZON = 283, 17, 78, 60


def _kernels(seed: int) -> list[torch.Tensor]:
    """GEMM, batched GEMM, GEMV, Cholesky and triangular solves on seeded float64 inputs."""
    gen = torch.Generator().manual_seed(seed)

    def draw(*shape: int) -> torch.Tensor:
        return torch.randn(*shape, generator=gen, dtype=torch.float64)

    inputs = draw(N, INPUTS)
    gram = inputs @ inputs.T / INPUTS + torch.eye(N, dtype=torch.float64)  # (N, N), SPD
    chol = torch.linalg.cholesky(gram)
    return [
        inputs @ draw(INPUTS, N),  # (N, N): cross terms of the kernels
        torch.bmm(draw(PAIRS, HORIZON, N), draw(PAIRS, N, INPUTS)),  # (78, 60, 17)
        inputs.T @ draw(N),  # (17,)
        chol,  # (N, N)
        torch.cholesky_solve(draw(N, 12), chol),  # (N, 12)
        torch.linalg.solve_triangular(chol, draw(N, 5), upper=False),  # (N, 5)
    ]


def float_path_fingerprint() -> str:
    """A 16-hex-digit hash of the bits of :func:`_kernels`, on one torch thread, in this and a worker thread.

    Deterministic within a process and across processes on one machine with the same environment
    (``MKL_CBWR``, ``ATEN_CPU_CAPABILITY``); torch's thread count is restored afterwards.
    """
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        results = _kernels(seed=0)
        worker: list[torch.Tensor] = []
        thread = threading.Thread(target=lambda: worker.extend(_kernels(seed=1)))
        thread.start()
        thread.join()
    finally:
        torch.set_num_threads(previous)
    digest = hashlib.sha256()
    for tensor in results + worker:
        digest.update(tensor.contiguous().numpy().tobytes())
    return digest.hexdigest()[:16]

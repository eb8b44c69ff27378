"""The float path the tests' pinned learning runs were recorded on, and a skip for the pins elsewhere.

A seeded learning run repeats itself to the step only where torch and MKL run the same float64 kernels
(``sb3_pilco.common.float_path``). The tests that pin flights split what they check:

* what every float path learns alike (the first flight and the first predicted ``J``, by
  ``benchmarks/results/float_paths/amd_epyc_avx2.json``): asserted everywhere;
* the later flights and returns, which depend on the float path: asserted where the fingerprint is the
  recorded one, and skipped with the two fingerprints named elsewhere (an AVX-512 machine, another MKL), so a
  pin made on one machine is never mistaken for a regression on another, and never silently passes.
"""

from __future__ import annotations

import functools

import pytest

from sb3_pilco.common.float_path import float_path_fingerprint

__all__ = ["RECORDED_FLOAT_PATH", "float_path", "require_recorded_float_path"]

#: ``float_path_fingerprint()`` of the machine the pins were made on: this project's 2-core AMD EPYC VM
#: (AVX2, no AVX-512), with ``tests/conftest.py``'s ``ATEN_CPU_CAPABILITY=avx2`` and no ``MKL_CBWR``
RECORDED_FLOAT_PATH = "d85165d87b61144c"


@functools.cache
def float_path() -> str:
    """This process's fingerprint (computed once)."""
    return float_path_fingerprint()


def require_recorded_float_path(what: str) -> None:
    """Skip the calling test unless this process runs the float path ``what`` (the pins) was recorded on."""
    here = float_path()
    if here != RECORDED_FLOAT_PATH:
        pytest.skip(
            f"{what} were recorded on float path {RECORDED_FLOAT_PATH}; this machine runs {here} "
            "(other float64 kernels: a seeded run learns other flights, docs/modules/pilco.md, "
            "Reproducibility across machines)"
        )

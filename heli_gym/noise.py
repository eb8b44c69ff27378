"""Standard-normal sources ε for the AR(1) disturbance (``heli_competition.md`` §4.3, §9.4).

Two sources feed the same physics (the step kernel takes pre-drawn ε, STYLE.md guideline 12):

* ``"numpy"``: ``numpy.random.Generator.standard_normal``, the Gymnasium way (seeded through
  ``reset(seed=...)``).
* ``"java"``: a bit-exact re-implementation of ``java.util.Random`` (48-bit LCG) followed by the simulator's
  own Box–Muller transform, ``ε = √(−2 ln x1)·cos(2π x2)`` with ``x1`` drawn first. Each control step
  consumes 12 ``nextDouble()`` values, ``(x1, x2)`` for the channels u, v, w, p, q, r in that order (§4.3
  step 2). Seeded with S it reproduces the original simulator whose ``Random`` was seeded with S.

The Java generator runs on a ``uint64`` state array, one LCG per helicopter, inside numba kernels, so it is as
fast for one helicopter as for a batch.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "JavaRandom",
    "java_scramble_seed",
    "java_standard_normals",
]

# [SRC] java.util.Random (public API definition, §9.4).
_MULTIPLIER = np.uint64(0x5DEECE66D)
_ADDEND = np.uint64(0xB)
_MASK = np.uint64((1 << 48) - 1)
_SHIFT_27 = np.uint64(27)
_SHIFT_22 = np.uint64(48 - 26)
_SHIFT_21 = np.uint64(48 - 27)
_DOUBLE_UNIT = 1.0 / float(1 << 53)
_TWO_PI = 2.0 * math.pi


def java_scramble_seed(seed: int) -> int:
    """Initial LCG state of ``new java.util.Random(seed)``: ``(seed XOR 0x5DEECE66D) mod 2⁴⁸``.

    :param seed: a Java ``long`` (any Python int; it is reduced to 64-bit two's complement first).
    :return: the 48-bit state.
    """
    return ((int(seed) & 0xFFFFFFFFFFFFFFFF) ^ 0x5DEECE66D) & ((1 << 48) - 1)


@njit(cache=True)
def _next_double(states: np.ndarray, i: int) -> float:
    """``nextDouble()`` of LCG ``i``: ``(next(26)·2²⁷ + next(27))·2⁻⁵³``; advances ``states[i]`` twice."""
    s = (states[i] * _MULTIPLIER + _ADDEND) & _MASK
    high = s >> _SHIFT_22
    s = (s * _MULTIPLIER + _ADDEND) & _MASK
    low = s >> _SHIFT_21
    states[i] = s
    return float((high << _SHIFT_27) + low) * _DOUBLE_UNIT


@njit(cache=True)
def java_next_doubles(states: np.ndarray, out: np.ndarray) -> None:
    """Fill ``out`` with ``nextDouble()`` values, row ``i`` from LCG ``i``.

    :param states: ``(B,)`` uint64 LCG states, advanced in place.
    :param out: ``(B, K)`` float64, written in place; row ``i`` gets K consecutive values of LCG ``i``.
    """
    for i in range(out.shape[0]):
        for j in range(out.shape[1]):
            out[i, j] = _next_double(states, i)


@njit(cache=True)
def java_standard_normals(states: np.ndarray, out: np.ndarray) -> None:
    """Fill ``out`` with the simulator's Box–Muller normals, row ``i`` from LCG ``i`` (§4.3 step 2).

    Each entry consumes ``x1`` then ``x2`` and is ``√(−2 ln x1)·cos(2π x2)``; ``x1 = 0`` (probability
    2⁻⁵³) gives ``+inf`` as in the original.

    :param states: ``(B,)`` uint64 LCG states, advanced by ``2·K`` draws each.
    :param out: ``(B, K)`` float64 (K = 6 for one control step), written in place.
    """
    for i in range(out.shape[0]):
        for j in range(out.shape[1]):
            x1 = _next_double(states, i)
            x2 = _next_double(states, i)
            if x1 == 0.0:
                out[i, j] = math.inf
            else:
                out[i, j] = math.sqrt(-2.0 * math.log(x1)) * math.cos(_TWO_PI * x2)


class JavaRandom:
    """A ``java.util.Random`` (the 48-bit LCG of §9.4) with the simulator's Box–Muller normal.

    :param seed: the Java seed; the state becomes :func:`java_scramble_seed` of it.
    """

    def __init__(self, seed: int) -> None:
        self._states = np.zeros(1, dtype=np.uint64)
        self.set_seed(seed)

    def set_seed(self, seed: int) -> None:
        """Re-seed, as ``Random.setSeed(seed)``.

        :param seed: the Java seed.
        """
        self._states[0] = np.uint64(java_scramble_seed(seed))

    @property
    def state(self) -> int:
        """The current 48-bit LCG state."""
        return int(self._states[0])

    def next_double(self) -> float:
        """``Random.nextDouble()``: a uniform double in [0, 1) with 53 random bits."""
        out = np.empty((1, 1), dtype=np.float64)
        java_next_doubles(self._states, out)
        return float(out[0, 0])

    def standard_normals(self, size: int) -> np.ndarray:
        """``size`` Box–Muller normals, ``x1`` before ``x2`` for each (§4.3 step 2).

        :param size: number of normals.
        :return: ``(size,)`` float64.
        """
        out = np.empty((1, size), dtype=np.float64)
        java_standard_normals(self._states, out)
        return out[0]

"""Wind models of the competition versions (``heli_competition.md`` §4.4).

* ``"none"``: no wind (RL-Library default, ``wind0 = wind1 = 0``).
* ``"static"`` (2008 / RL-Library): ``wind_NS = 5·w0``, ``wind_EW = 5·w1``, constant in time [SRC S1c, S2].
* ``"sinusoidal"`` (2009 = 2013/2014): per axis ``wind(t) = A·sin(Ω·t + Φ) + C`` with the time **truncated**
  to 10 ms, ``t = trunc(100·(n·0.1 + k·0.01))/100``, at sub-step ``k`` of control step ``n`` [SRC S1, JAR].

A model is stored as a kind code plus a ``(2, 4)`` coefficient array, rows (north, east), columns
``(A, Ω, Φ, C)``; the step kernel evaluates it with :func:`wind_at`. Wind enters only the horizontal drag
(§4.3 step 3.4).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

__all__ = [
    "WIND_KINDS",
    "WindMemo",
    "WindModel",
    "sinusoid_from_raw",
    "wind_at",
    "wind_at_cached",
    "wind_lookup",
    "wind_tick",
    "wind_time",
]

WIND_NONE = 0
WIND_STATIC = 1
WIND_SINUSOIDAL = 2
WIND_KINDS: dict[str, int] = {"none": WIND_NONE, "static": WIND_STATIC, "sinusoidal": WIND_SINUSOIDAL}
"""Kind name → code read by the kernel."""

# [SRC] §4.4: WIND_MAX = 5 (m/s scale of the raw parameters), WIND_MAXHZ = 10 (Hz scale).
WIND_MAX = 5.0
WIND_MAXHZ = 10.0
# [SRC] §4.3/§4.4: wind time uses the 0.1 s control period and the 0.01 s sub-step.
CONTROL_PERIOD = 0.1
SUBSTEP = 0.01

Sinusoid = tuple[float, float, float, float]


def sinusoid_from_raw(max_strength: float, hz: float, phase: float, center: float) -> Sinusoid:
    """Derive ``(A, Ω, Φ, C)`` of one axis from the four raw 2009 parameters, as the jar does (§4.4).

    ``HZ = 10·hz``, ``M = 5·max_strength``, ``C = 5·center``, ``A = M − C`` (replaced by ``M + C`` if ``A >
    5``, which never happens for raw values in [0, 1]; ``A`` may be negative), ``Ω = 2π·HZ``, and ``Φ =
    phase·(Ω/HZ)`` if ``HZ ≠ 0``, else 0 (the value a fresh Java object keeps).

    :param max_strength: raw ``maxStr``, nominally in [0, 1].
    :param hz: raw frequency, nominally in [0, 1] (1 ↔ 10 Hz).
    :param phase: raw phase, nominally in [0, 1] (1 ↔ 2π).
    :param center: raw centre, nominally in [0, 1].
    :return: ``(A [m/s], Ω [rad/s], Φ [rad], C [m/s])``.
    """
    freq = WIND_MAXHZ * hz
    strength = WIND_MAX * max_strength
    center_value = WIND_MAX * center
    amplitude = strength - center_value
    if amplitude > WIND_MAX:  # [SRC] §4.4: dead code for inputs in [0, 1], kept for fidelity.
        amplitude = strength + center_value
    omega = 2.0 * math.pi * freq
    phi = phase * (omega / freq) if freq != 0.0 else 0.0
    return (amplitude, omega, phi, center_value)


@njit(cache=True)
def wind_tick(n: int, k: int) -> int:
    """The truncated wind time of sub-step ``k`` of control step ``n`` in units of 10 ms (§4.4).

    ``trunc(100·(n·0.1 + k·0.01))``: integer truncation of the floating product, so a raw time of 0.2999…
    gives 29.

    :param n: control steps already taken in the episode (before the increment).
    :param k: sub-step index, 0..9.
    :return: the tick ``m``; the wind time is ``m / 100`` s.
    """
    t = n * CONTROL_PERIOD + k * SUBSTEP
    return int(100.0 * t)


@njit(cache=True)
def wind_time(n: int, k: int) -> float:
    """Truncated wind time ``trunc(100·(n·0.1 + k·0.01))/100`` [s] of sub-step ``k`` of step ``n`` (§4.4).

    :param n: control steps already taken in the episode (before the increment).
    :param k: sub-step index, 0..9.
    :return: the quantised time [s].
    """
    return float(wind_tick(n, k)) / 100.0


Coefficients = tuple[float, float, float, float, float, float, float, float]


@njit(cache=True)
def coefficient_tuple(coef: np.ndarray) -> Coefficients:
    """The ``(2, 4)`` coefficient array as a flat 8-tuple ``(A, Ω, Φ, C)`` north, then east."""
    return (coef[0, 0], coef[0, 1], coef[0, 2], coef[0, 3], coef[1, 0], coef[1, 1], coef[1, 2], coef[1, 3])


@njit(cache=True, inline="always")
def _sinusoid_pair(c: Coefficients, t: float) -> tuple[float, float]:
    """``A·sin(Ω·t + Φ) + C`` for both axes (§4.4)."""
    north = c[0] * math.sin(c[1] * t + c[2]) + c[3]
    east = c[4] * math.sin(c[5] * t + c[6]) + c[7]
    return (north, east)


@njit(cache=True, inline="always")
def _wind_direct(kind: int, c: Coefficients, n: int, k: int) -> tuple[float, float]:
    """:func:`wind_at` on the flat coefficient tuple."""
    if kind == WIND_SINUSOIDAL:
        return _sinusoid_pair(c, wind_time(n, k))
    if kind == WIND_STATIC:
        return (c[3], c[7])
    return (0.0, 0.0)


@njit(cache=True, inline="always")
def wind_lookup(
    kind: int, c: Coefficients, n: int, k: int, table: np.ndarray, slot: int
) -> tuple[float, float]:
    """The kernel's wind: :func:`wind_at` memoised per 10 ms tick in ``table[slot]`` (same bits).

    The sinusoidal wind depends on ``(n, k)`` only through the tick ``m`` of :func:`wind_tick`, so its two
    ``sin`` calls (with arguments up to ~3·10⁴ rad) are computed once per tick and task and then looked up;
    entries still NaN are computed and stored on first use.

    :param kind: wind kind code.
    :param c: coefficients as from :func:`coefficient_tuple`.
    :param n: control steps already taken.
    :param k: sub-step index.
    :param table: ``(T, M, 2)`` float64 memo, NaN where not yet computed.
    :param slot: this task's row of ``table``, or −1 for no memo.
    :return: ``(wind_NS, wind_EW)`` [m/s].
    """
    if kind != WIND_SINUSOIDAL or slot < 0:
        return _wind_direct(kind, c, n, k)
    m = wind_tick(n, k)
    if m < 0 or m >= table.shape[1]:
        return _sinusoid_pair(c, float(m) / 100.0)
    north = table[slot, m, 0]
    if north != north:  # NaN: not computed yet
        north, east = _sinusoid_pair(c, float(m) / 100.0)
        table[slot, m, 0] = north
        table[slot, m, 1] = east
        return (north, east)
    return (north, table[slot, m, 1])


@njit(cache=True)
def wind_at(kind: int, coef: np.ndarray, n: int, k: int) -> tuple[float, float]:
    """Wind (north, east) at sub-step ``k`` of control step ``n`` (§4.4).

    :param kind: ``WIND_NONE``, ``WIND_STATIC`` or ``WIND_SINUSOIDAL``.
    :param coef: ``(2, 4)`` array, rows (north, east), columns ``(A, Ω, Φ, C)``; ``"static"`` reads ``C``
        only.
    :param n: control steps already taken (before the increment).
    :param k: sub-step index, 0..9.
    :return: ``(wind_NS, wind_EW)`` [m/s].
    """
    return _wind_direct(kind, coefficient_tuple(coef), n, k)


@njit(cache=True)
def wind_at_cached(
    kind: int, coef: np.ndarray, n: int, k: int, table: np.ndarray, slot: int
) -> tuple[float, float]:
    """:func:`wind_lookup` with the coefficients as a ``(2, 4)`` array (for tests and callers in Python).

    :param kind: wind kind code.
    :param coef: ``(2, 4)`` coefficients.
    :param n: control steps already taken.
    :param k: sub-step index.
    :param table: ``(T, M, 2)`` float64 memo, NaN where not yet computed.
    :param slot: this task's row of ``table``, or −1 for no memo.
    :return: ``(wind_NS, wind_EW)`` [m/s].
    """
    return wind_lookup(kind, coefficient_tuple(coef), n, k, table, slot)


class WindMemo:
    """Memo tables of :func:`wind_lookup` for the sinusoidal tasks of a batch.

    Rows with the same wind share a slot; at most ``max_slots`` distinct sinusoidal winds get one (the others,
    and all non-sinusoidal rows, get −1 and are computed directly). A table holds ``10·max_steps + 10`` ticks
    (0.96 MB per task for 6000 steps).

    :param max_steps: episode length, which bounds the ticks worth storing.
    :param max_slots: the most distinct winds to memoise.
    """

    def __init__(self, max_steps: int, max_slots: int = 16) -> None:
        self.length = 10 * int(max_steps) + 10
        self.max_slots = int(max_slots)
        self.table = np.full((0, self.length, 2), np.nan)

    def assign(self, kinds: np.ndarray, coefs: np.ndarray, *, fill: bool = False) -> np.ndarray:
        """Build fresh tables for the given rows and return each row's slot.

        :param kinds: ``(B,)`` wind kind codes.
        :param coefs: ``(B, 2, 4)`` coefficients.
        :param fill: compute every entry now (about 10⁵ ``sin`` calls per task) instead of on first use; a
            filled memo is only read by the kernel, as the multi-threaded kernel requires.
        :return: ``(B,)`` int64 slots (−1: not memoised).
        """
        slots = np.full(len(kinds), -1, dtype=np.int64)
        seen: dict[bytes, int] = {}
        first_row: list[int] = []
        for row in range(len(kinds)):
            if int(kinds[row]) != WIND_SINUSOIDAL:
                continue
            key = np.ascontiguousarray(coefs[row], dtype=np.float64).tobytes()
            if key not in seen and len(seen) < self.max_slots:
                seen[key] = len(seen)
                first_row.append(row)
            slots[row] = seen.get(key, -1)
        self.table = np.full((len(seen), self.length, 2), np.nan)
        if fill:
            for slot, row in enumerate(first_row):
                _fill_memo(self.table, slot, np.ascontiguousarray(coefs[row], dtype=np.float64))
        return slots


@njit(cache=True)
def _fill_memo(table: np.ndarray, slot: int, coef: np.ndarray) -> None:
    """Compute every tick of ``table[slot]`` (the values :func:`wind_lookup` would store)."""
    c = coefficient_tuple(coef)
    for m in range(table.shape[1]):
        north, east = _sinusoid_pair(c, float(m) / 100.0)
        table[slot, m, 0] = north
        table[slot, m, 1] = east


@dataclass(frozen=True)
class WindModel:
    """A wind model: its kind and the ``(A, Ω, Φ, C)`` of each horizontal axis (§4.4).

    Build one with :meth:`none`, :meth:`static`, :meth:`from_2008` or :meth:`from_2009`.

    :param kind: ``"none"``, ``"static"`` or ``"sinusoidal"``.
    :param north: ``(A [m/s], Ω [rad/s], Φ [rad], C [m/s])`` of the north-south axis.
    :param east: the same for the east-west axis.
    """

    kind: str
    north: Sinusoid = (0.0, 0.0, 0.0, 0.0)
    east: Sinusoid = (0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if self.kind not in WIND_KINDS:
            raise ValueError(f"wind kind must be one of {sorted(WIND_KINDS)}, got {self.kind!r}")

    @classmethod
    def none(cls) -> WindModel:
        """No wind."""
        return cls("none")

    @classmethod
    def static(cls, wind_ns: float, wind_ew: float) -> WindModel:
        """Constant wind of the given strength.

        :param wind_ns: north-south wind [m/s].
        :param wind_ew: east-west wind [m/s].
        """
        return cls("static", (0.0, 0.0, 0.0, float(wind_ns)), (0.0, 0.0, 0.0, float(wind_ew)))

    @classmethod
    def from_2008(cls, w0: float, w1: float) -> WindModel:
        """The 2008 static wind ``(5·w0, 5·w1)`` (§4.4).

        :param w0: raw north-south parameter, nominally in [−1, 1].
        :param w1: raw east-west parameter, nominally in [−1, 1].
        """
        return cls.static(WIND_MAX * w0, WIND_MAX * w1)

    @classmethod
    def from_2009(cls, raw: Sequence[float]) -> WindModel:
        """The 2009 sinusoidal wind from its 8 raw parameters (§4.4, §7.1).

        :param raw: ``(maxStr, hz, phase, center)`` of the north-south axis, then the same four of the
            east-west axis, nominally in [0, 1].
        """
        values = [float(v) for v in raw]
        if len(values) != 8:
            raise ValueError(f"a 2009 wind needs 8 raw parameters, got {len(values)}")
        return cls("sinusoidal", sinusoid_from_raw(*values[:4]), sinusoid_from_raw(*values[4:]))

    @property
    def kind_code(self) -> int:
        """The kernel's code of :attr:`kind`."""
        return WIND_KINDS[self.kind]

    @property
    def coefficients(self) -> np.ndarray:
        """Coefficient array of shape ``(2, 4)``: rows (north, east), columns ``(A, Ω, Φ, C)``."""
        return np.array([self.north, self.east], dtype=np.float64)

    def at(self, n: int, k: int = 0) -> tuple[float, float]:
        """Wind (north, east) [m/s] at sub-step ``k`` of control step ``n``.

        :param n: control steps already taken in the episode.
        :param k: sub-step index, 0..9.
        """
        return wind_at(self.kind_code, self.coefficients, int(n), int(k))

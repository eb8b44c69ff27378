"""The competition's hand-coded weak baseline controller (``heli_competition.md`` §9.1).

A linear feedback on the (clipped) observation, identical in the 2008, 2009 and 2013 agent packages
[SRC S1e ``weak_baseline_controller.cpp``]::

    a0 = −0.0196·o4 − 0.0367·o1 − 0.7475·o9 + 0.02     aileron:    y error, v, qx, trim
    a1 = −0.0185·o3 − 0.0322·o0 + 0.7904·o10 + 0       elevator:   x error, u, qy, trim
    a2 = −0.1969·o11                                   rudder:     qz
    a3 = 0.0513·o5 + 0.1348·o2 + 0.23                  collective: z error, w, trim

Evaluated in float64 with the terms in the order written, it reproduces the action columns of the reference
trajectories exactly. Without noise and wind it hovers for the full 6000 steps (return −27.172593757, §9.2).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["WEAK_BASELINE_GAINS", "weak_baseline"]

WEAK_BASELINE_GAINS: dict[str, float] = {
    "y": 0.0196,
    "roll": 0.7475,
    "v": 0.0367,
    "x": 0.0185,
    "pitch": 0.7904,
    "u": 0.0322,
    "yaw": 0.1969,
    "z": 0.0513,
    "w": 0.1348,
    "aileron_trim": 0.02,
    "elevator_trim": 0.0,
    "collective_trim": 0.23,
}
"""Weights and trims of §9.1 (for reference; :func:`weak_baseline` uses the same literals)."""


def _weak_baseline_row(o: list[float]) -> list[float]:
    """The four formulas of §9.1 on one observation given as 12 Python floats (IEEE float64)."""
    return [
        -0.0196 * o[4] - 0.0367 * o[1] - 0.7475 * o[9] + 0.02,
        -0.0185 * o[3] - 0.0322 * o[0] + 0.7904 * o[10] + 0.0,
        -0.1969 * o[11],
        0.0513 * o[5] + 0.1348 * o[2] + 0.23,
    ]


def weak_baseline(obs: npt.ArrayLike) -> np.ndarray:
    """Action of the weak baseline controller for one observation or a batch (§9.1).

    The result is not clipped: the env clamps actions to [−1, 1] itself (near hover the baseline stays
    inside).

    :param obs: ``(12,)`` or ``(B, 12)`` observations of ``HeliCompetition-v0`` (body velocity, body position
        error, rates, quaternion vector part).
    :return: ``(4,)`` or ``(B, 4)`` float64 actions (aileron, elevator, rudder, collective).
    :raises ValueError: if the last axis is not 12 long or there are more than two axes.
    """
    o = np.asarray(obs, dtype=np.float64)
    if o.shape == (12,):
        # Scalar fast path: Python floats are IEEE doubles, so the values equal the batched path bit for bit.
        return np.array(_weak_baseline_row(o.tolist()), dtype=np.float64)
    if o.ndim != 2 or o.shape[1] != 12:
        raise ValueError(f"obs must have shape (12,) or (B, 12), got {o.shape}")
    out = np.empty((o.shape[0], 4), dtype=np.float64)
    out[:, 0] = -0.0196 * o[:, 4] - 0.0367 * o[:, 1] - 0.7475 * o[:, 9] + 0.02
    out[:, 1] = -0.0185 * o[:, 3] - 0.0322 * o[:, 0] + 0.7904 * o[:, 10] + 0.0
    out[:, 2] = -0.1969 * o[:, 11]
    out[:, 3] = 0.0513 * o[:, 5] + 0.1348 * o[:, 2] + 0.23
    return out

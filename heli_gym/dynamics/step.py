"""The physics of one control step, over a batch axis of ``B`` helicopters (``heli_competition.md`` §4.3).

The physics is a function of (state, action, pre-drawn ε, wind,
:class:`~heli_gym.dynamics.params.HeliParams`): the numpy and the Java noise sources share it (STYLE.md
guideline 12). It does not know the task: the reward of §6 (§4.3 step 5) is computed after it, from the
post-step state, by :func:`heli_gym.tasks.reward.write_rewards`. The entry points are the numba kernels
:func:`step_kernel` and :func:`step_kernel_parallel`, compiled from one source (:func:`_all_rows_kernel`),
which update the state arrays in place and write every per-step output of the physics into one
``(B, OUT_SIZE)`` array. What they read and update besides the action and that output is one
:class:`StepArrays`. The simulator :class:`~heli_gym.envs.simulator.HeliBatch` (behind the env, ``B = 1``,
and the vector env) is their one caller, so every path runs the same compiled code and agrees bit for bit.

Row layout of the output (columns): ``OUT_OBS`` observation (12); ``OUT_REWARD`` reward (1) and ``OUT_TERMS``
the five reward terms of :data:`heli_gym.tasks.reward.REWARD_TERMS`, both left to the task (the kernel does
not write them); ``OUT_WIND`` wind (north, east) at the last sub-step (2); ``OUT_STATE`` a copy of the
post-step state row (19, see :data:`heli_gym.dynamics.state.STATE_FIELDS`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from heli_gym.dynamics import params as prm
from heli_gym.dynamics.quaternion import (
    quat_from_rotation_vector,
    quat_mult,
    rotate_body_to_world,
    rotate_world_to_body,
)
from heli_gym.dynamics.state import S_NOISE, S_POS, S_QUAT, S_RATE, S_VEL, STATE_SIZE
from heli_gym.dynamics.wind import wind_lookup

__all__ = [
    "OUT_OBS",
    "OUT_REWARD",
    "OUT_SIZE",
    "OUT_STATE",
    "OUT_TERMS",
    "OUT_WIND",
    "StepArrays",
    "first_bad_row",
    "step_kernel",
    "step_kernel_parallel",
]

OUT_OBS = 0
OUT_REWARD = 12
OUT_TERMS = 13
OUT_WIND = 18
OUT_STATE = 20
OUT_SIZE = OUT_STATE + STATE_SIZE


class StepArrays(NamedTuple):
    """What the step kernels read and update for ``B`` helicopters, besides the action and the output rows.

    A simulator (:class:`~heli_gym.envs.simulator.HeliBatch`) builds it once from its own arrays, which the
    kernels then update in place, and builds it again when one of them is replaced (a new task's wind memo).
    The kernels take it, or its plain tuple ``tuple(arrays)``: they name the fields again inside
    (``StepArrays(*fields)``). Numba's dispatcher types a plain tuple faster than a named one, and separate
    arrays faster still, so the simulator's fused step from Python takes the fields one by one
    (:func:`~heli_gym.envs.simulator.step_and_reward`).

    :param values: ``(B, 19)`` float64 state (:class:`~heli_gym.dynamics.state.HeliState` ``.values``),
        updated.
    :param n: ``(B,)`` int64 steps taken, incremented.
    :param crashed: ``(B,)`` bool sticky crash flags, updated.
    :param eps: ``(B, 6)`` float64 standard-normal draws of this step (zeros for noise off), filled by the
        caller before each step.
    :param wind_kind: ``(B,)`` int64 wind kind codes (:data:`heli_gym.dynamics.wind.WIND_KINDS`).
    :param wind_coef: ``(B, 2, 4)`` float64 wind coefficients ``(A, Ω, Φ, C)`` per axis.
    :param wind_table: ``(T, M, 2)`` float64 memo of the sinusoidal winds
        (:class:`~heli_gym.dynamics.wind.WindMemo`), filled in place by the serial kernel; ``T = 0`` for none.
    :param wind_slot: ``(B,)`` int64 row of ``wind_table`` for each helicopter, −1 for none.
    :param params: ``(P,)`` float64 packed parameters (:func:`~heli_gym.dynamics.params.params_vector`).
    :param check_altitude: also crash on |D| > 20 (off in the competition).
    :param clip_obs: clip the observation (on in the competition).
    """

    values: np.ndarray
    n: np.ndarray
    crashed: np.ndarray
    eps: np.ndarray
    wind_kind: np.ndarray
    wind_coef: np.ndarray
    wind_table: np.ndarray
    wind_slot: np.ndarray
    params: np.ndarray
    check_altitude: bool
    clip_obs: bool


@njit(cache=True)
def _clamp(value: float) -> float:
    """Clamp to [−1, 1] as the source does: ``if a > 1: a = 1; if a < −1: a = −1`` (§3)."""
    if value > 1.0:
        return 1.0
    if value < -1.0:
        return -1.0
    return value


@njit(cache=True)
def _clip(value: float, bound: float) -> float:
    """Clamp an observation entry to ±bound (§2.2 ``enforceObservationConstraints``)."""
    if value > bound:
        return bound
    if value < -bound:
        return -bound
    return value


@njit(cache=True)
def _crash_test(
    vel: tuple[float, float, float],
    pos: tuple[float, float, float],
    rates: tuple[float, float, float],
    qw: float,
    limits: tuple[float, float, float, float],
    check_altitude: bool,
) -> bool:
    """Crash conditions of one sub-step (§4.3 step 3.8).

    [SRC] §4.3/§12.6: the source tests |E| twice and never |D|; that bug is the competition behaviour.
    ``check_altitude`` adds the missing |D| test (Koppejan-style limits). Velocities are tested in the world
    frame, rates in the body frame. ``limits`` is ``(max_pos, max_vel, max_rate, min_qw)``.
    """
    max_pos, max_vel, max_rate, min_qw = limits
    crashed = abs(pos[0]) > max_pos or abs(pos[1]) > max_pos or abs(pos[1]) > max_pos
    if check_altitude:
        crashed = crashed or abs(pos[2]) > max_pos
    crashed = crashed or abs(vel[0]) > max_vel or abs(vel[1]) > max_vel or abs(vel[2]) > max_vel
    crashed = crashed or abs(rates[0]) > max_rate or abs(rates[1]) > max_rate or abs(rates[2]) > max_rate
    return crashed or abs(qw) < min_qw


@njit(cache=True, inline="always")
def _update_noise(values: np.ndarray, b: int, eps: np.ndarray, p: np.ndarray) -> None:
    """AR(1) disturbance update of helicopter ``b``, once per control step (§4.3 step 2).

    ``noise_i ← 0.8·noise_i + (0.3999999999999999·ε_i)·σ_i``: Java folds (1 − 0.8)·2.0 to that double and
    multiplies in this order [SRC, JAR].

    :param values: ``(B, 19)`` float64 states, row ``b`` updated.
    :param b: the helicopter.
    :param eps: ``(B, 6)`` float64 standard-normal draws.
    :param p: ``(P,)`` float64 packed parameters.
    """
    memory = p[prm.PRM_NOISE_MEMORY]
    gain = p[prm.PRM_NOISE_GAIN]
    for i in range(6):
        values[b, S_NOISE + i] = (
            memory * values[b, S_NOISE + i] + (gain * eps[b, i]) * p[prm.PRM_NOISE_STD + i]
        )


@njit(cache=True, inline="always")
def _step_row(arrays: StepArrays, action: np.ndarray, out: np.ndarray, b: int) -> None:
    """One control step of helicopter ``b`` (§4.3), in place; see :func:`step_kernel`.

    :param arrays: the batch's :class:`StepArrays`; row ``b`` of its state is updated.
    :param action: ``(B, 4)`` float64 finite actions.
    :param out: ``(B, OUT_SIZE)`` float64 output rows; row ``b`` is written.
    :param b: the helicopter.
    """
    # Written arrays as locals: numba's parfors drop a store into a field of a tuple (``arrays.n[b] = ...``).
    values, n, crashed, p = arrays.values, arrays.n, arrays.crashed, arrays.params
    dt = p[prm.PRM_DT]
    # §4.3 step 1: clamp the action to [-1, 1]^4 (nothing is rejected or rescaled).
    a0 = _clamp(action[b, 0])
    a1 = _clamp(action[b, 1])
    a2 = _clamp(action[b, 2])
    a3 = _clamp(action[b, 3])
    # §4.3 step 2: AR(1) noise, updated once and held over the 10 sub-steps.
    _update_noise(values, b, arrays.eps, p)
    n0 = values[b, S_NOISE + 0]
    n1 = values[b, S_NOISE + 1]
    n2 = values[b, S_NOISE + 2]
    n3 = values[b, S_NOISE + 3]
    n4 = values[b, S_NOISE + 4]
    n5 = values[b, S_NOISE + 5]
    vel = (values[b, S_VEL], values[b, S_VEL + 1], values[b, S_VEL + 2])
    pos = (values[b, S_POS], values[b, S_POS + 1], values[b, S_POS + 2])
    rp, rq, rr = values[b, S_RATE], values[b, S_RATE + 1], values[b, S_RATE + 2]
    quat = (values[b, S_QUAT], values[b, S_QUAT + 1], values[b, S_QUAT + 2], values[b, S_QUAT + 3])
    crash = crashed[b]
    step_index = n[b]
    # Everything the sub-steps read, as scalars: no array views inside the loop.
    kind, slot = arrays.wind_kind[b], arrays.wind_slot[b]
    wind_coef, wind_table = arrays.wind_coef, arrays.wind_table
    coef = (
        wind_coef[b, 0, 0], wind_coef[b, 0, 1], wind_coef[b, 0, 2], wind_coef[b, 0, 3],
        wind_coef[b, 1, 0], wind_coef[b, 1, 1], wind_coef[b, 1, 2], wind_coef[b, 1, 3],
    )  # fmt: skip
    limits = (p[prm.PRM_MAX_POS], p[prm.PRM_MAX_VEL], p[prm.PRM_MAX_RATE], p[prm.PRM_MIN_QW])
    drag_u, drag_v, drag_w = p[prm.PRM_DRAG_U], p[prm.PRM_DRAG_V], p[prm.PRM_DRAG_W]
    drag_p, drag_q, drag_r = p[prm.PRM_DRAG_P], p[prm.PRM_DRAG_Q], p[prm.PRM_DRAG_R]
    gain_p, gain_q, gain_r, gain_w = (
        p[prm.PRM_GAIN_P],
        p[prm.PRM_GAIN_Q],
        p[prm.PRM_GAIN_R],
        p[prm.PRM_GAIN_W],
    )
    tail_side, gravity = p[prm.PRM_TAIL_SIDE], p[prm.PRM_GRAVITY]
    wind_ns = 0.0
    wind_ew = 0.0
    # §4.3 step 3: 10 Euler sub-steps of dt = 0.01 s, in the exact order of the source.
    for k in range(int(p[prm.PRM_SUBSTEPS])):
        # 3.1: wind at the truncated time of this sub-step (§4.4).
        wind_ns, wind_ew = wind_lookup(kind, coef, step_index, k, wind_table, slot)
        # 3.2: position from the old velocity.
        pos = (pos[0] + dt * vel[0], pos[1] + dt * vel[1], pos[2] + dt * vel[2])
        # 3.3: body velocity and body wind.
        uvw = rotate_world_to_body(quat, vel)
        wind_body = rotate_world_to_body(quat, (wind_ns, wind_ew, 0.0))
        # 3.4: body specific force; wind enters only the horizontal drag, none on w.
        f_u = -drag_u * (uvw[0] + wind_body[0]) + n0
        f_v = -drag_v * (uvw[1] + wind_body[1]) + tail_side + n1
        f_w = -drag_w * uvw[2] + gain_w * a3 + n2
        # 3.5: world acceleration plus gravity on the down axis.
        acc = rotate_body_to_world(quat, (f_u, f_v, f_w))
        vel = (
            vel[0] + dt * (acc[0] + 0.0),
            vel[1] + dt * (acc[1] + 0.0),
            vel[2] + dt * (acc[2] + gravity),
        )
        # 3.6: attitude from the old rates, right-multiplied body increment; never renormalised (§2.1).
        quat = quat_mult(quat, quat_from_rotation_vector((rp * dt, rq * dt, rr * dt)))
        # 3.7: angular accelerations, then the rates.
        dp = -drag_p * rp + gain_p * a0 + n3
        dq = -drag_q * rq + gain_q * a1 + n4
        dr = -drag_r * rr + gain_r * a2 + n5
        rp = rp + dt * dp
        rq = rq + dt * dq
        rr = rr + dt * dr
        # 3.8: sticky crash test inside every sub-step; integration goes on to the end of the 10 sub-steps.
        crash = _crash_test(vel, pos, (rp, rq, rr), quat[3], limits, arrays.check_altitude) or crash
    # §4.3 step 4: count the step (the episode length N_MAX and the reward of step 5 are the task's).
    n[b] = step_index + 1
    crashed[b] = crash
    # §2.2: observation = body velocity, body position error, rates, quaternion vector part; clipped.
    body_vel = rotate_world_to_body(quat, vel)
    body_pos = rotate_world_to_body(quat, pos)
    obs = (body_vel[0], body_vel[1], body_vel[2], body_pos[0], body_pos[1], body_pos[2], rp, rq, rr)
    for i in range(9):
        out[b, OUT_OBS + i] = obs[i]
    for i in range(3):
        out[b, OUT_OBS + 9 + i] = quat[i]
    if arrays.clip_obs:
        for i in range(12):
            bound = p[prm.PRM_MAX_VEL + i // 3] if i < 9 else p[prm.PRM_MAX_QUAT]
            out[b, OUT_OBS + i] = _clip(out[b, OUT_OBS + i], bound)
    out[b, OUT_WIND] = wind_ns
    out[b, OUT_WIND + 1] = wind_ew
    # Write the state back, and a copy of it into the output row.
    for i in range(3):
        values[b, S_VEL + i] = vel[i]
        values[b, S_POS + i] = pos[i]
    values[b, S_RATE] = rp
    values[b, S_RATE + 1] = rq
    values[b, S_RATE + 2] = rr
    for i in range(4):
        values[b, S_QUAT + i] = quat[i]
    for i in range(STATE_SIZE):
        out[b, OUT_STATE + i] = values[b, i]


@njit(cache=True)
def first_bad_row(action: np.ndarray) -> int:
    """Index of the first row of ``action`` with a NaN or infinite entry, or −1.

    :param action: ``(B, 4)`` float64 actions.
    :return: the row, or −1 if every entry is finite.
    """
    for b in range(action.shape[0]):
        for j in range(action.shape[1]):
            if not np.isfinite(action[b, j]):
                return b
    return -1


def _all_rows_kernel(name: str, doc: str) -> Callable[[tuple, np.ndarray, np.ndarray], int]:
    """The step of every row, as a Python function named ``name``: the one source of both kernels.

    Its rows loop is numba's ``prange``, which is ``range`` where numba compiles without ``parallel=True``.
    Each kernel gets a function of its own name because numba's disk cache keys its entries by the function's
    name and source, not by the compile options: one function compiled twice would load the serial and the
    threaded machine code from the same cache entry.

    :param name: the kernel's name (its ``__name__`` and ``__qualname__``).
    :param doc: its docstring.
    :return: the uncompiled kernel.
    """

    def kernel(fields: tuple, action: np.ndarray, out: np.ndarray) -> int:
        arrays = StepArrays(*fields)
        bad = first_bad_row(action)
        if bad >= 0:
            return bad
        for b in prange(arrays.values.shape[0]):
            _step_row(arrays, action, out, b)
        return -1

    kernel.__name__ = kernel.__qualname__ = name
    kernel.__doc__ = doc
    return kernel


step_kernel = njit(cache=True, inline="always")(
    _all_rows_kernel(
        "step_kernel",
        """Advance ``B`` helicopters by one control step of the physics (§4.3 steps 1–4), in place.

    The reward columns of ``out`` are not written (§4.3 step 5 is the task's:
    :func:`heli_gym.tasks.reward.write_rewards`). Nothing is changed if an action entry is NaN or infinite:
    the kernel then returns the index of the first such row (the caller raises). Otherwise every row is
    stepped and −1 is returned. Inlined into the simulator's fused step
    (:func:`heli_gym.envs.simulator.step_and_reward`).

    :param fields: the batch's :class:`StepArrays`, or its plain tuple (faster to call from Python); its state
        arrays are updated and its wind memo may be filled.
    :param action: ``(B, 4)`` float64 actions (aileron, elevator, rudder, collective); clamped to [−1, 1]
        internally, the array itself is not modified.
    :param out: ``(B, OUT_SIZE)`` float64, written: observation, wind, state copy (the reward columns are left
        as they are).
    :return: −1, or the first row whose action is not finite.
    """,
    )
)

step_kernel_parallel = njit(cache=True, parallel=True)(
    _all_rows_kernel(
        "step_kernel_parallel",
        """:func:`step_kernel` with the rows spread over numba's threads (the same source, the same bits).

    Rows are independent, so the result does not depend on the number of threads. The wind memo must be
    filled beforehand (:meth:`~heli_gym.dynamics.wind.WindMemo.assign` with ``fill=True``), so that the
    threads only read it. Worth it for large ``B`` only (thread start-up costs some microseconds).

    :param fields: the batch's :class:`StepArrays`, or its plain tuple; its state arrays are updated.
    :param action: ``(B, 4)`` float64 actions, clamped to [−1, 1] internally.
    :param out: ``(B, OUT_SIZE)`` float64, written as by :func:`step_kernel`.
    :return: −1, or the first row whose action is not finite (then nothing is changed).
    """,
    )
)

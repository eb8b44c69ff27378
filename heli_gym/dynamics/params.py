"""Physical constants of the RL-Competition helicopter simulator.

Every value comes from ``spec/heli_competition.md`` §4.1 (read in the competition's ``HelicopterState.java``
and confirmed in the bytecode of the distributed jar: tags [SRC] and [JAR]). The same constants hold for the
2008, 2009 and 2013/2014 versions (§1); only the wind differs (:mod:`heli_gym.dynamics.wind`).

The numba kernels cannot read a dataclass, so :func:`params_vector` packs a :class:`HeliParams` into a float64
vector whose positions are the ``PRM_*`` constants of this module.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

__all__ = [
    "DEFAULT_PARAMS",
    "HeliParams",
    "params_vector",
]


@dataclass(frozen=True)
class HeliParams:
    """Constants of the helicopter model (``heli_competition.md`` §4.1), with units.

    The defaults are the competition's values; change them only to build a research variant (a changed
    model is not the competition simulator). Signs follow the source: drags are positive numbers applied
    with a minus sign; a gain multiplies an action component in [-1, 1].

    :param drag_u: forward drag coefficient Du [1/s] [SRC].
    :param drag_v: lateral drag coefficient Dv [1/s] [SRC].
    :param drag_w: vertical drag coefficient Dw [1/s] [SRC].
    :param drag_p: roll-rate damping Dp [1/s] [SRC].
    :param drag_q: pitch-rate damping Dq [1/s] [SRC].
    :param drag_r: yaw-rate damping Dr [1/s] [SRC].
    :param gain_p: aileron (a0) to roll acceleration Kp [rad/s²] [SRC].
    :param gain_q: elevator (a1) to pitch acceleration Kq [rad/s²] [SRC].
    :param gain_r: rudder (a2) to yaw acceleration Kr [rad/s²] [SRC].
    :param gain_w: collective (a3) to body-down acceleration Kw [m/s²]; negative, so a3 > 0 lifts [SRC].
    :param tail_side_force: tail-rotor side thrust along body y [m/s²] [SRC].
    :param gravity: gravity, added to the world-down velocity [m/s²] [SRC].
    :param noise_std: standard deviations σ of the six disturbance channels (u, v, w in m/s², p, q, r in
        rad/s²) [SRC].
    :param noise_multiplier: multiplier of the AR(1) innovation (2.0) [SRC].
    :param noise_memory: AR(1) coefficient of the disturbance (0.8) [SRC].
    :param max_vel: crash limit and clip bound of every velocity component [m/s] [SRC].
    :param max_pos: crash limit (north, east) and clip bound of the position [m] [SRC].
    :param max_rate: crash limit and clip bound of the body rates [rad/s]; 2·3.1415·2 = 12.566, not 4π [SRC].
    :param max_quat: clip bound of the observed quaternion vector part [-] [SRC].
    :param min_qw: crash when |qw| drops below cos 15° [-] [SRC].
    :param dt: Euler sub-step [s] [SRC].
    :param substeps: Euler sub-steps per control step (10, so the control period is 0.1 s) [SRC].
    """

    drag_u: float = 0.18
    drag_v: float = 0.43
    drag_w: float = 0.49
    drag_p: float = 12.78
    drag_q: float = 10.12
    drag_r: float = 8.16
    gain_p: float = 33.04
    gain_q: float = -33.32
    gain_r: float = 70.54
    gain_w: float = -42.15
    tail_side_force: float = -0.54
    gravity: float = 9.81
    noise_std: tuple[float, float, float, float, float, float] = (
        0.1941,
        0.2975,
        0.6058,
        0.1508,
        0.2492,
        0.0734,
    )
    noise_multiplier: float = 2.0
    noise_memory: float = 0.8
    max_vel: float = 5.0
    max_pos: float = 20.0
    # [SRC] §4.1: written 2 * 3.1415 * 2 in the source; the doublings are exact, so this is the double 12.566.
    max_rate: float = 2.0 * 3.1415 * 2.0
    max_quat: float = 1.0
    # [SRC] §4.1: cos(15°) = 0.96592582628906830.
    min_qw: float = 0.9659258262890683
    dt: float = 0.01
    substeps: int = 10

    @property
    def noise_gain(self) -> float:
        """Innovation factor (1 − memory)·multiplier of the AR(1) update.

        For the defaults Java folds it to the double 0.3999999999999999 (§4.3 step 2); this property
        reproduces that value by evaluating the same expression in float64.
        """
        return (1.0 - self.noise_memory) * self.noise_multiplier

    @property
    def control_period(self) -> float:
        """Length of one control step, ``substeps · dt`` [s] (0.1 s)."""
        return self.substeps * self.dt

    @property
    def crash_penalty_per_step(self) -> float:
        """P of the crash penalty −P·(N_MAX − n) (§6).

        ``P = 3·max_pos² + 3·max_rate² + 3·max_vel² + (1 − min_qw²)``, the largest value the quadratic cost
        of one step can take inside the limits. For the defaults it is 1748.780055298108 to 16 digits.
        """
        return (
            3.0 * self.max_pos * self.max_pos
            + 3.0 * self.max_rate * self.max_rate
            + 3.0 * self.max_vel * self.max_vel
            + (1.0 - self.min_qw * self.min_qw)
        )

    @property
    def observation_bounds(self) -> np.ndarray:
        """Clip bounds H of the 12 observation entries (§2.2), shape ``(12,)``."""
        return np.array(
            [self.max_vel] * 3 + [self.max_pos] * 3 + [self.max_rate] * 3 + [self.max_quat] * 3,
            dtype=np.float64,
        )


DEFAULT_PARAMS = HeliParams()
"""The competition's constants (§4.1)."""

# Positions inside the packed parameter vector read by the numba kernels (see :func:`params_vector`).
PRM_DRAG_U = 0
PRM_DRAG_V = 1
PRM_DRAG_W = 2
PRM_DRAG_P = 3
PRM_DRAG_Q = 4
PRM_DRAG_R = 5
PRM_GAIN_P = 6
PRM_GAIN_Q = 7
PRM_GAIN_R = 8
PRM_GAIN_W = 9
PRM_TAIL_SIDE = 10
PRM_GRAVITY = 11
PRM_NOISE_STD = 12  # six entries, 12..17
PRM_NOISE_MEMORY = 18
PRM_NOISE_GAIN = 19
PRM_MAX_VEL = 20
PRM_MAX_POS = 21
PRM_MAX_RATE = 22
PRM_MAX_QUAT = 23
PRM_MIN_QW = 24
PRM_DT = 25
PRM_SUBSTEPS = 26
PRM_CONTROL_PERIOD = 27
PRM_PENALTY = 28
PRM_SIZE = 29


@functools.lru_cache(maxsize=32)
def params_vector(params: HeliParams = DEFAULT_PARAMS) -> np.ndarray:
    """Pack ``params`` into the read-only float64 vector the numba kernels read.

    :param params: the model constants.
    :return: vector of shape ``(PRM_SIZE,)``; position ``PRM_X`` holds field ``x``. Cached per ``params``.
    """
    vec = np.empty(PRM_SIZE, dtype=np.float64)
    vec[PRM_DRAG_U] = params.drag_u
    vec[PRM_DRAG_V] = params.drag_v
    vec[PRM_DRAG_W] = params.drag_w
    vec[PRM_DRAG_P] = params.drag_p
    vec[PRM_DRAG_Q] = params.drag_q
    vec[PRM_DRAG_R] = params.drag_r
    vec[PRM_GAIN_P] = params.gain_p
    vec[PRM_GAIN_Q] = params.gain_q
    vec[PRM_GAIN_R] = params.gain_r
    vec[PRM_GAIN_W] = params.gain_w
    vec[PRM_TAIL_SIDE] = params.tail_side_force
    vec[PRM_GRAVITY] = params.gravity
    vec[PRM_NOISE_STD : PRM_NOISE_STD + 6] = params.noise_std
    vec[PRM_NOISE_MEMORY] = params.noise_memory
    vec[PRM_NOISE_GAIN] = params.noise_gain
    vec[PRM_MAX_VEL] = params.max_vel
    vec[PRM_MAX_POS] = params.max_pos
    vec[PRM_MAX_RATE] = params.max_rate
    vec[PRM_MAX_QUAT] = params.max_quat
    vec[PRM_MIN_QW] = params.min_qw
    vec[PRM_DT] = params.dt
    vec[PRM_SUBSTEPS] = params.substeps
    vec[PRM_CONTROL_PERIOD] = params.control_period
    vec[PRM_PENALTY] = params.crash_penalty_per_step
    vec.setflags(write=False)
    return vec

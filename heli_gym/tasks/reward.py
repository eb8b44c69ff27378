"""Reward of the competition (``heli_competition.md`` §6).

* Non-terminal step: ``r = −(vN² + vE² + vD² + N² + E² + D² + p² + q² + r² + qx² + qy² + qz²)`` on the
  **world-frame, unclipped** velocity and position, the body rates and the quaternion vector part, summed in
  that order; no weights, qw not included [SRC S1 ``Helicopter.getReward``; JAR; RUN].
* Terminal step (crash, or the time limit): ``r = −P·(N_MAX − n)`` with ``n`` the step count after the
  increment and ``P = 3·20² + 3·12.566² + 3·5² + (1 − cos²15°) ≈ 1748.780055298108``. The final step of a
  successful episode therefore yields 0, not the quadratic cost; so does a crash at the last step.

The reward is the task's, not the physics': :func:`write_rewards` computes it after the physics step
(:func:`heli_gym.dynamics.step.step_kernel`), from the post-step state, into the reward columns of the step
output rows; the simulator's :func:`~heli_gym.envs.simulator.finish_step` runs it after the physics.

The reward splits into named terms (reported in ``info`` like Gymnasium's MuJoCo v5 envs):
:data:`REWARD_TERMS`. On a non-terminal step the four quadratic terms sum to the reward (up to the rounding of
the regrouped sum) and ``reward_crash`` is 0; on a terminal step the quadratic terms are 0 and
``reward_crash`` is the reward.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from heli_gym import FULL_FLIGHT_STEPS
from heli_gym.dynamics.params import DEFAULT_PARAMS, HeliParams
from heli_gym.dynamics.state import S_POS, S_QUAT, S_RATE, S_VEL
from heli_gym.dynamics.step import OUT_REWARD, OUT_TERMS

__all__ = [
    "REWARD_TERMS",
    "crash_penalty",
    "quadratic_reward",
    "reward_from_state",
    "write_rewards",
]

REWARD_TERMS: tuple[str, ...] = (
    "reward_velocity",
    "reward_position",
    "reward_rate",
    "reward_attitude",
    "reward_crash",
)
"""Names of the reward terms, in the order :func:`write_rewards` writes them."""


@njit(cache=True)
def quadratic_reward(
    vel: tuple[float, float, float],
    pos: tuple[float, float, float],
    rates: tuple[float, float, float],
    quat: tuple[float, float, float, float],
) -> tuple[float, float, float, float, float]:
    """Quadratic reward of a non-terminal step and its four terms (§6).

    :param vel: world velocity (vN, vE, vD) [m/s].
    :param pos: world position (N, E, D) [m].
    :param rates: body rates (p, q, r) [rad/s].
    :param quat: quaternion (x, y, z, w); ``w`` is not used.
    :return: ``(reward, velocity term, position term, rate term, attitude term)``; the reward is the
        left-to-right sum of the twelve squares, negated.
    """
    v0 = vel[0] * vel[0]
    v1 = vel[1] * vel[1]
    v2 = vel[2] * vel[2]
    p0 = pos[0] * pos[0]
    p1 = pos[1] * pos[1]
    p2 = pos[2] * pos[2]
    w0 = rates[0] * rates[0]
    w1 = rates[1] * rates[1]
    w2 = rates[2] * rates[2]
    q0 = quat[0] * quat[0]
    q1 = quat[1] * quat[1]
    q2 = quat[2] * quat[2]
    total = v0 + v1 + v2 + p0 + p1 + p2 + w0 + w1 + w2 + q0 + q1 + q2
    return (-total, -(v0 + v1 + v2), -(p0 + p1 + p2), -(w0 + w1 + w2), -(q0 + q1 + q2))


@njit(cache=True)
def crash_penalty(n: int, max_steps: int, penalty_per_step: float) -> float:
    """Reward of a terminal step, ``−P·(N_MAX − n)`` (§6).

    :param n: control steps taken, after the increment.
    :param max_steps: episode length N_MAX (6000 in the competition).
    :param penalty_per_step: P.
    :return: the penalty; ``0.0`` (not ``-0.0``) when ``n == max_steps``.
    """
    return -(penalty_per_step * float(max_steps - n)) + 0.0


@njit(cache=True, inline="always")
def write_rewards(
    values: np.ndarray,
    n: np.ndarray,
    crashed: np.ndarray,
    max_steps: int,
    penalty_per_step: float,
    out: np.ndarray,
) -> None:
    """Reward of §6 (§4.3 step 5) of every helicopter after its physics step, into its step output row.

    A step is terminal if the helicopter crashed or reached ``max_steps``; it pays ``−P·(N_MAX − n)`` (so the
    last step of a successful episode pays 0), any other step the quadratic reward of the unclipped world
    state.

    :param values: ``(B, 19)`` post-step states (:class:`~heli_gym.dynamics.state.HeliState` ``.values``).
    :param n: ``(B,)`` int64 control steps taken, after the increment.
    :param crashed: ``(B,)`` bool sticky crash flags after the step.
    :param max_steps: episode length N_MAX.
    :param penalty_per_step: P (:attr:`~heli_gym.dynamics.params.HeliParams.crash_penalty_per_step`).
    :param out: ``(B, OUT_SIZE)`` step output rows (:mod:`heli_gym.dynamics.step`); written: column
        ``OUT_REWARD`` and the five ``OUT_TERMS`` columns named by :data:`REWARD_TERMS`.
    """
    for b in range(values.shape[0]):
        step_index = n[b]
        if crashed[b] or step_index >= max_steps:
            penalty = crash_penalty(step_index, max_steps, penalty_per_step)
            out[b, OUT_REWARD] = penalty
            for i in range(4):
                out[b, OUT_TERMS + i] = 0.0
            out[b, OUT_TERMS + 4] = penalty
        else:
            terms = quadratic_reward(
                (values[b, S_VEL], values[b, S_VEL + 1], values[b, S_VEL + 2]),
                (values[b, S_POS], values[b, S_POS + 1], values[b, S_POS + 2]),
                (values[b, S_RATE], values[b, S_RATE + 1], values[b, S_RATE + 2]),
                (values[b, S_QUAT], values[b, S_QUAT + 1], values[b, S_QUAT + 2], values[b, S_QUAT + 3]),
            )
            out[b, OUT_REWARD] = terms[0]
            for i in range(4):
                out[b, OUT_TERMS + i] = terms[i + 1]
            out[b, OUT_TERMS + 4] = 0.0


def reward_from_state(
    world_vel: np.ndarray,
    world_pos: np.ndarray,
    rates: np.ndarray,
    quat: np.ndarray,
    terminal: np.ndarray | bool,
    n: np.ndarray | int,
    *,
    max_steps: int = FULL_FLIGHT_STEPS,
    params: HeliParams = DEFAULT_PARAMS,
) -> np.ndarray:
    """Reward of §6 for a batch of post-step states, in numpy (equal to :func:`write_rewards` bit for bit).

    :param world_vel: ``(..., 3)`` world velocity [m/s].
    :param world_pos: ``(..., 3)`` world position [m].
    :param rates: ``(..., 3)`` body rates [rad/s].
    :param quat: ``(..., 4)`` quaternion (x, y, z, w).
    :param terminal: ``(...)`` terminal flag after the step (crash, or ``n == max_steps``).
    :param n: ``(...)`` control steps taken, after the increment.
    :param max_steps: episode length N_MAX.
    :param params: model constants (they give P).
    :return: ``(...)`` float64 rewards.
    """
    parts = [np.asarray(world_vel, dtype=np.float64), np.asarray(world_pos, dtype=np.float64)]
    parts += [np.asarray(rates, dtype=np.float64), np.asarray(quat, dtype=np.float64)[..., :3]]
    total = np.zeros(np.broadcast_shapes(*(p.shape[:-1] for p in parts)), dtype=np.float64)
    for part in parts:
        for i in range(3):
            total = total + part[..., i] * part[..., i]
    remaining = (max_steps - np.asarray(n, dtype=np.int64)).astype(np.float64)
    penalty = -(params.crash_penalty_per_step * remaining) + 0.0
    return np.where(np.asarray(terminal, dtype=bool), penalty, -total)

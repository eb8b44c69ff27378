"""Quaternion algebra of the simulator (``heli_competition.md`` §4.2).

Quaternions are tuples ``(x, y, z, w)`` with the scalar **last**, vectors are tuples ``(x, y, z)``. The
functions are numba-compiled scalar kernels (no fastmath, so every operation rounds as in IEEE float64):
they are the building blocks of the batched step kernel in :mod:`heli_gym.dynamics.step`, and they can be
called from plain Python with tuples of floats as well.

The operation order inside every formula follows §4.2, so that results agree with the Java simulator to the
last bits that ``sin``/``cos``/``sqrt`` allow.
"""

from __future__ import annotations

import math

from numba import njit

__all__ = [
    "quat_conj",
    "quat_from_rotation_vector",
    "quat_mult",
    "rotate_body_to_world",
    "rotate_world_to_body",
]

Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]

# [SRC] §4.2: below this rotation angle [rad] the vector part is phi / 2 (small-angle branch).
SMALL_ANGLE = 1e-4


@njit(cache=True)
def quat_mult(a: Quat, b: Quat) -> Quat:
    """Hamilton product ``a ∘ b`` (§4.2).

    Mathematically: vector part ``a_w·b_v + b_w·a_v + a_v × b_v``, scalar part ``a_w·b_w − a_v·b_v``. The
    terms are summed left to right in the expanded component order below; that order reproduces both reference
    trajectories of the jar bit for bit (the vector-form grouping differs in the last bits).

    :param a: left factor ``(x, y, z, w)``.
    :param b: right factor ``(x, y, z, w)``.
    :return: the product ``(x, y, z, w)``.
    """
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    w = aw * bw - ax * bx - ay * by - az * bz
    return (x, y, z, w)


@njit(cache=True)
def quat_conj(q: Quat) -> Quat:
    """Conjugate: the vector part negated (§4.2).

    :param q: quaternion ``(x, y, z, w)``.
    :return: ``(−x, −y, −z, w)``.
    """
    return (-q[0], -q[1], -q[2], q[3])


@njit(cache=True)
def _rotate(q: Quat, v: Vec3) -> Vec3:
    """Vector part of ``q ∘ (v, 0) ∘ conj(q)``."""
    qv = quat_mult(q, (v[0], v[1], v[2], 0.0))
    r = quat_mult(qv, quat_conj(q))
    return (r[0], r[1], r[2])


@njit(cache=True)
def rotate_body_to_world(q: Quat, v: Vec3) -> Vec3:
    """Rotate a body-frame vector into the world (NED) frame: ``R(q)·v`` (§4.2).

    :param q: body→world orientation ``(x, y, z, w)``.
    :param v: body-frame vector ``(x, y, z)``.
    :return: world-frame vector ``(north, east, down)``.
    """
    return _rotate(q, v)


@njit(cache=True)
def rotate_world_to_body(q: Quat, v: Vec3) -> Vec3:
    """Express a world-frame vector in the body frame: ``R(q)ᵀ·v``, the rotation by ``conj(q)`` (§4.2).

    :param q: body→world orientation ``(x, y, z, w)``.
    :param v: world-frame vector ``(north, east, down)``.
    :return: body-frame vector ``(forward, right, down)``.
    """
    return _rotate(quat_conj(q), v)


@njit(cache=True)
def quat_from_rotation_vector(phi: Vec3) -> Quat:
    """Quaternion of the rotation vector ``phi`` (axis · angle, in rad) (§4.2).

    With ``α = |phi|``: if ``α < 1e-4`` the vector part is ``phi / 2`` and ``w = √(1 − |phi/2|²)``; otherwise
    the vector part is ``sin(α/2)·phi/α``, evaluated as ``(phi/α)·sin(α/2)`` (the order that reproduces the
    reference trajectories bit for bit), and ``w = cos(α/2)``.

    :param phi: rotation vector ``(x, y, z)`` [rad].
    :return: unit quaternion ``(x, y, z, w)``.
    """
    px, py, pz = phi
    angle = math.sqrt(px * px + py * py + pz * pz)
    if angle < SMALL_ANGLE:
        x = px / 2.0
        y = py / 2.0
        z = pz / 2.0
        return (x, y, z, math.sqrt(1.0 - (x * x + y * y + z * z)))
    half_sin = math.sin(angle / 2.0)
    return (px / angle * half_sin, py / angle * half_sin, pz / angle * half_sin, math.cos(angle / 2.0))

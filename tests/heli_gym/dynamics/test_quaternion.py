"""Quaternion conventions of spec §4.2: (x, y, z, w), Hamilton product, body→world rotation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from heli_gym.dynamics.quaternion import (
    quat_conj,
    quat_from_rotation_vector,
    quat_mult,
    rotate_body_to_world,
    rotate_world_to_body,
)


def _unit(rng: np.random.Generator) -> tuple[float, float, float, float]:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    x, y, z, w = (float(v) for v in q)
    return x, y, z, w


def _vec3(a: np.ndarray) -> tuple[float, float, float]:
    """The three entries of ``a`` as Python floats."""
    x, y, z = (float(v) for v in a)
    return x, y, z


def _matrix(q: tuple[float, float, float, float]) -> np.ndarray:
    """Textbook body→world rotation matrix of a scalar-last unit quaternion."""
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_hamilton_basis_products() -> None:
    i, j, k, one = (1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0)
    assert quat_mult(i, j) == k
    assert quat_mult(j, k) == i
    assert quat_mult(k, i) == j
    assert quat_mult(i, i) == (0.0, 0.0, 0.0, -1.0)
    assert quat_mult(one, i) == i


def test_product_matches_vector_formula() -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        a, b = rng.normal(size=4), rng.normal(size=4)
        vec = a[3] * b[:3] + b[3] * a[:3] + np.cross(a[:3], b[:3])
        scal = a[3] * b[3] - a[:3] @ b[:3]
        np.testing.assert_allclose(quat_mult(tuple(a), tuple(b)), [*vec, scal], atol=1e-14)


def test_conjugate() -> None:
    assert quat_conj((0.1, -0.2, 0.3, 0.9)) == (-0.1, 0.2, -0.3, 0.9)


def test_rotations_match_matrix_and_are_inverse() -> None:
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = _unit(rng)
        v = _vec3(rng.normal(size=3))
        world = rotate_body_to_world(q, v)
        np.testing.assert_allclose(world, _matrix(q) @ np.array(v), atol=1e-14)
        np.testing.assert_allclose(rotate_world_to_body(q, world), v, atol=1e-14)


def test_yaw_example() -> None:
    """A 90° yaw (about body z = down): the body x axis points east in the NED world frame."""
    q = (0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4))
    np.testing.assert_allclose(rotate_body_to_world(q, (1.0, 0.0, 0.0)), (0.0, 1.0, 0.0), atol=1e-15)


@pytest.mark.parametrize("scale", [1e-6, 5e-5, 2e-4, 0.3])
def test_rotation_vector_both_branches(scale: float) -> None:
    rng = np.random.default_rng(2)
    phi = rng.normal(size=3)
    phi *= scale / np.linalg.norm(phi)
    q = np.array(quat_from_rotation_vector(_vec3(phi)))
    angle = np.linalg.norm(phi)
    expected = np.array([*(np.sin(angle / 2) * phi / angle), np.cos(angle / 2)])
    np.testing.assert_allclose(q, expected, atol=1e-13)
    assert abs(np.linalg.norm(q) - 1.0) < 1e-15


def test_small_angle_branch_is_the_half_vector() -> None:
    q = quat_from_rotation_vector((2e-5, -4e-5, 6e-5))
    assert q[:3] == (1e-5, -2e-5, 3e-5)
    assert q[3] == math.sqrt(1.0 - (1e-5**2 + 2e-5**2 + 3e-5**2))

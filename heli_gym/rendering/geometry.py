"""Numpy-only geometry for the renderer: quaternion rotation, the camera and the helicopter model.

Frames follow ``spec/heli_competition.md`` §2.1: the world frame is NED (x north, y east, z down) and the
body frame has x forward, y right, z down. Quaternions are ``(x, y, z, w)``, scalar last, and rotate body
vectors into the world frame with the Hamilton product, ``v_world = Q ∘ (v, 0) ∘ conj(Q)`` (§4.2).

This module is kept apart from ``heli_gym.dynamics`` on purpose: drawing needs only a rotation matrix, and
the renderer must not depend on the simulator's internals.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

#: Screen "up" in world coordinates: minus the NED down axis.
WORLD_UP = np.array([0.0, 0.0, -1.0])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two 3-vectors (``np.cross`` is slow for single vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def quat_to_matrix(quat_xyzw: np.ndarray) -> np.ndarray:
    """Body→world rotation matrix of a quaternion ``(x, y, z, w)``.

    The quaternion is normalised first (the simulator never renormalises it, §2.1; drawing needs a proper
    rotation). A zero or non-finite quaternion gives the identity.

    :param quat_xyzw: quaternion, scalar last ``[4]``.
    :return: rotation matrix ``R`` with ``v_world = R @ v_body`` ``[3 x 3]``.
    """
    q = np.asarray(quat_xyzw, dtype=np.float64)
    norm = float(np.linalg.norm(q))
    if not np.isfinite(norm) or norm < 1e-12:
        return np.eye(3)
    x, y, z, w = q / norm
    return np.array(
        [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)],
            [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
            [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)],
        ]
    )


@dataclass(frozen=True)
class Camera:
    """A pinhole camera looking at ``target`` from a direction given by azimuth and elevation.

    The azimuth is measured from north towards east, the elevation upwards from the north-east plane, so
    world "up" (``-D``) is screen up and D points down the screen.

    :param target: point the camera looks at, world NED ``[3]`` (m).
    :param azimuth: direction from the target to the eye, clockwise from north seen from above (rad).
    :param elevation: angle of the eye above the north-east plane (rad), in ``(0, π/2)``.
    :param distance: distance from the target to the eye (m).
    :param focal: focal length (pixels).
    :param center: pixel position of the target on the image ``(u, v)``.
    """

    target: np.ndarray
    azimuth: float
    elevation: float
    distance: float
    focal: float
    center: tuple[float, float]

    @functools.cached_property
    def _axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        ce, se = np.cos(self.elevation), np.sin(self.elevation)
        to_eye = np.array([ce * np.cos(self.azimuth), ce * np.sin(self.azimuth), -se])
        eye = np.asarray(self.target, dtype=np.float64) + self.distance * to_eye
        forward = -to_eye
        right = _cross(forward, WORLD_UP)
        right /= np.linalg.norm(right)
        up = _cross(right, forward)
        return eye, right, up, forward

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Eye position and the camera axes (right, up, forward), all in world coordinates.

        :return: ``(eye [3], right [3], up [3], forward [3])``.
        """
        return self._axes

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project world points to pixels.

        :param points: world NED points ``[... x 3]`` (m).
        :return: ``(pixels [... x 2], depth [...])``; depth is the distance along the viewing direction
            (larger is farther), clamped to a small positive value for points behind the eye.
        """
        eye, right, up, forward = self._axes
        cam = (np.asarray(points, dtype=np.float64) - eye) @ np.stack([right, up, forward], axis=1)
        depth = np.maximum(cam[..., 2], 1e-3)
        scale = self.focal / depth
        pixels = np.empty(cam.shape[:-1] + (2,))
        pixels[..., 0] = self.center[0] + scale * cam[..., 0]
        pixels[..., 1] = self.center[1] - scale * cam[..., 1]
        return pixels, depth


@dataclass(frozen=True)
class HelicopterModel:
    """A few simple solids in the body frame, in units of the model size (1 = fuselage length).

    Body frame: x forward, y right, z down; the rotor sits above (negative z), the skids below.
    """

    #: Fuselage: 8 corners of a frustum, tapered towards the nose; rear face first (x = -0.4), then front.
    fuselage: np.ndarray
    #: Indices into ``fuselage`` for the 6 faces, each wound around its outline (the solid is convex, so
    #: outward normals come from the face and solid centroids, not from the winding).
    faces: tuple[tuple[int, int, int, int], ...]
    #: Index of the nose (front) face in ``faces``, drawn as the windscreen.
    nose_face: int
    #: Rotor disc outline ``[K x 3]``.
    rotor: np.ndarray
    #: Line segments ``[L x 2 x 3]``: tail boom, mast, skids and struts.
    segments: np.ndarray
    #: Width of each segment relative to the model's pixel size ``[L]``.
    segment_widths: np.ndarray
    #: Tail fin polygon ``[4 x 3]``.
    fin: np.ndarray


def _frustum(
    rear: float, front: float, rear_half: tuple[float, float, float], front_half: tuple[float, float, float]
) -> np.ndarray:
    """Corners of a box whose rear and front faces have different sizes.

    :param rear: x of the rear face.
    :param front: x of the front face.
    :param rear_half: ``(half width y, top z, bottom z)`` of the rear face.
    :param front_half: ``(half width y, top z, bottom z)`` of the front face.
    :return: corners ``[8 x 3]``: rear (top-left, top-right, bottom-right, bottom-left), then front, with
        left meaning negative y and top negative z.
    """
    corners = []
    for x, (hy, top, bottom) in ((rear, rear_half), (front, front_half)):
        corners += [(x, -hy, top), (x, hy, top), (x, hy, bottom), (x, -hy, bottom)]
    return np.array(corners, dtype=np.float64)


def build_helicopter_model(rotor_points: int = 28) -> HelicopterModel:
    """Build the default helicopter model.

    :param rotor_points: number of vertices of the rotor-disc polygon.
    :return: the model, in body coordinates scaled to a fuselage length of 1.
    """
    fuselage = _frustum(-0.4, 0.5, (0.16, -0.16, 0.18), (0.08, -0.04, 0.12))
    # Faces: rear, front (nose), right, left, top, bottom.
    faces = ((0, 3, 2, 1), (4, 5, 6, 7), (1, 2, 6, 5), (0, 4, 7, 3), (0, 1, 5, 4), (3, 7, 6, 2))
    angles = np.linspace(0.0, 2.0 * np.pi, rotor_points, endpoint=False)
    rotor_z = -0.32
    rotor = np.stack([0.62 * np.cos(angles), 0.62 * np.sin(angles), np.full_like(angles, rotor_z)], axis=1)
    segments = np.array(
        [
            [(-0.38, 0.0, -0.06), (-1.15, 0.0, -0.10)],  # tail boom
            [(0.0, 0.0, -0.16), (0.0, 0.0, rotor_z)],  # mast
            [(-0.35, -0.2, 0.32), (0.42, -0.2, 0.32)],  # left skid
            [(-0.35, 0.2, 0.32), (0.42, 0.2, 0.32)],  # right skid
            [(-0.2, -0.12, 0.17), (-0.2, -0.2, 0.32)],  # struts
            [(-0.2, 0.12, 0.17), (-0.2, 0.2, 0.32)],
            [(0.25, -0.1, 0.15), (0.25, -0.2, 0.32)],
            [(0.25, 0.1, 0.15), (0.25, 0.2, 0.32)],
        ],
        dtype=np.float64,
    )
    widths = np.array([0.05, 0.03, 0.025, 0.025, 0.018, 0.018, 0.018, 0.018])
    fin = np.array([(-1.0, 0.0, -0.10), (-1.2, 0.0, -0.10), (-1.25, 0.0, -0.38), (-1.12, 0.0, -0.36)])
    return HelicopterModel(fuselage, faces, 1, rotor, segments, widths, fin)

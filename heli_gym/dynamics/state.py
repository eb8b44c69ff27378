"""Simulator state and the published observation layout (``heli_competition.md`` §2).

:class:`HeliState` holds a batch of ``B`` helicopters in one float array of shape ``(B, 19)`` (the layout is
:data:`STATE_FIELDS`) plus the step counter and the sticky crash flag. :class:`StateLayout` describes the 12
observation entries (names, units, frames, clip bounds, which entries are learned as deltas, which are
angles); other code, PILCO in particular, reads it instead of hard-coding slices (STYLE.md guideline 13).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from heli_gym.dynamics.params import DEFAULT_PARAMS, HeliParams

__all__ = [
    "OBSERVATION_LAYOUT",
    "STATE_FIELDS",
    "STATE_SIZE",
    "HeliState",
    "StateLayout",
    "observation_layout",
]

# Column positions inside ``HeliState.values`` (§2.1).
S_VEL = 0  # world-frame velocity (vN, vE, vD) [m/s], columns 0..2
S_POS = 3  # world-frame position (N, E, D) [m], columns 3..5
S_RATE = 6  # body rates (p, q, r) [rad/s], columns 6..8
S_QUAT = 9  # body→world quaternion (qx, qy, qz, qw), columns 9..12
S_NOISE = 13  # AR(1) disturbance (u, v, w [m/s²], p, q, r [rad/s²]), columns 13..18
STATE_SIZE = 19

STATE_FIELDS: dict[str, slice] = {
    "world_vel": slice(S_VEL, S_VEL + 3),
    "world_pos": slice(S_POS, S_POS + 3),
    "rates": slice(S_RATE, S_RATE + 3),
    "quat": slice(S_QUAT, S_QUAT + 4),
    "noise": slice(S_NOISE, S_NOISE + 6),
}
"""Field name → columns of ``HeliState.values``."""


@dataclass
class HeliState:
    """State of ``B`` helicopters (§2.1).

    The arrays are mutable; the step kernel updates them in place (a simulator binds them to its kernel:
    change their contents, not the arrays).

    :param values: ``(B, 19)`` float64: world velocity, world position, body rates, quaternion (x, y, z, w),
        disturbance; see :data:`STATE_FIELDS`.
    :param n: ``(B,)`` int64, control steps taken in the current episode.
    :param crashed: ``(B,)`` bool, the sticky crash flag (§4.3 step 3.8).
    """

    values: np.ndarray
    n: np.ndarray
    crashed: np.ndarray

    @classmethod
    def initial(cls, batch_size: int = 1) -> HeliState:
        """``B`` helicopters in the initial state of §4.5: at rest at the origin, level, no disturbance.

        :param batch_size: ``B``.
        """
        values = np.zeros((batch_size, STATE_SIZE), dtype=np.float64)
        values[:, S_QUAT + 3] = 1.0
        return cls(values, np.zeros(batch_size, dtype=np.int64), np.zeros(batch_size, dtype=bool))

    @property
    def batch_size(self) -> int:
        """``B``."""
        return int(self.values.shape[0])

    @property
    def world_vel(self) -> np.ndarray:
        """World-frame velocity (vN, vE, vD) [m/s], view of shape ``(B, 3)``."""
        return self.values[:, STATE_FIELDS["world_vel"]]

    @property
    def world_pos(self) -> np.ndarray:
        """World-frame position (N, E, D) [m], view of shape ``(B, 3)``; the target is the origin."""
        return self.values[:, STATE_FIELDS["world_pos"]]

    @property
    def rates(self) -> np.ndarray:
        """Body rates (p, q, r) [rad/s], view of shape ``(B, 3)``."""
        return self.values[:, STATE_FIELDS["rates"]]

    @property
    def quat(self) -> np.ndarray:
        """Body→world quaternion (x, y, z, w), view of shape ``(B, 4)``; never renormalised (§2.1)."""
        return self.values[:, STATE_FIELDS["quat"]]

    @property
    def noise(self) -> np.ndarray:
        """AR(1) disturbance (u, v, w, p, q, r channels), view of shape ``(B, 6)``."""
        return self.values[:, STATE_FIELDS["noise"]]

    def copy(self) -> HeliState:
        """A deep copy."""
        return HeliState(self.values.copy(), self.n.copy(), self.crashed.copy())

    def reset_rows(self, rows: np.ndarray | slice | None = None, *, keep_noise: bool = True) -> None:
        """Put the selected helicopters back into the initial state of §4.5, in place.

        :param rows: index, boolean mask or slice of the rows to reset; ``None`` resets all.
        :param keep_noise: keep the disturbance, as the original does between episodes (§4.5); ``False``
            zeros it.
        """
        sel = slice(None) if rows is None else rows
        end = STATE_SIZE if not keep_noise else S_NOISE
        self.values[sel, :end] = 0.0
        self.values[sel, S_QUAT + 3] = 1.0
        self.n[sel] = 0
        self.crashed[sel] = False


@dataclass(frozen=True)
class StateLayout:
    """Description of a state or observation vector (STYLE.md guideline 13).

    :param names: short name of each entry.
    :param units: SI unit of each entry (``"1"`` for dimensionless).
    :param frames: for each entry ``"body"`` (body axes: forward, right, down), ``"world"`` (NED) or
        ``"body->world"`` (a component of the orientation quaternion).
    :param descriptions: one line per entry.
    :param low: lower clip bound of each entry (``-inf`` when not clipped).
    :param high: upper clip bound of each entry (``inf`` when not clipped).
    :param delta_indices: entries a dynamics model should learn as differences ``x_{t+1} − x_t``.
    :param angle_indices: entries that are angles and want a sin/cos augmentation (none for the helicopter,
        whose attitude is a quaternion).
    """

    names: tuple[str, ...]
    units: tuple[str, ...]
    frames: tuple[str, ...]
    descriptions: tuple[str, ...]
    low: tuple[float, ...]
    high: tuple[float, ...]
    delta_indices: tuple[int, ...]
    angle_indices: tuple[int, ...]

    def __post_init__(self) -> None:
        sizes = {len(self.names), len(self.units), len(self.frames), len(self.descriptions)}
        sizes |= {len(self.low), len(self.high)}
        if len(sizes) != 1:
            raise ValueError(
                f"all StateLayout fields must have one entry per dimension, got sizes {sorted(sizes)}"
            )

    @property
    def size(self) -> int:
        """Number of entries."""
        return len(self.names)

    def index(self, name: str) -> int:
        """Position of the entry called ``name``.

        :param name: one of :attr:`names`.
        """
        try:
            return self.names.index(name)
        except ValueError as e:
            raise ValueError(f"unknown entry {name!r}; known entries are {list(self.names)}") from e

    def indices(self, *names: str) -> tuple[int, ...]:
        """Positions of several entries, in the order given.

        :param names: entries of :attr:`names`.
        """
        return tuple(self.index(name) for name in names)


_OBS_NAMES = ("u", "v", "w", "x_err", "y_err", "z_err", "p", "q", "r", "qx", "qy", "qz")
_OBS_UNITS = ("m/s",) * 3 + ("m",) * 3 + ("rad/s",) * 3 + ("1",) * 3
_OBS_FRAMES = ("body",) * 9 + ("body->world",) * 3
_OBS_DESCRIPTIONS = (
    "forward velocity, R(Q)^T vel",
    "rightward velocity, R(Q)^T vel",
    "downward velocity, R(Q)^T vel",
    "position error along body x, R(Q)^T pos",
    "position error along body y, R(Q)^T pos",
    "position error along body z, R(Q)^T pos",
    "roll rate",
    "pitch rate",
    "yaw rate",
    "x of the body->world quaternion Q (not conjugated)",
    "y of the body->world quaternion Q",
    "z of the body->world quaternion Q",
)


def observation_layout(params: HeliParams = DEFAULT_PARAMS, *, clipped: bool = True) -> StateLayout:
    """Layout of the 12-entry observation of §2.2.

    :param params: model constants (they give the clip bounds).
    :param clipped: whether the observation is clipped; if not, the bounds are infinite.
    :return: the layout; every entry is learned as a delta and none is an angle.
    """
    bounds = params.observation_bounds if clipped else np.full(12, np.inf)
    return StateLayout(
        names=_OBS_NAMES,
        units=_OBS_UNITS,
        frames=_OBS_FRAMES,
        descriptions=_OBS_DESCRIPTIONS,
        low=tuple(float(-b) for b in bounds),
        high=tuple(float(b) for b in bounds),
        delta_indices=tuple(range(12)),
        angle_indices=(),
    )


OBSERVATION_LAYOUT = observation_layout()
"""Layout of the competition's clipped observation (§2.2)."""

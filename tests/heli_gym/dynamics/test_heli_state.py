"""HeliState and the published observation layout (STYLE.md guideline 13)."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from heli_gym.dynamics.state import OBSERVATION_LAYOUT, STATE_FIELDS, STATE_SIZE, HeliState, StateLayout


def test_initial_state_and_views() -> None:
    state = HeliState.initial(3)
    assert state.values.shape == (3, STATE_SIZE) and state.batch_size == 3
    np.testing.assert_array_equal(state.quat, np.tile([0, 0, 0, 1], (3, 1)))
    state.world_pos[1] = [1, 2, 3]
    assert state.values[1, STATE_FIELDS["world_pos"]].tolist() == [1, 2, 3]
    assert sum(s.stop - s.start for s in STATE_FIELDS.values()) == STATE_SIZE


def test_reset_rows_keeps_or_zeros_noise() -> None:
    state = HeliState.initial(2)
    state.values[:] = 0.5
    state.n[:] = 7
    state.crashed[:] = True
    state.reset_rows(np.array([0]), keep_noise=True)
    assert (state.noise[0] == 0.5).all() and not state.world_vel[0].any() and state.quat[0, 3] == 1.0
    assert state.n.tolist() == [0, 7] and state.crashed.tolist() == [False, True]
    state.reset_rows(keep_noise=False)
    assert not state.noise.any() and state.n.tolist() == [0, 0]


def test_observation_layout() -> None:
    layout = OBSERVATION_LAYOUT
    assert layout.size == 12
    assert layout.names == ("u", "v", "w", "x_err", "y_err", "z_err", "p", "q", "r", "qx", "qy", "qz")
    assert layout.units[:3] == ("m/s",) * 3 and layout.units[6] == "rad/s"
    assert layout.frames[:9] == ("body",) * 9
    assert layout.high == (5.0, 5.0, 5.0, 20.0, 20.0, 20.0, 12.566, 12.566, 12.566, 1.0, 1.0, 1.0)
    assert layout.low == tuple(-h for h in layout.high)
    assert layout.delta_indices == tuple(range(12)) and layout.angle_indices == ()
    assert layout.index("qx") == 9 and layout.indices("p", "r") == (6, 8)
    assert pickle.loads(pickle.dumps(layout)) == layout
    with pytest.raises(ValueError, match="unknown entry"):
        layout.index("altitude")


def test_layout_rejects_inconsistent_sizes() -> None:
    with pytest.raises(ValueError, match="one entry per dimension"):
        StateLayout(("a",), ("m", "m"), ("body",), ("x",), (0.0,), (1.0,), (0,), ())

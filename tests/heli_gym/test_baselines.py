"""The weak baseline controller of spec §9.1."""

from __future__ import annotations

import numpy as np
import pytest

from heli_gym.baselines import WEAK_BASELINE_GAINS, weak_baseline


def test_formulas() -> None:
    o = np.arange(1.0, 13.0) / 10.0
    g = WEAK_BASELINE_GAINS
    expected = [
        -g["y"] * o[4] - g["v"] * o[1] - g["roll"] * o[9] + g["aileron_trim"],
        -g["x"] * o[3] - g["u"] * o[0] + g["pitch"] * o[10] + g["elevator_trim"],
        -g["yaw"] * o[11],
        g["z"] * o[5] + g["w"] * o[2] + g["collective_trim"],
    ]
    assert weak_baseline(o).tolist() == expected
    assert weak_baseline(np.zeros(12)).tolist() == [0.02, 0.0, -0.0, 0.23]


def test_batch_equals_rows_bit_for_bit() -> None:
    obs = np.random.default_rng(0).normal(size=(50, 12))
    batch = weak_baseline(obs)
    assert batch.shape == (50, 4) and batch.dtype == np.float64
    for row in range(50):
        np.testing.assert_array_equal(weak_baseline(obs[row]), batch[row])
    assert weak_baseline(list(obs[0])).shape == (4,)


@pytest.mark.parametrize("shape", [(11,), (3, 11), (2, 3, 12)])
def test_bad_shapes(shape: tuple[int, ...]) -> None:
    with pytest.raises(ValueError, match="shape"):
        weak_baseline(np.zeros(shape))

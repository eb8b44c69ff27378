"""Constants of spec §4.1 and the derived values of §4.3 and §6."""

from __future__ import annotations

import math

from heli_gym.dynamics.params import DEFAULT_PARAMS, PRM_SIZE, HeliParams, params_vector


def test_penalty_per_step() -> None:
    p = DEFAULT_PARAMS.crash_penalty_per_step
    assert f"{p:.16g}" == "1748.780055298108"
    assert abs(p - 1748.780055298108) <= math.ulp(p)


def test_folded_noise_gain_and_limits() -> None:
    assert DEFAULT_PARAMS.noise_gain == 0.3999999999999999
    assert DEFAULT_PARAMS.max_rate == 12.566 != 4 * math.pi
    assert DEFAULT_PARAMS.min_qw == math.cos(math.radians(15.0)) == 0.96592582628906830
    assert DEFAULT_PARAMS.control_period == 0.1
    assert DEFAULT_PARAMS.observation_bounds.tolist() == [5.0] * 3 + [20.0] * 3 + [12.566] * 3 + [1.0] * 3


def test_params_vector_is_cached_and_readonly() -> None:
    vec = params_vector(DEFAULT_PARAMS)
    assert vec.shape == (PRM_SIZE,) and not vec.flags.writeable
    assert params_vector(HeliParams()) is vec
    assert params_vector(HeliParams(drag_u=0.2)) is not vec

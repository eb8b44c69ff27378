"""Wind models of spec §4.4 and the derived 2009 table of §7.1."""

from __future__ import annotations

import math

import numpy as np
import pytest

from heli_gym.dynamics.wind import (
    WIND_SINUSOIDAL,
    WindMemo,
    WindModel,
    sinusoid_from_raw,
    wind_at,
    wind_at_cached,
    wind_tick,
    wind_time,
)
from heli_gym.tasks.mdps import MDPS_2009

# §7.1, derived (A, Ω, Φ, C) as computed by the jar [RUN]
DERIVED_2009 = (
    ((0.52833, 7.249162, 4.207171, 2.940925), (2.432515, 15.869378, 4.760116, 1.837165)),
    ((0.357365, 39.917328, 0.278923, 3.242825), (-3.406485, 16.328553, 0.546373, 4.068555)),
    ((-0.307355, 41.889934, 1.958412, 3.93032), (0.18887, 1.327386, 1.488461, 2.814475)),
    ((2.199625, 27.826971, 2.268104, 0.836035), (-2.3484, 46.636189, 0.017907, 2.754905)),
    ((3.39251, 17.391166, 0.722830, 1.35388), (-3.51629, 54.126186, 5.921481, 4.857275)),
    ((-0.466365, 54.531640, 5.760431, 3.21949), (-3.43223, 26.709507, 4.767310, 4.487925)),
    ((-3.249615, 23.486358, 0.713625, 3.833265), (0.734855, 1.349063, 6.252863, 1.405755)),
    ((0.372685, 1.547172, 1.409953, 3.03103), (-0.78678, 24.994008, 0.271302, 4.486185)),
    ((-1.7023, 49.714636, 4.624833, 3.692285), (4.19979, 10.640637, 3.348335, 0.748195)),
    ((-3.54613, 39.678127, 1.686231, 4.48188), (-3.693175, 45.662798, 4.814516, 4.647445)),
)


@pytest.mark.parametrize("mdp", range(10))
def test_derived_2009_parameters(mdp: int) -> None:
    model = WindModel.from_2009(MDPS_2009[mdp])
    np.testing.assert_allclose(model.north, DERIVED_2009[mdp][0], rtol=0, atol=1.5e-6)
    np.testing.assert_allclose(model.east, DERIVED_2009[mdp][1], rtol=0, atol=1.5e-6)


def test_amplitude_quirk_and_zero_frequency() -> None:
    amplitude, omega, phase, center = sinusoid_from_raw(1.0, 0.0, 0.5, 0.0)
    assert (amplitude, omega, phase, center) == (5.0, 0.0, 0.0, 0.0)  # Φ keeps 0 when HZ = 0
    assert sinusoid_from_raw(2.0, 0.1, 0.0, 0.5)[0] == 12.5  # A = M − C > 5 → M + C (dead code in [0, 1])
    assert sinusoid_from_raw(0.2, 0.1, 0.0, 0.9)[0] == pytest.approx(-3.5)  # A may be negative


def test_time_truncation() -> None:
    assert wind_time(0, 0) == 0.0 and wind_time(0, 9) == 0.09
    assert wind_time(3, 0) == 0.3 and wind_time(12, 4) == 1.24
    for n in range(0, 6000, 7):
        for k in range(10):
            t = n * 0.1 + k * 0.01
            assert wind_tick(n, k) == math.floor(100.0 * t)
            assert wind_time(n, k) == math.floor(100.0 * t) / 100.0
    ticks = [wind_tick(n, k) for n in range(6000) for k in range(10)]
    assert max(ticks) < 60000 and min(np.diff(ticks)) >= 0


def test_truncation_loses_ticks_somewhere() -> None:
    """The float product is truncated, so some raw times just below a tick fall back a whole 10 ms."""
    ticks = np.array([wind_tick(n, k) for n in range(6000) for k in range(10)])
    assert (ticks != np.arange(60000)).any()


def test_wind_at_kinds() -> None:
    static = WindModel.from_2008(-0.5, 0.25)
    assert static.at(0) == (-2.5, 1.25) == static.at(1234, 7)
    assert WindModel.none().at(10, 3) == (0.0, 0.0)
    model = WindModel.from_2009(MDPS_2009[1])
    (a, om, ph, c), (a2, om2, ph2, c2) = model.north, model.east
    t = wind_time(17, 3)
    assert model.at(17, 3) == (a * math.sin(om * t + ph) + c, a2 * math.sin(om2 * t + ph2) + c2)


def test_memo_equals_direct_bit_for_bit() -> None:
    memo = WindMemo(max_steps=60, max_slots=2)
    models = [WindModel.from_2009(MDPS_2009[i]) for i in (0, 1, 1, 2)]
    kinds = np.array([m.kind_code for m in models])
    coefs = np.stack([m.coefficients for m in models])
    slots = memo.assign(kinds, coefs)
    assert slots.tolist() == [0, 1, 1, -1] and memo.table.shape == (2, 610, 2)
    for _ in range(2):  # first pass fills, second pass reads
        for n in range(70):  # past max_steps: falls back to the direct formula
            for k in range(10):
                for row in range(4):
                    direct = wind_at(kinds[row], coefs[row], n, k)
                    assert wind_at_cached(kinds[row], coefs[row], n, k, memo.table, slots[row]) == direct
    assert kinds[0] == WIND_SINUSOIDAL
    filled = WindMemo(max_steps=60, max_slots=2)
    assert filled.assign(kinds, coefs, fill=True).tolist() == [0, 1, 1, -1]
    visited = ~np.isnan(memo.table)  # the lazy memo holds the ticks that occurred
    assert visited.mean() > 0.9 and not np.isnan(filled.table).any()
    np.testing.assert_array_equal(filled.table[visited], memo.table[visited])


def test_invalid_kind() -> None:
    with pytest.raises(ValueError, match="wind kind"):
        WindModel("gusty")
    with pytest.raises(ValueError, match="8 raw"):
        WindModel.from_2009([0.1] * 4)

"""Tasks as data (spec §7): training MDP tables and the generalized-task sampler."""

from __future__ import annotations

import numpy as np
import pytest

from heli_gym.dynamics.wind import WindModel
from heli_gym.tasks.mdps import MDPS_2008, MDPS_2009, mdp_wind_params, sample_wind_params, wind_model


def test_tables() -> None:
    assert len(MDPS_2009) == 10 and all(len(row) == 8 for row in MDPS_2009)
    assert len(MDPS_2008) == 10 and all(len(row) == 2 for row in MDPS_2008)
    assert MDPS_2009[0] == (0.693851, 0.115374, 0.669592, 0.588185, 0.853936, 0.252569, 0.757596, 0.367433)
    assert MDPS_2009[9][7] == 0.929489 and MDPS_2008[5] == (0.999573, 0.149759)
    assert all(0.0 <= v <= 1.0 for row in MDPS_2009 for v in row)
    assert all(-1.0 <= v <= 1.0 for row in MDPS_2008 for v in row)


def test_wind_model_by_version() -> None:
    assert wind_model("2009", mdp=4) == WindModel.from_2009(MDPS_2009[4])
    assert wind_model("2008", mdp=4) == WindModel.static(5 * MDPS_2008[4][0], 5 * MDPS_2008[4][1])
    assert wind_model("none", mdp=4) == WindModel.none()
    assert wind_model("2008", [0.2, -0.4]).at(0) == (1.0, -2.0)
    assert mdp_wind_params("none", 3) == ()


@pytest.mark.parametrize("bad", [10, -1, 2.0, "1", None])
def test_bad_mdp(bad) -> None:
    with pytest.raises(ValueError, match="mdp"):
        mdp_wind_params("2009", bad)


def test_bad_version() -> None:
    with pytest.raises(ValueError, match="version"):
        wind_model("2014")


def test_sampler_ranges_and_reproducibility() -> None:
    draws = [sample_wind_params(np.random.default_rng(s)) for s in range(200)]
    assert all(len(d) == 8 and all(0.0 <= v <= 1.0 for v in d) for d in draws)
    assert sample_wind_params(np.random.default_rng(7)) == sample_wind_params(np.random.default_rng(7))
    d2008 = [sample_wind_params(np.random.default_rng(s), "2008") for s in range(200)]
    assert all(len(d) == 2 and all(-1.0 <= v <= 1.0 for v in d) for d in d2008)
    assert min(d[0] for d in d2008) < 0 < max(d[0] for d in d2008)  # 2008 keeps the sign of P1
    assert sample_wind_params(np.random.default_rng(0), "none") == ()
    WindModel.from_2009(draws[0])  # a sampled task is a valid wind


def test_sampler_distributions() -> None:
    """P1 = ½N(0,0.3²) + ¼N(−0.7,0.1²) + ¼N(0.8,0.2²) truncated to [−1, 1]; P2 uniform (§7.3)."""
    rng = np.random.default_rng(11)
    n = 4000
    signed = np.array([sample_wind_params(rng, "2008") for _ in range(n)])
    p1, p2 = signed[:, 0], signed[:, 1]
    # Mixture weights by region: values below −0.45 come almost only from the N(−0.7, 0.1) component.
    frac_low = np.mean(p1 < -0.45)
    expected_low = 0.25 * (1 - 0.0062) + 0.5 * 0.0668  # P(N(-.7,.1) < -.45 | in range) and the N(0, .3) tail
    assert abs(frac_low - expected_low) < 5 * np.sqrt(expected_low * (1 - expected_low) / n)
    assert abs(p2.mean()) < 5 * np.sqrt(1 / 3 / n)
    absolute = np.array([sample_wind_params(rng)[:4] for _ in range(n // 4)]).ravel()
    assert (absolute >= 0).all()
    east = np.array([sample_wind_params(rng)[4:] for _ in range(n // 4)]).ravel()
    assert abs(east.mean() - 0.5) < 5 * np.sqrt(1 / 12 / east.size)

"""Which transitions of a flight PILCO adds (report §4.3.3 ``ΔN_u`` and §4.4 NLPD selection).

The NLPD tests check *which* transitions are picked, not only how many: the ``ΔN_u`` with the highest NLPD,
in flight order, ties to the earlier one, and a NaN counted as the worst fit.  The PILCO-level test flies a
tiny Pendulum PILCO with a small ``ΔN_u`` and checks that the data set gained exactly the transitions of the
flight where the fitted dynamics GP was most wrong.
"""

from __future__ import annotations

import numpy as np
import pytest

from sb3_pilco.pilco.data_selection import optimal_nlpd, select_transitions
from tests.support.pilco_envs import pendulum, tiny_pilco


def test_nlpd_selection_picks_the_highest_nlpd_transitions() -> None:
    rng = np.random.default_rng(0)
    nlpd = rng.normal(size=200)
    idx = select_transitions(200, 15, mode="nlpd", nlpd=nlpd)
    expected = np.sort(np.argsort(nlpd)[-15:])
    np.testing.assert_array_equal(idx, expected)
    # every picked value beats every value left out
    left_out = np.setdiff1d(np.arange(200), idx)
    assert nlpd[idx].min() > nlpd[left_out].max()
    assert idx.dtype == np.int64


def test_nlpd_selection_is_not_the_first_transitions() -> None:
    nlpd = np.arange(50, dtype=float)  # the model fits the start of the flight best
    np.testing.assert_array_equal(select_transitions(50, 5, mode="nlpd", nlpd=nlpd), np.arange(45, 50))
    np.testing.assert_array_equal(select_transitions(50, 5, mode="first", nlpd=nlpd), np.arange(5))


def test_nlpd_ties_keep_the_earlier_transition_and_nan_counts_as_worst() -> None:
    nlpd = np.array([1.0, 3.0, 3.0, 3.0, 0.0, np.nan, -np.inf, np.inf])
    np.testing.assert_array_equal(select_transitions(8, 3, mode="nlpd", nlpd=nlpd), [1, 5, 7])
    np.testing.assert_array_equal(select_transitions(8, 4, mode="nlpd", nlpd=nlpd), [1, 2, 5, 7])


def test_a_short_flight_is_added_whole_in_either_mode() -> None:
    np.testing.assert_array_equal(select_transitions(4, 10, mode="nlpd", nlpd=np.zeros(4)), np.arange(4))
    np.testing.assert_array_equal(select_transitions(10, 10, mode="first"), np.arange(10))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(mode="worst"), "must be 'first' or 'nlpd'"),
        (dict(mode="nlpd"), "needs one NLPD value per transition"),
        (dict(mode="nlpd", nlpd=np.zeros(3)), r"\(20\), got 3"),
    ],
)
def test_bad_selection_arguments_name_the_problem(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        select_transitions(20, 5, **kwargs)


def test_optimal_nlpd_is_the_mean_and_std_of_the_nlpd_of_own_samples() -> None:
    rng = np.random.default_rng(1)
    var = np.array([[0.3, 2.0, 0.05]])
    samples = rng.normal(size=(200_000, 3)) * np.sqrt(var)
    nlpd = 0.5 * (np.log(2 * np.pi * var) + samples**2 / var).sum(-1)
    mean, std = optimal_nlpd(var)
    assert mean[0] == pytest.approx(nlpd.mean(), abs=0.012)  # 4.4 standard errors (std sqrt(3/2))
    assert std[0] == pytest.approx(nlpd.std(), rel=1e-2)


def test_pilco_selects_the_flights_highest_nlpd_transitions() -> None:
    from sb3_pilco import PILCO
    from sb3_pilco.models.data import TransitionDataset
    from sb3_pilco.pilco.diagnostics import flight_nlpd
    from sb3_pilco.pilco.experience import Flight, selected_transitions

    max_new = 6
    model = PILCO(
        "LinearPolicy", pendulum(), **tiny_pilco(data_selection="nlpd", max_new_transitions=max_new)
    )
    model.learn(total_timesteps=25)  # random data and one GP fit, then one short flight
    assert model.dynamics is not None

    # a 30-step flight with large random actions: some transitions the GP fits well, some badly
    rng = np.random.default_rng(3)
    obs = rng.uniform(-1.0, 1.0, size=(31, 3))
    data = TransitionDataset(3, 1, delta_indices=model.dataset.delta_indices)
    data.add_episode(obs, rng.uniform(-2.0, 2.0, size=(30, 1)), rng.normal(size=30))
    flight = Flight(data=data, done=True, terminated=False, stopped=False, wall_s=0.0)
    nlpd = flight_nlpd(model, data)
    assert nlpd is not None and nlpd.shape == (30,) and np.ptp(nlpd) > 0

    kept = selected_transitions(model, flight, nlpd)
    assert len(kept) == max_new
    added = kept.observations
    expected = obs[:-1][np.sort(np.argsort(-nlpd)[:max_new])]
    np.testing.assert_array_equal(added, expected)
    assert not np.array_equal(added, obs[:max_new])  # not simply the first ones


def test_the_default_selection_is_nlpd() -> None:
    from sb3_pilco import PILCO

    assert PILCO("MlpPolicy", pendulum()).data_selection == "nlpd"

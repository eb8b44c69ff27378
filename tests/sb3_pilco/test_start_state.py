"""The start distribution ``N(μ_0, Σ_0)`` PILCO plans from (``sb3_pilco/pilco/start_state.py``).

``μ_0`` is the mean of the K observed first observations and ``Σ_0`` their unbiased sample covariance plus
``var_floor·I``, so a deterministic start (the helicopter's all-zero first observation) gives
``Σ_0 = 1e-4·I``, as pmediano/helicopterRL (``spec/pilco_math.md`` §7). A
:class:`~sb3_pilco.common.warnings.PILCOInputWarning` flags start states that vary a lot, both in absolute
terms (more than ten floor stds) and against the spread of all visited states (``wide_ratio ·
reference_std``), the gym-Pendulum effect of nrontsis/PILCO PR#23. The expected values are computed here
from the definitions.
"""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest
from numpy.typing import ArrayLike

from sb3_pilco.common.warnings import PILCOInputWarning
from sb3_pilco.pilco.start_state import estimate_start_distribution

#: the default ``var_floor``: ``Σ_0 = 1e-4·I`` of pmediano/helicopterRL (``spec/pilco_math.md`` §7)
DEFAULT_FLOOR = 1e-4
#: start std above which (and above ``wide_ratio · reference_std``) the start counts as wide, for the default
#: floor: ten floor stds
ABSOLUTE_WIDE_STD = 10.0 * np.sqrt(DEFAULT_FLOOR)
#: the default ``wide_ratio``
WIDE_RATIO = 0.1
#: how far the test data sit from a threshold: beyond the factor √(K/(K−1)) = √2 (K = 2) between the sample
#: std with and without Bessel's correction, so the outcome does not depend on which one the code compares
MARGIN = 2.0
#: the start of the warning's message
WIDE_MESSAGE = "initial observations vary a lot"


def _sample_covariance(states: np.ndarray) -> np.ndarray:
    """Unbiased sample covariance of the rows of ``states (K x D)``, from its definition."""
    centred = states - states.mean(axis=0)
    return centred.T @ centred / (states.shape[0] - 1)


def _pair_with_std(std: ArrayLike) -> np.ndarray:
    """Two start states ``±std``: per entry, population std ``std`` and sample std ``√2 · std``, mean 0."""
    entries = np.asarray(std, dtype=np.float64)
    return np.stack([-entries, entries])


def _estimate_without_warning(states: np.ndarray, **kwargs) -> None:
    """Estimate, failing on any :class:`PILCOInputWarning`."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", PILCOInputWarning)
        estimate_start_distribution(states, **kwargs)


# ---------------------------------------------------------------------------------------------- the estimate
@pytest.mark.parametrize("var_floor", [DEFAULT_FLOOR, 0.05, 0.0])
def test_mean_and_unbiased_covariance_plus_floor(var_floor: float) -> None:
    rng = np.random.default_rng(0)
    states = rng.normal(size=(7, 3)) @ np.array([[1.0, 0.5, 0.0], [0.0, 0.3, 0.2], [0.0, 0.0, 0.1]])
    start = estimate_start_distribution(states, var_floor=var_floor)
    assert start.n_episodes == 7
    assert start.mean.dtype == np.float64 and start.cov.dtype == np.float64
    assert start.mean.shape == (3,) and start.cov.shape == (3, 3)
    # the estimate and the definition differ only in the order of the float64 sums: rounding tolerances
    np.testing.assert_allclose(start.mean, states.sum(axis=0) / 7, rtol=1e-13, atol=1e-15)
    expected = _sample_covariance(states) + var_floor * np.eye(3)
    np.testing.assert_allclose(start.cov, expected, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(start.cov, start.cov.T)


def test_deterministic_start_gives_the_floor() -> None:
    """The helicopter: every episode starts at the all-zero observation, so ``Σ_0 = 1e-4·I`` exactly."""
    start = estimate_start_distribution(np.zeros((5, 12)))
    np.testing.assert_array_equal(start.mean, np.zeros(12))
    np.testing.assert_array_equal(start.cov, DEFAULT_FLOOR * np.eye(12))
    assert start.n_episodes == 5


def test_single_start_gives_the_floor() -> None:
    state = np.array([[0.3, -1.2, 4.0]])
    start = estimate_start_distribution(state, var_floor=0.04)
    np.testing.assert_array_equal(start.mean, state[0])
    np.testing.assert_array_equal(start.cov, 0.04 * np.eye(3))
    assert start.n_episodes == 1


def test_one_dimensional_state() -> None:
    states = np.array([[1.0], [2.0], [4.0]])
    start = estimate_start_distribution(states)
    assert start.mean.shape == (1,) and start.cov.shape == (1, 1)
    np.testing.assert_allclose(start.cov, [[7.0 / 3.0 + DEFAULT_FLOOR]], rtol=1e-14)  # Σ (x − 7/3)² / 2 = 7/3


def test_integer_input_is_estimated_in_float64() -> None:
    start = estimate_start_distribution(np.array([[1, 2], [3, 6]]))
    assert start.mean.dtype == np.float64 and start.cov.dtype == np.float64
    np.testing.assert_array_equal(start.mean, [2.0, 4.0])
    expected = np.array([[2.0, 4.0], [4.0, 8.0]]) + DEFAULT_FLOOR * np.eye(2)
    np.testing.assert_allclose(start.cov, expected, rtol=1e-14)


# ---------------------------------------------------------------------------------------------- the warning
def test_wide_start_warns_and_names_the_wide_entries() -> None:
    reference = np.array([1.0, 1.0, 2.0])
    wide = MARGIN * max(ABSOLUTE_WIDE_STD, WIDE_RATIO * 2.0)  # above both thresholds of entry 2
    states = _pair_with_std([0.0, 0.0, wide])
    with pytest.warns(PILCOInputWarning, match=WIDE_MESSAGE) as record:
        start = estimate_start_distribution(states, reference_std=reference)
    messages = [str(w.message) for w in record if issubclass(w.category, PILCOInputWarning)]
    assert len(messages) == 1
    named = re.findall(r"x\[(\d+)\]: start std [\d.e+-]+ vs state std ([\d.e+-]+)", messages[0])
    assert named == [("2", "2")]  # only entry 2, with its reference std
    assert "reset options" in messages[0]  # the message says what to do
    # the warning only informs: the estimate is the same without it
    silent = estimate_start_distribution(states, reference_std=reference, warn=False)
    np.testing.assert_array_equal(start.mean, silent.mean)
    np.testing.assert_array_equal(start.cov, silent.cov)


def test_start_within_ten_floor_stds_does_not_warn() -> None:
    """Wide against the visited states, but below ``10·sqrt(var_floor)``: no warning."""
    std = ABSOLUTE_WIDE_STD / (MARGIN * np.sqrt(2.0))
    reference = np.full(2, std / (MARGIN * WIDE_RATIO))  # the relative test alone would warn
    _estimate_without_warning(_pair_with_std([std, std]), reference_std=reference)
    # a larger floor raises the absolute threshold with it
    big = MARGIN * ABSOLUTE_WIDE_STD
    with pytest.warns(PILCOInputWarning, match=WIDE_MESSAGE):
        estimate_start_distribution(_pair_with_std([big, big]), reference_std=reference)
    floor = (MARGIN * np.sqrt(2.0) * big / 10.0) ** 2  # ten floor stds: beyond the start's sample std
    _estimate_without_warning(_pair_with_std([big, big]), reference_std=reference, var_floor=floor)


def test_start_narrow_against_the_visited_states_does_not_warn() -> None:
    """Above ``10·sqrt(var_floor)``, but below ``wide_ratio`` times the visited spread: no warning."""
    std = MARGIN * ABSOLUTE_WIDE_STD
    states = _pair_with_std([std, std])
    reference = np.full(2, MARGIN * np.sqrt(2.0) * std / WIDE_RATIO)
    _estimate_without_warning(states, reference_std=reference)
    # the same start is wide for a smaller ratio
    with pytest.warns(PILCOInputWarning, match=WIDE_MESSAGE):
        estimate_start_distribution(states, reference_std=reference, wide_ratio=WIDE_RATIO / MARGIN**3)


@pytest.mark.parametrize(
    ("states", "kwargs"),
    [
        (_pair_with_std([1.0, 1.0]), {"reference_std": None}),  # no scale: the check is skipped
        (_pair_with_std([1.0, 1.0]), {"reference_std": np.ones(2), "warn": False}),
    ],
    ids=["no-reference", "warn-false"],
)
def test_no_warning_without_a_scale_or_when_silenced(states: np.ndarray, kwargs: dict) -> None:
    """Starts wide by both thresholds (std 1 and √2 against 0.1 and 0.1 · 1), yet no warning."""
    _estimate_without_warning(states, **kwargs)


# ---------------------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("states", "shape"),
    [(np.zeros((0, 3)), "(0, 3)"), (np.zeros(3), "(3,)"), (np.zeros((2, 3, 1)), "(2, 3, 1)"), (5.0, "()")],
    ids=["empty", "1-d", "3-d", "scalar"],
)
def test_bad_start_states_raise_value_error(states: np.ndarray, shape: str) -> None:
    with pytest.raises(ValueError, match=re.escape(f"non-empty (K, D) array, got shape {shape}")):
        estimate_start_distribution(states)

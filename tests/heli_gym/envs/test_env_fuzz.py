"""Fuzzing (hypothesis) of the env's actions and reset options (issue "Reliability under faults", item 4).

Every generated input is either handled as documented (an out-of-range action is clipped to the action box, a
valid reset option sets the task) or rejected with an error that names the problem, and a rejected input
changes nothing. Never a bare numpy error, never a silently wrong result. This extends
``test_properties.py`` (finite float64 arrays, NaN in a float64 array), ``test_env_api.py`` (two wrong shapes)
and ``test_options.py`` (three fixed bad reset options) to generated dtypes, containers, shapes and option
dicts, through ``gym.make`` and on the bare env.
"""

from __future__ import annotations

import copy
import math
from typing import Literal

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import heli_gym  # noqa: F401  (registers HeliCompetition-v0)
from heli_gym.envs.heli_competition import HeliCompetitionEnv
from heli_gym.tasks.mdps import wind_model

ENV_ID = "HeliCompetition-v0"
SETTINGS = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
INFO_ARRAYS = ("world_vel", "world_pos", "rates", "quat", "noise", "wind")
NON_FINITE = (math.nan, math.inf, -math.inf)

seeds = st.integers(min_value=0, max_value=2**31 - 1)
BOTH_ENVS = pytest.mark.parametrize("through", ["make", "unwrapped"])  # gym.make and .unwrapped


@pytest.fixture(scope="module")
def made():
    """``gym.make("HeliCompetition-v0", mdp=0)``, shared by the examples (each one resets it first)."""
    env = gym.make(ENV_ID, mdp=0)
    yield env
    env.close()


@pytest.fixture(scope="module")
def reference() -> HeliCompetitionEnv:
    """A bare env stepped with the already clipped float64 action."""
    return HeliCompetitionEnv(mdp=0)


def _env(made, through: str):
    return made if through == "make" else made.unwrapped


def _snapshot(made) -> tuple:
    """Everything a rejected step or reset must leave as it was: the state and the task."""
    env = made.unwrapped
    state = env.state
    return state.values.copy(), state.n.copy(), env.mdp, env.wind_params, env.wind


def _assert_unchanged(made, before: tuple) -> None:
    values, n, mdp, wind_params, wind = _snapshot(made)
    np.testing.assert_array_equal(values, before[0])
    np.testing.assert_array_equal(n, before[1])
    assert (mdp, wind_params, wind) == before[2:]


# ---------------------------------------------------------------------------------------------- actions
# The bits of a float dtype from its itemsize (bytes), typed as st.floats(width=...) takes them
FLOAT_WIDTHS: dict[int, Literal[16, 32, 64]] = {2: 16, 4: 32, 8: 64}


def _finite_elements(dtype: np.dtype) -> st.SearchStrategy | None:
    """Finite values over the whole range of ``dtype`` (huge ones included); None: hypothesis' default."""
    dtype = np.dtype(dtype)
    if dtype.kind == "f":
        return st.floats(allow_nan=False, allow_infinity=False, width=FLOAT_WIDTHS[dtype.itemsize])
    return None  # every int / bool value is finite


REAL_DTYPES = (np.float16, np.float32, np.float64, np.int8, np.int32, np.int64, np.uint8, np.bool_)
FLOAT_DTYPES = (np.float16, np.float32, np.float64)


def real_arrays(dtypes: tuple = REAL_DTYPES, shape: tuple[int, ...] = (4,)) -> st.SearchStrategy[np.ndarray]:
    return st.sampled_from(dtypes).flatmap(lambda dt: hnp.arrays(dt, shape, elements=_finite_elements(dt)))


FORMS = ("array", "object array", "list", "tuple")


def _as_form(action: np.ndarray, form: str):
    """The action as the caller passes it: an array, an object array of Python numbers, a list or a tuple."""
    if form == "array":
        return action
    if form == "object array":
        return action.astype(object)
    if form == "list":
        return action.tolist()
    return tuple(action.tolist())


@SETTINGS
@given(action=real_arrays(), form=st.sampled_from(FORMS), seed=seeds)
@example(action=np.array([1.7976931348623157e308, -1e300, 5e-324, -0.0]), form="array", seed=0)
@example(action=np.full(4, np.finfo(np.float16).max, dtype=np.float16), form="list", seed=0)
@example(action=np.array([np.iinfo(np.int64).min, -2, 3, np.iinfo(np.int64).max]), form="tuple", seed=0)
@example(action=np.array([True, False, True, True]), form="array", seed=0)
def test_real_actions_are_clipped_to_the_box(made, reference, action, form, seed) -> None:
    """Any finite real action, of any dtype or container, steps exactly as its clip to [-1, 1] (§3)."""
    given_action = _as_form(action, form)
    before = copy.deepcopy(given_action)
    made.reset(seed=seed, options={"mdp": 0})
    reference.reset(seed=seed, options={"mdp": 0})
    obs, reward, terminated, truncated, info = made.step(given_action)
    expected = reference.step(np.clip(action.astype(np.float64), -1.0, 1.0))
    np.testing.assert_array_equal(obs, expected[0])
    assert (reward, terminated, truncated) == expected[1:4]
    for key in INFO_ARRAYS:
        np.testing.assert_array_equal(info[key], expected[4][key])
    assert made.observation_space.contains(obs)
    # the caller's action is not modified (the Java original overwrites it with the clamped values, §3)
    if isinstance(given_action, np.ndarray):
        assert given_action.dtype == before.dtype
        np.testing.assert_array_equal(given_action, before)
    else:
        assert given_action == before


@BOTH_ENVS
@SETTINGS
@given(
    action=real_arrays(FLOAT_DTYPES),
    bad=st.lists(st.tuples(st.integers(0, 3), st.sampled_from(NON_FINITE)), min_size=1, max_size=4),
    form=st.sampled_from(FORMS),
    seed=seeds,
)
def test_non_finite_actions_raise(made, through, action, bad, form, seed) -> None:
    """NaN or ±inf anywhere raises ``ValueError`` (never clipped), even next to huge finite values."""
    env = _env(made, through)
    env.reset(seed=seed)
    action = action.copy()
    for index, value in bad:
        action[index] = value
    before = _snapshot(made)
    with pytest.raises(ValueError, match="action must be finite"):
        env.step(_as_form(action, form))
    _assert_unchanged(made, before)
    env.step(np.zeros(4))  # the env is still usable


wrong_shapes = hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=5).filter(lambda s: s != (4,))


@BOTH_ENVS
@SETTINGS
@given(shape=wrong_shapes, as_list=st.booleans())
@example(shape=(), as_list=False)  # a scalar
@example(shape=(), as_list=True)  # a Python float
@example(shape=(3,), as_list=False)
@example(shape=(5,), as_list=True)
@example(shape=(4, 1), as_list=False)
@example(shape=(1, 4), as_list=False)  # a batch of one is not the (4,) action of this env either
@example(shape=(1, 4), as_list=True)
@example(shape=(0,), as_list=False)
def test_wrong_shape_actions_raise(made, through, shape, as_list) -> None:
    """Only a (4,) action is accepted: scalars, batches and other lengths raise, naming the shape."""
    env = _env(made, through)
    env.reset(seed=0)
    action = np.full(shape, 0.25)
    before = _snapshot(made)
    with pytest.raises(ValueError, match=r"action must have shape \(4,\)"):
        env.step(action.tolist() if as_list else action)
    _assert_unchanged(made, before)
    env.step(np.zeros(4))


# Entries that are no real number; letters only, so no string parses as a float ("nan", "inf", "1e3").
junk = st.one_of(
    st.none(),
    st.text(alphabet="abcxyz", max_size=4),
    st.dictionaries(st.text(alphabet="ab", max_size=2), st.integers(), max_size=2),
    st.lists(st.floats(-1, 1), min_size=2, max_size=3),
    st.complex_numbers(max_magnitude=1, allow_nan=False, allow_infinity=False).filter(lambda z: z.imag != 0),
)


@st.composite
def object_array_with_junk(draw) -> np.ndarray:
    action = np.empty(4, dtype=object)
    action[:] = draw(st.lists(st.floats(-2, 2), min_size=4, max_size=4))
    for index in draw(st.sets(st.integers(0, 3), min_size=1)):
        action[index] = draw(junk)
    return action


@st.composite
def huge_python_ints(draw) -> list[int]:
    """Python ints beyond the float64 range (finite, but no float64 holds them)."""
    action: list[int] = draw(st.lists(st.integers(-1, 1), min_size=4, max_size=4))
    big = draw(st.integers(min_value=2**1024, max_value=2**1100))
    action[draw(st.integers(0, 3))] = big * draw(st.sampled_from([1, -1]))
    return action


finite_in_box = st.floats(-2, 2)
non_numeric_actions = st.one_of(
    object_array_with_junk(),
    st.lists(st.text(alphabet="abcxyz", max_size=3), min_size=4, max_size=4),  # words
    hnp.arrays(np.float64, 4, elements=finite_in_box).map(lambda a: a.astype(str)),  # numeric strings
    hnp.arrays(
        np.complex128, 4, elements=st.complex_numbers(max_magnitude=2, allow_nan=False, allow_infinity=False)
    ).filter(lambda a: bool(np.any(a.imag != 0))),
    st.lists(st.complex_numbers(max_magnitude=2, allow_nan=False), min_size=4, max_size=4).filter(
        lambda v: any(z.imag != 0 for z in v)
    ),
    st.lists(st.lists(finite_in_box, min_size=1, max_size=4), min_size=2, max_size=4).filter(
        lambda rows: len({len(r) for r in rows}) > 1  # ragged
    ),
    huge_python_ints(),
    st.dictionaries(st.text(alphabet="abc", max_size=3), finite_in_box, min_size=1, max_size=4),
    st.text(alphabet="abcxyz", max_size=6),
    st.none(),
)


@BOTH_ENVS
@SETTINGS
@given(action=non_numeric_actions)
@example(action=np.array(["0.5", "0.1", "0.0", "0.2"]))  # numpy would parse these strings
@example(action=np.array([0.1 + 1j, 0.0, 0.0, 0.2]))  # numpy would drop the imaginary part (a warning)
@example(action=[[0.1, 0.2], [0.3]])
@example(action=[2**1024, 0, 0, 0])
@example(action=np.array([None, 0.0, 0.0, 0.0], dtype=object))
def test_non_numeric_actions_raise(made, through, action) -> None:
    """Strings, complex numbers, None, dicts, ragged lists, ints beyond float64: an error naming the action.

    ``Box(-1, 1, (4,), float64).contains`` rejects them; the env must not guess (parse a string, drop an
    imaginary part) nor fail inside numpy ("could not convert string to float", "inhomogeneous shape").
    """
    env = _env(made, through)
    env.reset(seed=0)
    before = _snapshot(made)
    with pytest.raises((TypeError, ValueError), match="action"):
        env.step(action)
    _assert_unchanged(made, before)
    env.step(np.zeros(4))


# ---------------------------------------------------------------------------------------------- reset options
valid_winds = st.one_of(
    st.lists(finite_in_box, min_size=8, max_size=8),
    st.lists(finite_in_box, min_size=8, max_size=8).map(tuple),
    hnp.arrays(np.float64, 8, elements=finite_in_box),
)
starts = st.tuples(st.integers(0, 9), st.none() | valid_winds)


def _start(made, start: tuple) -> tuple:
    """Put the env on a (generated) task, then return its snapshot."""
    mdp, wind_params = start
    made.reset(options={"mdp": mdp, "wind_params": wind_params})
    return _snapshot(made)


unknown_keys = st.one_of(
    st.text(max_size=8).filter(lambda k: k not in ("mdp", "wind_params")),
    st.integers(),
    st.none(),
    st.floats(),
    st.tuples(st.integers()),
)
any_values = st.one_of(
    st.none(), st.integers(-5, 15), st.floats(), st.text(max_size=3), st.lists(st.floats())
)


@SETTINGS
@given(
    unknown=st.dictionaries(unknown_keys, any_values, min_size=1, max_size=3),
    known=st.fixed_dictionaries({}, optional={"mdp": st.integers(0, 9), "wind_params": valid_winds}),
    start=starts,
)
@example(unknown={"seed": 1}, known={}, start=(0, None))
@example(unknown={1: 0, "seed": 0}, known={}, start=(0, None))  # keys that do not sort together
@example(unknown={None: 0}, known={"mdp": 3}, start=(0, None))
def test_unknown_reset_options_raise(made, unknown, known, start) -> None:
    """Any unknown key (of any type) raises, listing the allowed options, and changes nothing."""
    before = _start(made, start)
    with pytest.raises(ValueError, match="unknown reset options") as info:
        made.reset(options={**known, **unknown})
    assert "'mdp'" in str(info.value) and "'wind_params'" in str(info.value)
    _assert_unchanged(made, before)


mdp_values = st.one_of(
    st.integers(-3, 12),
    st.integers(0, 9).map(np.int64),
    st.booleans(),
    st.floats(),  # NaN, inf and integral floats such as 3.0 included
    st.text(max_size=2),
    st.none(),
    st.lists(st.integers(0, 9), max_size=2),
)


@st.composite
def non_finite_winds(draw) -> list[float]:
    wind = draw(st.lists(finite_in_box, min_size=8, max_size=8))
    wind[draw(st.integers(0, 7))] = draw(st.sampled_from(NON_FINITE))
    return wind


wind_values = st.one_of(
    st.none(),  # the MDP's table wind
    valid_winds,
    st.lists(finite_in_box, max_size=10),  # valid only with 8 values
    non_finite_winds(),
    st.floats(),  # one value, NaN included
    st.text(alphabet="abc", max_size=4),
    st.dictionaries(st.text(alphabet="ab", max_size=2), finite_in_box, max_size=8),
)


def _valid_mdp(mdp) -> bool:
    """Documented: an integer 0..9 (``bool`` is not an MDP)."""
    return isinstance(mdp, int | np.integer) and not isinstance(mdp, bool) and 0 <= int(mdp) <= 9


def _valid_wind(wind) -> bool:
    """Documented for version 2009: None (the MDP's wind) or 8 finite numbers."""
    if wind is None:
        return True
    if not isinstance(wind, list | tuple | np.ndarray):
        return False
    return len(wind) == 8 and all(math.isfinite(v) for v in wind)


@SETTINGS
@given(
    options=st.fixed_dictionaries({}, optional={"mdp": mdp_values, "wind_params": wind_values}),
    start=starts,
)
@example(options={"mdp": 3, "wind_params": [0.1] * 7}, start=(0, None))  # a valid MDP with a bad wind
@example(options={"mdp": 5, "wind_params": [0.1] * 7 + [math.nan]}, start=(2, None))
@example(options={"mdp": math.nan}, start=(0, None))
@example(options={"mdp": np.int64(4), "wind_params": None}, start=(1, [0.2] * 8))
@example(options={}, start=(6, [0.3] * 8))
def test_reset_option_values(made, options, start) -> None:
    """Valid values set the task as documented; a bad MDP or wind raises, naming it, and changes nothing."""
    before = _start(made, start)
    if "mdp" in options and not _valid_mdp(options["mdp"]):
        with pytest.raises(ValueError, match=r"mdp must be an integer in 0\.\.9"):
            made.reset(options=options)
        _assert_unchanged(made, before)
        return
    if "wind_params" in options and not _valid_wind(options["wind_params"]):
        with pytest.raises(ValueError, match="wind_params"):
            made.reset(options=options)
        # a rejected reset leaves the task alone: no env whose mdp is the new one but whose wind the old one
        _assert_unchanged(made, before)
        return
    obs, info = made.reset(options=options)
    np.testing.assert_array_equal(obs, np.zeros(12))
    env = made.unwrapped
    mdp = int(options.get("mdp", before[2]))
    if "wind_params" in options:
        raw = options["wind_params"]
        wind_params = None if raw is None else tuple(float(v) for v in raw)
    else:  # {"mdp": k} drops explicit wind parameters; no option keeps them
        wind_params = None if "mdp" in options else before[3]
    assert env.mdp == mdp
    assert env.wind_params == wind_params
    assert env.wind == wind_model("2009", wind_params, mdp=mdp)
    np.testing.assert_array_equal(info["wind"], env.wind.at(0, 0))

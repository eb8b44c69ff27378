"""Fuzzing (hypothesis) of PILCO's user-facing inputs (issue "Reliability under faults", item 4).

``model.predict`` with generated observations, ``PILCO.load`` of truncated and foreign files,
``model.set_env`` with envs of other spaces. Each generated input gives a correct result or an error that
names the problem: never a NaN action, a bare torch/numpy error, an ``AssertionError`` or a ``KeyError`` from
deep inside SB3.
This extends ``test_bad_input.py`` (fixed bad spaces, settings and env outputs) and ``test_save_load.py``
(round trips). One model, built once per module and never trained: an untrained PILCO model predicts.
"""

from __future__ import annotations

import gzip
import io
import json
import math
import re
import string
import zipfile
from pathlib import PurePosixPath
from typing import Literal

import numpy as np
import pytest
from gymnasium import spaces
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from stable_baselines3 import PPO, SAC

from sb3_pilco import PILCO
from tests.support.pilco_envs import ToyEnv, pendulum, tiny_pilco

pytestmark = pytest.mark.filterwarnings("ignore::sb3_pilco.common.warnings.PILCOWarning")

SETTINGS = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
OBS_DIM = 3  # Pendulum-v1: cos θ, sin θ, θ̇
NON_FINITE = (math.nan, math.inf, -math.inf)
# A load error names the file's problem: not a (complete) zip file, or not a PILCO model. The files are
# BytesIO objects, so no path in the message can match by accident.
LOAD_ERROR = r"(?i)zip|pilco"


@pytest.fixture(scope="module")
def model() -> PILCO:
    return PILCO("LinearPolicy", pendulum(), **tiny_pilco("LinearPolicy"))


@pytest.fixture(scope="module")
def saved(model, tmp_path_factory) -> bytes:
    """The bytes of the model's zip, saved to a file."""
    path = tmp_path_factory.mktemp("saved") / "model.zip"
    model.save(path)
    return path.read_bytes()


# ---------------------------------------------------------------------------------------------- predict
REAL_DTYPES = (np.float16, np.float32, np.float64, np.int8, np.int32, np.int64, np.uint8, np.bool_)
FLOAT_DTYPES = (np.float16, np.float32, np.float64)
#: the ``width`` of ``st.floats`` for a float dtype's itemsize
FLOAT_WIDTHS: dict[int, Literal[16, 32, 64]] = {2: 16, 4: 32, 8: 64}
obs_shapes = st.one_of(st.just((OBS_DIM,)), st.integers(1, 8).map(lambda b: (b, OBS_DIM)))


def _finite_elements(dtype: np.dtype) -> st.SearchStrategy:
    """Finite values of ``dtype``, huge ones included (float64 below 1e300, so that ``W x`` stays finite)."""
    dtype = np.dtype(dtype)
    if dtype.kind == "f":
        width = FLOAT_WIDTHS[dtype.itemsize]
        if width == 64:
            return st.floats(-1e300, 1e300, allow_nan=False, allow_infinity=False, width=width)
        return st.floats(allow_nan=False, allow_infinity=False, width=width)
    if dtype.kind == "b":
        return st.booleans()
    info = np.iinfo(dtype)
    return st.integers(max(int(info.min), -(2**31)), min(int(info.max), 2**31))


def observations(dtypes: tuple = REAL_DTYPES, shapes: st.SearchStrategy = obs_shapes) -> st.SearchStrategy:
    return st.tuples(st.sampled_from(dtypes), shapes).flatmap(
        lambda a: hnp.arrays(a[0], a[1], elements=_finite_elements(a[0]))
    )


def _as_form(obs: np.ndarray, form: str):
    if form == "array":
        return obs
    if form == "list":
        return obs.tolist()
    return tuple(obs.tolist())


FORMS = ("array", "list", "tuple")


@SETTINGS
@given(obs=observations(), form=st.sampled_from(FORMS))
@example(obs=np.array([1e300, -1e300, 5e-324]), form="array")
@example(obs=np.full((2, OBS_DIM), np.finfo(np.float16).max, dtype=np.float16), form="list")
@example(obs=np.array([True, False, True]), form="tuple")
def test_predict_accepts_real_observations(model, obs, form) -> None:
    """Any finite real observation (any dtype, list, tuple, single or batch) gives an in-bounds action.

    The maths runs in float64, so the action equals the action of the observation cast to float64.
    """
    action, state = model.predict(_as_form(obs, form), deterministic=True)
    space = model.action_space
    assert state is None
    assert action.shape == (*obs.shape[:-1], *space.shape) and action.dtype == space.dtype
    assert np.all(np.isfinite(action))
    assert np.all(action >= space.low) and np.all(action <= space.high)
    np.testing.assert_array_equal(action, model.predict(obs.astype(np.float64), deterministic=True)[0])


@SETTINGS
@given(
    batch=hnp.arrays(np.float64, st.tuples(st.integers(1, 8), st.just(OBS_DIM)), elements=st.floats(-10, 10))
)
def test_predict_batch_rows_are_single_predictions(model, batch) -> None:
    actions, _ = model.predict(batch, deterministic=True)
    singles = np.stack([model.predict(row, deterministic=True)[0] for row in batch])
    np.testing.assert_allclose(actions, singles, rtol=1e-6, atol=1e-6)


@SETTINGS
@given(
    obs=observations(FLOAT_DTYPES),
    bad=st.lists(st.tuples(st.integers(0, 100), st.sampled_from(NON_FINITE)), min_size=1, max_size=3),
    form=st.sampled_from(FORMS),
)
@example(obs=np.zeros(OBS_DIM), bad=[(0, math.nan)], form="array")
@example(obs=np.zeros((4, OBS_DIM), dtype=np.float32), bad=[(7, math.inf)], form="list")
def test_predict_rejects_non_finite_observations(model, obs, bad, form) -> None:
    """NaN or ±inf anywhere in the observation: a ``ValueError`` naming it, not a NaN action."""
    obs = obs.copy()
    for index, value in bad:
        obs.flat[index % obs.size] = value
    with pytest.raises(ValueError, match=r"(?s)finite.*observation|observation.*finite"):
        model.predict(_as_form(obs, form), deterministic=True)


wrong_obs_shapes = hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=5).filter(
    lambda s: s != (OBS_DIM,) and not (len(s) == 2 and s[1] == OBS_DIM)
)


@SETTINGS
@given(shape=wrong_obs_shapes, as_list=st.booleans())
@example(shape=(), as_list=False)  # a scalar
@example(shape=(), as_list=True)  # a Python float
@example(shape=(2,), as_list=False)
@example(shape=(4,), as_list=True)
@example(shape=(OBS_DIM, 1), as_list=False)
@example(shape=(2, 2, OBS_DIM), as_list=False)
@example(shape=(0,), as_list=False)
def test_predict_rejects_wrong_shapes(model, shape, as_list) -> None:
    """Only (3,) or (batch, 3): SB3's ``ValueError`` names the observation shape."""
    obs = np.full(shape, 0.5)
    with pytest.raises(ValueError, match="observation shape"):
        model.predict(obs.tolist() if as_list else obs)


# Entries that are no real number; letters only, so that no string parses as a float ("nan", "inf", "1e3").
junk = st.one_of(
    st.none(),
    st.text(alphabet="abcxyz", max_size=4),
    st.dictionaries(st.text(alphabet="ab", max_size=2), st.integers(), max_size=2),
    st.lists(st.floats(-1, 1), min_size=2, max_size=3),
)


@st.composite
def object_array_with_junk(draw) -> np.ndarray:
    obs = np.empty(OBS_DIM, dtype=object)
    obs[:] = draw(st.lists(st.floats(-1, 1), min_size=OBS_DIM, max_size=OBS_DIM))
    for index in draw(st.sets(st.integers(0, OBS_DIM - 1), min_size=1)):
        obs[index] = draw(junk)
    return obs


finite_small = st.floats(-10, 10)
non_numeric_observations = st.one_of(
    object_array_with_junk(),
    hnp.arrays(np.float64, OBS_DIM, elements=finite_small).map(lambda a: a.astype(str)),  # numeric strings
    hnp.arrays(
        np.complex128,
        OBS_DIM,
        elements=st.complex_numbers(max_magnitude=10, allow_nan=False, allow_infinity=False),
    ).filter(lambda a: bool(np.any(a.imag != 0))),
    st.lists(st.lists(finite_small, min_size=1, max_size=4), min_size=2, max_size=4).filter(
        lambda rows: len({len(r) for r in rows}) > 1  # ragged
    ),
    st.dictionaries(
        st.sampled_from(["obs", "observation", "state"]),
        hnp.arrays(np.float64, OBS_DIM, elements=finite_small),
        min_size=1,
    ),
    st.text(alphabet="abcxyz", max_size=6),
    st.none(),
)


@SETTINGS
@given(obs=non_numeric_observations)
@example(obs=np.array([None, 0.0, 0.0], dtype=object))  # torch: "can't convert np.ndarray of type object"
@example(obs=np.array(["0.1", "0.2", "0.3"]))
@example(obs=np.array([0.1 + 1j, 0.0, 0.0]))  # torch would drop the imaginary part (a warning)
@example(obs=[[0.1, 0.2, 0.3], [0.1]])  # numpy: "inhomogeneous shape"
@example(obs={"obs": np.zeros(OBS_DIM)})  # SB3: an AssertionError
def test_predict_rejects_non_numeric_observations(model, obs) -> None:
    """Strings, complex numbers, None, dicts, ragged lists: an error that names the observation."""
    with pytest.raises((TypeError, ValueError), match="observation"):
        model.predict(obs)


@SETTINGS
@given(obs=observations(shapes=st.just((OBS_DIM,))), info=st.dictionaries(st.text(max_size=4), st.integers()))
def test_predict_rejects_the_reset_tuple(model, obs, info) -> None:
    """``obs, info = env.reset()`` passed whole: SB3's ``ValueError`` names the tuple."""
    with pytest.raises(ValueError, match="tuple"):
        model.predict((obs, info))


# ---------------------------------------------------------------------------------------------- load
def test_load_cut_at_member_boundaries(model, saved) -> None:
    """The saved zip cut at the start, the middle and the end of each member, and before the directory.

    After a cut behind a stored ``.pth`` member (itself a zip written by ``torch.save``), ``zipfile`` finds
    that member's end record and opens it as the archive; SB3 then fails an ``assert data is not None``.
    """
    loaded = PILCO.load(io.BytesIO(saved))  # the whole file loads
    obs = np.linspace(-1.0, 1.0, 4 * OBS_DIM).reshape(4, OBS_DIM)
    np.testing.assert_array_equal(loaded.predict(obs)[0], model.predict(obs)[0])
    with zipfile.ZipFile(io.BytesIO(saved)) as archive:
        members = archive.infolist()
        directory = archive.start_dir
    cuts = {0: "empty file", directory: "before the central directory", len(saved) - 1: "last byte missing"}
    for info in members:
        cuts[info.header_offset] = f"before member {info.filename!r}"
        # about the middle of the member's data (the local header is 30 bytes, the name, an extra field)
        cuts[info.header_offset + 30 + len(info.filename) + info.compress_size // 2] = (
            f"inside member {info.filename!r}"
        )
    for i, info in enumerate(members[:-1]):
        cuts[members[i + 1].header_offset] = f"right after member {info.filename!r}"
    for cut, where in sorted(cuts.items()):
        try:
            PILCO.load(io.BytesIO(saved[:cut]))
        except ValueError as error:
            assert re.search(LOAD_ERROR, str(error)), f"cut at byte {cut} ({where}): {error}"
        except Exception as error:  # any other type is the failure this test reports
            pytest.fail(f"cut at byte {cut} of {len(saved)} ({where}): {type(error).__name__}: {error}")
        else:
            pytest.fail(f"cut at byte {cut} of {len(saved)} ({where}) loaded")


def test_load_takes_what_sb3_takes(model, saved, tmp_path) -> None:
    """A path and an open buffered binary file load; an unbuffered or a text file is a ``TypeError``."""
    path = tmp_path / "model.zip"
    path.write_bytes(saved)
    obs = np.linspace(-1.0, 1.0, 4 * OBS_DIM).reshape(4, OBS_DIM)
    expected = model.predict(obs)[0]
    with open(path, "rb") as file:
        np.testing.assert_array_equal(PILCO.load(file).predict(obs)[0], expected)
    np.testing.assert_array_equal(PILCO.load(path).predict(obs)[0], expected)
    np.testing.assert_array_equal(PILCO.load(str(path)[: -len(".zip")]).predict(obs)[0], expected)
    np.testing.assert_array_equal(PILCO.load(PurePosixPath(path)).predict(obs)[0], expected)  # any PathLike
    np.testing.assert_array_equal(PILCO.load(io.BytesIO(saved)).predict(obs)[0], expected)
    for mode, buffering in (("rb", 0), ("r", -1)):
        with open(path, mode, buffering=buffering) as file, pytest.raises(TypeError, match="buffered binary"):
            PILCO.load(file)
    with gzip.GzipFile(path, "rb") as file, pytest.raises(TypeError, match="buffered binary"):
        PILCO.load(file)  # a BufferedIOBase that SB3 does not open


@SETTINGS
@given(data=st.data())
def test_load_truncated_file_raises(saved, data) -> None:
    cut = data.draw(st.integers(0, len(saved) - 1), label="cut")
    with pytest.raises(ValueError, match=LOAD_ERROR):
        PILCO.load(io.BytesIO(saved[:cut]))


SB3_MEMBERS = (
    "data",
    "policy.pth",
    "pytorch_variables.pth",
    "policy.optimizer.pth",
    "_stable_baselines3_version",
    "system_info.txt",
)
# JSON keys without ":" (SB3 unpickles a dict with a ":serialized:" key; random data is never unpickled here).
json_keys = st.text(alphabet=string.ascii_letters + "_", max_size=10)
json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers()
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=8),
    lambda children: st.lists(children, max_size=3) | st.dictionaries(json_keys, children, max_size=3),
    max_leaves=10,
)
member_contents = st.one_of(st.binary(max_size=64), json_values.map(lambda v: json.dumps(v).encode()))
member_names = st.one_of(
    st.sampled_from(SB3_MEMBERS), st.text(alphabet=string.ascii_lowercase + "._-", min_size=1, max_size=12)
)


def _zip(members: dict[str, bytes]) -> io.BytesIO:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for name, content in members.items():
            archive.writestr(name, content)
    buffer.seek(0)
    return buffer


@SETTINGS
@given(members=st.dictionaries(member_names, member_contents, max_size=6))
@example(members={})  # SB3: AssertionError "No data found in the saved file"
@example(members={"data": b"{}"})  # SB3: KeyError (no observation_space)
@example(members={"data": b"[1, 2]"})  # SB3: AttributeError ('list' object has no attribute 'items')
@example(members={"data": b"\x80garbage"})  # UnicodeDecodeError
@example(members={"data": b"not json"})  # JSONDecodeError
@example(members={"data": b"{}", "policy.pth": b"garbage"})  # torch.load of garbage
@example(members={"policy.pth": b"true"})  # torch's unpickler: IndexError on an empty stack
def test_load_foreign_zip_raises(members) -> None:
    """A valid zip that is no PILCO model (random members and contents): a ``ValueError`` saying so."""
    with pytest.raises(ValueError, match=LOAD_ERROR):
        PILCO.load(_zip(members))


@pytest.mark.parametrize("algorithm", [PPO, SAC], ids=["PPO", "SAC"])
def test_load_other_algorithm_raises(algorithm) -> None:
    """An SB3 PPO/SAC zip is a valid SB3 file, but no PILCO model: a ``ValueError`` saying so."""
    kwargs = {"n_steps": 64, "batch_size": 64} if algorithm is PPO else {"buffer_size": 100}
    other = algorithm("MlpPolicy", pendulum(), seed=0, device="cpu", **kwargs)
    buffer = io.BytesIO()
    other.save(buffer)
    buffer.seek(0)
    with pytest.raises(ValueError, match=r"(?i)pilco"):
        PILCO.load(buffer)


# ---------------------------------------------------------------------------------------------- set_env
def _assert_model_unchanged(model, env_before) -> None:
    assert model.get_env() is env_before
    assert model.observation_space.shape == (OBS_DIM,)
    model.predict(np.zeros(OBS_DIM, dtype=np.float32))  # still usable


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    dim=st.integers(1, 6),
    dtype=st.sampled_from([np.float32, np.float64]),
    high=st.integers(1, 100).map(float),  # exact in float32: no precision warning from Box
)
@example(dim=4, dtype=np.float32, high=8.0)
@example(dim=2, dtype=np.float64, high=10.0)
def test_set_env_with_another_observation_space_raises(model, dim, dtype, high) -> None:
    observation_space = spaces.Box(-high, high, (dim,), dtype)
    assume(observation_space != model.observation_space)
    env_before = model.get_env()
    env = ToyEnv(observation_space=observation_space, action_space=model.action_space)
    with pytest.raises(ValueError, match="Observation spaces do not match"):
        model.set_env(env)
    _assert_model_unchanged(model, env_before)


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    dim=st.integers(1, 3),
    dtype=st.sampled_from([np.float32, np.float64]),
    high=st.integers(1, 40).map(lambda k: k / 4),  # exact in float32
)
@example(dim=2, dtype=np.float32, high=2.0)
def test_set_env_with_another_action_space_raises(model, dim, dtype, high) -> None:
    action_space = spaces.Box(-high, high, (dim,), dtype)
    assume(action_space != model.action_space)
    env_before = model.get_env()
    env = ToyEnv(observation_space=model.observation_space, action_space=action_space)
    with pytest.raises(ValueError, match="Action spaces do not match"):
        model.set_env(env)
    _assert_model_unchanged(model, env_before)


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(shape=hnp.array_shapes(min_dims=2, max_dims=3, min_side=1, max_side=4))
def test_set_env_with_multi_dimensional_observations_raises(model, shape) -> None:
    env_before = model.get_env()
    env = ToyEnv(observation_space=spaces.Box(-1.0, 1.0, shape, np.float64), action_space=model.action_space)
    with pytest.raises(ValueError, match="multi-dimensional observations"):
        model.set_env(env)
    _assert_model_unchanged(model, env_before)

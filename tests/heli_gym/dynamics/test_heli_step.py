"""The batched control step of spec §4.3, through the simulator, against a plain-Python transcription."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from heli_gym.dynamics.params import DEFAULT_PARAMS as P
from heli_gym.dynamics.state import S_NOISE, S_POS, S_QUAT, S_RATE, S_VEL, HeliState
from heli_gym.dynamics.step import OUT_SIZE, OUT_TERMS, OUT_WIND
from heli_gym.dynamics.wind import WindModel, wind_time
from heli_gym.envs.simulator import BatchStep, HeliBatch
from heli_gym.tasks.reward import REWARD_TERMS


# --------------------------------------------------------------------- plain-Python reference of §4.3
def _mul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def _rot(q, v):
    r = _mul(_mul(q, (*v, 0.0)), (-q[0], -q[1], -q[2], q[3]))
    return r[:3]


def _inv(q):
    return (-q[0], -q[1], -q[2], q[3])


def _rotvec(phi):
    angle = math.sqrt(phi[0] ** 2 + phi[1] ** 2 + phi[2] ** 2)
    if angle < 1e-4:
        half = [c / 2.0 for c in phi]
        return (*half, math.sqrt(1.0 - (half[0] ** 2 + half[1] ** 2 + half[2] ** 2)))
    s = math.sin(angle / 2.0)
    return (phi[0] / angle * s, phi[1] / angle * s, phi[2] / angle * s, math.cos(angle / 2.0))


def reference_step(row, n, crashed, action, eps, wind: WindModel, check_altitude=False):
    """One control step, transcribed from the spec text (not from the package)."""
    vel, pos = list(row[S_VEL : S_VEL + 3]), list(row[S_POS : S_POS + 3])
    w, q = list(row[S_RATE : S_RATE + 3]), tuple(row[S_QUAT : S_QUAT + 4])
    noise = list(row[S_NOISE : S_NOISE + 6])
    a = [min(max(x, -1.0), 1.0) for x in action]
    for i in range(6):
        noise[i] = 0.8 * noise[i] + (0.3999999999999999 * eps[i]) * P.noise_std[i]
    for k in range(10):
        wn, we = wind.at(n, k)
        pos = [pos[i] + 0.01 * vel[i] for i in range(3)]
        uvw, wb = _rot(_inv(q), vel), _rot(_inv(q), (wn, we, 0.0))
        f = (
            -0.18 * (uvw[0] + wb[0]) + noise[0],
            -0.43 * (uvw[1] + wb[1]) + -0.54 + noise[1],
            -0.49 * uvw[2] + -42.15 * a[3] + noise[2],
        )
        acc = _rot(q, f)
        vel = [
            vel[0] + 0.01 * (acc[0] + 0.0),
            vel[1] + 0.01 * (acc[1] + 0.0),
            vel[2] + 0.01 * (acc[2] + 9.81),
        ]
        q = _mul(q, _rotvec((w[0] * 0.01, w[1] * 0.01, w[2] * 0.01)))
        dw = (-12.78 * w[0] + 33.04 * a[0] + noise[3], -10.12 * w[1] + -33.32 * a[1] + noise[4],
              -8.16 * w[2] + 70.54 * a[2] + noise[5])  # fmt: skip
        w = [w[i] + 0.01 * dw[i] for i in range(3)]
        crash = abs(pos[0]) > 20 or abs(pos[1]) > 20 or abs(pos[1]) > 20  # E twice, never D
        crash = crash or (check_altitude and abs(pos[2]) > 20)
        crash = crash or any(abs(v) > 5.0 for v in vel) or any(abs(r) > 12.566 for r in w)
        crashed = crashed or crash or abs(q[3]) < 0.9659258262890683
    n += 1
    if crashed or n >= 6000:
        reward = -(P.crash_penalty_per_step * float(6000 - n)) + 0.0
    else:
        reward = -sum(x * x for x in [*vel, *pos, *w, *q[:3]])
    obs = [*_rot(_inv(q), vel), *_rot(_inv(q), pos), *w, *q[:3]]
    bounds = [5.0] * 3 + [20.0] * 3 + [12.566] * 3 + [1.0] * 3
    obs = [min(max(o, -b), b) for o, b in zip(obs, bounds, strict=True)]
    return [*vel, *pos, *w, *q, *noise], n, crashed, reward, obs


def _random_batch(rng: np.random.Generator, batch: int) -> HeliState:
    state = HeliState.initial(batch)
    state.values[:, S_VEL : S_VEL + 3] = rng.normal(0, 2.0, (batch, 3))
    state.values[:, S_POS : S_POS + 3] = rng.normal(0, 12.0, (batch, 3))
    state.values[:, S_RATE : S_RATE + 3] = rng.normal(0, 1.0, (batch, 3)) * rng.choice(
        [1e-4, 1e-2, 3], (batch, 1)
    )
    q = rng.normal(0, 0.1, (batch, 4))
    q[:, 3] = 1.0
    state.values[:, S_QUAT : S_QUAT + 4] = q / np.linalg.norm(q, axis=1, keepdims=True)
    state.values[:, S_NOISE : S_NOISE + 6] = rng.normal(0, 0.2, (batch, 6))
    state.n[:] = rng.integers(0, 6000, batch)
    state.n[:3] = 5999
    state.crashed[:] = rng.random(batch) < 0.1
    return state


def _step_from(
    batch: HeliBatch, start: HeliState, actions: np.ndarray, seed: int
) -> tuple[BatchStep, np.ndarray]:
    """One step of ``batch`` from the state ``start`` (copied in); also the ε it drew.

    With ``rng="numpy"`` a step draws its ``(B, 6)`` ε from ``np_random`` in one call, so a generator with
    the same seed gives them.
    """
    batch.state.values[:] = start.values
    batch.state.n[:] = start.n
    batch.state.crashed[:] = start.crashed
    batch.np_random = np.random.default_rng(seed)
    eps = np.random.default_rng(seed).standard_normal((batch.num_envs, 6))
    return batch.step(actions), eps


# Batches covering every wind kind: the ten sinusoidal winds of 2009, a static 2008 wind, no wind.
WIND_BATCHES: tuple[dict[str, Any], ...] = (
    {"version": "2009", "mdp": [i % 10 for i in range(62)]},
    {"version": "2008", "wind_params": (0.3, -0.7), "num_envs": 1},
    {"version": "none", "num_envs": 1},
)


@pytest.mark.parametrize("check_altitude", [False, True])
def test_batched_core_matches_reference_transcription(check_altitude: bool) -> None:
    rng = np.random.default_rng(3)
    terminated = []
    for seed, options in enumerate(WIND_BATCHES):
        kwargs = dict(options)
        num_envs = int(kwargs.pop("num_envs", len(kwargs.get("mdp", []))))
        batch = HeliBatch(num_envs, check_altitude=check_altitude, **kwargs)
        state = _random_batch(rng, num_envs)
        actions = rng.uniform(-1.5, 1.5, (num_envs, 4))
        result, eps = _step_from(batch, state, actions, seed)
        after = batch.state
        for b in range(num_envs):
            row, n, crashed, reward, obs = reference_step(
                state.values[b],
                int(state.n[b]),
                bool(state.crashed[b]),
                actions[b],
                eps[b],
                batch.winds[b],
                check_altitude,
            )
            np.testing.assert_array_equal(after.values[b], row)
            assert (after.n[b], after.crashed[b]) == (n, crashed)
            assert result.reward[b] == reward
            np.testing.assert_array_equal(result.observation[b], obs)
        np.testing.assert_array_equal(result.terminated, after.crashed)
        assert result.truncated.tolist() == ((after.n >= 6000) & ~after.crashed).tolist()
        terms = result.raw[:, OUT_TERMS : OUT_TERMS + len(REWARD_TERMS)]
        np.testing.assert_allclose(terms.sum(axis=1), result.reward, rtol=1e-13, atol=0)
        terminated.append(result.terminated)
        wind = result.raw[:, OUT_WIND : OUT_WIND + 2]
        if options["version"] == "2008":
            assert wind.tolist() == [[1.5, -3.5]]
        if options["version"] == "none":
            assert wind.tolist() == [[0.0, 0.0]]
    every = np.concatenate(terminated)
    assert every.any() and (~every).any()


def test_rows_are_independent() -> None:
    """A row's step does not depend on the batch it is in (B = 1 vs B = 16), nor does its Java stream."""
    rng = np.random.default_rng(5)
    start = _random_batch(rng, 16)
    actions = rng.uniform(-1, 1, (16, 4))
    seeds = list(range(100, 116))

    def stepped(rows: slice) -> HeliBatch:
        batch = HeliBatch(rows.stop - rows.start, mdp=6, rng="java")
        batch.reset(seeds=seeds[rows])
        batch.state.values[:] = start.values[rows]
        batch.state.n[:] = start.n[rows]
        batch.state.crashed[:] = start.crashed[rows]
        batch.step(actions[rows])
        return batch

    full = stepped(slice(0, 16))
    for b in (0, 7, 15):
        one = stepped(slice(b, b + 1))
        np.testing.assert_array_equal(one.state.values[0], full.state.values[b])
        assert (one.state.n[0], one.state.crashed[0]) == (full.state.n[b], full.state.crashed[b])


def test_sticky_crash_and_east_tested_twice_never_down() -> None:
    batch = HeliBatch(3, version="none", noise=False)
    batch.state.values[0, S_POS + 0] = 20.5  # north beyond the limit: crash
    batch.state.values[1, S_POS + 1] = -20.5  # east beyond the limit: crash
    batch.state.values[2, S_POS + 2] = 30.0  # down (altitude) beyond the limit: no crash (§4.3 step 3.8)
    hover = np.tile([0.02, 0.0, 0.0, 0.23], (3, 1))
    assert batch.step(hover).terminated.tolist() == [True, True, False]
    batch.state.values[0, S_POS] = 0.0
    assert batch.step(hover).terminated[0]  # sticky


def test_non_finite_action_rejected_without_change() -> None:
    batch = HeliBatch(2)
    batch.reset(seeds=[0, None])
    generator = batch.np_random.bit_generator.state
    actions = np.array([[0.0, 0.0, 0.0, 0.2], [0.0, np.inf, 0.0, 0.2]])
    with pytest.raises(ValueError, match="row 1"):
        batch.step(actions)
    with pytest.raises(ValueError, match="shape"):
        batch.step(np.zeros((3, 4)))
    np.testing.assert_array_equal(batch.state.values, HeliState.initial(2).values)
    assert not batch.state.n.any() and batch.np_random.bit_generator.state == generator  # nothing drawn


def test_output_layout_constants() -> None:
    assert OUT_SIZE == 39 and len(REWARD_TERMS) == 5
    assert wind_time(0, 0) == 0.0

"""The simulator HeliBatch behind the env (B = 1) and the vector env; the physics without the task."""

from __future__ import annotations

import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from heli_gym.baselines import weak_baseline
from heli_gym.dynamics.state import S_NOISE, S_POS, S_QUAT, S_RATE, S_VEL, HeliState
from heli_gym.dynamics.step import OUT_SIZE, StepArrays, step_kernel
from heli_gym.dynamics.wind import WindMemo, WindModel
from heli_gym.envs.heli_competition import HeliCompetitionEnv
from heli_gym.envs.simulator import END_TERMINATED, END_TRUNCATED, HeliBatch, step_and_reward
from heli_gym.tasks.mdps import MDPS_2009
from heli_gym.tasks.reward import write_rewards

REPO_ROOT = Path(__file__).resolve().parents[3]


def test_physics_does_not_import_the_task() -> None:
    code = (
        "import sys, heli_gym.dynamics.step\n"
        "print(sorted(m for m in sys.modules if m.startswith(('heli_gym.tasks', 'heli_gym.envs'))))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO_ROOT, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


# Run in fresh processes, so that the second run loads both kernels from numba's disk cache.
_KERNELS_APART = """
import numba, numpy as np
from heli_gym.dynamics.step import OUT_SIZE, step_kernel, step_kernel_parallel
from heli_gym.envs.simulator import HeliBatch

serial, threaded = (HeliBatch(8, mdp=list(range(8)), parallel=True) for _ in range(2))
actions = np.tile([0.02, 0.0, 0.0, 0.23], (8, 1))
outs = np.zeros((2, 8, OUT_SIZE))
for _ in range(3):
    assert step_kernel(serial._kernel_fields, actions, outs[0]) == -1
try:
    numba.threading_layer()
    print("the serial kernel started numba's threads")
except ValueError:  # no threaded code has run
    pass
for _ in range(3):
    assert step_kernel_parallel(threaded._kernel_fields, actions, outs[1]) == -1
numba.threading_layer()  # raises if the threaded kernel ran serial code
print("same bits" if np.array_equal(outs[0], outs[1]) else "different bits")
print("same state" if np.array_equal(serial.state.n, threaded.state.n) else "different state")
"""


def test_serial_and_threaded_kernels_are_cached_apart() -> None:
    """One source, two compilations: numba's disk cache gives each kernel its own machine code, same bits."""
    for _ in range(2):  # the first run may compile and save, the second loads from the cache
        run = subprocess.run(
            [sys.executable, "-c", _KERNELS_APART], cwd=REPO_ROOT, capture_output=True, text=True, timeout=600
        )
        assert run.returncode == 0, run.stderr
        assert run.stdout.split("\n")[:2] == ["same bits", "same state"], run.stdout


def _random_rows(rng: np.random.Generator, batch: int) -> HeliState:
    state = HeliState.initial(batch)
    state.values[:, S_VEL : S_VEL + 3] = rng.normal(0, 2.0, (batch, 3))
    state.values[:, S_POS : S_POS + 3] = rng.normal(0, 12.0, (batch, 3))
    state.values[:, S_RATE : S_RATE + 3] = rng.normal(0, 2.0, (batch, 3))
    q = rng.normal(0, 0.1, (batch, 4))
    q[:, 3] = 1.0
    state.values[:, S_QUAT : S_QUAT + 4] = q / np.linalg.norm(q, axis=1, keepdims=True)
    state.values[:, S_NOISE : S_NOISE + 6] = rng.normal(0, 0.2, (batch, 6))
    state.n[:] = rng.integers(0, 6000, batch)
    state.n[:3] = 5999
    state.crashed[:] = rng.random(batch) < 0.1
    return state


def test_fused_step_equals_physics_then_reward() -> None:
    """``step_and_reward`` is the step kernel, then the reward and the episode ends, bit for bit.

    It inlines both, and numba's cache of it checks only its own file: a failure here after an edit of
    ``heli_gym/dynamics`` or the reward means a stale cache (delete the ``*.nbi``/``*.nbc`` files).
    """
    rng = np.random.default_rng(11)
    batch = 48
    models = [WindModel.from_2009(MDPS_2009[i % 10]) for i in range(batch - 2)]
    models += [WindModel.from_2008(0.3, -0.7), WindModel.none()]
    kinds = np.array([m.kind_code for m in models])
    coefs = np.stack([m.coefficients for m in models])
    memo = WindMemo(6000)
    slots = memo.assign(kinds, coefs)
    batch_sim = HeliBatch(1)
    p, penalty = batch_sim._params_vec, batch_sim.params.crash_penalty_per_step
    actions, eps = rng.uniform(-1.5, 1.5, (batch, 4)), rng.normal(size=(batch, 6))
    start = _random_rows(rng, batch)
    fused, split = start.copy(), start.copy()
    out_fused, out_split = np.full((batch, OUT_SIZE), np.nan), np.full((batch, OUT_SIZE), np.nan)
    ends = np.zeros((2, batch), dtype=bool)

    def arrays(state: HeliState) -> StepArrays:
        return StepArrays(
            values=state.values, n=state.n, crashed=state.crashed, eps=eps, wind_kind=kinds, wind_coef=coefs,
            wind_table=memo.table, wind_slot=slots, params=p, check_altitude=False, clip_obs=True,
        )  # fmt: skip

    assert step_and_reward(*arrays(fused), actions, 6000, penalty, out_fused, ends) == -1
    assert step_kernel(arrays(split), actions, out_split) == -1  # the named structure works as well
    write_rewards(split.values, split.n, split.crashed, 6000, penalty, out_split)
    np.testing.assert_array_equal(out_fused, out_split)
    np.testing.assert_array_equal(fused.values, split.values)
    np.testing.assert_array_equal(ends[END_TERMINATED], split.crashed)
    np.testing.assert_array_equal(ends[END_TRUNCATED], (split.n >= 6000) & ~split.crashed)
    assert ends[END_TRUNCATED].any() and ends[END_TERMINATED].any()
    assert not np.isnan(out_fused).any()


@pytest.mark.parametrize("rng", ["numpy", "java"])
def test_env_is_a_batch_of_one(rng: str) -> None:
    """The env's steps are those of a ``HeliBatch(1)`` with the same seed, across episodes and tasks."""
    env = HeliCompetitionEnv(mdp=4, rng=rng, max_steps=30)
    batch = HeliBatch(1, mdp=4, rng=rng, max_steps=30)
    obs, _ = env.reset(seed=5)
    batch.reset(seeds=[5])
    for t in range(70):
        if t == 40:
            env.reset(options={"wind_params": MDPS_2009[8]})
            batch.apply_reset_options([0], [{"wind_params": MDPS_2009[8]}])
            batch.reset()
        action = weak_baseline(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        result = batch.step(action[None])
        np.testing.assert_array_equal(obs, result.observation[0])
        assert reward == result.reward[0] and info["n"] == batch.state.n[0]
        assert (terminated, truncated) == (result.terminated[0], result.truncated[0])
        if terminated or truncated:
            obs, _ = env.reset()
            batch.reset()
    assert env.wind == batch.winds[0] and env.wind_params == MDPS_2009[8]
    assert (env.mdp, env.rng, env.max_steps) == (4, rng, 30)


def test_env_options_are_the_simulators() -> None:
    env = HeliCompetitionEnv(version="2008", mdp=3, noise=False, max_steps=7)
    assert (env.version, env.noise, env.max_steps, env.mdp) == ("2008", False, 7, 3)
    assert env.observation_layout is env._batch.observation_layout
    with pytest.raises(AttributeError):
        env.max_steps = 8  # type: ignore[misc]


def test_batch_pickle_rebuilds_the_wind_memo() -> None:
    batch = HeliBatch(3, rng="java", mdp=[0, 1, 2])
    batch.reset(seeds=[1, 2, 3])
    for _ in range(10):
        batch.step(np.tile([0.02, 0.0, 0.0, 0.23], (3, 1)))
    clone = pickle.loads(pickle.dumps(batch))
    assert np.isnan(clone._wind_memo.table).all()  # only a cache: rebuilt empty
    for _ in range(10):
        actions = np.tile([0.02, 0.0, 0.0, 0.23], (3, 1))
        np.testing.assert_array_equal(batch.step(actions).raw, clone.step(actions).raw)


def test_reset_options_are_checked_before_anything_changes() -> None:
    batch = HeliBatch(2, mdp=[1, 2])
    with pytest.raises(ValueError, match="unknown reset options"):
        batch.apply_reset_options([0, 1], [{"mdp": 5}, {"seed": 1}])
    with pytest.raises(ValueError, match="mdp"):
        batch.apply_reset_options([0, 1], [{"mdp": 5}, {"mdp": 10}])
    assert batch.mdp.tolist() == [1, 2]
    with pytest.raises(ValueError, match=r"helicopter 1"):
        batch.apply_reset_options([0, 1], [{}, {"wind_params": [0.5]}])

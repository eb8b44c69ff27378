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
from heli_gym.dynamics.step import OUT_SIZE, step_kernel
from heli_gym.dynamics.wind import WindMemo, WindModel
from heli_gym.envs.heli_competition import HeliCompetitionEnv
from heli_gym.envs.simulator import HeliBatch, step_and_reward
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
    """``step_and_reward`` is the step kernel and then the reward, bit for bit.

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
    args = (actions, eps, kinds, coefs, memo.table, slots, p)
    flags = (False, True)  # check_altitude, clip_obs
    fused_args = (*args, 6000, *flags, penalty, out_fused)  # + max_steps and the penalty
    assert step_and_reward(fused.values, fused.n, fused.crashed, *fused_args) == -1
    assert step_kernel(split.values, split.n, split.crashed, *args, *flags, out_split) == -1
    write_rewards(split.values, split.n, split.crashed, 6000, penalty, out_split)
    np.testing.assert_array_equal(out_fused, out_split)
    np.testing.assert_array_equal(fused.values, split.values)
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

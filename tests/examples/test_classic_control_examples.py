"""``examples/cartpole_swingup.py`` and ``examples/classic_control.py``: smoke runs, the cost, the rules.

The smoke tests run each script as a user runs it, ``python examples/<name>.py``, in a subprocess with
``CI=1`` (tiny budgets: 10- or 20-step episodes, one random episode, at most 2 trials, a few optimiser
iterations) from an empty working folder with ``--out-dir`` in ``tmp_path``, and check what it writes and
prints. Each takes a few seconds. A smoke run cannot solve its task, so it flies its 2 trials; the trial
lengths follow from the episode lengths, and everything the summary derives is checked against its parts.
"""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch

from examples import cartpole_swingup, classic_control
from examples._trials import Evaluation
from examples.envs.cartpole_swingup import saturating_loss
from sb3_pilco import PILCO
from tests.support.examples import run_example as run_quietly

pytestmark = pytest.mark.filterwarnings("ignore::sb3_pilco.common.warnings.PILCOWarning")

SMOKE_TRIALS = 2
SUMMARY_KEYS = {
    "env",
    "seed",
    "settings",
    "solved",
    "solved_at_trial",
    "trials",
    "env_steps",
    "control_period_s",
    "experience_s",
    "wall_s",
    "cpu_s",
    "eval_s",
    "eval_episodes",
    "eval_return_mean",
    "eval_return_std",
    "eval_returns",
    "trial_lengths",
    "trial_returns",
    "trial_terminated",
    "trial_eval_return_means",
    "dataset_size",
    "model",
}


def run_example(script: str, *args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """:func:`tests.support.examples.run_example` with ``--verbose 0``."""
    return run_quietly(script, "--verbose", "0", *args, cwd=cwd)


def check_summary(folder: Path, *, env_id: str, episode_steps: int, dt: float) -> dict:
    """What every smoke run writes: the keys, the 2 capped trials, and figures consistent with each other."""
    summary = json.loads((folder / "summary.json").read_text())
    missing = SUMMARY_KEYS - set(summary)
    assert not missing, f"summary.json lacks {sorted(missing)}"
    assert summary["env"] == env_id == summary["settings"]["env"] and summary["seed"] == 0
    assert summary["settings"]["policy"] == "RBFPolicy"
    assert summary["settings"]["episode_steps"] == episode_steps
    assert summary["solved"] is False and summary["solved_at_trial"] is None
    assert summary["trials"] == SMOKE_TRIALS == summary["settings"]["max_trials"]
    assert summary["trial_lengths"] == [episode_steps] * SMOKE_TRIALS  # neither task ends early here
    assert summary["trial_terminated"] == [False] * SMOKE_TRIALS
    n_random = summary["settings"]["pilco"]["n_initial_transitions"]
    assert summary["env_steps"] == n_random + SMOKE_TRIALS * episode_steps  # evaluations are not experience
    assert summary["control_period_s"] == pytest.approx(dt)
    assert summary["experience_s"] == pytest.approx(summary["env_steps"] * dt)
    assert summary["wall_s"] > 0 and summary["eval_s"] > 0
    # one evaluation of 10 episodes per trial; the summary's is the last trial's, the final policy's
    assert summary["eval_episodes"] == len(summary["eval_returns"]) == 10
    assert summary["eval_return_mean"] == pytest.approx(np.mean(summary["eval_returns"]))
    assert summary["eval_return_std"] == pytest.approx(np.std(summary["eval_returns"]))
    assert len(summary["trial_eval_return_means"]) == SMOKE_TRIALS
    assert summary["trial_eval_return_means"][-1] == pytest.approx(summary["eval_return_mean"])
    assert len(summary["trial_returns"]) == SMOKE_TRIALS
    assert Path(summary["model"]) == folder / "model.zip"
    return summary


def test_cartpole_swingup_smoke(tmp_path):
    from PIL import Image

    cwd, out = tmp_path / "cwd", tmp_path / "out"
    result = run_example("cartpole_swingup.py", "--out-dir", str(out), cwd=cwd)
    folder = out / "seed0"
    summary = check_summary(
        folder, env_id=cartpole_swingup.ENV_ID, episode_steps=cartpole_swingup.SMOKE_EPISODE_STEPS, dt=0.1
    )
    pilco = summary["settings"]["pilco"]
    assert pilco["cost"] == "saturating"  # the known loss_cp.m cost
    assert pilco["horizon"] == pilco["max_horizon"] == cartpole_swingup.SMOKE_EPISODE_STEPS  # H = episode
    assert pilco["horizon_increment"] == 0
    assert len(summary["eval_final_tip_distance"]) == 10
    # every reward is in [-1, 0]: a return is between -steps and 0
    assert all(-10.0 <= r <= 0.0 for r in summary["eval_returns"] + summary["trial_returns"])
    assert sorted(p.name for p in folder.iterdir()) == ["model.zip", "summary.json", "swingup.gif"]
    with Image.open(folder / "swingup.gif") as image:
        assert image.n_frames == summary["gif_frames"] == cartpole_swingup.SMOKE_EPISODE_STEPS + 1
    model = PILCO.load(folder / "model.zip")
    # the known cost is saved with the model (by value: the script's class lives in its __main__)
    assert type(model.cost).__name__ == "CartPoleLoss"
    state = torch.tensor([[0.3, 0.0, 0.0, 2.5]], dtype=torch.float64)
    zero = torch.zeros(1, 4, 4, dtype=torch.float64)
    assert model.cost(state, zero).mean.item() == pytest.approx(saturating_loss(state.numpy())[0], abs=1e-12)
    assert model.n_trials == SMOKE_TRIALS
    assert (
        "cart-pole swing-up, seed 0: not solved within 2 trials; 2 trials, 3.0 s of experience"
        in result.stdout
    )
    assert list(cwd.iterdir()) == []  # everything went to --out-dir


@pytest.mark.parametrize(
    ("env_id", "dt", "target"), [("Pendulum-v1", 0.05, None), ("MountainCarContinuous-v0", 1 / 30, 90.0)]
)
def test_classic_control_smoke(tmp_path, env_id, dt, target):
    cwd, out = tmp_path / "cwd", tmp_path / "out"
    result = run_example("classic_control.py", "--env", env_id, "--out-dir", str(out), cwd=cwd)
    folder = out / env_id / "seed0"
    summary = check_summary(folder, env_id=env_id, episode_steps=classic_control.SMOKE_EPISODE_STEPS, dt=dt)
    settings = summary["settings"]
    assert settings["target_return"] == target
    assert settings["pilco"]["start_components"] == "auto"
    assert "cost" not in settings["pilco"]  # the default: learned from the reward
    assert sorted(p.name for p in folder.iterdir()) == ["model.zip", "summary.json"]
    assert PILCO.load(folder / "model.zip").n_trials == SMOKE_TRIALS
    assert f"{env_id}, seed 0: " in result.stdout and f"{SMOKE_TRIALS} trials" in result.stdout
    assert list(cwd.iterdir()) == []


def test_classic_control_is_deterministic_for_a_seed():
    """Two runs with the same seed fly the same trials and evaluate the same (in-process, no files)."""
    args = classic_control.Args(env="Pendulum-v1", seed=3, smoke_test=True, verbose=0)
    runs = [classic_control.learn(args)[1] for _ in range(2)]
    keys = ("trial_lengths", "trial_returns", "eval_returns", "trial_eval_return_means", "env_steps")
    assert [{k: r[k] for k in keys} for r in runs][0] == {k: runs[1][k] for k in keys}
    other = classic_control.learn(classic_control.Args(env="Pendulum-v1", seed=4, smoke_test=True, verbose=0))
    assert other[1]["trial_returns"] != runs[0]["trial_returns"]  # the seed matters


# --- the settings rules ------------------------------------------------------------------------------------


def test_classic_control_settings_rule():
    """RBFPolicy, start_components="auto", the rest PILCO's defaults, the horizon capped at the episode."""
    for env_id, steps, target in (("Pendulum-v1", 200, None), ("MountainCarContinuous-v0", 999, 90.0)):
        args = classic_control.Args(env=env_id, smoke_test=False)
        assert args.episode_steps() == steps and args.target() == target
        kwargs = args.pilco_kwargs()
        assert kwargs == dict(start_components="auto", max_horizon=60, n_threads="auto", seed=0, verbose=1)
    assert classic_control.Args(smoke_test=True).pilco_kwargs()["max_horizon"] == 20  # capped at the episode
    assert classic_control.Args(env="Pendulum-v1", target_return=-300.0).target() == -300.0
    assert classic_control.Args(smoke_test=False).settings()["args"]["target_return"] is None  # not NaN


def test_cartpole_settings_are_settings_cp():
    args = cartpole_swingup.Args(smoke_test=False)
    kwargs = args.pilco_kwargs()
    assert (
        kwargs["horizon"] == kwargs["max_horizon"] == 40 and kwargs["horizon_increment"] == 0
    )  # H = 4 s / dt
    assert kwargs["n_initial_transitions"] == 40  # J = 1 random episode
    assert kwargs["policy_kwargs"] == {"controller_kwargs": {"n_basis": 10}}  # nc = 10
    assert kwargs["policy_opt_iters"] == 150 and kwargs["n_inducing"] == 300
    assert kwargs["policy_opt_stall"] is None  # minimize.m spends the whole budget
    assert args.observation_noise_std == 0.01 and args.trial_cap == 15
    assert cartpole_swingup.Args(cost="reward_model").pilco_kwargs()["cost"] == "reward_model"


def test_cartpole_solved_rule():
    """Solved: in every episode the tip is within the distance at each of the last ``steps`` steps."""

    def evaluation(*episodes: list[float]) -> Evaluation:
        return Evaluation([0.0] * len(episodes), [len(e) for e in episodes], {"tip_distance": list(episodes)})

    up = [1.0] * 30 + [0.05] * 10
    assert cartpole_swingup.is_solved(evaluation(up, up), 0.1, 10)
    late = [1.0] * 31 + [0.05] * 9  # up for 0.9 s only
    assert not cartpole_swingup.is_solved(evaluation(up, late), 0.1, 10)
    assert not cartpole_swingup.is_solved(evaluation(up, [1.0] * 30 + [0.05] * 9 + [0.2]), 0.1, 10)
    assert not cartpole_swingup.is_solved(evaluation(), 0.1, 10)


# --- the known cost -----------------------------------------------------------------------------------------


def test_cartpole_loss_at_a_point_is_the_env_cost():
    states = np.random.default_rng(0).normal(size=(20, 4)) * [1.0, 1.0, 3.0, 3.0]
    zero = torch.zeros(20, 4, 4, dtype=torch.float64)
    moments = cartpole_swingup.CartPoleLoss()(torch.tensor(states), zero)
    np.testing.assert_allclose(moments.mean[..., 0].numpy(), saturating_loss(states), rtol=0, atol=1e-12)
    np.testing.assert_allclose(moments.cov.numpy(), 0.0, atol=1e-12)


def test_cartpole_loss_moments_against_monte_carlo():
    """Mean and variance of the cost of a Gaussian state, and its covariance with the state."""
    rng = np.random.default_rng(1)
    mean = np.array([0.1, 0.2, -0.3, 2.8])
    a = rng.normal(size=(4, 4)) * 0.2
    cov = a @ a.T + 0.01 * np.eye(4)
    moments = cartpole_swingup.CartPoleLoss()(torch.tensor(mean), torch.tensor(cov))
    x = rng.multivariate_normal(mean, cov, size=200_000)
    loss = saturating_loss(x)
    assert moments.mean.item() == pytest.approx(loss.mean(), abs=3e-3)
    assert moments.cov.item() == pytest.approx(loss.var(), abs=3e-3)
    cov_x_loss = ((x - x.mean(0)) * (loss - loss.mean())[:, None]).mean(0)
    # the cross term takes [x, sin, cos] as Gaussian (loss_cp.m's approximation): close, not exact
    np.testing.assert_allclose((torch.tensor(cov) @ moments.cross)[:, 0].numpy(), cov_x_loss, atol=3e-3)
    assert math.isfinite(moments.mean.item())

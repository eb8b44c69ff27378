"""The helicopter examples run end to end in their ``CI=1`` smoke-test mode (STYLE.md guideline 15).

Each script runs as a user runs it, ``python examples/<name>.py``, in a subprocess with ``CI=1`` (tiny
budgets: at most 2 trials, a 30-step GIF flight) from an empty working folder, with ``--out-dir`` pointing
into ``tmp_path``. The tests check the files it writes and the summary it prints; each takes about 10 s.

The run is seeded (MDP 0, seed 0) and PILCO gives the same result for the same seed on the same float code
path (``tests/sb3_pilco/test_deterministic.py``; ``tests/conftest.py`` sets torch's AVX2 kernels, and the
subprocess inherits it), so on the float path the pins were recorded on (``tests.support.float_path``) the
outcome is pinned, not bounded: a change of PILCO's defaults, of the smoke budget or of the simulator shows up
here. ``demo.py`` is ``fly_helicopter.py`` with ``max_trials=10``, which the smoke test caps at 2, so both
scripts give the same outcome, on every float path.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import gymnasium as gym
import pytest

import heli_gym  # noqa: F401  (registers HeliCompetition-v0)
from sb3_pilco import PILCO
from tests.support.examples import run_example
from tests.support.float_path import require_recorded_float_path

SMOKE_MAX_TRIALS = 2  # fly_helicopter.main's trial cap in a smoke test
SMOKE_GIF_STEPS = 30  # ... and the length of its GIF flight
SMOKE_RANDOM_STEPS = 30  # the smoke budget's n_initial_transitions, flown with random actions first
GIF_STRIDE, GIF_SIZE = 20, 240  # fly_helicopter.Args defaults: one frame every 20 steps, 240 x 240 pixels
GIF_SEED_OFFSET = 1000  # the GIF flight's env seed is the run's seed + 1000 (fly_helicopter.fly_and_render)
CONTROL_PERIOD_S = 0.1
#: the smoke run's outcome with the defaults since 52d84f1 (the preconditioned search, stall (10, 1e-3)) on
#: this project's AVX2 VM (``tests.support.float_path.RECORDED_FLOAT_PATH``, with torch's AVX2 kernels of
#: ``tests/conftest.py``): both trials crash (after 7 and 20 steps), so no full flight, and the GIF flight of
#: the final policy crashes after 18 steps. Another float path learns other flights,
#: and ``test_smoke_runs_repeat_the_recorded_flights`` is skipped there
SMOKE_TRIAL_LENGTHS = [7, 20]
SMOKE_LAST_RETURN = -10457968.461763963
SMOKE_GIF_FLIGHT_STEPS = 18
SMOKE_GIF_FLIGHT_RETURN = -10461401.150643632
#: relative tolerance of the pinned returns: float64 sums of rewards of order 1e7, which another CPU or BLAS
#: may round differently; a crash one step earlier or later moves a return by the crash penalty per step,
#: P ≈ 1749 (spec §6), i.e. by 1.7e-4 relative
RETURN_RTOL = 1e-9
SUMMARY_KEYS = {
    "mdp",
    "seed",
    "policy",
    "cost",
    "solved",
    "trials",
    "experience_s",
    "env_steps",
    "wall_s",
    "cpu_s",
    "experience_before_success_s",
    "return",
    "last_flight_steps",
    "trial_lengths",
    "dataset_size",
    "gif",
    "gif_flight_steps",
    "gif_flight_return",
}


def fly_gif_flight(model: PILCO, max_steps: int) -> tuple[int, float]:
    """Fly ``model`` as the GIF flight does (MDP 0, env seed 0 + 1000, deterministic): (steps, return)."""
    env = gym.make("HeliCompetition-v0", mdp=0)
    try:
        obs, _ = env.reset(seed=GIF_SEED_OFFSET)
        total, steps = 0.0, 0
        for _ in range(max_steps):
            action, _ = model.predict(obs, deterministic=True)
            assert env.action_space.contains(action)
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            steps += 1
            if terminated or truncated:
                break
    finally:
        env.close()
    return steps, total


def check_outputs(folder: Path, stdout: str) -> dict:
    """Check what ``fly_helicopter.main`` writes to ``folder`` (= ``<out_dir>/mdp0``) and prints."""
    from PIL import GifImagePlugin, Image  # the render extra, which writing the GIF needs

    summary = json.loads((folder / "summary.json").read_text())
    missing = SUMMARY_KEYS - set(summary)
    assert not missing, f"summary.json lacks {sorted(missing)}"
    assert summary["mdp"] == 0 and summary["seed"] == 0
    assert summary["policy"] == "MlpPolicy" and summary["cost"] == "reward_model"

    # the outcome: the random flights, then the trial cap with no full flight (the smoke budget is too small)
    lengths = summary["trial_lengths"]
    env_steps = SMOKE_RANDOM_STEPS + sum(lengths)
    assert summary["solved"] is False
    assert summary["trials"] == SMOKE_MAX_TRIALS == len(lengths)
    assert all(isinstance(n, int) and 1 <= n < 6000 for n in lengths)
    assert summary["last_flight_steps"] == lengths[-1]
    assert summary["env_steps"] == env_steps
    assert summary["dataset_size"] == env_steps  # this small budget keeps every transition
    assert summary["experience_s"] == pytest.approx(env_steps * CONTROL_PERIOD_S)
    assert summary["experience_before_success_s"] == summary["experience_s"]  # no success: all of it

    # the GIF of the final policy's (short) flight: a frame every GIF_STRIDE steps and one of the end
    gif = folder / "flight.gif"
    assert Path(summary["gif"]) == gif
    gif_steps = summary["gif_flight_steps"]
    assert 1 <= gif_steps <= SMOKE_GIF_STEPS
    with Image.open(gif) as image:
        assert isinstance(image, GifImagePlugin.GifImageFile)
        assert image.format == "GIF" and image.size == (GIF_SIZE, GIF_SIZE)
        assert image.n_frames == math.ceil(gif_steps / GIF_STRIDE) + 1

    # TensorBoard logs
    assert list((folder / "tb").rglob("events.out.tfevents.*"))

    # the saved model is the final policy: flown again, it repeats the GIF flight
    steps, total = fly_gif_flight(PILCO.load(folder / "model.zip"), SMOKE_GIF_STEPS)
    assert steps == summary["gif_flight_steps"]
    assert total == pytest.approx(summary["gif_flight_return"], rel=RETURN_RTOL)

    # the printed summary line
    assert (
        f"MDP 0: no full flight within {SMOKE_MAX_TRIALS} trials after {SMOKE_MAX_TRIALS} trials, "
        f"{env_steps * CONTROL_PERIOD_S:.1f} s of real experience ({env_steps} steps)"
    ) in stdout
    assert f"({lengths[-1]} steps). Model: {folder / 'model.zip'}" in stdout
    return summary


def check_recorded_outcome(summary: dict) -> None:
    """The pinned flights and returns of the recorded float path."""
    assert summary["trial_lengths"] == SMOKE_TRIAL_LENGTHS
    assert summary["return"] == pytest.approx(SMOKE_LAST_RETURN, rel=RETURN_RTOL)
    assert summary["gif_flight_steps"] == SMOKE_GIF_FLIGHT_STEPS
    assert summary["gif_flight_return"] == pytest.approx(SMOKE_GIF_FLIGHT_RETURN, rel=RETURN_RTOL)


def smoke_run(tmp_path: Path, script: str) -> dict:
    """Run ``script`` with its smoke budget into ``tmp_path``; check its outputs; its summary."""
    cwd, out = tmp_path / "cwd", tmp_path / "out"
    result = run_example(script, "--out-dir", str(out), cwd=cwd)
    summary = check_outputs(out / "mdp0", result.stdout)
    assert list(cwd.iterdir()) == []  # everything went to --out-dir (nothing in the default runs/...)
    return summary


@pytest.fixture(scope="module")
def fly_helicopter_summary(tmp_path_factory) -> dict:
    return smoke_run(tmp_path_factory.mktemp("fly_helicopter"), "fly_helicopter.py")


@pytest.fixture(scope="module")
def demo_summary(tmp_path_factory) -> dict:
    return smoke_run(tmp_path_factory.mktemp("demo"), "demo.py")


def test_fly_helicopter_smoke(fly_helicopter_summary):
    assert fly_helicopter_summary["mdp"] == 0  # the outputs were checked as the run ended


def test_fly_helicopter_flags(tmp_path):
    """Flags reach the run: ``--no-gif --no-tensorboard`` leave out the GIF and the logs."""
    out = tmp_path / "out"
    run_example(
        "fly_helicopter.py", "--out-dir", str(out), "--no-gif", "--no-tensorboard", cwd=tmp_path / "cwd"
    )
    folder = out / "mdp0"
    assert sorted(p.name for p in folder.iterdir()) == ["model.zip", "summary.json"]
    assert "gif" not in json.loads((folder / "summary.json").read_text())


def test_demo_smoke(demo_summary, fly_helicopter_summary):
    """The demo's outputs were checked as the run ended; it flies what ``fly_helicopter.py`` flies."""
    for key in ("trial_lengths", "return", "gif_flight_steps", "gif_flight_return", "env_steps"):
        assert demo_summary[key] == fly_helicopter_summary[key], key


def test_smoke_runs_repeat_the_recorded_flights(fly_helicopter_summary, demo_summary):
    """Both scripts fly the same seeded run: the pinned flights, where the float path is the recorded one."""
    require_recorded_float_path("the smoke runs' flights and returns")
    check_recorded_outcome(fly_helicopter_summary)
    check_recorded_outcome(demo_summary)

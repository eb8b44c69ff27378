"""Kill and resume: ``CheckpointEveryTrial`` saves each trial with its data, ``PILCO.save`` is atomic.

Tiny budgets throughout (``tiny_pilco``, Pendulum cut to ``EPISODE`` steps): every trial is one
``EPISODE``-step flight that adds ``ADDED`` transitions after ``RANDOM`` random ones.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from stable_baselines3.common import base_class, save_util

from sb3_pilco import PILCO, CheckpointEveryTrial
from sb3_pilco.models.data import TransitionDataset
from tests.support.pilco_envs import EPISODE, TINY_PILCO, pendulum, tiny_pilco

pytestmark = pytest.mark.filterwarnings("ignore::sb3_pilco.common.warnings.PILCOWarning")

REPO_ROOT = Path(__file__).resolve().parents[2]
SETTINGS = dict(max_horizon=6)  # the horizon grows 3, 4, 5, 6: the schedule shows over a few trials
RANDOM = TINY_PILCO["n_initial_transitions"]  # 20 < EPISODE: one unfinished random episode
ADDED = TINY_PILCO["max_new_transitions"]  # 20 of the EPISODE transitions of each trial
#: measured, not learned: the wall times and the memory (two runs of the same seed differ only in these)
TIMINGS = ("model_fit_s", "policy_opt_s", "flight_s", "rss_mb")

CHILD = f"""
import sys
from sb3_pilco import PILCO, CheckpointEveryTrial
from tests.support.pilco_envs import pendulum, tiny_pilco

model = PILCO("LinearPolicy", pendulum(), **tiny_pilco(**{SETTINGS!r}))
model.learn(total_timesteps=10**7, callback=CheckpointEveryTrial(sys.argv[1]))
"""


def rows(dataset: TransitionDataset) -> np.ndarray:
    """``(N, 2D + U + 2)``: every stored transition with its reward and episode id."""
    return np.column_stack(
        (
            dataset.observations,
            dataset.actions,
            dataset.next_observations,
            dataset.rewards,
            dataset.episode_ids,
        )
    )


def schedule(model: PILCO, k: int) -> int:
    """``H_k = min(horizon + k·horizon_increment, max_horizon)``, the horizon of optimisation k (0-based)."""
    return min(model.horizon + k * model.horizon_increment, model.max_horizon)


def tail(log: Path) -> str:
    """The end of the training process's output, for a failure message."""
    return log.read_text(errors="replace")[-3000:]


def without_timings(record: dict[str, float]) -> dict[str, float]:
    return {key: value for key, value in record.items() if key not in TIMINGS}


def test_checkpoint_after_every_trial(tmp_path):
    model = PILCO("LinearPolicy", pendulum(), **tiny_pilco(**SETTINGS))
    every = CheckpointEveryTrial(tmp_path / "all")
    last = CheckpointEveryTrial(tmp_path / "last", keep_last=1)
    only = CheckpointEveryTrial(tmp_path / "last", name_prefix="only", keep_last=0)
    model.learn(total_timesteps=RANDOM + 3 * EPISODE, callback=[every, last, only])
    assert model.n_trials == 3
    assert sorted(every.checkpoints()) == [1, 2, 3]
    assert sorted(path.name for path in (tmp_path / "all").iterdir()) == [
        "pilco_1_trials.zip",
        "pilco_2_trials.zip",
        "pilco_3_trials.zip",
        "pilco_latest.zip",
    ]
    assert sorted(path.name for path in (tmp_path / "last").iterdir()) == [
        "only_latest.zip",
        "pilco_3_trials.zip",
        "pilco_latest.zip",
    ]

    final = rows(model.dataset)
    for k in (1, 2, 3):
        loaded = PILCO.load(every.checkpoint_path(k))
        # exactly k trials, each with its data and its flight-log entry
        assert loaded.n_trials == k
        assert len(loaded.flight_log) == k
        assert [entry["trial"] for entry in loaded.flight_log] == [float(i) for i in range(1, k + 1)]
        np.testing.assert_equal(loaded.flight_log, model.flight_log[:k])
        assert loaded.dataset_size == RANDOM + k * ADDED
        np.testing.assert_array_equal(rows(loaded.dataset), final[: loaded.dataset_size])
        assert len(loaded.start_states) == k + 1  # the random episode and one per trial
        np.testing.assert_array_equal(loaded.start_states, model.start_states[: k + 1])
        assert loaded.num_timesteps == RANDOM + k * EPISODE
        # the schedule: k optimisations done, the next one plans over H_k
        assert loaded.n_policy_optimisations == k
        assert loaded._n_updates == k
        assert loaded.flight_log[-1]["horizon"] == schedule(loaded, k - 1)
        assert loaded.next_horizon == schedule(loaded, k)

    for path in (every.latest_path, last.latest_path, only.latest_path, last.checkpoint_path(3)):
        latest = PILCO.load(path)
        assert latest.n_trials == 3
        np.testing.assert_array_equal(rows(latest.dataset), final)


@pytest.mark.timeout(300)
@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL (POSIX)")
def test_kill_and_resume(tmp_path):
    folder = tmp_path / "checkpoints"
    log = tmp_path / "child.log"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO_ROOT), os.environ.get("PYTHONPATH")) if p)
    watcher = CheckpointEveryTrial(folder)  # only reads the folder
    with log.open("wb") as out:
        child = subprocess.Popen(
            [sys.executable, "-c", CHILD, str(folder)],
            cwd=REPO_ROOT,
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    try:
        deadline = time.monotonic() + 120.0
        while not (folder.is_dir() and max(watcher.checkpoints(), default=0) >= 2):
            assert child.poll() is None, f"training exited ({child.returncode}):\n{tail(log)}"
            assert time.monotonic() < deadline, f"no checkpoint of 2 trials after 120 s:\n{tail(log)}"
            time.sleep(0.05)
        os.kill(child.pid, signal.SIGKILL)  # wherever it is: fitting, optimising, flying or saving
        assert child.wait(timeout=60) == -signal.SIGKILL
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()

    model = PILCO.load(folder / "pilco_latest.zip", env=pendulum())
    k = model.n_trials
    assert k >= 2  # the latest file is written before the numbered copy
    assert len(model.flight_log) == k == model.n_policy_optimisations
    assert model.num_timesteps == RANDOM + k * EPISODE
    assert model.next_horizon == schedule(model, k)
    before = rows(model.dataset)
    assert len(before) == RANDOM + k * ADDED

    steps = model.num_timesteps
    resumed = CheckpointEveryTrial(folder)
    model.learn(total_timesteps=EPISODE, callback=resumed, reset_num_timesteps=False)
    # the counters, the flight log and the horizon schedule continue
    assert model.n_trials == k + 1
    assert model.num_timesteps == steps + EPISODE
    assert [entry["trial"] for entry in model.flight_log] == [float(i) for i in range(1, k + 2)]
    assert [entry["optimisation"] for entry in model.flight_log] == [float(i) for i in range(1, k + 2)]
    assert [entry["horizon"] for entry in model.flight_log] == [
        float(schedule(model, i)) for i in range(k + 1)
    ]
    assert model.next_horizon == schedule(model, k + 1)
    # the data set continues: the checkpoint's rows, then the new trial's, each transition once
    after = rows(model.dataset)
    assert len(after) == len(before) + ADDED
    np.testing.assert_array_equal(after[: len(before)], before)
    transitions = after[:, : 2 * model.dataset.state_dim + model.dataset.action_dim]
    assert len(np.unique(transitions, axis=0)) == len(transitions)
    # the resumed run checkpoints on, and removed what the killed save left behind
    assert sorted(resumed.checkpoints())[-1] == k + 1
    assert not list(folder.glob("*.tmp"))
    np.testing.assert_array_equal(rows(PILCO.load(resumed.latest_path).dataset), after)


def test_resume_is_reproducible(tmp_path):
    model = PILCO("LinearPolicy", pendulum(), **tiny_pilco(**SETTINGS))
    callback = CheckpointEveryTrial(tmp_path)
    model.learn(total_timesteps=RANDOM + 2 * EPISODE, callback=callback)

    def resume(**kwargs):
        # load re-seeds torch, numpy, the action space and the env with the saved (or the given) seed
        loaded = PILCO.load(callback.latest_path, env=pendulum(), **kwargs)
        size = loaded.dataset_size
        loaded.learn(total_timesteps=EPISODE, reset_num_timesteps=False)
        assert loaded.n_trials == 3
        return loaded, rows(loaded.dataset)[size:]

    a, new_a = resume()
    b, new_b = resume()
    assert a.seed == b.seed == TINY_PILCO["seed"]
    assert len(new_a) == ADDED
    np.testing.assert_array_equal(new_a, new_b)
    np.testing.assert_array_equal(a.start_states, b.start_states)
    for (name, value), other in zip(
        a.policy.state_dict().items(), b.policy.state_dict().values(), strict=True
    ):
        torch.testing.assert_close(value, other, rtol=0, atol=0, msg=name)
    np.testing.assert_equal(without_timings(a.flight_log[-1]), without_timings(b.flight_log[-1]))
    # the random state is not in the checkpoint: another seed starts the env elsewhere, another flight
    _, new_c = resume(seed=TINY_PILCO["seed"] + 1)
    assert not np.array_equal(new_c, new_a)


def test_failed_save_keeps_the_previous_checkpoint(tmp_path, monkeypatch):
    model = PILCO("LinearPolicy", pendulum(), **tiny_pilco(**SETTINGS))
    callback = CheckpointEveryTrial(tmp_path / "checkpoints")
    model.learn(total_timesteps=RANDOM + EPISODE, callback=callback)
    latest, first = callback.latest_path, callback.checkpoint_path(1)
    good_latest, good_first = latest.read_bytes(), first.read_bytes()
    # PILCO.save appends ".zip" when the path has none, as SB3 does, and leaves no temporary file
    model.save(tmp_path / "direct")
    direct = tmp_path / "direct.zip"
    assert PILCO.load(direct).n_trials == 1
    good_direct = direct.read_bytes()
    assert not list(tmp_path.rglob("*.tmp"))

    def half_written(save_path, *args, **kwargs):
        file = save_util.open_path(save_path, "w", verbose=0, suffix="zip")
        file.write(b"PK\x03\x04 half an archive")
        file.flush()
        raise OSError("disk full")

    monkeypatch.setattr(base_class, "save_to_zip_file", half_written)
    try:
        with pytest.raises(OSError, match="disk full"):  # the checkpoint after trial 2 fails
            model.learn(total_timesteps=EPISODE, callback=callback, reset_num_timesteps=False)
        with pytest.raises(OSError, match="disk full"):
            model.save(direct)
        with pytest.raises(OSError, match="disk full"):
            model.save(str(tmp_path / "direct"))
    finally:
        monkeypatch.undo()
    assert model.n_trials == 2  # the trial was flown and kept; only its checkpoint failed
    assert latest.read_bytes() == good_latest
    assert first.read_bytes() == good_first
    assert direct.read_bytes() == good_direct
    assert not callback.checkpoint_path(2).exists()
    assert not list(tmp_path.rglob("*.tmp"))
    for path in (latest, first, direct):
        loaded = PILCO.load(path)
        assert loaded.n_trials == 1 and loaded.dataset_size == RANDOM + ADDED

    # with a working writer again, the next checkpoint holds the trial whose checkpoint failed too
    model.learn(total_timesteps=EPISODE, callback=callback, reset_num_timesteps=False)
    assert sorted(callback.checkpoints()) == [1, 3]
    loaded = PILCO.load(latest)
    assert loaded.n_trials == 3 and loaded.dataset_size == RANDOM + 3 * ADDED
    np.testing.assert_array_equal(rows(loaded.dataset), rows(model.dataset))

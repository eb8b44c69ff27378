"""Logging tests after SB3's ``tests/test_tensorboard.py``: event files, PILCO keys, types and formats."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from stable_baselines3.common.logger import Figure, KVWriter, Logger, configure

from sb3_pilco import PILCO
from tests.support.pilco_envs import EPISODE, pendulum, tiny_pilco

pytestmark = pytest.mark.filterwarnings("ignore::sb3_pilco.common.warnings.PILCOWarning")

PILCO_SCALARS = {
    "rollout/ep_rew_mean",
    "rollout/ep_len_mean",
    "rollout/trials",
    "rollout/last_ep_len",
    "rollout/last_ep_rew",
    "rollout/real_cost",
    "rollout/flight_time_s",
    "rollout/experience_s",
    "train/dataset_size",
    "train/horizon",
    "train/gp_nlml",
    "train/gp_nlml_d0",
    "train/gp_nlml_d2",
    "train/gp_snr_d0",
    "train/gp_snr_d2",
    "train/gp_snr_max",
    "train/reward_gp_nlml",
    "train/reward_gp_snr",
    "train/predicted_cost",
    "train/predicted_cost_std",
    "train/policy_opt_iters",
    "train/policy_opt_evals",
    "train/learning_rate",
    "train/nlpd_mean",
    "time/model_fit_s",
    "time/policy_opt_s",
    "time/flight_s",
    "time/rss_mb",
    "time/fps",
}
PILCO_FIGURES = {"pilco/cost_along_traj", "pilco/nlpd_along_traj"}


def read_events(folder: Path) -> tuple[set[str], set[str], dict[str, list[float]]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(folder), size_guidance={"scalars": 0, "images": 0})
    acc.Reload()
    tags = acc.Tags()
    scalars = {tag: [e.step for e in acc.Scalars(tag)] for tag in tags["scalars"]}
    return set(tags["scalars"]), set(tags["images"]), scalars


def test_tensorboard_pilco_keys(tmp_path):
    model = PILCO("LinearPolicy", pendulum(), tensorboard_log=str(tmp_path), **tiny_pilco())
    model.learn(total_timesteps=21 + EPISODE)
    runs = sorted(p.name for p in tmp_path.iterdir())
    assert runs == ["PILCO_1"]
    scalars, images, steps = read_events(tmp_path / "PILCO_1")
    missing = PILCO_SCALARS - scalars
    assert not missing, f"missing TensorBoard scalars: {sorted(missing)}"
    assert PILCO_FIGURES <= images
    # not sent to TensorBoard, as in SB3
    assert "time/total_timesteps" not in scalars and "time/time_elapsed" not in scalars
    # TensorBoard's step is num_timesteps: random data (20), then one dump per trial
    assert steps["rollout/trials"] == [20, 45, 70]
    assert steps["train/horizon"] == [45, 70]

    # continuing keeps the same run folder; a fresh learn() starts a new one
    model.learn(total_timesteps=EPISODE, reset_num_timesteps=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["PILCO_1"]
    model.learn(total_timesteps=EPISODE, tb_log_name="again")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["PILCO_1", "again_1"]


class RecordingWriter(KVWriter):
    """Keeps every (key, value) written, to check types and key lengths."""

    def __init__(self) -> None:
        self.records: list[dict] = []

    def write(self, key_values, key_excluded, step=0):
        self.records.append(
            {
                k: v
                for k, v in key_values.items()
                if not (key_excluded.get(k) and "tensorboard" in key_excluded[k])
            }
        )

    def close(self) -> None:
        pass


def test_scalar_types_and_key_lengths():
    writer = RecordingWriter()
    model = PILCO(
        "RBFPolicy",
        pendulum(),
        **tiny_pilco("RBFPolicy", policy_kwargs=dict(controller_kwargs=dict(n_basis=4))),
    )
    model.set_logger(Logger(folder=None, output_formats=[writer]))
    model.learn(total_timesteps=21 + EPISODE)
    keys = set()
    for record in writer.records:
        for key, value in record.items():
            keys.add(key)
            assert len(key) <= 36, key
            if not isinstance(value, Figure):
                assert type(value) is float, f"{key} is {type(value).__name__}, not a Python float"
    assert {"train/gp_snr_d0", "rollout/trials", "train/predicted_cost"} <= keys
    # the memory after the trial: one reading, the same in the logger and in the flight log
    assert writer.records[-1]["time/rss_mb"] == model.flight_log[-1]["rss_mb"] > 0


def test_all_output_formats(tmp_path):
    """Figures are excluded from stdout/log/csv/json, so every SB3 format works."""
    model = PILCO("LinearPolicy", pendulum(), **tiny_pilco())
    model.set_logger(configure(str(tmp_path), ["stdout", "csv", "json", "log", "tensorboard"]))
    model.learn(total_timesteps=21 + EPISODE)
    csv = (tmp_path / "progress.csv").read_text()
    assert "train/predicted_cost" in csv and "pilco/cost_along_traj" not in csv
    _, images, _ = read_events(tmp_path)
    assert PILCO_FIGURES <= images


def test_no_figures_without_tensorboard(monkeypatch):
    import sb3_pilco.pilco.figures as figures

    def fail(*args, **kwargs):
        raise AssertionError("figures must not be drawn when no TensorBoard output is configured")

    monkeypatch.setattr(figures, "cost_figure", fail)
    monkeypatch.setattr(figures, "nlpd_figure", fail)
    PILCO("LinearPolicy", pendulum(), verbose=1, **tiny_pilco()).learn(total_timesteps=21)


def test_figures_draw():
    from sb3_pilco.pilco.data_selection import optimal_nlpd
    from sb3_pilco.pilco.figures import cost_figure, nlpd_figure

    fig = cost_figure(np.linspace(1, 0, 5), np.full(5, 0.1), np.linspace(1, 0.2, 12))
    assert fig.axes
    mean, std = optimal_nlpd(np.full((30, 3), 0.5))
    np.testing.assert_allclose(mean, 0.5 * 3 * np.log(2 * np.pi * 0.5) + 1.5)
    np.testing.assert_allclose(std, np.sqrt(1.5))
    assert nlpd_figure(mean + 1.0, mean, std).axes

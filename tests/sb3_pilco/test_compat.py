"""Zips of older versions still load (``pilco/_compat.py``).

``benchmarks/results/models/pilco-linear_mdp0_seed0.zip`` was saved before the data set became a
``TransitionDataset`` (four numpy arrays ``data_obs``, ``data_actions``, ``data_next_obs``, ``data_rewards``
and the ``_gp_*`` fit bookkeeping) and before ``gradient_checkpointing`` was renamed from ``checkpoint``.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.save_util import load_from_zip_file

import heli_gym  # noqa: F401  (registers HeliCompetition-v0)
from sb3_pilco import PILCO

OLD_ZIP = (
    Path(__file__).resolve().parents[2] / "benchmarks" / "results" / "models" / "pilco-linear_mdp0_seed0.zip"
)


@pytest.fixture(scope="module")
def old_data() -> dict:
    data, _, _ = load_from_zip_file(OLD_ZIP, device="cpu", print_system_info=False)
    assert data is not None and "data_obs" in data and "dataset" not in data  # really an old-format zip
    return data


def test_an_old_zip_loads_with_its_whole_data_set(old_data: dict) -> None:
    model = PILCO.load(OLD_ZIP, env=gym.make("HeliCompetition-v0", mdp=0))
    for field, legacy in [
        ("observations", "data_obs"),
        ("actions", "data_actions"),
        ("next_observations", "data_next_obs"),
        ("rewards", "data_rewards"),
    ]:
        np.testing.assert_array_equal(getattr(model.dataset, field), np.asarray(old_data[legacy]))
    assert not any(name in model.__dict__ for name in ("data_obs", "_gp_targets", "_gp_n_train"))
    assert model.flight_log == []  # old runs kept no flight log
    assert old_data["checkpoint"] is False  # the old name of gradient_checkpointing
    assert "checkpoint" not in model.__dict__ and model.gradient_checkpointing is False
    assert "rbf_centres" not in old_data and model.rbf_centres == "start"  # the centres of the code of then
    # the GP is rebuilt on the data it was trained on, and the policy predicts
    assert model.dynamics is not None
    assert model.dynamics.num_data == int(old_data["_gp_n_train"])
    obs, _ = gym.make("HeliCompetition-v0", mdp=0).reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (4,) and np.isfinite(action).all()


def test_a_current_zip_is_left_alone(tmp_path: Path) -> None:
    from sb3_pilco.pilco._compat import upgrade_saved_state
    from tests.support.pilco_envs import pendulum, tiny_pilco

    model = PILCO("LinearPolicy", pendulum(), **tiny_pilco())
    before = dict(model.__dict__)
    upgrade_saved_state(model)
    assert model.__dict__.keys() == before.keys()
    assert model.dataset is before["dataset"]


@pytest.mark.parametrize("value", [False, True])
def test_a_zip_with_the_old_name_checkpoint_keeps_its_value(tmp_path: Path, value: bool) -> None:
    from tests.support.pilco_envs import pendulum, tiny_pilco

    model = PILCO("LinearPolicy", pendulum(), **tiny_pilco())
    del model.gradient_checkpointing  # as a zip of before the rename: the attribute was `checkpoint`
    model.__dict__["checkpoint"] = value  # an attribute PILCO no longer declares
    model.save(tmp_path / "old.zip")
    data, _, _ = load_from_zip_file(tmp_path / "old.zip", device="cpu", print_system_info=False)
    assert data is not None and data["checkpoint"] is value and "gradient_checkpointing" not in data
    loaded = PILCO.load(tmp_path / "old.zip", env=pendulum())  # construction defaults to off
    assert loaded.gradient_checkpointing is value and "checkpoint" not in loaded.__dict__


def test_a_flight_log_of_before_rss_mb_loads_and_learns_on(tmp_path: Path) -> None:
    """Entries of zips written before ``rss_mb`` stay as they were; the trials after loading have it."""
    from tests.support.pilco_envs import EPISODE, TINY_PILCO, pendulum, tiny_pilco

    model = PILCO("LinearPolicy", pendulum(), **tiny_pilco())
    model.learn(total_timesteps=TINY_PILCO["n_initial_transitions"] + EPISODE)
    for entry in model.flight_log:
        del entry["rss_mb"]
    model.save(tmp_path / "old.zip")
    loaded = PILCO.load(tmp_path / "old.zip", env=pendulum())
    loaded.learn(total_timesteps=EPISODE, reset_num_timesteps=False)  # logs the new trial's time/rss_mb
    assert len(loaded.flight_log) == 2
    assert "rss_mb" not in loaded.flight_log[0] and loaded.flight_log[-1]["rss_mb"] > 0

"""TransitionDataset: GP inputs, delta targets, selection, save/load round trip, validation."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sb3_pilco.models import DynamicsGP, TransitionDataset


@pytest.fixture
def episodes():
    rng = np.random.default_rng(0)
    return [
        {"obs": rng.normal(size=(6, 3)), "act": rng.normal(size=(5, 2)), "rew": -rng.random(5)},
        {"obs": rng.normal(size=(4, 3)), "act": rng.normal(size=(3, 2)), "rew": -rng.random(3)},
    ]


@pytest.fixture
def dataset(episodes):
    data = TransitionDataset(3, 2)
    for ep in episodes:
        data.add_episode(ep["obs"], ep["act"], ep["rew"])
    return data


def test_add_episodes_and_raw_training_data(dataset, episodes):
    assert len(dataset) == 8 and dataset.num_episodes == 2 and dataset.input_dim == 5
    np.testing.assert_array_equal(dataset.episode_ids, [0] * 5 + [1] * 3)
    x, y = dataset.raw_training_data()
    assert x.dtype == torch.float64 and x.shape == (8, 5) and y.shape == (8, 3)
    first = episodes[0]
    np.testing.assert_allclose(x[:5].numpy(), np.concatenate([first["obs"][:-1], first["act"]], 1))
    np.testing.assert_allclose(y[:5].numpy(), first["obs"][1:] - first["obs"][:-1])  # all deltas by default
    states, rewards = dataset.reward_data()
    np.testing.assert_allclose(states[:5].numpy(), first["obs"][1:])  # reward of arriving in x'
    np.testing.assert_allclose(rewards[:5].numpy(), first["rew"])
    np.testing.assert_array_equal(dataset.episode_indices(1), [5, 6, 7])
    DynamicsGP(x, y)  # fits the model's interface


def test_partial_delta_indices(episodes):
    data = TransitionDataset(3, 2, delta_indices=[2, 0])
    ep = episodes[0]
    data.add_episode(ep["obs"], ep["act"], ep["rew"])
    assert data.delta_indices == (0, 2)
    y = data.targets().numpy()
    np.testing.assert_allclose(y[:, [0, 2]], ep["obs"][1:, [0, 2]] - ep["obs"][:-1, [0, 2]])
    np.testing.assert_allclose(y[:, 1], ep["obs"][1:, 1])
    np.testing.assert_allclose(data.next_state(data.observations, y).numpy(), data.next_observations)


def test_select_and_extend(dataset):
    sub = dataset.select([7, 0, 3])
    assert len(sub) == 3
    np.testing.assert_array_equal(sub.episode_ids, [1, 0, 0])
    np.testing.assert_allclose(sub.observations, dataset.observations[[7, 0, 3]])
    mask = dataset.episode_ids == 1
    assert len(dataset.select(mask)) == 3 and len(dataset.select([])) == 0
    with pytest.raises(ValueError, match="out of range"):
        dataset.select([8])
    with pytest.raises(ValueError, match="mask"):
        dataset.select(np.ones(3, dtype=bool))
    both = dataset.select([0, 1])
    both.extend(dataset.select([5]))
    np.testing.assert_array_equal(both.episode_ids, [0, 0, 1])
    with pytest.raises(ValueError, match="differ"):
        both.extend(TransitionDataset(3, 1))


def test_round_trip(dataset, tmp_path):
    restored = TransitionDataset.from_dict(dataset.to_dict())
    for name in ("observations", "actions", "next_observations", "rewards", "episode_ids"):
        np.testing.assert_array_equal(getattr(restored, name), getattr(dataset, name))
    assert restored.delta_indices == dataset.delta_indices
    path = tmp_path / "data.npz"
    np.savez(path, **dataset.to_dict())
    with np.load(path) as loaded:
        again = TransitionDataset.from_dict(dict(loaded))
    torch.testing.assert_close(again.raw_inputs(), dataset.raw_inputs(), rtol=0, atol=0)
    torch.testing.assert_close(again.targets(), dataset.targets(), rtol=0, atol=0)
    empty = TransitionDataset.from_dict(TransitionDataset(4, 1, delta_indices=[1]).to_dict())
    assert len(empty) == 0 and empty.state_dim == 4 and empty.delta_indices == (1,)


def test_validation_errors(dataset, episodes):
    ep = episodes[0]
    with pytest.raises(ValueError, match=r"observations must have shape \(N, 3\)"):
        dataset.append(ep["obs"][:, :2], ep["act"], ep["obs"][:, :2], ep["rew"])
    with pytest.raises(ValueError, match=r"actions must have shape \(5, 2\)"):
        dataset.add_episode(ep["obs"], ep["act"][:4], ep["rew"])
    with pytest.raises(ValueError, match=r"rewards must have shape \(5,\)"):
        dataset.add_episode(ep["obs"], ep["act"], ep["rew"][:, None])
    bad = ep["obs"].copy()
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match=r"observations contains NaN or inf \(first bad rows: \[2\]\)"):
        dataset.add_episode(bad, ep["act"], ep["rew"])
    with pytest.raises(ValueError, match="at least 2 observations"):
        dataset.add_episode(ep["obs"][:1], ep["act"][:0], ep["rew"][:0])
    with pytest.raises(ValueError, match="delta_indices"):
        TransitionDataset(3, 2, delta_indices=[3])
    with pytest.raises(ValueError, match="delta_indices"):
        TransitionDataset(3, 2, delta_indices=[1, 1])
    with pytest.raises(ValueError, match="state_dim"):
        TransitionDataset(0, 2)
    saved = dataset.to_dict()
    del saved["rewards"]
    with pytest.raises(ValueError, match="missing key"):
        TransitionDataset.from_dict(saved)
    saved = dataset.to_dict()
    saved["episode_ids"] = saved["episode_ids"][:3]
    with pytest.raises(ValueError, match="episode_ids"):
        TransitionDataset.from_dict(saved)
    assert len(dataset) == 8  # failed appends left it unchanged


def test_explicit_episode_id(dataset, episodes):
    ep = episodes[1]
    assert dataset.add_episode(ep["obs"], ep["act"], ep["rew"], episode_id=42) == 42
    assert dataset.add_episode(ep["obs"], ep["act"], ep["rew"]) == 43

"""Same seed, same result (sb3-contrib ``tests/test_deterministic.py``): data, policy and actions match
exactly."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_pilco import PILCO
from tests.support.pilco_envs import pendulum, tiny_pilco

pytestmark = pytest.mark.filterwarnings("ignore::sb3_pilco.common.warnings.PILCOWarning")


def run(seed: int, policy: str = "LinearPolicy", n_threads: int | str = "auto"):
    model = PILCO(
        policy, pendulum(), **tiny_pilco(policy, policy_opt_iters=4, seed=seed, n_threads=n_threads)
    )
    model.learn(total_timesteps=60)
    vec = model.get_env()
    assert vec is not None
    obs = vec.reset()
    actions, rewards = [], []
    for _ in range(50):
        assert isinstance(obs, np.ndarray)
        action, _ = model.predict(obs, deterministic=False)
        obs, reward, _, _ = vec.step(action)
        actions.append(action)
        rewards.append(reward)
    return model, np.sum(actions), np.sum(rewards)


@pytest.mark.parametrize(
    "policy, threads",
    [("LinearPolicy", ("auto", "auto")), ("MlpPolicy", ("auto", "auto")), ("RBFPolicy", (1, 3))],
)
def test_same_seed_same_result(policy, threads):
    # n_threads only spreads the fused kernel's pairs over workers, which compute the same numbers
    model_a, actions_a, rewards_a = run(3, policy, threads[0])
    model_b, actions_b, rewards_b = run(3, policy, threads[1])
    assert actions_a == actions_b
    assert rewards_a == rewards_b
    np.testing.assert_array_equal(model_a.dataset.observations, model_b.dataset.observations)
    np.testing.assert_array_equal(model_a.dataset.actions, model_b.dataset.actions)
    for (name, a), b in zip(
        model_a.policy.state_dict().items(), model_b.policy.state_dict().values(), strict=True
    ):
        np.testing.assert_array_equal(a.numpy(), b.numpy(), err_msg=name)


def test_different_seed_different_result():
    _, actions_a, _ = run(3)
    _, actions_b, _ = run(4)
    assert actions_a != actions_b

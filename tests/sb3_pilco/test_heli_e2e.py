"""End-to-end: PILCO learns to fly HeliCompetition-v0 (MDP 0) longer than random actions within 3 trials.

The default selection runs the user story with the library defaults unchanged (no prior knowledge) for three
trials, and the known-cost path with cut budgets; the ``expensive`` tests run the defaults to the first
10-minute flight.

Random actions crash the helicopter in about 3 steps (0.3 s). The full learning runs are
``examples/fly_helicopter.py`` and ``benchmarks/pilco_learn.py``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.callbacks import BaseCallback

import heli_gym  # noqa: F401 (registers HeliCompetition-v0)
from sb3_pilco import PILCO, StopTrainingOnFlightLength

pytestmark = pytest.mark.filterwarnings("ignore::sb3_pilco.common.warnings.PILCOWarning")


class TrialLengths(BaseCallback):
    def __init__(self) -> None:
        super().__init__()
        self.lengths: list[int] = []

    def _on_step(self) -> bool:
        if self.locals["phase"] == "trial" and bool(self.locals["dones"][0]):
            self.lengths.append(int(self.locals["episode_length"]))
        return True


def random_flight_lengths(n: int = 200, seed: int = 0) -> np.ndarray:
    env = gym.make("HeliCompetition-v0", mdp=0)
    env.action_space.seed(seed)
    lengths = []
    env.reset(seed=seed)
    for _ in range(n):
        env.reset()
        length, done = 0, False
        while not done:
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            length += 1
            done = terminated or truncated
        lengths.append(length)
    return np.array(lengths)


class StopAfterTrials(BaseCallback):
    """End ``learn()`` after ``n`` trials (flights of a learned policy)."""

    def __init__(self, n: int) -> None:
        super().__init__()
        self.n, self.trials = n, 0

    def _on_step(self) -> bool:
        if self.locals["phase"] == "trial" and bool(self.locals["dones"][0]):
            self.trials += 1
        return self.trials < self.n


#: the first three flights of ``PILCO("MlpPolicy", MDP 0, seed=0)`` with the defaults since 52d84f1 (the
#: preconditioned search, stall (10, 1e-3)) on this project's AMD EPYC VM with AVX2, as the committed
#: records of that machine have them (``benchmarks/results/float_paths/amd_epyc_avx2.json``, the library's
#: own path; ``benchmarks/results/pilco_learn/defaults_alone_mdp0_seed0.json``). On another CPU MKL may sum
#: in another order and the same seed learn other flights (docs/modules/pilco.md, *Reproducibility across
#: machines*).
RECORDED_FIRST_FLIGHTS = [8, 26, 12]


def test_the_user_story_with_the_real_defaults():
    """``PILCO("MlpPolicy", env, seed=0).learn(...)`` on MDP 0, unchanged defaults, three trials.

    What is learned does not depend on the threads (``n_threads``, ``test_deterministic.py``), so the flights
    are those of the committed records to the step. Random actions crash in about 3 steps;
    the learned flights are longer from the first.
    """
    random_mean = random_flight_lengths().mean()
    assert 2.0 < random_mean < 5.0  # "crash in about 3 steps"
    lengths = TrialLengths()
    model = PILCO("MlpPolicy", gym.make("heli_gym:HeliCompetition-v0", mdp=0), seed=0)
    assert model.uses_reward_model and model.cost_transform == "pessimistic"
    model.learn(10**9, callback=[lengths, StopAfterTrials(3)])
    assert [int(entry["length"]) for entry in model.flight_log] == lengths.lengths
    assert lengths.lengths == RECORDED_FIRST_FLIGHTS
    assert min(lengths.lengths) > random_mean
    assert [int(entry["horizon"]) for entry in model.flight_log] == [5, 15, 25]


@pytest.mark.expensive
def test_defaults_fly_ten_minutes_within_ten_flights():
    """The data-efficiency target on MDP 0 (report: ≤ 10 trials): the first 6000-step flight by trial 10."""
    lengths = TrialLengths()
    model = PILCO("MlpPolicy", gym.make("HeliCompetition-v0", mdp=0), seed=0)
    stop = StopTrainingOnFlightLength(6000)
    while model.n_trials < 10 and stop.success_length is None:
        model.learn(total_timesteps=1, callback=[lengths, stop], reset_num_timesteps=model.num_timesteps == 0)
    assert stop.success_length == 6000, f"no 10-minute flight within 10 trials: {lengths.lengths}"


@pytest.mark.parametrize("cost", ["saturating", pytest.param("reward_model", marks=pytest.mark.expensive)])
def test_third_trial_flies_longer_than_random(cost):
    random_mean = random_flight_lengths().mean()
    assert 2.0 < random_mean < 5.0  # "crash in about 3 steps"
    lengths = TrialLengths()
    model = PILCO(
        "LinearPolicy",
        gym.make("HeliCompetition-v0", mdp=0),
        cost=cost,
        n_initial_transitions=100,
        horizon=5,
        horizon_increment=5,
        max_new_transitions=100,
        max_reruns=0,
        policy_opt_iters=20,
        gp_train_iters=50,
        sparse_threshold=None,
        n_threads=1,
        seed=0,
    )
    model.learn(total_timesteps=101, callback=lengths)
    while model.n_trials < 3:
        model.learn(total_timesteps=1, callback=lengths, reset_num_timesteps=False)
    assert model.n_trials == 3 and len(lengths.lengths) == 3
    assert model.next_horizon == 20
    third = lengths.lengths[2]
    assert third >= 5 * random_mean, f"trial lengths {lengths.lengths} vs random mean {random_mean:.1f}"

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
from tests.support.float_path import require_recorded_float_path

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


#: what the first trial of ``PILCO("MlpPolicy", MDP 0, seed=0)`` with the defaults since 52d84f1 (the
#: preconditioned search, stall (10, 1e-3)) is on every float path of
#: ``benchmarks/results/float_paths/amd_epyc_avx2.json`` (four MKL settings): an 8-step flight after an
#: optimisation of 38 evaluations, whose predicted J was -3.2308083 to -3.2308099 (a spread of 5e-7 relative)
FIRST_FLIGHT, FIRST_OPT_EVALS, FIRST_PREDICTED_J, FIRST_J_RTOL = 8, 38, -3.230809, 1e-5
#: the first three flights on this project's AVX2 VM (``tests.support.float_path.RECORDED_FLOAT_PATH``), as
#: its committed records have them (the float_paths record's library row;
#: ``benchmarks/results/pilco_learn/defaults_alone_mdp0_seed0.json``). From the second optimisation on each
#: float path learns its own flights (docs/modules/pilco.md, *Reproducibility across machines*).
RECORDED_FIRST_FLIGHTS = [8, 26, 12]


@pytest.fixture(scope="module")
def three_trials() -> tuple[PILCO, list[int]]:
    """``PILCO("MlpPolicy", env, seed=0).learn(...)`` on MDP 0, the defaults, stopped after three trials."""
    lengths = TrialLengths()
    model = PILCO("MlpPolicy", gym.make("heli_gym:HeliCompetition-v0", mdp=0), seed=0)
    assert model.uses_reward_model and model.cost_transform == "pessimistic"
    model.learn(10**9, callback=[lengths, StopAfterTrials(3)])
    return model, lengths.lengths


def test_the_user_story_with_the_real_defaults(three_trials):
    """``PILCO("MlpPolicy", env, seed=0).learn(...)`` on MDP 0, unchanged defaults, three trials.

    Random actions crash in about 3 steps; the learned flights are longer from the first. The first trial is
    the same on every float path, to the step and to 1e-5 in its predicted ``J``.
    """
    random_mean = random_flight_lengths().mean()
    assert 2.0 < random_mean < 5.0  # "crash in about 3 steps"
    model, lengths = three_trials
    assert [int(entry["length"]) for entry in model.flight_log] == lengths
    assert len(lengths) == 3 and min(lengths) > random_mean
    assert [int(entry["horizon"]) for entry in model.flight_log] == [5, 15, 25]
    first = model.flight_log[0]
    assert lengths[0] == FIRST_FLIGHT
    assert int(first["policy_opt_evals"]) == FIRST_OPT_EVALS
    assert first["predicted_cost"] == pytest.approx(FIRST_PREDICTED_J, rel=FIRST_J_RTOL)


def test_the_flights_of_the_recorded_float_path(three_trials):
    """The three flights to the step, where the float path is the one they were recorded on.

    What is learned does not depend on the threads (``n_threads``, ``test_deterministic.py``), so on that
    path the flights are those of the committed records.
    """
    require_recorded_float_path("the first three flights of MDP 0 seed 0")
    _, lengths = three_trials
    assert lengths == RECORDED_FIRST_FLIGHTS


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

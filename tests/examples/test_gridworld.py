"""Tests of the report's §2.1.7 gridworld reproduction (examples/gridworld)."""

import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

REPO_ROOT = Path(__file__).resolve().parents[2]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

from examples.gridworld import ENV_ID  # noqa: E402
from examples.gridworld.env import Cell, GridWorldEnv, GridWorldModel, parse_layout  # noqa: E402
from examples.gridworld.learners import (  # noqa: E402
    TemperatureSchedule,
    _first_visit_mask,
    run_sarsa,
    run_softmax_mc,
    softmax_probabilities,
    value_keys,
)
from examples.gridworld.plots import mean_and_ci95, plot_value_function  # noqa: E402
from examples.gridworld.run import Args, main, parse_args, smoke_test_from_env  # noqa: E402
from examples.gridworld.value_iteration import greedy_policy, rollout_return, value_iteration  # noqa: E402

OPTIMAL_RETURN = -4.0
LEFT, DOWN, RIGHT, UP = range(4)


@pytest.fixture
def model() -> GridWorldModel:
    return GridWorldModel.from_layout()


# --- env -------------------------------------------------------------------------------------------


def test_check_env_passes_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(ENV_ID).unwrapped, skip_render_check=False)
        check_env(gym.make(ENV_ID, render_mode="ansi").unwrapped, skip_render_check=False)


def test_registered_id_makes_the_env():
    env = gym.make(ENV_ID)
    observation, _ = env.reset(seed=0)
    assert observation == env.unwrapped.model.start_state


def test_env_steps_agree_with_model_tables():
    env = GridWorldEnv()
    model = env.model
    rng = np.random.default_rng(0)
    observation, _ = env.reset(seed=0)
    n_terminations = 0
    for _ in range(2000):
        action = int(rng.integers(4))
        next_observation, reward, terminated, truncated, _ = env.step(action)
        assert next_observation == model.next_state[observation, action]
        assert reward == model.reward[observation, action]
        assert terminated == bool(model.terminal[next_observation])
        observation = next_observation
        if terminated or truncated:
            n_terminations += terminated
            observation, _ = env.reset()
    assert n_terminations > 0


def test_rewards_of_moves_bump_trap_and_goal():
    env = GridWorldEnv(["S.X", "..G"])
    env.reset(seed=0)
    assert env.step(LEFT)[1:4] == (-1.0, False, False)  # off the grid: stays put, still pays the move
    assert env.step(RIGHT)[1:4] == (-1.0, False, False)
    observation, reward, terminated, _, info = env.step(RIGHT)  # trap: -6, the episode goes on
    assert (reward, terminated, info["cell"]) == (-6.0, False, "trap")
    assert env.step(UP)[1] == -6.0  # bumping while on a trap is charged for the trap site
    observation, reward, terminated, _, info = env.step(DOWN)
    assert (reward, terminated, info["cell"]) == (10.0, True, "goal")


def test_obstructed_site_ends_the_episode_without_reward():
    env = GridWorldEnv(["SO", ".G"])
    env.reset(seed=0)
    _, reward, terminated, truncated, info = env.step(RIGHT)
    assert (reward, terminated, truncated, info["cell"]) == (0.0, True, False, "obstructed")


def test_truncation_after_max_episode_steps():
    env = GridWorldEnv(["S.", ".G"], max_episode_steps=3)
    env.reset(seed=0)
    flags = [env.step(LEFT)[2:4] for _ in range(3)]
    assert flags == [(False, False), (False, False), (False, True)]


def test_render_ansi_marks_the_agent():
    env = GridWorldEnv(["S.", ".G"], render_mode="ansi")
    env.reset(seed=0)
    env.step(RIGHT)
    assert env.render() == "SA\n.G\n"


@pytest.mark.parametrize(
    "layout",
    [
        [],
        "S.G",
        ["S..", ".G"],
        ["S.?", "..G"],
        ["S.S", "..G"],
        ["...", "..G"],
        ["S..", "..."],
    ],
)
def test_invalid_layout_raises(layout):
    with pytest.raises(ValueError):
        GridWorldEnv(layout)


@pytest.mark.parametrize("max_episode_steps", [0, -5, 2.5, True])
def test_invalid_max_episode_steps_raises(max_episode_steps):
    with pytest.raises(ValueError, match="max_episode_steps"):
        GridWorldEnv(max_episode_steps=max_episode_steps)


def test_invalid_render_mode_raises():
    with pytest.raises(ValueError, match="render_mode"):
        GridWorldEnv(render_mode="human")


@pytest.mark.parametrize("action", [-1, 4, 1.0, True, "up"])
def test_invalid_action_raises(action):
    env = GridWorldEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(action)


@pytest.mark.parametrize("cells", [np.zeros(4), np.full((2, 2), 7), np.zeros((2, 2))])
def test_invalid_model_cells_raise(cells):
    with pytest.raises(ValueError, match="cells"):
        GridWorldModel(cells)


def test_parse_layout_codes():
    cells = parse_layout(["SX", "OG"])
    assert cells.tolist() == [[Cell.START, Cell.TRAP], [Cell.OBSTRUCTED, Cell.GOAL]]


# --- value iteration (Figure 2) --------------------------------------------------------------------


def test_value_iteration_greedy_policy_returns_exactly_minus_four(model):
    solution = value_iteration(model)
    env = GridWorldEnv()
    assert rollout_return(env, greedy_policy(solution.q_values), seed=0) == OPTIMAL_RETURN
    assert solution.values[model.start_state] == pytest.approx(OPTIMAL_RETURN, abs=1e-9)


def test_value_iteration_satisfies_bellman_optimality(model):
    solution = value_iteration(model)
    backup = np.max(model.reward + solution.values[model.next_state], axis=1)
    backup[model.terminal] = 0.0
    np.testing.assert_allclose(solution.values, backup, atol=1e-9)
    assert np.all(solution.values[model.terminal] == 0.0)


def test_obstructed_sites_never_beat_the_goal_from_the_start(model):
    # Ending on an obstructed site k moves away returns -(k - 1); the layout keeps that below -4.
    solution = value_iteration(model)
    goal_free = GridWorldModel(np.where(model.cells == Cell.GOAL, Cell.EMPTY, model.cells))
    assert value_iteration(goal_free).values[model.start_state] < OPTIMAL_RETURN - 1
    assert solution.values[model.start_state] == pytest.approx(OPTIMAL_RETURN)


@pytest.mark.parametrize("kwargs", [{"gamma": 0.0}, {"gamma": 1.5}, {"tol": 0.0}, {"max_iterations": 0}])
def test_value_iteration_invalid_inputs_raise(model, kwargs):
    with pytest.raises(ValueError):
        value_iteration(model, **kwargs)


def test_value_figure_rejects_wrong_shape(model):
    with pytest.raises(ValueError, match="shape"):
        plot_value_function(model, np.zeros(model.n_states + 1))


# --- learners (Figure 3) ---------------------------------------------------------------------------


def test_softmax_probabilities_limits():
    q_values = np.array([[1.0, 2.0, 0.0, -3.0]])
    probabilities = softmax_probabilities(q_values, 1.0)
    np.testing.assert_allclose(probabilities.sum(axis=-1), 1.0)
    np.testing.assert_allclose(probabilities, softmax_probabilities(q_values + 100.0, 1.0))
    np.testing.assert_allclose(softmax_probabilities(q_values, 1e6), 0.25, atol=1e-5)
    np.testing.assert_allclose(softmax_probabilities(q_values, 1e-3), [[0.0, 1.0, 0.0, 0.0]], atol=1e-12)
    with pytest.raises(ValueError, match="temperature"):
        softmax_probabilities(q_values, 0.0)


def test_temperature_schedule_anneals_geometrically():
    schedule = TemperatureSchedule(initial=4.0, final=0.25, anneal_episodes=4)
    temperatures = [schedule(episode) for episode in range(7)]
    np.testing.assert_allclose(temperatures, [4.0, 2.0, 1.0, 0.5, 0.25, 0.25, 0.25])


@pytest.mark.parametrize("kwargs", [{"initial": 0.0}, {"final": -1.0}, {"anneal_episodes": 0}])
def test_temperature_schedule_invalid_inputs_raise(kwargs):
    with pytest.raises(ValueError):
        TemperatureSchedule(**kwargs)


def test_first_visit_mask_marks_first_occurrence_only():
    entry = np.array([[3, 1, 3, 2, 1], [0, 0, 0, 4, 4]])
    taken = np.array([[True, True, True, True, False], [True, True, True, False, False]])
    expected = [[True, True, False, True, False], [True, False, False, False, False]]
    assert _first_visit_mask(entry, taken, 5).tolist() == expected


def test_afterstate_keys_share_values_between_moves_to_the_same_site(model):
    keys = value_keys(model, afterstates=True)
    np.testing.assert_array_equal(keys, model.next_state)
    start = model.start_state  # bottom-left corner: left and down both stay on the start site
    assert keys[start, LEFT] == keys[start, DOWN] == start
    plain = value_keys(model, afterstates=False)
    assert np.unique(plain).size == model.n_states * model.n_actions


@pytest.mark.parametrize("afterstates", [True, False])
def test_sarsa_improves_on_its_first_ten_episodes(model, afterstates):
    returns = run_sarsa(model, n_runs=20, n_episodes=100, afterstates=afterstates, seed=0)
    assert returns.shape == (20, 100)
    assert returns.max() <= OPTIMAL_RETURN
    assert returns[:, -10:].mean() > returns[:, :10].mean() + 5.0


def test_optimistic_softmax_mc_reaches_the_optimum_and_pessimistic_does_not(model):
    optimistic = run_softmax_mc(model, n_runs=50, n_episodes=500, initial_q=10.0, seed=0)
    assert optimistic.max() <= OPTIMAL_RETURN  # nothing can beat the value-iteration optimum
    assert abs(optimistic[:, -20:].mean() - OPTIMAL_RETURN) < 1.0
    pessimistic = run_softmax_mc(model, n_runs=50, n_episodes=500, initial_q=-100.0, seed=1)
    assert pessimistic[:, -20:].mean() < OPTIMAL_RETURN - 5.0


def test_learners_are_deterministic_given_a_seed(model):
    first = run_softmax_mc(model, n_runs=4, n_episodes=20, initial_q=10.0, seed=3)
    np.testing.assert_array_equal(
        first, run_softmax_mc(model, n_runs=4, n_episodes=20, initial_q=10.0, seed=3)
    )
    np.testing.assert_array_equal(run_sarsa(model, 4, 20, seed=3), run_sarsa(model, 4, 20, seed=3))


@pytest.mark.parametrize(
    "kwargs", [{"n_runs": 0}, {"n_episodes": 0}, {"alpha": 0.0}, {"gamma": 1.5}, {"max_episode_steps": 0}]
)
def test_learners_invalid_inputs_raise(model, kwargs):
    settings = {"n_runs": 2, "n_episodes": 2, **kwargs}
    with pytest.raises(ValueError):
        run_sarsa(model, **settings)
    with pytest.raises(ValueError):
        run_softmax_mc(model, initial_q=0.0, **settings)


@pytest.mark.parametrize("epsilon", [-0.1, 1.1])
def test_sarsa_invalid_epsilon_raises(model, epsilon):
    with pytest.raises(ValueError, match="epsilon"):
        run_sarsa(model, 2, 2, epsilon=epsilon)


def test_mean_and_ci95():
    returns = np.array([[0.0, 1.0], [2.0, 1.0], [4.0, 1.0]])
    mean, half_width = mean_and_ci95(returns)
    np.testing.assert_allclose(mean, [2.0, 1.0])
    np.testing.assert_allclose(half_width, [1.959963984540054 * 2.0 / np.sqrt(3.0), 0.0])
    with pytest.raises(ValueError):
        mean_and_ci95(returns[:1])


# --- run.py ----------------------------------------------------------------------------------------


def test_main_smoke_test_saves_both_figures(tmp_path):
    result = main(Args(smoke_test=True, output_dir=str(tmp_path), seed=1))
    assert result.optimal_return == OPTIMAL_RETURN
    assert result.value_figure.stat().st_size > 0 and result.learning_figure.stat().st_size > 0
    assert {returns.shape for returns in result.curves.values()} == {(8, 30)}


def test_smoke_test_follows_ci_variable(monkeypatch):
    monkeypatch.setenv("CI", "true")
    assert smoke_test_from_env() and Args().smoke_test
    monkeypatch.setenv("CI", "0")
    assert not smoke_test_from_env()
    monkeypatch.delenv("CI")
    assert not Args().smoke_test


def test_parse_args_reads_typed_flags(monkeypatch):
    monkeypatch.delenv("CI", raising=False)
    args = parse_args(["--n-runs", "7", "--epsilon", "0.2", "--no-afterstates", "--output-dir", "out"])
    assert (args.n_runs, args.epsilon, args.afterstates, args.output_dir) == (7, 0.2, False, "out")
    assert args.n_episodes == Args().n_episodes and not args.smoke_test

"""The gridworld of the report's §2.1.7: env, value iteration and the SARSA / softmax Monte Carlo baselines.

Importing the package registers the env as ``examples/GridWorld-v0`` with Gymnasium.
"""

import gymnasium as gym

from examples.gridworld.env import DEFAULT_LAYOUT, Cell, GridRewards, GridWorldEnv, GridWorldModel
from examples.gridworld.learners import TemperatureSchedule, run_sarsa, run_softmax_mc
from examples.gridworld.value_iteration import (
    ValueIterationResult,
    greedy_policy,
    rollout_return,
    value_iteration,
)

#: Gymnasium id of :class:`GridWorldEnv` (the env truncates itself, so no TimeLimit is added).
ENV_ID = "examples/GridWorld-v0"

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="examples.gridworld.env:GridWorldEnv")

__all__ = [
    "DEFAULT_LAYOUT",
    "ENV_ID",
    "Cell",
    "GridRewards",
    "GridWorldEnv",
    "GridWorldModel",
    "TemperatureSchedule",
    "ValueIterationResult",
    "greedy_policy",
    "rollout_return",
    "run_sarsa",
    "run_softmax_mc",
    "value_iteration",
]

"""``heli_gym``: the RL-Competition 2009/2013/2014 helicopter hovering simulator as a Gymnasium env.

Importing the package registers ``HeliCompetition-v0`` (entry point
``heli_gym.envs.heli_competition:HeliCompetitionEnv``, ``max_episode_steps=FULL_FLIGHT_STEPS``, i.e. 6000);
the import is light (no numba compilation, no pygame). Two ways to make the env::

    import gymnasium as gym
    import heli_gym  # noqa: F401  (or: gym.register_envs(heli_gym))

    env = gym.make("HeliCompetition-v0", mdp=3)
    env = gym.make("heli_gym:HeliCompetition-v0")  # imports heli_gym itself

Public API: :class:`~heli_gym.envs.heli_competition.HeliCompetitionEnv`,
:func:`~heli_gym.baselines.weak_baseline`, :class:`~heli_gym.vector.HeliVecEnv` (an SB3 ``VecEnv`` running
``B`` helicopters on the batched simulator :class:`~heli_gym.envs.simulator.HeliBatch`, which the env runs
with ``B = 1``), and the tasks of :mod:`heli_gym.tasks`. They are loaded lazily on first attribute access.
"""

from __future__ import annotations

import importlib
from typing import Any

from gymnasium.envs.registration import register, registry

__all__ = [
    "FULL_FLIGHT_STEPS",
    "OBSERVATION_LAYOUT",
    "HeliCompetitionEnv",
    "HeliParams",
    "HeliState",
    "HeliVecEnv",
    "StateLayout",
    "weak_baseline",
]

ENV_ID = "HeliCompetition-v0"
#: The competition's episode length N_MAX: 6000 control steps, 10 simulated minutes, a "full flight"
#: (spec/heli_competition.md §4.1: "Episode length `N_MAX = 6000` control steps"). The env's ``max_steps``
#: default, the registration's ``max_episode_steps`` and the benchmarks' full flight all use it.
FULL_FLIGHT_STEPS = 6000

if ENV_ID not in registry:
    register(
        id=ENV_ID,
        entry_point="heli_gym.envs.heli_competition:HeliCompetitionEnv",
        max_episode_steps=FULL_FLIGHT_STEPS,
    )

_LAZY = {
    "HeliCompetitionEnv": "heli_gym.envs.heli_competition",
    "weak_baseline": "heli_gym.baselines",
    "HeliVecEnv": "heli_gym.vector",
    "HeliParams": "heli_gym.dynamics.params",
    "HeliState": "heli_gym.dynamics.state",
    "StateLayout": "heli_gym.dynamics.state",
    "OBSERVATION_LAYOUT": "heli_gym.dynamics.state",
}


def __getattr__(name: str) -> Any:
    """Load the public names lazily, keeping ``import heli_gym`` cheap."""
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'heli_gym' has no attribute {name!r}")

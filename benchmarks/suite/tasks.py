"""The tasks a run learns: a 2009 training MDP, or a testing task whose wind ``sample_wind_params`` draws.

A task is a name (``mdp<k>`` or ``sampled<k>``), the MDP and, for a drawn task, its raw wind parameters; the
env of a task is ``HeliCompetition-v0`` with ``mdp`` and ``wind_params`` (explicit wind replaces the MDP's).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

#: Seed of the generator that draws the sampled tasks (the competition's year: every sweep draws the same).
SAMPLED_SEED = 2009


@dataclasses.dataclass(frozen=True)
class Task:
    """One learning task.

    :param name: ``mdp<k>`` for a training MDP, ``sampled<k>`` for the ``k``-th drawn task.
    :param mdp: the training MDP (0..9); a drawn task keeps MDP 0 and replaces its wind.
    :param wind_params: explicit raw wind (8 values, ``sample_wind_params``), or ``None`` for the MDP's.
    """

    name: str
    mdp: int = 0
    wind_params: tuple[float, ...] | None = None

    def env_kwargs(self) -> dict[str, Any]:
        """``gym.make`` kwargs of the task: ``mdp`` and, for a drawn task, ``wind_params``."""
        kwargs: dict[str, Any] = {"mdp": self.mdp}
        if self.wind_params is not None:
            kwargs["wind_params"] = self.wind_params
        return kwargs

    def make_env(self) -> gym.Env:
        """``HeliCompetition-v0`` on this task."""
        return gym.make("heli_gym:HeliCompetition-v0", **self.env_kwargs())


def mdp_task(mdp: int) -> Task:
    """The task of 2009 training MDP ``mdp``."""
    return Task(f"mdp{mdp}", mdp=mdp)


def sampled_tasks(count: int, seed: int = SAMPLED_SEED) -> list[Task]:
    """``count`` testing tasks drawn as the competition drew its testing MDPs (spec §7.3)."""
    from heli_gym.tasks.mdps import sample_wind_params

    rng = np.random.default_rng(seed)
    return [Task(f"sampled{k}", wind_params=tuple(sample_wind_params(rng, "2009"))) for k in range(count)]


def task_of(name: str, n_sampled: int) -> Task:
    """The task named ``mdp<k>`` or ``sampled<k>`` (``k < n_sampled``: drawn among ``n_sampled``)."""
    if name.startswith("mdp"):
        return mdp_task(int(name.removeprefix("mdp")))
    return sampled_tasks(n_sampled)[int(name.removeprefix("sampled"))]


def select_tasks(
    mdps: Sequence[int], n_sampled: int = 0, only_sampled: Sequence[int] | None = None
) -> list[Task]:
    """The tasks of a sweep: the training MDPs ``mdps``, then the ``n_sampled`` drawn tasks (only those whose
    index is in ``only_sampled``, when given), as ``pilco_learn.py --mdps --sampled-tasks --only-sampled``."""
    drawn = sampled_tasks(n_sampled)
    chosen = [t for i, t in enumerate(drawn) if only_sampled is None or i in only_sampled]
    return [*(mdp_task(k) for k in mdps), *chosen]

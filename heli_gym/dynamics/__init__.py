"""The pure simulator core of ``heli_gym`` (``spec/heli_competition.md`` §2–§4).

* :mod:`~heli_gym.dynamics.params`: the constants (:class:`HeliParams`);
* :mod:`~heli_gym.dynamics.quaternion`: the (x, y, z, w) quaternion algebra;
* :mod:`~heli_gym.dynamics.wind`: the none / static (2008) / sinusoidal (2009) winds;
* :mod:`~heli_gym.dynamics.state`: :class:`HeliState` and the published :class:`StateLayout`;
* :mod:`~heli_gym.dynamics.step`: one control step of the physics over a batch of ``B`` helicopters.

The physics does not know the task: the reward (§6) is :mod:`heli_gym.tasks.reward`'s, and the step with the
reward, :meth:`~heli_gym.envs.simulator.HeliBatch.advance`, is the simulator's. Nothing here imports
``heli_gym.envs`` or ``heli_gym.tasks`` (``docs/dev/architecture.md``).

The kernels are numba functions compiled on first use and cached on disk (``cache=True``, next to the
sources in ``__pycache__``). Numba checks only the kernel's own source file when it reuses a cache entry, so
after editing one of these modules (or :mod:`heli_gym.tasks.reward`) delete the ``*.nbi``/``*.nbc`` files
under ``heli_gym/`` to force a rebuild of the kernels that inline it; the simulator's
:func:`~heli_gym.envs.simulator.step_and_reward` inlines the step kernel, the reward and the episode ends.
"""

from heli_gym.dynamics.params import DEFAULT_PARAMS, HeliParams
from heli_gym.dynamics.state import OBSERVATION_LAYOUT, HeliState, StateLayout
from heli_gym.dynamics.wind import WindModel

__all__ = [
    "DEFAULT_PARAMS",
    "OBSERVATION_LAYOUT",
    "HeliParams",
    "HeliState",
    "StateLayout",
    "WindModel",
]

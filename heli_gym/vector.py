"""``B`` helicopters at once on the batched core, for model-free baselines.

Two layers:

* :class:`HeliBatch` (defined in :mod:`heli_gym.envs.simulator`): ``B`` independent helicopters (each with
  its own task, step counter and disturbance) advanced together by one compiled call (the physics kernel
  :func:`heli_gym.dynamics.step.step_kernel`, then the task's reward and episode ends); no auto-reset. It is
  the simulator of :class:`~heli_gym.envs.heli_competition.HeliCompetitionEnv` too, whose ``step`` is
  :meth:`HeliBatch.advance` with ``B = 1``, so the results agree bit for bit.
* :class:`HeliVecEnv`: an SB3 :class:`~stable_baselines3.common.vec_env.VecEnv` on top of it, with SB3's
  semantics: ``reset()`` returns only the observations ``(B, 12)``; ``step`` returns
  ``(obs, rewards, dones, infos)`` with ``dones = terminated | truncated``, and a finished helicopter is reset
  **in the same step**: its final observation is in ``infos[i]["terminal_observation"]`` and
  ``infos[i]["TimeLimit.truncated"]`` is ``truncated and not terminated``. ``seed(s)`` and ``set_options``
  apply at the next ``reset()``.

Use from SB3 (PPO, SAC, ...)::

    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor
    from heli_gym.vector import HeliVecEnv

    venv = VecMonitor(HeliVecEnv(64, mdp=0, max_steps=6000))  # VecMonitor logs episode returns
    venv.seed(0)
    model = PPO("MlpPolicy", venv, n_steps=256).learn(1_000_000)

    from stable_baselines3 import SAC  # off-policy: one transition per helicopter and step

    model = SAC("MlpPolicy", VecMonitor(HeliVecEnv(8)), train_freq=1, gradient_steps=8).learn(200_000)

For large batches on otherwise idle cores, ``HeliVecEnv(B, parallel=True)`` spreads the helicopters over
numba's threads (same results, bit for bit); it is off by default because an oversubscribed machine makes it
slower.

Noise sources: with ``rng="java"`` every helicopter has its own ``java.util.Random``, and a helicopter seeded
with ``S`` (``seed(s)`` gives helicopter ``i`` the seed ``s + i``, as every SB3 VecEnv) reproduces the single
env ``reset(seed=S)`` bit for bit. With ``rng="numpy"`` (the default) the batch shares one
``numpy.random.Generator`` seeded with helicopter 0's seed, drawing ``(B, 6)`` normals per step (a ``B = 1``
batch therefore equals the single env).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from heli_gym.dynamics.state import HeliState
from heli_gym.envs.simulator import RENDER_MODES, BatchStep, HeliBatch
from heli_gym.envs.utils import check_choice

__all__ = ["BatchStep", "HeliBatch", "HeliVecEnv"]


class HeliVecEnv(VecEnv):
    """SB3 ``VecEnv`` of ``B`` ``HeliCompetition-v0`` helicopters on the batched core (see the module docs).

    :param num_envs: ``B`` ≥ 1.
    :param render_mode: None or ``"rgb_array"`` (frames of every helicopter, tiled by SB3's ``render``).
    :param kwargs: the options of :class:`HeliBatch` (``mdp``, ``version``, ``wind_params``, ``noise``,
        ``rng``, ``carry_noise``, ``max_steps``, ``clip_obs``, ``check_altitude``, ``params``, ``parallel``).
    :raises ValueError: for an invalid option.
    """

    def __init__(self, num_envs: int, render_mode: str | None = None, **kwargs: Any) -> None:
        self.render_mode = check_choice("render_mode", render_mode, (None, "rgb_array"))
        self.batch = HeliBatch(num_envs, **kwargs)
        layout = self.batch.observation_layout
        observation_space = spaces.Box(np.array(layout.low), np.array(layout.high), dtype=np.float64)
        action_space = spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float64)
        super().__init__(self.batch.num_envs, observation_space, action_space)
        metadata: dict[str, Any] = {
            "render_modes": [m for m in RENDER_MODES if m == "rgb_array"],
            "render_fps": 10,
            "observation_layout": layout,
        }
        self.metadata = metadata
        self.observation_layout = layout
        self._actions: np.ndarray | None = None
        self._last_actions = np.zeros((self.num_envs, 4), dtype=np.float64)
        self._last_rewards = np.zeros(self.num_envs, dtype=np.float64)

    # ------------------------------------------------------------------ VecEnv API
    def reset(self) -> VecEnvObs:
        """Reset every helicopter, using (once) the seeds of :meth:`seed` and the options of ``set_options``.

        :return: ``(B, 12)`` observations (zeros).
        """
        task_rows = [row for row, options in enumerate(self._options) if options]
        if task_rows:
            self.batch.apply_reset_options(task_rows, [self._options[row] for row in task_rows])
        obs = self.batch.reset(np.arange(self.num_envs), self._seeds)
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._last_actions[:] = 0.0
        self._last_rewards[:] = 0.0
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions for :meth:`step_wait`.

        :param actions: ``(B, 4)`` actions.
        """
        self._actions = np.array(actions, dtype=np.float64).reshape(self.num_envs, 4)

    def step_wait(self) -> VecEnvStepReturn:
        """Step every helicopter and reset the finished ones in the same step (SB3 semantics).

        :return: ``obs (B, 12)``, ``rewards (B,)`` float64, ``dones (B,)`` bool, ``infos`` (B dicts).
        """
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        result = self.batch.step(self._actions)
        self._last_actions = self._actions  # a fresh array (step_async); drawn clipped
        self._actions = None
        self._last_rewards = result.reward
        dones = result.terminated | result.truncated
        obs = result.observation
        infos: list[dict[str, Any]] = [{"TimeLimit.truncated": False} for _ in range(self.num_envs)]
        finished = np.flatnonzero(dones)
        for i in finished.tolist():
            infos[i]["terminal_observation"] = obs[i].copy()
            infos[i]["TimeLimit.truncated"] = bool(result.truncated[i])
            infos[i]["crashed"] = bool(result.terminated[i])
        if finished.size:
            obs[finished] = self.batch.reset(finished)
            for i in finished.tolist():
                self.reset_infos[i] = {}
        return obs, result.reward, dones, infos

    def close(self) -> None:
        """Nothing to release."""

    def _indices(self, indices: VecEnvIndices) -> list[int]:
        """The helicopter indices selected by ``indices``."""
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int | np.integer):
            return [int(indices)]
        return [int(i) for i in indices]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Attribute of the vector env, repeated once per selected helicopter (``mdp`` is per helicopter).

        :param attr_name: attribute name.
        :param indices: helicopters.
        :return: one value per selected helicopter.
        :raises AttributeError: if there is no such attribute.
        """
        idx = self._indices(indices)
        if attr_name == "mdp":
            return [int(self.batch.mdp[i]) for i in idx]
        if hasattr(self, attr_name):
            value = getattr(self, attr_name)
        elif hasattr(self.batch, attr_name):
            value = getattr(self.batch, attr_name)
        else:
            raise AttributeError(f"HeliVecEnv has no attribute {attr_name!r}")
        return [value for _ in idx]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of the vector env (shared by all helicopters).

        :param attr_name: attribute name.
        :param value: new value.
        :param indices: must select every helicopter (the attributes are shared).
        :raises ValueError: if ``indices`` selects a strict subset.
        """
        if len(self._indices(indices)) != self.num_envs:
            raise ValueError("HeliVecEnv attributes are shared by all helicopters; set them for every index")
        setattr(self, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        """Call a method of the vector env once and repeat the result per selected helicopter.

        :param method_name: method name.
        :param method_args: positional arguments.
        :param indices: helicopters.
        :param method_kwargs: keyword arguments.
        :return: one (the same) result per selected helicopter.
        """
        result = getattr(self, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        """No helicopter is wrapped by a Gymnasium wrapper.

        :param wrapper_class: the wrapper class asked about.
        :param indices: helicopters.
        :return: ``False`` per selected helicopter.
        """
        return [False for _ in self._indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """One 480×480 RGB frame per helicopter (``render_mode="rgb_array"``), drawn lazily.

        :return: ``B`` frames, or ``B`` Nones without a render mode.
        """
        if self.render_mode != "rgb_array":
            return [None for _ in range(self.num_envs)]
        return [
            self.batch.render_frame(i, self._last_actions[i], float(self._last_rewards[i]))
            for i in range(self.num_envs)
        ]

    @property
    def state(self) -> HeliState:
        """A copy of the state of all helicopters (``B`` rows)."""
        return self.batch.state.copy()

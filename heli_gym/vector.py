"""``B`` helicopters at once on the batched core, for model-free baselines.

Two layers:

* :class:`HeliBatch`: ``B`` independent helicopters (each with its own task, step counter and disturbance)
  advanced together by one call of the compiled kernel :func:`heli_gym.dynamics.step.step_kernel`; no
  auto-reset. This is the same code path as :class:`~heli_gym.envs.heli_competition.HeliCompetitionEnv`, which
  runs it with ``B = 1``, so the results agree bit for bit.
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

import numbers
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from heli_gym.dynamics.params import DEFAULT_PARAMS, HeliParams, params_vector
from heli_gym.dynamics.state import STATE_FIELDS, HeliState, StateLayout, observation_layout
from heli_gym.dynamics.step import OUT_OBS, OUT_REWARD, OUT_SIZE, step_kernel, step_kernel_parallel
from heli_gym.dynamics.wind import WindMemo
from heli_gym.envs.heli_competition import RENDER_MODES, RESET_OPTIONS, RNG_CHOICES
from heli_gym.envs.utils import check_bool, check_choice, check_positive_int
from heli_gym.noise import java_scramble_seed, java_standard_normals
from heli_gym.tasks.mdps import VERSIONS, mdp_wind_params, wind_model

__all__ = ["BatchStep", "HeliBatch", "HeliVecEnv"]


@dataclass(frozen=True)
class BatchStep:
    """Outputs of :meth:`HeliBatch.step` (fresh arrays).

    :param observation: ``(B, 12)`` observations.
    :param reward: ``(B,)`` float64 rewards.
    :param terminated: ``(B,)`` crashed.
    :param truncated: ``(B,)`` reached ``max_steps`` without a crash.
    :param raw: ``(B, OUT_SIZE)`` the kernel's output rows (reward terms, wind, state copy; see
        :mod:`heli_gym.dynamics.step`).
    """

    observation: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    raw: np.ndarray


def _per_row(value: Any, batch: int, name: str) -> list[Any]:
    """Broadcast a scalar option (or None) to ``batch`` rows, or check a per-row sequence's length."""
    if value is None or isinstance(value, int | np.integer):
        return [value] * batch
    values = list(value)
    if len(values) != batch:
        raise ValueError(
            f"{name} must be a single value or have one entry per helicopter ({batch}), got {len(values)}"
        )
    return values


class HeliBatch:
    """``B`` helicopters of ``HeliCompetition-v0`` advanced by one kernel call per step; no auto-reset.

    The options mean what they mean for :class:`~heli_gym.envs.heli_competition.HeliCompetitionEnv`; ``mdp``
    and ``wind_params`` may also be given per helicopter.

    :param num_envs: ``B`` ≥ 1.
    :param mdp: training MDP 0..9, or one per helicopter.
    :param version: ``"2009"``, ``"2008"`` or ``"none"`` (shared).
    :param wind_params: None (the MDP's wind), one raw parameter set for all, or ``B`` sets (None entries take
        the MDP's).
    :param noise: enable the disturbance.
    :param rng: ``"numpy"`` (one shared generator) or ``"java"`` (one ``java.util.Random`` per helicopter).
    :param carry_noise: keep the disturbance across unseeded resets.
    :param max_steps: episode length N_MAX.
    :param clip_obs: clip the observation.
    :param check_altitude: also crash on |D| > 20.
    :param params: model constants; None for the competition's.
    :param parallel: spread the rows over numba's threads (``numba.set_num_threads`` sets how many); the
        results are the same bits. It pays off for large ``B`` on otherwise idle cores only: on an
        oversubscribed machine every step waits for the slowest thread, so it is off by default.
    :raises ValueError: for an invalid option.
    """

    def __init__(
        self,
        num_envs: int,
        *,
        mdp: int | Sequence[int] = 0,
        version: str = "2009",
        wind_params: Sequence[float] | Sequence[Sequence[float] | None] | None = None,
        noise: bool = True,
        rng: str = "numpy",
        carry_noise: bool = True,
        max_steps: int = 6000,
        clip_obs: bool = True,
        check_altitude: bool = False,
        params: HeliParams | None = None,
        parallel: bool = False,
    ) -> None:
        self.num_envs = check_positive_int("num_envs", num_envs)
        self.parallel = check_bool("parallel", parallel)
        self.version = check_choice("version", version, VERSIONS)
        self.noise = check_bool("noise", noise)
        self.rng = check_choice("rng", rng, RNG_CHOICES)
        self.carry_noise = check_bool("carry_noise", carry_noise)
        self.max_steps = check_positive_int("max_steps", max_steps)
        self.clip_obs = check_bool("clip_obs", clip_obs)
        self.check_altitude = check_bool("check_altitude", check_altitude)
        if params is not None and not isinstance(params, HeliParams):
            raise ValueError(f"params must be a heli_gym.dynamics.params.HeliParams or None, got {params!r}")
        self.params = DEFAULT_PARAMS if params is None else params
        self._params_vec = params_vector(self.params)
        self.observation_layout: StateLayout = observation_layout(self.params, clipped=self.clip_obs)

        batch = self.num_envs
        self.state = HeliState.initial(batch)
        self.mdp = np.zeros(batch, dtype=np.int64)
        self.wind_kind = np.zeros(batch, dtype=np.int64)
        self.wind_coef = np.zeros((batch, 2, 4), dtype=np.float64)
        self._wind_memo = WindMemo(self.max_steps)
        self._wind_slot = np.full(batch, -1, dtype=np.int64)
        mdps = _per_row(mdp, batch, "mdp")
        self.set_tasks(range(batch), mdps, self._split_wind_params(wind_params))
        self._eps = np.zeros((batch, 6), dtype=np.float64)
        self.np_random = np.random.default_rng()
        self._java_states: np.ndarray | None = None

    def _split_wind_params(self, wind_params: Any) -> list[Any]:
        """One raw wind set (or None) per helicopter: a flat sequence of numbers is shared by all."""
        if wind_params is None:
            return [None] * self.num_envs
        items = list(wind_params)
        if all(isinstance(v, numbers.Real) for v in items):
            return [tuple(float(v) for v in items)] * self.num_envs
        return _per_row(items, self.num_envs, "wind_params")

    def set_tasks(self, rows: Iterable[int], mdps: Sequence[int | None], wind_params: Sequence[Any]) -> None:
        """Set the task of some helicopters (takes effect at once; call between episodes).

        :param rows: helicopter indices.
        :param mdps: one MDP per row (None keeps the current one).
        :param wind_params: one raw wind set per row (None: the MDP's table wind).
        """
        for row, mdp, raw in zip(rows, mdps, wind_params, strict=True):
            if mdp is not None:
                mdp_wind_params(self.version, mdp)
                self.mdp[row] = int(mdp)
            try:
                model = wind_model(self.version, raw, mdp=int(self.mdp[row]))
            except ValueError as e:
                raise ValueError(f"invalid wind_params for helicopter {row}: {e}") from e
            self.wind_kind[row] = model.kind_code
            self.wind_coef[row] = model.coefficients
        # The threaded kernel needs a memo it only reads, so fill it now (a few ms per distinct wind).
        self._wind_slot = self._wind_memo.assign(self.wind_kind, self.wind_coef, fill=self.parallel)

    def reset(self, rows: np.ndarray | None = None, seeds: Sequence[int | None] | None = None) -> np.ndarray:
        """Put helicopters back into the initial state (§4.5).

        A seeded helicopter starts like a freshly built simulator (disturbance 0; with ``rng="java"`` its
        stream is re-seeded); an unseeded one keeps its disturbance if ``carry_noise``. With ``rng="numpy"``
        the shared generator is re-seeded with the first seed given.

        :param rows: ``(R,)`` indices of the helicopters to reset; None resets all.
        :param seeds: one seed (or None) per reset row.
        :return: ``(R, 12)`` initial observations (zeros).
        """
        idx = np.arange(self.num_envs) if rows is None else np.asarray(rows, dtype=np.int64).reshape(-1)
        seed_list = [None] * len(idx) if seeds is None else list(seeds)
        if len(seed_list) != len(idx):
            raise ValueError(f"seeds must have one entry per reset row ({len(idx)}), got {len(seed_list)}")
        seeded = np.array([s is not None for s in seed_list], dtype=bool)
        given = [int(s) for s in seed_list if s is not None]
        if self.rng == "numpy" and given:
            self.np_random = np.random.default_rng(given[0])
        if self.rng == "java" and given:
            states = self._java_state_array()
            for row, seed in zip(idx, seed_list, strict=True):
                if seed is not None:
                    states[row] = np.uint64(java_scramble_seed(int(seed)))
        # §4.5: a seeded helicopter is a freshly built simulator; an unseeded one carries its disturbance
        # over.
        self.state.reset_rows(idx[seeded], keep_noise=False)
        self.state.reset_rows(idx[~seeded], keep_noise=self.carry_noise)
        return np.zeros((len(idx), 12), dtype=np.float64)

    def _java_state_array(self) -> np.ndarray:
        """The per-helicopter LCG states, seeded from ``np_random`` on first use."""
        if self._java_states is None:
            seeds = self.np_random.integers(0, 1 << 48, size=self.num_envs)
            self._java_states = np.asarray(seeds, dtype=np.uint64)
        return self._java_states

    def _draw_eps(self) -> np.ndarray:
        """The ``(B, 6)`` ε of this step."""
        if self.noise:
            if self.rng == "numpy":
                self.np_random.standard_normal(out=self._eps)
            else:
                java_standard_normals(self._java_state_array(), self._eps)
        return self._eps

    def step(self, actions: np.ndarray) -> BatchStep:
        """Advance every helicopter by one control step (§4.3).

        :param actions: ``(B, 4)`` actions, clipped to [−1, 1].
        :return: the step's outputs.
        :raises ValueError: for a wrong shape or a NaN/infinite action (nothing is changed then).
        """
        act = np.ascontiguousarray(actions, dtype=np.float64)
        if act.shape != (self.num_envs, 4):
            raise ValueError(f"actions must have shape ({self.num_envs}, 4), got {act.shape}")
        if not np.isfinite(act).all():
            bad = int(np.flatnonzero(~np.isfinite(act).all(axis=1))[0])
            raise ValueError(f"actions must be finite (NaN and inf are not allowed); row {bad} is {act[bad]}")
        eps = self._draw_eps()
        out = np.empty((self.num_envs, OUT_SIZE), dtype=np.float64)
        state = self.state
        kernel = step_kernel_parallel if self.parallel else step_kernel
        kernel(
            state.values, state.n, state.crashed, act, eps, self.wind_kind, self.wind_coef,
            self._wind_memo.table, self._wind_slot, self._params_vec, self.max_steps, self.check_altitude,
            self.clip_obs, out,
        )  # fmt: skip
        terminated = state.crashed.copy()
        truncated = (state.n >= self.max_steps) & ~terminated
        return BatchStep(
            observation=out[:, OUT_OBS : OUT_OBS + 12].copy(),
            reward=out[:, OUT_REWARD].copy(),
            terminated=terminated,
            truncated=truncated,
            raw=out,
        )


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
        rows = np.arange(self.num_envs)
        task_rows = [row for row, options in enumerate(self._options) if options]
        for row in task_rows:
            unknown = sorted(set(self._options[row]) - set(RESET_OPTIONS))
            if unknown:
                raise ValueError(
                    f"unknown reset options {unknown}; allowed options are {list(RESET_OPTIONS)}"
                )
        if task_rows:
            self.batch.set_tasks(
                task_rows,
                [self._options[row].get("mdp") for row in task_rows],
                [self._options[row].get("wind_params") for row in task_rows],
            )
        obs = self.batch.reset(rows, self._seeds)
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
        self._last_actions = np.clip(self._actions, -1.0, 1.0)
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
        from heli_gym.rendering.frame import draw_frame

        values = self.batch.state.values
        return [
            draw_frame(
                values[i, STATE_FIELDS["world_pos"]].copy(),
                values[i, STATE_FIELDS["world_vel"]].copy(),
                values[i, STATE_FIELDS["quat"]].copy(),
                self._last_actions[i].copy(),
                -float(self._last_rewards[i]),
            )
            for i in range(self.num_envs)
        ]

    @property
    def state(self) -> HeliState:
        """A copy of the state of all helicopters (``B`` rows)."""
        return self.batch.state.copy()

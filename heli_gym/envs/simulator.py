"""The simulator of ``HeliCompetition-v0``: ``B`` helicopters, each with its own task, counter and noise.

:class:`HeliBatch` is the one simulator behind both
:class:`~heli_gym.envs.heli_competition.HeliCompetitionEnv` (a batch of ``B = 1``) and
:class:`~heli_gym.vector.HeliVecEnv`, so the two agree bit for bit. It holds what the physics does not: the
options (validated here, once), the task of every helicopter (training MDP and wind, §4.4, §7), the noise
source (numpy or ``java.util.Random``, §4.3 step 2, §9.4), and the frame drawing. One step is the physics
kernel :func:`heli_gym.dynamics.step.step_kernel` followed by the task's part, :func:`finish_step`: the
reward :func:`heli_gym.tasks.reward.write_rewards` (§6) and whether each episode ended (§5); the physics does
not know the task. :meth:`HeliBatch.advance` is the one path that checks the actions, steps, computes the
rewards and decides termination and truncation; :meth:`HeliBatch.step` and the env's ``step`` are built on it.

Importing this module is light (no Stable-Baselines3, no pygame): the env imports it.
"""

from __future__ import annotations

import numbers
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from math import isfinite
from typing import Any

import numpy as np
from numba import njit

from heli_gym import FULL_FLIGHT_STEPS
from heli_gym.dynamics.params import DEFAULT_PARAMS, HeliParams, params_vector
from heli_gym.dynamics.state import STATE_FIELDS, HeliState, StateLayout, observation_layout
from heli_gym.dynamics.step import (
    OUT_OBS,
    OUT_REWARD,
    OUT_SIZE,
    StepArrays,
    first_bad_row,
    step_kernel,
    step_kernel_parallel,
)
from heli_gym.dynamics.wind import WindMemo, WindModel
from heli_gym.envs.utils import as_real_array, check_bool, check_choice, check_positive_int
from heli_gym.noise import java_scramble_seed, java_standard_normals
from heli_gym.tasks.mdps import VERSIONS, mdp_wind_params, wind_model
from heli_gym.tasks.reward import write_rewards

__all__ = [
    "END_TERMINATED",
    "END_TRUNCATED",
    "RENDER_MODES",
    "RESET_OPTIONS",
    "RNG_CHOICES",
    "BatchStep",
    "HeliBatch",
    "finish_step",
    "step_and_reward",
]

RNG_CHOICES: tuple[str, ...] = ("numpy", "java")
RENDER_MODES: tuple[str, ...] = ("human", "rgb_array")
RESET_OPTIONS: tuple[str, ...] = ("mdp", "wind_params")
_FLOAT64 = np.dtype(np.float64)  # native float64: an array's dtype *is* this object (a cheap test)


END_TERMINATED = 0
END_TRUNCATED = 1
"""Rows of the ``(2, B)`` episode-end flags of a step: terminated (crashed), truncated (the time limit)."""


@njit(cache=True, inline="always")
def finish_step(
    fields: tuple, max_steps: int, penalty_per_step: float, out: np.ndarray, ends: np.ndarray
) -> None:
    """The task's part of a step, after the physics: the rewards (§6) and the episode ends (§5).

    A helicopter's episode is terminated when it has crashed, and truncated when it has taken ``max_steps``
    steps without a crash.

    :param fields: the batch's :class:`~heli_gym.dynamics.step.StepArrays` (or its plain tuple), after the
        physics step.
    :param max_steps: episode length N_MAX.
    :param penalty_per_step: P (:attr:`~heli_gym.dynamics.params.HeliParams.crash_penalty_per_step`).
    :param out: ``(B, OUT_SIZE)`` float64 output rows of the physics step; the reward columns are written.
    :param ends: ``(2, B)`` bool, written: row ``END_TERMINATED`` and row ``END_TRUNCATED``.
    """
    arrays = StepArrays(*fields)
    n, crashed = arrays.n, arrays.crashed
    write_rewards(arrays.values, n, crashed, max_steps, penalty_per_step, out)
    for b in range(n.shape[0]):
        ends[END_TERMINATED, b] = crashed[b]
        ends[END_TRUNCATED, b] = n[b] >= max_steps and not crashed[b]


@njit(cache=True)
def step_and_reward(
    values: np.ndarray,
    n: np.ndarray,
    crashed: np.ndarray,
    eps: np.ndarray,
    wind_kind: np.ndarray,
    wind_coef: np.ndarray,
    wind_table: np.ndarray,
    wind_slot: np.ndarray,
    params: np.ndarray,
    check_altitude: bool,
    clip_obs: bool,
    action: np.ndarray,
    max_steps: int,
    penalty_per_step: float,
    out: np.ndarray,
    ends: np.ndarray,
) -> int:
    """One step of the simulator, in place: the physics (§4.3 steps 1–4), then the task's part (step 5, §5).

    :func:`~heli_gym.dynamics.step.step_kernel` followed by :func:`finish_step`, compiled into one call (a
    call of a numba function from Python has a fixed cost of its own).

    The first eleven arguments are the fields of :class:`~heli_gym.dynamics.step.StepArrays`, in order: the
    simulator calls ``step_and_reward(*arrays, action, ...)``. This one entry point from Python spells them
    out because numba's dispatcher unboxes separate arrays faster than a tuple of them, which made the env
    measurably slower (``benchmarks/env_speed.py --baseline-rev``); inside, they are one ``StepArrays``
    again. The other arguments are those of the two kernels.

    Numba's cache of this function checks only this file: after editing ``heli_gym/dynamics`` or
    ``heli_gym/tasks/reward.py``, delete the ``*.nbi``/``*.nbc`` files (see :mod:`heli_gym.dynamics`).

    :return: −1, or the first row whose action is not finite (then nothing is changed).
    """
    fields = (
        values,
        n,
        crashed,
        eps,
        wind_kind,
        wind_coef,
        wind_table,
        wind_slot,
        params,
        check_altitude,
        clip_obs,
    )
    bad = step_kernel(fields, action, out)
    if bad < 0:
        finish_step(fields, max_steps, penalty_per_step, out, ends)
    return bad


@dataclass(frozen=True)
class BatchStep:
    """Outputs of :meth:`HeliBatch.step` (fresh arrays).

    :param observation: ``(B, 12)`` float64 observations.
    :param reward: ``(B,)`` float64 rewards.
    :param terminated: ``(B,)`` bool crashed.
    :param truncated: ``(B,)`` bool reached ``max_steps`` without a crash.
    :param raw: ``(B, OUT_SIZE)`` the step's output rows (reward terms, wind, state copy; see
        :mod:`heli_gym.dynamics.step`).
    """

    observation: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    raw: np.ndarray


def _is_scalar(value: Any) -> bool:
    """Whether an option value is one for all helicopters: None, a string or anything not iterable."""
    return value is None or isinstance(value, str | bytes) or not isinstance(value, Iterable)


def _per_row(value: Any, batch: int, name: str) -> list[Any]:
    """Broadcast a scalar option (or None) to ``batch`` rows, or check a per-row sequence's length."""
    if _is_scalar(value):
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
    and ``wind_params`` may also be given per helicopter. They are fixed at construction: the kernel's
    :class:`~heli_gym.dynamics.step.StepArrays` is bound to them and to the batch's arrays, which every step
    updates in place (so :attr:`state` is read-only: change its arrays' contents, not the arrays).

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
        max_steps: int = FULL_FLIGHT_STEPS,
        clip_obs: bool = True,
        check_altitude: bool = False,
        params: HeliParams | None = None,
        parallel: bool = False,
    ) -> None:
        self.num_envs = check_positive_int("num_envs", num_envs)
        self.parallel = check_bool("parallel", parallel)
        self.version = check_choice("version", version, VERSIONS)
        mdps = _per_row(mdp, self.num_envs, "mdp")
        for value in mdps:
            mdp_wind_params(self.version, value)  # validates the MDP number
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
        self._penalty_per_step = self.params.crash_penalty_per_step
        self.observation_layout: StateLayout = observation_layout(self.params, clipped=self.clip_obs)

        batch = self.num_envs
        self._state = HeliState.initial(batch)
        self.mdp = np.zeros(batch, dtype=np.int64)
        self.winds: list[WindModel] = [WindModel.none()] * batch
        self.raw_wind_params: list[tuple[float, ...] | None] = [None] * batch
        self.wind_kind = np.zeros(batch, dtype=np.int64)
        self.wind_coef = np.zeros((batch, 2, 4), dtype=np.float64)
        self._wind_memo = WindMemo(self.max_steps)
        self._wind_slot = np.full(batch, -1, dtype=np.int64)
        self._eps = np.zeros((batch, 6), dtype=np.float64)
        self._action_shape = (batch, 4)
        self._action_strides = np.empty(self._action_shape).strides  # those of a C-contiguous float64 array
        self._out_shape = (batch, OUT_SIZE)
        self._ends = np.zeros((2, batch), dtype=bool)
        self._kernel_fields: tuple[Any, ...] = ()
        self.set_tasks(range(batch), mdps, self._split_wind_params(wind_params))
        self.np_random = np.random.default_rng()
        self._java_states: np.ndarray | None = None

    @property
    def state(self) -> HeliState:
        """The state of the ``B`` helicopters, updated in place by every step and reset."""
        return self._state

    def _bind_kernel(self) -> None:
        """Build the kernels' :class:`~heli_gym.dynamics.step.StepArrays` from the batch's arrays (only here).

        Called whenever one of those arrays is replaced (a task's wind memo and slots); the kernels update the
        others in place. The kernels get its plain tuple, which numba types faster than the named one.
        """
        arrays = StepArrays(
            values=self._state.values,
            n=self._state.n,
            crashed=self._state.crashed,
            eps=self._eps,
            wind_kind=self.wind_kind,
            wind_coef=self.wind_coef,
            wind_table=self._wind_memo.table,
            wind_slot=self._wind_slot,
            params=self._params_vec,
            check_altitude=self.check_altitude,
            clip_obs=self.clip_obs,
        )
        self._kernel_fields = tuple(arrays)

    # ------------------------------------------------------------------ tasks (§4.4, §7)
    def _split_wind_params(self, wind_params: Any) -> list[Any]:
        """One raw wind set (or None) per helicopter: a flat sequence of numbers is shared by all."""
        if _is_scalar(wind_params):
            return [wind_params] * self.num_envs  # None, or not a parameter set (wind_model names the error)
        items = list(wind_params)
        if all(isinstance(v, numbers.Real) for v in items):
            return [tuple(float(v) for v in items)] * self.num_envs
        return _per_row(items, self.num_envs, "wind_params")

    def set_tasks(self, rows: Iterable[int], mdps: Sequence[int | None], wind_params: Sequence[Any]) -> None:
        """Set the task of some helicopters (takes effect at once; call between episodes).

        :param rows: helicopter indices.
        :param mdps: one MDP per row (None keeps the current one).
        :param wind_params: one raw wind set per row (None: the MDP's table wind).
        :raises ValueError: for an invalid MDP or wind (then no row is changed).
        """
        tasks = []  # every task is checked before any is set
        for row, mdp, raw in zip(rows, mdps, wind_params, strict=True):
            if mdp is not None:
                mdp_wind_params(self.version, mdp)
            task_mdp = int(self.mdp[row]) if mdp is None else int(mdp)
            try:
                model = wind_model(self.version, raw, mdp=task_mdp)
            except ValueError as e:
                where = f" (helicopter {row})" if self.num_envs > 1 else ""
                raise ValueError(f"invalid wind_params for version {self.version!r}{where}: {e}") from e
            tasks.append((row, task_mdp, raw, model))
        for row, task_mdp, raw, model in tasks:
            self.mdp[row] = task_mdp
            self.winds[row] = model
            self.raw_wind_params[row] = None if raw is None else tuple(float(v) for v in np.ravel(raw))
            self.wind_kind[row] = model.kind_code
            self.wind_coef[row] = model.coefficients
        # The threaded kernel needs a memo it only reads, so fill it now (a few ms per distinct wind).
        self._wind_slot = self._wind_memo.assign(self.wind_kind, self.wind_coef, fill=self.parallel)
        self._bind_kernel()

    def apply_reset_options(self, rows: Sequence[int], options: Sequence[Mapping[str, Any]]) -> None:
        """Apply the ``reset`` options of some helicopters (the env's and the vector env's).

        ``{"mdp": k}`` switches to training MDP ``k`` and its table wind (dropping explicit ``wind_params``);
        ``{"wind_params": raw}`` sets an explicit wind (with both, the MDP and that wind).

        :param rows: helicopter indices.
        :param options: one options mapping per row.
        :raises ValueError: for an unknown option or an invalid MDP (nothing is changed then), or an invalid
            wind.
        """
        for opts in options:
            unknown = sorted(set(opts) - set(RESET_OPTIONS), key=repr)  # keys of any type
            if unknown:
                allowed = list(RESET_OPTIONS)
                raise ValueError(f"unknown reset options {unknown}; allowed options are {allowed}")
            if "mdp" in opts:
                mdp_wind_params(self.version, opts["mdp"])
        self.set_tasks(rows, [o.get("mdp") for o in options], [o.get("wind_params") for o in options])

    # ------------------------------------------------------------------ episodes and noise (§4.3, §4.5)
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
            if self._java_states is None and np.unique(idx[seeded]).size == self.num_envs:
                self._java_states = np.zeros(self.num_envs, dtype=np.uint64)  # all seeded: nothing to draw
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

    def _draw_eps(self) -> None:
        """Fill the kernels' ``(B, 6)`` ε with this step's draws (§4.3 step 2); all zeros without noise."""
        if self.noise:
            if self.rng == "numpy":
                self.np_random.standard_normal(out=self._eps)
            else:
                java_standard_normals(self._java_state_array(), self._eps)

    # ------------------------------------------------------------------ stepping (§4.3, §5, §6)
    def check_actions(self, actions: np.ndarray) -> np.ndarray:
        """``actions`` as a C-contiguous float64 ``(B, 4)`` array, checked for the kernel.

        :param actions: ``(B, 4)`` actions.
        :return: the array (``actions`` itself if it already is one).
        :raises ValueError: for a wrong shape or a NaN/infinite entry.
        :raises TypeError: for entries that are not real numbers.
        """
        if (
            type(actions) is np.ndarray
            and actions.dtype is _FLOAT64
            and actions.shape == self._action_shape
            and actions.strides == self._action_strides  # C-contiguous (cheaper to ask than ``flags``)
        ):
            act = actions  # the fast path of the env and the vector env
        else:
            act = as_real_array(actions, (self.num_envs, 4), "actions")
        if self.num_envs == 1:  # the env's case: four Python floats are checked faster than a compiled call
            ((a0, a1, a2, a3),) = act.tolist()
            bad = -1 if isfinite(a0) and isfinite(a1) and isfinite(a2) and isfinite(a3) else 0
        else:
            bad = first_bad_row(act)
        if bad >= 0:
            where = f" (row {bad})" if self.num_envs > 1 else ""
            raise ValueError(f"action must be finite (NaN and inf are not allowed), got {act[bad]}{where}")
        return act

    def advance(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Advance every helicopter by one control step (§4.3), with its reward (§6) and episode end (§5).

        The one stepping path: :meth:`step` and the env's ``step`` call it.

        :param actions: ``(B, 4)`` actions, checked by :meth:`check_actions` and clipped to [−1, 1] by the
            physics.
        :return: ``out``, ``(B, OUT_SIZE)`` float64 fresh output rows (:mod:`heli_gym.dynamics.step`), and
            ``ends``, ``(2, B)`` bool episode-end flags: row ``END_TERMINATED`` crashed, row ``END_TRUNCATED``
            reached ``max_steps`` without a crash. ``ends`` is the batch's buffer, overwritten by the next
            step (copy it to keep it; a fresh array every step would slow the env by a few per cent).
        :raises ValueError: for a wrong shape or a NaN/infinite action (nothing is changed then).
        :raises TypeError: for entries that are not real numbers.
        """
        act = self.check_actions(actions)
        self._draw_eps()
        out = np.empty(self._out_shape)
        if not self.parallel:
            # numba's stub types the call by the signature, and mypy cannot count the unpacked fields
            step_and_reward(  # type: ignore[call-arg]
                *self._kernel_fields, act, self.max_steps, self._penalty_per_step, out, self._ends
            )
            return out, self._ends
        # The threaded physics cannot be called from a cached kernel (numba then crashes on loading the
        # cache), so it is one call and the task's part another (the extra call is nothing next to a large B).
        step_kernel_parallel(self._kernel_fields, act, out)
        finish_step(self._kernel_fields, self.max_steps, self._penalty_per_step, out, self._ends)
        return out, self._ends

    def step(self, actions: np.ndarray) -> BatchStep:
        """Advance every helicopter by one control step (§4.3): :meth:`advance`, its outputs as fresh arrays.

        :param actions: ``(B, 4)`` actions, clipped to [−1, 1].
        :return: the step's outputs.
        :raises ValueError: for a wrong shape or a NaN/infinite action (nothing is changed then).
        :raises TypeError: for entries that are not real numbers.
        """
        out, ends = self.advance(actions)
        ends = ends.copy()
        return BatchStep(
            observation=out[:, OUT_OBS : OUT_OBS + 12].copy(),
            reward=out[:, OUT_REWARD].copy(),
            terminated=ends[END_TERMINATED],
            truncated=ends[END_TRUNCATED],
            raw=out,
        )

    # ------------------------------------------------------------------ rendering
    def render_frame(self, row: int, action: np.ndarray, reward: float) -> np.ndarray:
        """One 480×480 RGB frame of helicopter ``row`` (report §3.4); the drawing code is imported only here.

        :param row: helicopter index.
        :param action: ``(4,)`` its last action (drawn clipped to [−1, 1]).
        :param reward: its last reward (the frame shows the cost, −reward).
        :return: ``(480, 480, 3)`` uint8.
        """
        from heli_gym.rendering.frame import draw_frame

        values = self.state.values[row]
        return draw_frame(
            values[STATE_FIELDS["world_pos"]].copy(),
            values[STATE_FIELDS["world_vel"]].copy(),
            values[STATE_FIELDS["quat"]].copy(),
            np.clip(action, -1.0, 1.0),
            -float(reward),
            width=480,
            height=480,
        )

    # ------------------------------------------------------------------ pickling
    def __getstate__(self) -> dict[str, Any]:
        """Pickle everything but the wind memo (rebuilt empty: it is only a cache) and the kernel's arrays."""
        state = self.__dict__.copy()
        state["_wind_memo"] = WindMemo(self.max_steps)
        state["_kernel_fields"] = ()
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Restore a pickled batch, with a fresh wind memo, and bind the kernel's arrays to it."""
        self.__dict__.update(state)
        self._action_strides = np.empty(self._action_shape).strides  # (pickles of older versions lack it)
        self._wind_slot = self._wind_memo.assign(self.wind_kind, self.wind_coef, fill=self.parallel)
        self._bind_kernel()

"""``HeliCompetition-v0``: the RL-Competition 2009/2013/2014 helicopter hovering simulator for Gymnasium."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding

from heli_gym import FULL_FLIGHT_STEPS
from heli_gym.dynamics.params import HeliParams
from heli_gym.dynamics.state import STATE_FIELDS, HeliState, StateLayout, observation_layout
from heli_gym.dynamics.step import OUT_OBS, OUT_REWARD, OUT_STATE, OUT_TERMS, OUT_WIND
from heli_gym.dynamics.wind import WindModel
from heli_gym.envs.simulator import RENDER_MODES, RESET_OPTIONS, RNG_CHOICES, HeliBatch
from heli_gym.envs.utils import as_real_array, check_choice

# The option constants live with the simulator; they are re-exported from here, where they were first defined.
__all__ = ["RENDER_MODES", "RESET_OPTIONS", "RNG_CHOICES", "HeliCompetitionEnv"]

# Columns of the step output row (heli_gym.dynamics.step) that the info dict exposes.
_INFO_SLICES = {name: slice(OUT_STATE + s.start, OUT_STATE + s.stop) for name, s in STATE_FIELDS.items()}
_VEL, _POS, _RATE = _INFO_SLICES["world_vel"], _INFO_SLICES["world_pos"], _INFO_SLICES["rates"]
_QUAT, _NOISE = _INFO_SLICES["quat"], _INFO_SLICES["noise"]
_WIND = slice(OUT_WIND, OUT_WIND + 2)
_OBS = slice(OUT_OBS, OUT_OBS + 12)
# The reward and the five reward terms (adjacent columns), in the order of heli_gym.tasks.reward.REWARD_TERMS.
assert OUT_TERMS == OUT_REWARD + 1
_REWARD_AND_TERMS = slice(OUT_REWARD, OUT_TERMS + 5)


def _option(name: str, doc: str) -> Any:
    """A read-only env attribute that is the option ``name`` of the env's simulator (one source of truth)."""
    return property(lambda self: getattr(self._batch, name), doc=doc)


class HeliCompetitionEnv(gym.Env[np.ndarray, np.ndarray]):
    r"""The RL-Competition helicopter hovering simulator, faithful to the distributed Java jar.

    ## Description

    A re-implementation of the "generalized helicopter hovering" domain of the RL-Competition 2009, whose
    simulator the 2013 and 2014 competitions shipped unchanged, with the 2008 static-wind variant as an
    option. The model is the "very crude helicopter model, okay around hover" of Abbeel, Coates, Ng et al.
    (XCell Tempest). The task is to hover at the origin for 10 simulated minutes (6000 control steps of
    0.1 s) under an AR(1) disturbance and wind. Every formula and every quirk of the original follows
    ``spec/heli_competition.md`` (cited below as §): the trajectories of the jar are reproduced bit for bit.

    Frames: the world frame is **NED** (x north, y east, z **down**); the body frame is x forward, y right,
    z down. The orientation is the body→world quaternion ``Q = (qx, qy, qz, qw)``, scalar last, never
    renormalised. In neutral orientation (level, facing north) the axes coincide.

    One control step (§4.3): clamp the action; update the disturbance ``noise ← 0.8·noise + 0.4·ε·σ`` once;
    then 10 Euler sub-steps of 0.01 s, each: wind at the truncated time, position from the old velocity, drag
    on the air-relative body velocity, force rotated to the world plus gravity, attitude from the old rates,
    rate update, and a sticky crash test.

    ## Action Space

    ``Box(-1, 1, (4,), float64)``. Out-of-range values are **clipped**, not rejected; NaN or infinite values
    raise ``ValueError``. The web documentation of the competition lists another order; this is the order of
    the code (§3).

    | Num | Action | Min | Max | Effect (gain) | Unit of the effect |
    |-----|--------|-----|-----|---------------|--------------------|
    | 0 | aileron (lateral cyclic) | -1 | 1 | roll acceleration, +33.04 | rad/s² |
    | 1 | elevator (longitudinal cyclic) | -1 | 1 | pitch acceleration, −33.32 | rad/s² |
    | 2 | rudder (tail-rotor collective) | -1 | 1 | yaw acceleration, +70.54 | rad/s² |
    | 3 | collective (main rotor) | -1 | 1 | body-down acceleration, −42.15 (a3 > 0 lifts) | m/s² |

    ## Observation Space

    ``Box(-H, H, (12,), float64)`` with ``H = [5, 5, 5, 20, 20, 20, 12.566, 12.566, 12.566, 1, 1, 1]``; each
    entry is clipped to ±H (§2.2). ``qw`` is not observed. The layout is published as
    :attr:`observation_layout` and ``metadata["observation_layout"]`` (a
    :class:`~heli_gym.dynamics.state.StateLayout`).

    | Num | Observation | Min | Max | Frame | Unit |
    |-----|-------------|-----|-----|-------|------|
    | 0 | forward velocity u = (Rᵀ vel)ₓ | -5 | 5 | body | m/s |
    | 1 | rightward velocity v | -5 | 5 | body | m/s |
    | 2 | downward velocity w | -5 | 5 | body | m/s |
    | 3 | position error x = (Rᵀ pos)ₓ | -20 | 20 | body | m |
    | 4 | position error y | -20 | 20 | body | m |
    | 5 | position error z | -20 | 20 | body | m |
    | 6 | roll rate p | -12.566 | 12.566 | body | rad/s |
    | 7 | pitch rate q | -12.566 | 12.566 | body | rad/s |
    | 8 | yaw rate r | -12.566 | 12.566 | body | rad/s |
    | 9 | qx of Q (not conjugated) | -1 | 1 | body→world | 1 |
    | 10 | qy of Q | -1 | 1 | body→world | 1 |
    | 11 | qz of Q | -1 | 1 | body→world | 1 |

    ## Rewards

    On the **unclipped world-frame** state after the step (§6):

    * non-terminal step: ``r = −(vN² + vE² + vD² + N² + E² + D² + p² + q² + r² + qx² + qy² + qz²)``;
    * terminal step (crash or the time limit): ``r = −P·(N_MAX − n)``, with ``n`` the steps taken including
      this one and ``P = 3·20² + 3·12.566² + 3·5² + (1 − cos²15°) ≈ 1748.780055298108``. The **last step of
      a successful episode yields 0**; a crash at step n costs P·(6000 − n).

    The reward is at most 0; the worst single reward is −P·5999 ≈ −1.0491e7 (a crash at the first step).
    ``info`` splits it into ``reward_velocity``, ``reward_position``, ``reward_rate``, ``reward_attitude``
    (the quadratic terms, zero on a terminal step) and ``reward_crash`` (the terminal penalty, zero
    otherwise). The discount of the task is 1.

    ## Starting State

    Every episode starts at rest at the origin, level and facing north: pos = vel = ω = 0, Q = (0, 0, 0, 1),
    n = 0 (§4.5). There is no randomisation: the first observation is all zeros. **The disturbance is not
    reset** between episodes (it carries over as in the original, ``carry_noise=True``), except by a reset
    with a seed, which restores the state of a freshly built simulator (disturbance 0, RNG re-seeded).

    ## Episode End

    * **Termination**: a crash, tested at every 0.01 s sub-step (sticky; the 10 sub-steps still complete):
      ``|N| > 20`` or ``|E| > 20`` or any ``|vel_i| > 5`` (world frame) or any ``|ω_i| > 12.566`` or
      ``|qw| < cos 15°``. **The source tests E twice and never tests the altitude D** (§4.3 step 3.8; kept,
      ``check_altitude=True`` adds ``|D| > 20``).
    * **Truncation**: ``max_steps`` (6000) steps without a crash. The env sets ``truncated`` itself; the
      registration's ``max_episode_steps`` (both :data:`heli_gym.FULL_FLIGHT_STEPS`) agrees with it.

    ## Arguments

    | Parameter | Type | Default | Description |
    |-----------|------|---------|-------------|
    | ``mdp`` | int | ``0`` | training MDP 0..9 of the version (§7.1, §7.2) |
    | ``version`` | str | ``"2009"`` | ``"2009"`` (= 2013/2014, sinusoidal), ``"2008"`` (static), ``"none"`` |
    | ``wind_params`` | sequence, None | ``None`` | explicit raw wind instead of the MDP's (see below) |
    | ``noise`` | bool | ``True`` | the AR(1) disturbance; ``False`` sets ε = 0 exactly |
    | ``rng`` | str | ``"numpy"`` | ``"numpy"`` (``self.np_random``) or ``"java"`` (``java.util.Random``) |
    | ``carry_noise`` | bool | ``True`` | keep the disturbance across unseeded resets, as the original |
    | ``max_steps`` | int | ``6000`` | episode length N_MAX (penalty and zero final reward use it too) |
    | ``clip_obs`` | bool | ``True`` | clip the observation; ``False`` gives an unbounded space |
    | ``check_altitude`` | bool | ``False`` | also crash on ``|D| > 20`` (not the competition's behaviour) |
    | ``render_mode`` | str, None | ``None`` | ``"rgb_array"`` (480×480 uint8) or ``"human"`` (pygame) |
    | ``params`` | HeliParams, None | ``None`` | model constants (§4.1); others give a research variant |

    ``wind_params``: 8 values for 2009 (north-south maxStr, hz, phase, center, then the same for east-west,
    nominally in [0, 1]), 2 for 2008 (w0, w1 in [−1, 1]); new tasks can be drawn with
    :func:`heli_gym.tasks.mdps.sample_wind_params` (§7.3). ``noise=False`` is the references' "no noise" (the
    jar's RNG replaced by one returning 1.0). ``clip_obs=False`` is the 2008 RC3 behaviour.

    Invalid values raise ``ValueError`` naming the option and its allowed values.

    ## Reset Options

    ``reset(options={"mdp": k})`` switches to training MDP ``k`` (its table wind, dropping explicit
    ``wind_params``); ``reset(options={"wind_params": raw})`` sets an explicit wind. The wind is fixed within
    an episode; the wind time restarts at 0 with every episode.

    ## Info

    ``world_vel`` (3,) m/s, ``world_pos`` (3,) m, ``rates`` (3,) rad/s, ``quat`` (4,) (x, y, z, w), ``noise``
    (6,) the disturbance, ``wind`` (2,) (north, east) m/s at the last sub-step, ``crashed`` bool, ``n`` int,
    and (from ``step``) the five reward terms. Every call returns fresh arrays and a fresh dict.

    ## Noise and seeding

    ``rng="numpy"`` draws ε from ``self.np_random`` (seeded by ``reset(seed=...)``). ``rng="java"`` consumes
    12 ``nextDouble()`` per step from a ``java.util.Random`` (x1 then x2 of Box–Muller, channels u, v, w, p,
    q, r): ``reset(seed=S)`` on a fresh env reproduces the original simulator seeded with S; an unseeded reset
    continues the stream. Without a seed ever given, the Java stream is seeded from ``self.np_random``.

    ## Version History

    * v0: the 2009/2013/2014 competition simulator (default), with the 2008 and no-wind variants; reproduces
      the reference trajectories of the jar exactly.

    :param render_mode: ``None``, ``"human"`` or ``"rgb_array"``.
    :param mdp: training MDP 0..9.
    :param version: ``"2009"``, ``"2008"`` or ``"none"``.
    :param wind_params: explicit raw wind parameters, or None for the MDP's.
    :param noise: enable the disturbance.
    :param rng: ``"numpy"`` or ``"java"``.
    :param carry_noise: carry the disturbance across unseeded resets.
    :param max_steps: episode length N_MAX (≥ 1).
    :param clip_obs: clip the observation.
    :param check_altitude: also crash on |D| > 20.
    :param params: model constants; None for the competition's.
    :raises ValueError: for an invalid option.
    """

    metadata: dict[str, Any] = {
        "render_modes": list(RENDER_MODES),
        "render_fps": 10,
        "observation_layout": observation_layout(),
    }

    version = _option("version", 'The wind version (``"2009"``, ``"2008"`` or ``"none"``).')
    noise = _option("noise", "Whether the AR(1) disturbance is on.")
    rng = _option("rng", 'The noise source, ``"numpy"`` or ``"java"``.')
    carry_noise = _option("carry_noise", "Whether the disturbance carries over unseeded resets.")
    max_steps = _option("max_steps", "The episode length N_MAX.")
    clip_obs = _option("clip_obs", "Whether the observation is clipped.")
    check_altitude = _option("check_altitude", "Whether |D| > 20 is a crash too.")
    params = _option("params", "The model constants (:class:`~heli_gym.dynamics.params.HeliParams`).")

    def __init__(
        self,
        render_mode: str | None = None,
        *,
        mdp: int = 0,
        version: str = "2009",
        wind_params: Sequence[float] | None = None,
        noise: bool = True,
        rng: str = "numpy",
        carry_noise: bool = True,
        max_steps: int = FULL_FLIGHT_STEPS,
        clip_obs: bool = True,
        check_altitude: bool = False,
        params: HeliParams | None = None,
    ) -> None:
        self.render_mode = check_choice("render_mode", render_mode, (None, *RENDER_MODES))
        # The simulator: a batch of one helicopter, which validates the options and holds the task and the
        # noise source; the env adds the Gymnasium API, the episode bookkeeping and the window.
        self._batch = HeliBatch(
            1, mdp=mdp, version=version, wind_params=wind_params, noise=noise, rng=rng,
            carry_noise=carry_noise, max_steps=max_steps, clip_obs=clip_obs, check_altitude=check_altitude,
            params=params,
        )  # fmt: skip
        # The generator that Gymnasium's first use would make, with its seed (``np_random_seed``); it lives in
        # the simulator (see ``_np_random``).
        self._np_random, self._np_random_seed = seeding.np_random()
        self.observation_layout: StateLayout = self._batch.observation_layout
        self.metadata = {**type(self).metadata, "observation_layout": self.observation_layout}
        self.observation_space = spaces.Box(
            np.array(self.observation_layout.low), np.array(self.observation_layout.high), dtype=np.float64
        )
        self.action_space = spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float64)
        self._last_action = np.zeros(4, dtype=np.float64)
        self._last_reward = 0.0
        self._done = False
        self._window: Any = None

    # ------------------------------------------------------------------ the task
    @property
    def mdp(self) -> int:
        """The training MDP (0..9) whose wind is used unless :attr:`wind_params` is set."""
        return int(self._batch.mdp[0])

    @property
    def wind_params(self) -> tuple[float, ...] | None:
        """The explicit raw wind parameters, or None for the MDP's."""
        return self._batch.raw_wind_params[0]

    @property
    def wind(self) -> WindModel:
        """The wind of the current task (§4.4)."""
        return self._batch.winds[0]

    # ------------------------------------------------------------------ the generator
    @property
    def _np_random(self) -> np.random.Generator:
        """Gymnasium's slot for ``self.np_random``, held by the simulator: the env's generator is the batch's.

        Gymnasium sets the generator through this slot in every case (``reset(seed=...)``, the ``np_random``
        setter, the first use, ``np_random_seed``), so the simulator draws ε (``rng="numpy"``) and the first
        Java seed from the env's generator without being handed it at every step.
        """
        return self._batch.np_random

    @_np_random.setter
    def _np_random(self, value: np.random.Generator) -> None:
        self._batch.np_random = value

    # ------------------------------------------------------------------ Gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict]:
        """Start an episode in the fixed initial state of §4.5.

        :param seed: seeds ``self.np_random`` and, with ``rng="java"``, the Java stream; a seeded reset also
            zeros the disturbance (a freshly built simulator). Without a seed the streams continue and the
            disturbance carries over (if ``carry_noise``).
        :param options: ``{"mdp": k}`` and/or ``{"wind_params": raw}``.
        :return: the all-zero observation ``(12,)`` and the info dict.
        """
        super().reset(seed=seed)
        if options:
            self._batch.apply_reset_options([0], [options])
        # §4.5: the disturbance is not reset between episodes in the original; a seeded reset rebuilds it.
        obs = self._batch.reset(seeds=[seed])[0]
        self._last_action = np.zeros(4, dtype=np.float64)
        self._last_reward = 0.0
        self._done = False
        values = self._batch.state.values[0]
        info = {
            "world_vel": values[STATE_FIELDS["world_vel"]].copy(),
            "world_pos": values[STATE_FIELDS["world_pos"]].copy(),
            "rates": values[STATE_FIELDS["rates"]].copy(),
            "quat": values[STATE_FIELDS["quat"]].copy(),
            "noise": values[STATE_FIELDS["noise"]].copy(),
            "wind": np.array(self.wind.at(0, 0), dtype=np.float64),
            "crashed": False,
            "n": 0,
        }
        if self.render_mode == "human":
            self.render()
        return obs, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Advance one control step of 0.1 s (§4.3): the simulator's step of its one helicopter.

        :param action: ``(4,)`` aileron, elevator, rudder, collective; clipped to [−1, 1].
        :return: ``(obs (12,), reward, terminated, truncated, info)``; ``terminated`` = crashed,
            ``truncated`` = reached ``max_steps`` without a crash.
        :raises ValueError: for a wrong shape or a NaN/infinite action.
        :raises TypeError: for entries that are not real numbers (strings, complex numbers, None, ...).
        """
        # The env's action is the one (4,) row of the simulator's (1, 4) actions, which checks the rest.
        act = as_real_array(action, (4,)).reshape(1, 4)
        out, ends = self._batch.advance(act)
        if self._done:
            gym.logger.warn(
                "step() called after the episode ended; call reset() first (the result is undefined)"
            )
        row = out[0]
        (crashed,), (truncated,) = ends.tolist()  # the rows END_TERMINATED and END_TRUNCATED
        n = self._batch.state.n.item()
        self._done = crashed or truncated
        reward, t0, t1, t2, t3, t4 = row[_REWARD_AND_TERMS].tolist()
        info = {
            "world_vel": row[_VEL],
            "world_pos": row[_POS],
            "rates": row[_RATE],
            "quat": row[_QUAT],
            "noise": row[_NOISE],
            "wind": row[_WIND],
            "crashed": crashed,
            "n": n,
            "reward_velocity": t0,
            "reward_position": t1,
            "reward_rate": t2,
            "reward_attitude": t3,
            "reward_crash": t4,
        }
        self._last_action = act[0]
        self._last_reward = reward
        if self.render_mode == "human":
            self.render()
        return row[_OBS], reward, crashed, truncated, info

    # ------------------------------------------------------------------ rendering
    def render(self) -> np.ndarray | None:
        """Draw the current state (Gymnasium semantics: the mode is fixed at construction).

        ``"rgb_array"`` returns a ``(480, 480, 3)`` uint8 frame; ``"human"`` shows it in a pygame window and
        returns None. The drawing code is imported only here.

        :return: the frame, or None.
        """
        if self.render_mode is None:
            gym.logger.warn(
                "You are calling render method without specifying any render mode. "
                "You can specify the render_mode at initialization, "
                'e.g. gym.make(id, render_mode="rgb_array")'
            )
            return None
        frame = self._batch.render_frame(0, self._last_action, self._last_reward)
        if self.render_mode == "rgb_array":
            return frame
        if self._window is None:
            from heli_gym.rendering.window import HumanWindow

            self._window = HumanWindow(480, 480, fps=self.metadata["render_fps"])
        self._window.show(frame)
        return None

    def close(self) -> None:
        """Close the window, if any; safe to call more than once."""
        if self._window is not None:
            self._window.close()
            self._window = None

    # ------------------------------------------------------------------ pickling
    def __getstate__(self) -> dict[str, Any]:
        """Pickle everything except the window (reopened lazily); the simulator drops its wind memo itself."""
        state = self.__dict__.copy()
        state["_window"] = None
        return state

    # ------------------------------------------------------------------ state access
    @property
    def state(self) -> HeliState:
        """A copy of the simulator state (a ``B = 1`` :class:`~heli_gym.dynamics.state.HeliState`)."""
        return self._batch.state.copy()

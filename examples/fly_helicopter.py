"""Learn to fly the RL-Competition helicopter with PILCO's defaults, until the first full 10-minute flight.

Usage::

    python examples/fly_helicopter.py              # MDP 0 -> runs/fly_helicopter/mdp0/{model.zip,flight.gif}
    python examples/fly_helicopter.py --mdp 4 --seed 1

This is ``PILCO("MlpPolicy", env)`` with the library defaults: no prior knowledge, the cost is learned from
the rewards (report §4.1). ``fly_helicopter_known_cost.py`` is the known-cost option. PILCO first flies random
actions (the helicopter crashes in about 3 steps, so this is
many short episodes), then repeats: fit the GP dynamics model, optimise the policy on the predicted cost,
fly it once in the real simulator (a *trial*). Learning stops at the first trial that flies the full
6000 steps (600 s) or after ``max_trials`` trials. The script prints the number of trials, the real
experience in seconds (env steps × 0.1 s), the wall time and the return of that flight, saves the model and
writes a GIF of a flight of the final policy (rendered with ``heli_gym.rendering``).

With the ``CI`` environment variable set (``smoke_test``), budgets are tiny and the flight is short.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CallbackList

import heli_gym  # registers HeliCompetition-v0
from sb3_pilco import PILCO, StopTrainingOnFlightLength

try:  # run as a script, or imported with examples/ on sys.path (examples/demo.py)
    from _args import parse_dataclass_args
except ModuleNotFoundError:  # imported as part of the ``examples`` package
    from examples._args import parse_dataclass_args

FULL_FLIGHT = heli_gym.FULL_FLIGHT_STEPS
CONTROL_PERIOD_S = 0.1


@dataclass
class Args:
    mdp: int = 0
    """index of the 2009 training MDP to learn (0..9)"""
    seed: int = 0
    """seed of PILCO and of the env's noise"""
    max_trials: int = 10
    """stop after this many trials (flights of a learned policy, every one counted) without a full flight"""
    cost: str = "reward_model"
    """``reward_model`` (the library default: a GP learns the cost from the rewards, no prior knowledge) or
    ``saturating`` (known cost around the origin, width 1: prior knowledge of the target; see
    ``fly_helicopter_known_cost.py``)"""
    n_threads: str = "auto"
    """threads of the moment-matching kernel while learning: ``auto`` (the library default, at most 2) or a
    number (what is learned does not depend on it)"""
    out_dir: str = "runs/fly_helicopter"
    """folder for the model, the GIF, the summary and TensorBoard logs (a sub-folder per MDP)"""
    tensorboard: bool = True
    """write TensorBoard logs"""
    gif: bool = True
    """render a GIF of a flight of the final policy"""
    gif_stride: int = 20
    """render every n-th step of the flight (20: one frame per 2 s of flight)"""
    gif_size: int = 240
    """GIF frame size in pixels"""
    verbose: int = 1
    """0 quiet, 1 PILCO's log table after every trial"""
    smoke_test: bool = field(default_factory=lambda: bool(os.environ.get("CI")))
    """tiny budgets (default: on when the ``CI`` environment variable is set)"""

    def pilco_kwargs(self) -> dict[str, Any]:
        """Constructor settings of PILCO: the library defaults, plus the cost mode and the smoke budgets."""
        kwargs: dict[str, Any] = dict(
            cost=self.cost,
            n_threads=self.n_threads if self.n_threads == "auto" else int(self.n_threads),
            seed=self.seed,
            verbose=self.verbose,
        )
        if self.cost == "saturating":
            kwargs["cost_kwargs"] = dict(target=np.zeros(12), width=1.0)
        if self.smoke_test:
            kwargs.update(n_initial_transitions=30, max_horizon=6, policy_opt_iters=3, gp_train_iters=5)
        return kwargs


class StopAfterTrials(BaseCallback):
    """Stop learning once ``max_trials`` trials have been flown (checked when a trial ends)."""

    def __init__(self, max_trials: int) -> None:
        super().__init__()
        self.max_trials = max_trials

    def _on_step(self) -> bool:
        if self.locals.get("phase") != "trial" or not bool(self.locals["dones"][0]):
            return True
        assert isinstance(self.model, PILCO)
        return self.model.n_trials + 1 < self.max_trials  # n_trials counts the flight once it is added


class TrialLog(BaseCallback):
    """Records (length, return) of every trial as it ends."""

    def __init__(self) -> None:
        super().__init__()
        self.trials: list[tuple[int, float]] = []
        self._return = 0.0

    def _on_step(self) -> bool:
        if self.locals.get("phase") != "trial":
            return True
        self._return += float(self.locals["reward"])
        if bool(self.locals["dones"][0]):
            self.trials.append((int(self.locals["episode_length"]), self._return))
            self._return = 0.0
        return True


def parse_args(argv: list[str] | None = None) -> Args:
    """Build :class:`Args` from the command line (one ``--name`` option per field)."""
    return parse_dataclass_args(Args, argv, description=__doc__)


def _rgb_frame(env: gym.Env) -> np.ndarray:
    """The frame of an env made with ``render_mode="rgb_array"``: one ``[H x W x 3]`` uint8 array."""
    frame = env.render()
    assert isinstance(frame, np.ndarray), f"expected an rgb_array frame, got {type(frame).__name__}"
    return frame


def fly_and_render(model: PILCO, args: Args, max_steps: int) -> tuple[list[np.ndarray], int, float]:
    """Fly the final policy once more in an ``rgb_array`` env and keep every ``gif_stride``-th frame.

    This demonstration flight is not a trial (learning is over) and its data is not used.
    """
    env = gym.make("HeliCompetition-v0", mdp=args.mdp, render_mode="rgb_array")
    frames: list[np.ndarray] = []
    try:
        obs, _ = env.reset(seed=args.seed + 1000)
        total, steps = 0.0, 0
        for step in range(max_steps):
            if step % args.gif_stride == 0:
                frames.append(_rgb_frame(env))
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            steps += 1
            if terminated or truncated:
                break
        frames.append(_rgb_frame(env))
    finally:
        env.close()
    return frames, steps, total


def write_gif(frames: list[np.ndarray], path: Path, size: int, fps: int = 10) -> None:
    """Write frames as an animated GIF (Pillow), resized to ``size x size``."""
    from PIL import Image

    images = [Image.fromarray(frame).resize((size, size), Image.Resampling.BILINEAR) for frame in frames]
    path.parent.mkdir(parents=True, exist_ok=True)
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)


def main(args: Args | None = None) -> dict[str, Any]:
    """Learn on ``args.mdp`` until the first full flight; save the model and the GIF; return a summary."""
    args = args or parse_args()
    out = Path(args.out_dir) / f"mdp{args.mdp}"
    out.mkdir(parents=True, exist_ok=True)
    env = gym.make("HeliCompetition-v0", mdp=args.mdp)
    model = PILCO(
        "MlpPolicy",
        env,
        tensorboard_log=str(out / "tb") if args.tensorboard else None,
        **args.pilco_kwargs(),
    )
    success = StopTrainingOnFlightLength(FULL_FLIGHT)
    log = TrialLog()
    max_trials = 2 if args.smoke_test else args.max_trials
    start, cpu_start = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=10**9, callback=CallbackList([log, success, StopAfterTrials(max_trials)]))
    wall_s = time.perf_counter() - start
    cpu_s = time.process_time() - cpu_start
    solved = success.success_length is not None
    last_len, last_ret = log.trials[-1] if log.trials else (0, float("nan"))
    summary: dict[str, Any] = {
        "mdp": args.mdp,
        "seed": args.seed,
        "policy": "MlpPolicy",
        "cost": args.cost,
        "solved": solved,
        "trials": model.n_trials,
        "experience_s": model.num_timesteps * CONTROL_PERIOD_S,
        "env_steps": model.num_timesteps,
        "wall_s": wall_s,
        "cpu_s": cpu_s,
        "experience_before_success_s": (model.num_timesteps - (last_len if solved else 0)) * CONTROL_PERIOD_S,
        "return": last_ret,
        "last_flight_steps": last_len,
        "trial_lengths": [length for length, _ in log.trials],
        "dataset_size": model.dataset_size,
    }
    model.save(out / "model.zip")
    if args.gif:
        steps = 30 if args.smoke_test else FULL_FLIGHT
        frames, flown, demo_return = fly_and_render(model, args, steps)
        write_gif(frames, out / "flight.gif", args.gif_size)
        summary.update(gif=str(out / "flight.gif"), gif_flight_steps=flown, gif_flight_return=demo_return)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    status = (
        f"first full {FULL_FLIGHT}-step flight" if solved else f"no full flight within {max_trials} trials"
    )
    print(
        f"MDP {args.mdp}: {status} after {summary['trials']} trials, "
        f"{summary['experience_s']:.1f} s of real experience ({summary['env_steps']} steps), "
        f"{wall_s:.0f} s wall time ({cpu_s:.0f} s CPU); return of the last trial {last_ret:.1f} "
        f"({last_len} steps). Model: {out / 'model.zip'}"
    )
    return summary


if __name__ == "__main__":
    main()

"""Record the weak baseline controller flying a HeliCompetition MDP as a GIF (or MP4).

Usage::

    python examples/record_flight.py      # MDP 0, 300 steps (30 s) -> outputs/weak_baseline_mdp0.gif
    python examples/record_flight.py --mdp 3 --steps 600 --out outputs/mdp3.mp4

Each frame is the visualisation of report §3.4 (Figure 9): the helicopter in its attitude with its body
axes, the world NED axes through the origin, the velocity arrow, the four control gauges and the immediate
cost. Writing MP4 needs an ffmpeg plugin for imageio (``pip install imageio-ffmpeg``); GIF needs nothing
beyond the ``render`` extra. With the ``CI`` environment variable set, only a few steps are flown.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np
from numpy.typing import ArrayLike

from heli_gym import baselines  # importing heli_gym registers HeliCompetition-v0

try:  # run as a script, or imported with examples/ on sys.path (examples/demo.py)
    from _args import parse_dataclass_args
except ModuleNotFoundError:  # imported as part of the ``examples`` package
    from examples._args import parse_dataclass_args


@dataclass
class Args:
    mdp: int = 0
    """index of the 2009 training MDP (spec §7.1)"""
    steps: int = 300
    """control steps to fly (0.1 s each); the episode may end earlier with a crash"""
    out: str = "outputs/weak_baseline_mdp0.gif"
    """output file; ``.gif`` or ``.mp4`` (the latter needs imageio-ffmpeg)"""
    fps: int = 10
    """frames per second of the recording (10 is real time)"""
    seed: int = 0
    """seed of the env's noise"""
    smoke_test: bool = field(default_factory=lambda: bool(os.environ.get("CI")))
    """fly only a few steps (default: on when the ``CI`` environment variable is set)"""

    @property
    def n_steps(self) -> int:
        """Steps actually flown: ``steps``, or at most 10 in a smoke test."""
        return min(self.steps, 10) if self.smoke_test else self.steps


def parse_args(argv: list[str] | None = None) -> Args:
    """Build :class:`Args` from the command line (one ``--name`` option per field).

    :param argv: arguments without the program name; ``None`` reads ``sys.argv``.
    :return: the parsed arguments.
    """
    return parse_dataclass_args(Args, argv, description=__doc__)


def _rgb_frame(env: gym.Env) -> np.ndarray:
    """The frame of an env made with ``render_mode="rgb_array"``: one ``[H x W x 3]`` uint8 array."""
    frame = env.render()
    assert isinstance(frame, np.ndarray), f"expected an rgb_array frame, got {type(frame).__name__}"
    return frame


def fly(args: Args) -> tuple[list[np.ndarray], float, int]:
    """Fly the weak baseline and collect one frame per step, the reset state included.

    :param args: the settings.
    :return: ``(frames, return, steps flown)``.
    """
    env = gym.make("HeliCompetition-v0", mdp=args.mdp, render_mode="rgb_array")
    try:
        obs, _ = env.reset(seed=args.seed)
        frames = [_rgb_frame(env)]
        total, steps = 0.0, 0
        for _ in range(args.n_steps):
            obs, reward, terminated, truncated, _ = env.step(baselines.weak_baseline(obs))
            total += float(reward)
            steps += 1
            frames.append(_rgb_frame(env))
            if terminated or truncated:
                break
    finally:
        env.close()
    return frames, total, steps


def save_video(frames: Sequence[np.ndarray], path: Path, fps: int) -> None:
    """Write the frames as a GIF (looping) or, for other suffixes, a video through imageio.

    :param frames: RGB frames ``[H x W x 3]`` uint8, all of one size.
    :param path: output file.
    :param fps: frames per second.
    """
    import imageio.v2 as imageio

    images: list[ArrayLike] = list(frames)  # imageio's stubs ask for a list
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".gif":
        imageio.mimsave(path, images, duration=1000.0 / fps, loop=0)
    else:
        imageio.mimsave(path, images, fps=fps)


def main(args: Args) -> float:
    """Fly, record and report.

    :param args: the settings.
    :return: the episode return over the steps flown.
    """
    frames, total, steps = fly(args)
    path = Path(args.out)
    save_video(frames, path, args.fps)
    print(f"MDP {args.mdp}: return {total:.4f} over {steps} steps; wrote {len(frames)} frames to {path}")
    return total


if __name__ == "__main__":
    main(parse_args())

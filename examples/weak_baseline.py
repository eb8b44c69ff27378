"""Fly the competition's weak baseline controller (spec §9.1) on one MDP and print the return.

Usage::

    python examples/weak_baseline.py                      # 2009 MDP 0, numpy noise, seed 0
    python examples/weak_baseline.py --mdp 4 --rng java --seed 7   # reproduces the jar: -97933.786934
    python examples/weak_baseline.py --version none --no-noise     # -27.172593757 (spec §9.2)

With the ``CI`` environment variable set (``smoke_test``), only 100 steps are flown.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import gymnasium as gym

import heli_gym  # registers HeliCompetition-v0
from heli_gym.baselines import weak_baseline

try:  # run as a script, or imported with examples/ on sys.path (examples/demo.py)
    from _args import parse_dataclass_args
except ModuleNotFoundError:  # imported as part of the ``examples`` package
    from examples._args import parse_dataclass_args


@dataclass
class Args:
    mdp: int = 0
    """training MDP 0..9 (spec §7.1, §7.2)"""
    version: str = "2009"
    """wind version: "2009" (= 2013/2014), "2008" or "none\""""
    noise: bool = True
    """enable the AR(1) disturbance"""
    rng: str = "numpy"
    """noise source: "numpy" or "java" (java.util.Random, reproduces the original jar)"""
    seed: int = 0
    """seed of the episode"""
    episodes: int = 1
    """episodes to fly (the first is seeded, the others continue the stream)"""
    smoke_test: bool = field(default_factory=lambda: bool(os.environ.get("CI")))
    """fly only 100 steps (default: on when the CI environment variable is set)"""


def parse_args(argv: list[str] | None = None) -> Args:
    """Build :class:`Args` from the command line (one ``--name`` option per field)."""
    return parse_dataclass_args(Args, argv, description=__doc__)


def fly(args: Args) -> list[tuple[float, int, bool]]:
    """Fly the episodes; return ``(return, steps, crashed)`` for each."""
    max_steps = 100 if args.smoke_test else heli_gym.FULL_FLIGHT_STEPS
    env = gym.make(
        "HeliCompetition-v0",
        mdp=args.mdp,
        version=args.version,
        noise=args.noise,
        rng=args.rng,
        max_steps=max_steps,
    )
    results = []
    for episode in range(args.episodes):
        obs, _ = env.reset(seed=args.seed if episode == 0 else None)
        total, steps = 0.0, 0
        while True:
            obs, reward, terminated, truncated, _ = env.step(weak_baseline(obs))
            total += float(reward)
            steps += 1
            if terminated or truncated:
                results.append((total, steps, bool(terminated)))
                break
    env.close()
    return results


def main(args: Args) -> list[tuple[float, int, bool]]:
    """Fly and print one line per episode."""
    results = fly(args)
    for i, (total, steps, crashed) in enumerate(results):
        status = "crashed" if crashed else "survived"
        print(f"{args.version} MDP {args.mdp} episode {i}: return {total:.6f} over {steps} steps ({status})")
    return results


if __name__ == "__main__":
    main(parse_args())

"""Speed of ``HeliCompetition-v0``: the single env and the batched core.

Usage::

    python benchmarks/env_speed.py --out benchmarks/results/env_speed.json
    python benchmarks/env_speed.py --steps 20000 --batch-sizes 1 64 1024 --repeats 3

Measured (each the best of ``--repeats`` runs, after a warm-up that also triggers numba compilation):

* ``single_env``: control steps per second of ``HeliCompetitionEnv`` flown by the weak baseline for
  ``--steps`` steps on MDP 0 with noise, including the baseline call and the resets (``unwrapped``; also
  through ``gym.make`` with its wrappers, and with ``rng="java"``).
* ``batched_core``: helicopter-steps per second at each batch size B, of the compiled kernel alone
  (``kernel``: one thread, pre-drawn ε; ``kernel_parallel``: the rows over numba's threads), of
  ``HeliBatch.step`` (``batch_step``: noise draws and output arrays included, one thread) and
  of ``HeliVecEnv.step`` (``vec_env_step``: SB3 semantics, infos and auto-reset included). The
  weak-baseline actions are computed outside the timed region.

Three rates per measurement, each the best over the repeats: wall clock over the whole run, CPU time
(``process_time``) over the whole run, and the fastest single burst (about 500 env steps or 4096
helicopter-steps), which estimates the uncontended speed on a busy machine. On a shared machine the CPU-time
rate is more stable than the wall rate (for the threaded kernel it sums the threads, so its wall rate is the
one that counts). The machine's load average at the start is recorded.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import gymnasium as gym
import numba
import numpy as np

import heli_gym  # noqa: F401  (registers HeliCompetition-v0)
from heli_gym.baselines import weak_baseline
from heli_gym.dynamics.step import OUT_SIZE, step_kernel, step_kernel_parallel
from heli_gym.envs.heli_competition import HeliCompetitionEnv
from heli_gym.vector import HeliBatch, HeliVecEnv


def machine_info() -> dict:
    """Platform, CPU count, library versions and load."""
    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        affinity = None
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "cpus_available": affinity,
        "load_average_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "numba": numba.__version__,
        "gymnasium": gym.__version__,
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
    }


@dataclass
class Timing:
    """Durations of consecutive bursts of work.

    :param walls: wall-clock seconds of each burst.
    :param cpu: CPU seconds of all bursts together.
    :param units_per_burst: work units (steps or helicopter-steps) in one burst.
    """

    walls: list[float] = field(default_factory=list)
    cpu: float = 0.0
    units_per_burst: int = 0


def summarise(timings: list[Timing]) -> dict:
    """Rates over the repeats: the best whole-run wall and CPU rates, and the best single burst.

    The best-burst rate estimates the uncontended speed on a busy machine (other processes delay some
    bursts, never speed one up).
    """
    whole_wall = max(t.units_per_burst * len(t.walls) / sum(t.walls) for t in timings)
    whole_cpu = max(t.units_per_burst * len(t.walls) / t.cpu for t in timings if t.cpu > 0)
    best_burst = max(t.units_per_burst / min(t.walls) for t in timings)
    return {
        "per_second_wall": whole_wall,
        "per_second_cpu": whole_cpu,
        "per_second_best_burst": best_burst,
        "units_per_run": timings[0].units_per_burst * len(timings[0].walls),
        "units_per_burst": timings[0].units_per_burst,
    }


def fly_single(env: gym.Env, steps: int, burst: int = 500) -> Timing:
    """``steps`` env steps with the weak baseline (the baseline call and the resets are timed too)."""
    obs, _ = env.reset(seed=0)
    timing = Timing(units_per_burst=burst)
    cpu = time.process_time()
    for _ in range(steps // burst):
        wall = time.perf_counter()
        for _ in range(burst):
            obs, _, terminated, truncated, _ = env.step(weak_baseline(obs))
            if terminated or truncated:
                obs, _ = env.reset()
        timing.walls.append(time.perf_counter() - wall)
    timing.cpu = time.process_time() - cpu
    return timing


def _time_calls(batch: int, steps: int, call: Callable[[np.ndarray], np.ndarray]) -> Timing:
    """Time ``steps`` calls of ``call(actions) -> obs``, in bursts of about 4096 helicopter-steps.

    The weak-baseline actions are computed between the timed calls.
    """
    burst = max(1, 4096 // batch)
    timing = Timing(units_per_burst=batch * burst)
    obs = np.zeros((batch, 12))
    for _ in range(max(1, steps // burst)):
        elapsed = 0.0
        for _ in range(burst):
            actions = weak_baseline(obs)
            wall, cpu = time.perf_counter(), time.process_time()
            obs = call(actions)
            elapsed += time.perf_counter() - wall
            timing.cpu += time.process_time() - cpu
        timing.walls.append(elapsed)
    return timing


def time_kernel(batch: int, steps: int, parallel: bool = False) -> Timing:
    """The bare kernel (single- or multi-threaded) on ``batch`` helicopters of MDP 0 with pre-drawn ε."""
    sim = HeliBatch(batch, parallel=parallel)
    kernel = step_kernel_parallel if parallel else step_kernel
    sim._eps[:] = np.random.default_rng(0).standard_normal((batch, 6))  # the kernel's ε, drawn once
    fields = sim._kernel_fields
    out = np.zeros((batch, OUT_SIZE))

    def call(actions: np.ndarray) -> np.ndarray:
        kernel(fields, actions, out)
        return out[:, :12]

    return _time_calls(batch, steps, call)


def time_batch_step(batch: int, steps: int) -> Timing:
    """``HeliBatch.step`` (noise draws and output arrays included)."""
    sim = HeliBatch(batch)
    sim.reset(seeds=[0] + [None] * (batch - 1))
    return _time_calls(batch, steps, lambda actions: sim.step(actions).observation)


def time_vec_env(batch: int, steps: int) -> Timing:
    """``HeliVecEnv.step`` (SB3 semantics: infos, same-step auto-reset)."""
    venv = HeliVecEnv(batch)
    venv.seed(0)
    venv.reset()
    return _time_calls(batch, steps, lambda actions: venv.step(actions)[0])


def best_of(repeats: int, run: Callable[[], Timing]) -> dict:
    """Run a measurement ``repeats`` times and summarise it."""
    return summarise([run() for _ in range(repeats)])


def run(steps: int, batch_sizes: list[int], repeats: int) -> dict:
    """All measurements."""
    fly_single(HeliCompetitionEnv(), 200)  # warm-up and compilation
    single = {
        "unwrapped_numpy_rng": best_of(repeats, lambda: fly_single(HeliCompetitionEnv(mdp=0), steps)),
        "gym_make_numpy_rng": best_of(
            repeats, lambda: fly_single(gym.make("HeliCompetition-v0", mdp=0), steps)
        ),
        "unwrapped_java_rng": best_of(
            repeats, lambda: fly_single(HeliCompetitionEnv(mdp=0, rng="java"), steps)
        ),
    }
    batched = {}
    for batch in batch_sizes:
        n_steps = max(100, steps // batch)
        time_kernel(batch, 5)
        time_kernel(batch, 5, parallel=True)
        batched[str(batch)] = {
            "steps": n_steps,
            "threads": numba.get_num_threads(),
            "kernel": best_of(repeats, lambda b=batch, s=n_steps: time_kernel(b, s)),
            "kernel_parallel": best_of(repeats, lambda b=batch, s=n_steps: time_kernel(b, s, parallel=True)),
            "batch_step": best_of(repeats, lambda b=batch, s=n_steps: time_batch_step(b, s)),
            "vec_env_step": best_of(repeats, lambda b=batch, s=n_steps: time_vec_env(b, s)),
        }
    return {"single_env_steps_per_second": single, "batched_core_helicopter_steps_per_second": batched}


def main(argv: list[str] | None = None) -> dict:
    """Parse the arguments, measure, print a summary and write the JSON file."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="JSON file to write")
    parser.add_argument("--steps", type=int, default=20_000, help="single-env steps (default 20000)")
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 64, 1024])
    parser.add_argument("--repeats", type=int, default=3, help="runs per measurement; the best is kept")
    args = parser.parse_args(argv)
    from benchmarks.suite.records import git_revision

    report = {
        "git": git_revision(),
        "machine": machine_info(),
        "settings": {
            "steps": args.steps,
            "batch_sizes": args.batch_sizes,
            "repeats": args.repeats,
            "mdp": 0,
            "version": "2009",
            "noise": True,
            "controller": "weak_baseline",
        },
        "results": run(args.steps, args.batch_sizes, args.repeats),
    }
    single = report["results"]["single_env_steps_per_second"]
    for name, value in single.items():
        print(
            f"single env {name:22s} {value['per_second_wall']:12,.0f} steps/s "
            f"(cpu {value['per_second_cpu']:,.0f}, best burst {value['per_second_best_burst']:,.0f})"
        )
    for batch, value in report["results"]["batched_core_helicopter_steps_per_second"].items():
        for name in ("kernel", "kernel_parallel", "batch_step", "vec_env_step"):
            rate = value[name]
            print(
                f"B={batch:>5} {name:15s} {rate['per_second_wall']:12,.0f} heli-steps/s "
                f"(cpu {rate['per_second_cpu']:,.0f}, best burst {rate['per_second_best_burst']:,.0f})"
            )
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(report, indent=2) + "\n")
        print(f"wrote {args.out}")
    return report


if __name__ == "__main__":
    main()

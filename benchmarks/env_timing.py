"""Timing of single-env stepping, for ``env_speed.py``; run as a script, the worker of ``--baseline-rev``.

The module imports ``heli_gym`` only inside its functions, so a process measures the ``heli_gym`` that its
``sys.path`` finds first. ``env_speed.py --baseline-rev REV`` starts this script twice, with ``PYTHONPATH``
set to an export of ``REV`` and to the current checkout, and alternates its requests between the two.

Worker protocol (one JSON object per line): it first prints ``{"heli_gym": <path of the imported package>}``
once the env is compiled; then for every request ``{"case": NAME, "steps": N}`` on stdin it flies that case
and prints the :class:`Timing` as ``{"walls": [...], "cpu": s, "units_per_burst": n}``. It ends at the end of
stdin.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict, dataclass, field
from typing import Any

SINGLE_ENV_CASES: tuple[str, ...] = ("unwrapped_numpy_rng", "gym_make_numpy_rng", "unwrapped_java_rng")
"""The single-env measurements: the env, through ``gym.make`` with its wrappers, and with ``rng="java"``."""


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


def make_single_env(case: str) -> Any:
    """A fresh env of one of :data:`SINGLE_ENV_CASES` on MDP 0 with noise.

    :param case: the case name.
    :return: the env (``HeliCompetitionEnv``, or ``gym.make``'s wrapped one).
    """
    import gymnasium as gym

    import heli_gym  # noqa: F401  (registers HeliCompetition-v0)
    from heli_gym.envs.heli_competition import HeliCompetitionEnv

    if case == "gym_make_numpy_rng":
        return gym.make("HeliCompetition-v0", mdp=0)
    rngs = {"unwrapped_numpy_rng": "numpy", "unwrapped_java_rng": "java"}
    return HeliCompetitionEnv(mdp=0, rng=rngs[case])


def fly_single(env: Any, steps: int, burst: int = 500) -> Timing:
    """``steps`` env steps with the weak baseline (the baseline call and the resets are timed too).

    :param env: the env.
    :param steps: steps to fly, in whole bursts (at least one).
    :param burst: steps per timed burst (fewer if ``steps`` is smaller).
    :return: the burst durations.
    """
    from heli_gym.baselines import weak_baseline

    burst = max(1, min(burst, steps))
    obs, _ = env.reset(seed=0)
    timing = Timing(units_per_burst=burst)
    cpu = time.process_time()
    for _ in range(max(1, steps // burst)):
        wall = time.perf_counter()
        for _ in range(burst):
            obs, _, terminated, truncated, _ = env.step(weak_baseline(obs))
            if terminated or truncated:
                obs, _ = env.reset()
        timing.walls.append(time.perf_counter() - wall)
    timing.cpu = time.process_time() - cpu
    return timing


def serve() -> None:
    """The worker loop of the module docstring, on stdin and stdout."""
    import heli_gym

    for case in SINGLE_ENV_CASES:  # warm-up and numba compilation
        fly_single(make_single_env(case), 200)
    print(json.dumps({"heli_gym": str(heli_gym.__file__)}), flush=True)
    for line in sys.stdin:
        request = json.loads(line)
        timing = fly_single(make_single_env(request["case"]), int(request["steps"]))
        print(json.dumps(asdict(timing)), flush=True)


if __name__ == "__main__":
    serve()

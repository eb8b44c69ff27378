"""Speed of ``HeliCompetition-v0``: the single env and the batched core.

Usage::

    python benchmarks/env_speed.py --out benchmarks/results/env_speed.json
    python benchmarks/env_speed.py --steps 20000 --batch-sizes 1 64 1024 --repeats 3
    python benchmarks/env_speed.py --baseline-rev main --repeats 20 --out /tmp/env_speed_vs_main.json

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

``--baseline-rev REV`` measures instead the single env of ``REV`` against the current checkout in one run:
``REV`` is exported (``git archive``) to a temporary folder, each code runs in a worker process of its own
(``benchmarks/env_timing.py`` with ``PYTHONPATH`` set to it), and every repeat of every single-env case runs
both, the order alternating (old then new, then new then old). The JSON holds both rates, their ratios (new
over old) and the ratio of each pair of consecutive runs, the machine, the load average before and after and
the CPU steal over the run (``/proc/stat``). Compare speeds only as such ratios.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import platform
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import partial
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import gymnasium as gym
import numba
import numpy as np

import heli_gym  # noqa: F401  (registers HeliCompetition-v0)
from benchmarks.env_timing import SINGLE_ENV_CASES, Timing, fly_single, make_single_env, summarise
from benchmarks.suite.records import cpu_times, git_revision, steal_fraction
from benchmarks.suite.records import machine_info as record_machine_info
from heli_gym.baselines import weak_baseline
from heli_gym.dynamics.step import OUT_SIZE, step_kernel, step_kernel_parallel
from heli_gym.vector import HeliBatch, HeliVecEnv

REPO_ROOT = Path(__file__).resolve().parents[1]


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

    def call(actions: np.ndarray) -> np.ndarray:
        return sim.step(actions).observation

    return _time_calls(batch, steps, call)


def time_vec_env(batch: int, steps: int) -> Timing:
    """``HeliVecEnv.step`` (SB3 semantics: infos, same-step auto-reset)."""
    venv = HeliVecEnv(batch)
    venv.seed(0)
    venv.reset()

    def call(actions: np.ndarray) -> np.ndarray:
        obs = venv.step(actions)[0]
        assert isinstance(obs, np.ndarray)  # HeliVecEnv observations are one (B, 12) array
        return obs

    return _time_calls(batch, steps, call)


def time_single_env(case: str, steps: int) -> Timing:
    """A fresh single env of ``case`` flown for ``steps`` steps."""
    return fly_single(make_single_env(case), steps)


def best_of(repeats: int, run: Callable[[], Timing]) -> dict:
    """Run a measurement ``repeats`` times and summarise it."""
    return summarise([run() for _ in range(repeats)])


def run(steps: int, batch_sizes: list[int], repeats: int) -> dict:
    """All measurements."""
    for case in SINGLE_ENV_CASES:  # warm-up and compilation
        fly_single(make_single_env(case), 200)
    single = {case: best_of(repeats, partial(time_single_env, case, steps)) for case in SINGLE_ENV_CASES}
    batched = {}
    for batch in batch_sizes:
        n_steps = max(100, steps // batch)
        time_kernel(batch, 5)
        time_kernel(batch, 5, parallel=True)
        batched[str(batch)] = {
            "steps": n_steps,
            "threads": numba.get_num_threads(),
            "kernel": best_of(repeats, partial(time_kernel, batch, n_steps)),
            "kernel_parallel": best_of(repeats, partial(time_kernel, batch, n_steps, parallel=True)),
            "batch_step": best_of(repeats, partial(time_batch_step, batch, n_steps)),
            "vec_env_step": best_of(repeats, partial(time_vec_env, batch, n_steps)),
        }
    return {"single_env_steps_per_second": single, "batched_core_helicopter_steps_per_second": batched}


# ---------------------------------------------------------------------- --baseline-rev: old against new
class Worker:
    """A ``benchmarks/env_timing.py`` process measuring the ``heli_gym`` of one source tree.

    :param tree: the folder whose ``heli_gym`` the worker imports (its ``PYTHONPATH``).
    :raises RuntimeError: if the worker imported ``heli_gym`` from elsewhere, or died.
    """

    def __init__(self, tree: Path) -> None:
        self.tree = tree
        env = {**os.environ, "PYTHONPATH": str(tree)}
        script = Path(__file__).resolve().with_name("env_timing.py")
        self._process = subprocess.Popen(
            [sys.executable, str(script)], cwd=tree, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            text=True,
        )  # fmt: skip
        imported = Path(self._reply()["heli_gym"]).resolve()
        if not imported.is_relative_to(tree.resolve()):
            raise RuntimeError(f"the worker for {tree} imported heli_gym from {imported}")

    def _reply(self) -> dict:
        """The worker's next JSON line."""
        assert self._process.stdout is not None
        line = self._process.stdout.readline()
        if not line:
            raise RuntimeError(f"the worker for {self.tree} ended (exit status {self._process.wait()})")
        return json.loads(line)

    def fly(self, case: str, steps: int) -> Timing:
        """One run of a single-env case (:data:`~benchmarks.env_timing.SINGLE_ENV_CASES`) in the worker."""
        assert self._process.stdin is not None
        self._process.stdin.write(json.dumps({"case": case, "steps": steps}) + "\n")
        self._process.stdin.flush()
        return Timing(**self._reply())

    def close(self) -> None:
        """End the worker (at the end of its stdin)."""
        if self._process.stdin is not None:
            self._process.stdin.close()
        self._process.wait(timeout=60)


def resolve_commit(rev: str) -> str:
    """The full commit hash of a revision of this repository.

    :raises SystemExit: if git does not know it.
    """
    found = subprocess.run(
        ["git", "rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}"],
        cwd=REPO_ROOT, capture_output=True, text=True,
    )  # fmt: skip
    if found.returncode != 0:
        raise SystemExit(f"--baseline-rev: git knows no commit {rev!r}")
    return found.stdout.strip()


@contextmanager
def exported_tree(commit: str) -> Iterator[Path]:
    """The files of ``commit`` (``git archive``) in a temporary folder, removed afterwards."""
    with tempfile.TemporaryDirectory(prefix="env_speed_baseline_") as folder:
        archive = subprocess.run(
            ["git", "archive", "--format=tar", commit], cwd=REPO_ROOT, capture_output=True, check=True
        ).stdout
        with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
            tar.extractall(folder, filter="data")
        yield Path(folder)


def compare_runs(baseline: list[Timing], new: list[Timing]) -> dict:
    """Both codes' rates (:func:`summarise`), new over old, and the wall-rate ratio of each pair of runs.

    :param baseline: the baseline's runs, in the order run.
    :param new: the new code's runs, ``new[i]`` next to ``baseline[i]``.
    """
    old_summary, new_summary = summarise(baseline), summarise(new)
    rates = ("per_second_wall", "per_second_cpu", "per_second_best_burst")

    def wall_rate(t: Timing) -> float:
        return t.units_per_burst * len(t.walls) / sum(t.walls)

    pairs = [wall_rate(n) / wall_rate(o) for o, n in zip(baseline, new, strict=True)]
    return {
        "baseline": old_summary,
        "new": new_summary,
        "ratio_new_over_baseline": {rate: new_summary[rate] / old_summary[rate] for rate in rates},
        "pair_ratios_wall": pairs,
        "median_pair_ratio_wall": statistics.median(pairs),
        "runs_wall_per_second": {
            "baseline": [wall_rate(t) for t in baseline],
            "new": [wall_rate(t) for t in new],
        },
    }


def compare_with_baseline(rev: str, steps: int, repeats: int) -> dict:
    """The single-env cases of ``rev`` and of this checkout, alternating in one run (module docstring)."""
    commit = resolve_commit(rev)
    with exported_tree(commit) as tree:
        workers = {}
        try:
            workers["baseline"] = Worker(tree)
            workers["new"] = Worker(REPO_ROOT)
            load_before, cpu_before = os.getloadavg()[0], cpu_times()
            runs: dict[str, dict[str, list[Timing]]] = {
                c: {"baseline": [], "new": []} for c in SINGLE_ENV_CASES
            }
            orders = []
            for repeat in range(repeats):
                order = ("baseline", "new") if repeat % 2 == 0 else ("new", "baseline")
                orders.append(list(order))
                for case in SINGLE_ENV_CASES:
                    for side in order:
                        runs[case][side].append(workers[side].fly(case, steps))
            cpu_after, load_after = cpu_times(), os.getloadavg()[0]
        finally:
            for worker in workers.values():
                worker.close()
    return {
        "baseline": {"rev": rev, "commit": commit},
        "orders": orders,
        "load_avg_1m_before": load_before,
        "load_avg_1m_after": load_after,
        "cpu_steal": steal_fraction(cpu_before, cpu_after),
        "single_env_steps_per_second": {
            case: compare_runs(sides["baseline"], sides["new"]) for case, sides in runs.items()
        },
    }


def main_compare(args: argparse.Namespace) -> dict:
    """``--baseline-rev``: measure, print the ratios and write the JSON file."""
    report = {
        "git": git_revision(),
        "machine": {**record_machine_info(), "numpy": np.__version__, "numba": numba.__version__},
        "settings": {"steps": args.steps, "repeats": args.repeats, "mdp": 0, "version": "2009", "noise": True,
                     "controller": "weak_baseline"},
        "comparison": compare_with_baseline(args.baseline_rev, args.steps, args.repeats),
    }  # fmt: skip
    comparison = report["comparison"]
    for name, value in comparison["single_env_steps_per_second"].items():
        print(
            f"single env {name:22s} baseline {value['baseline']['per_second_wall']:10,.0f} "
            f"new {value['new']['per_second_wall']:10,.0f} steps/s, new/baseline "
            f"{value['ratio_new_over_baseline']['per_second_wall']:.3f} "
            f"(median pair {value['median_pair_ratio_wall']:.3f})"
        )
    print(f"CPU steal {comparison['cpu_steal']}, load {comparison['load_avg_1m_before']:.2f} before")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(report, indent=2) + "\n")
        print(f"wrote {args.out}")
    return report


def main(argv: list[str] | None = None) -> dict:
    """Parse the arguments, measure, print a summary and write the JSON file."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="JSON file to write")
    parser.add_argument("--steps", type=int, default=20_000, help="single-env steps (default 20000)")
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 64, 1024])
    parser.add_argument("--repeats", type=int, default=3, help="runs per measurement; the best is kept")
    parser.add_argument(
        "--baseline-rev",
        default=None,
        help="compare the single env of this git revision with the checkout's, alternating (no batched runs)",
    )
    args = parser.parse_args(argv)
    if args.baseline_rev is not None:
        return main_compare(args)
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

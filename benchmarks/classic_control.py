"""PILCO on the classic control tasks: trials, experience, wall time and the evaluation return, per seed.

Each run is one call of an example's learning function, imported, not copied:
``examples/cartpole_swingup.py``'s :func:`~examples.cartpole_swingup.learn` for ``cartpole_swingup`` (pilco-
matlab's settings, the known cost of ``loss_cp.m``) and ``examples/classic_control.py``'s
:func:`~examples.classic_control.learn` for a Gymnasium id (the settings rule of that script, the cost
learned from the reward). Both learn until the 10-episode evaluation after a trial says solved, or their
trial cap::

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/classic_control.py \\
        --envs cartpole_swingup Pendulum-v1 MountainCarContinuous-v0 --seeds 0 1 2 \\
        --out benchmarks/results/classic_control/records.json

Pendulum-v1 has no ``spec.reward_threshold``; its runs are judged solved at the evaluation return of issue 21,
:data:`TARGET_RETURNS` (the other tasks use their script's rule). One record per (task, seed), keyed
``task/seedS``, holds the commit (the tree must be clean unless ``--allow-dirty``), the machine, the load
average before and after, the CPU steal, the package versions, the settings, and the example's summary:
trials, experience, wall time, the evaluation returns, the length, return and termination of every trial and
each trial's evaluation, plus PILCO's ``flight_log``. The file is rewritten after every finished run; a run
whose record is complete, with the same settings, and was made by the same code (the code key of
``benchmarks.suite.records.code_key``: ``sb3_pilco/``, ``heli_gym/``, this file and the examples it calls,
:data:`CODE_FILES`) is skipped, so a sweep resumes where it stopped. Run one process per core and nothing
beside it (``DEVELOPERS.md``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.suite.records import (  # noqa: E402
    LoadMeter,
    clean_revision,
    code_key,
    is_current,
    machine_info,
    package_versions,
    write_json,
)
from examples import cartpole_swingup, classic_control  # noqa: E402

SCHEMA = "classic_control/run/v1"
CARTPOLE = "cartpole_swingup"
DEFAULT_ENVS = (CARTPOLE, "Pendulum-v1", "MountainCarContinuous-v0")
#: issue 21's evaluation target for a task whose spec has no ``reward_threshold``
TARGET_RETURNS = {"Pendulum-v1": -300.0}
#: This benchmark's own code, keyed beside ``sb3_pilco/`` and ``heli_gym/`` (``records.code_key``): the
#: script, the examples whose ``learn`` it calls, and their envs.
CODE_FILES = (
    "benchmarks/classic_control.py",
    "examples/cartpole_swingup.py",
    "examples/classic_control.py",
    "examples/envs",
)


def example_for(task: str, seed: int, args: argparse.Namespace) -> tuple[Any, Callable[[Any], Any]]:
    """The example's ``Args`` for ``task`` and ``seed`` and its learning function ``learn(args)``."""
    common: dict[str, Any] = dict(seed=seed, verbose=args.verbose, tensorboard=False)
    if args.max_trials is not None:
        common["max_trials"] = args.max_trials
    if task == CARTPOLE:
        return cartpole_swingup.Args(gif=False, **common), cartpole_swingup.learn
    target = TARGET_RETURNS.get(task, float("nan"))
    return classic_control.Args(env=task, target_return=target, **common), classic_control.learn


def run_one(example_args: Any, learn: Callable[[Any], Any]) -> dict[str, Any]:
    """Learn through the example; return the record's measured part."""
    load, start = LoadMeter(), time.perf_counter()
    result, summary = learn(example_args)
    return {
        "status": "complete",
        "total_wall_s": time.perf_counter() - start,  # learning and evaluations
        **load.fields(),
        "summary": summary,
        "flight_log": result.model.flight_log,
    }


def run_key(task: str, seed: int) -> str:
    return f"{task}/seed{seed}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--envs", nargs="+", default=list(DEFAULT_ENVS), help="cartpole_swingup or Gymnasium ids"
    )
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--max-trials", type=int, default=None, help="trial cap (default: each script's own)")
    parser.add_argument("--verbose", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--allow-dirty", action="store_true", help="run from a work tree with changes")
    args = parser.parse_args(argv)

    revision = clean_revision(parser, args.allow_dirty)
    code = code_key(extra=CODE_FILES)
    doc: dict[str, Any] = (
        json.loads(args.out.read_text()) if args.out.exists() else {"schema": SCHEMA, "runs": {}}
    )
    for task in args.envs:
        for seed in args.seeds:
            key = run_key(task, seed)
            example_args, learn = example_for(task, seed, args)
            settings = example_args.settings()
            if is_current(doc["runs"].get(key), code, {"settings": settings}):
                print(f"skip {key}: complete with this code", flush=True)
                continue
            print(f"run {key}", flush=True)
            machine, versions = machine_info(), package_versions()
            part = run_one(example_args, learn)
            doc["runs"][key] = {
                "commit": revision["commit"],
                "dirty": revision["dirty"],
                "code": code,
                "machine": machine,
                "versions": versions,
                "task": task,
                "seed": seed,
                "settings": settings,
                **part,
            }
            write_json(args.out, doc)
            summary = part["summary"]
            print(
                f"done {key}: solved={summary['solved']} trials={summary['trials']} "
                f"experience_s={summary['experience_s']} wall_s={summary['wall_s']:.1f} "
                f"eval={summary['eval_return_mean']:.2f}±{summary['eval_return_std']:.2f}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""PILCO learning benchmark on HeliCompetition-v0: flights, experience and wall time to the first full flight.

Every run is ``PILCO("MlpPolicy", env, seed=seed, **overrides).learn(...)`` with the library defaults (no
prior knowledge) unless ``--set`` overrides a setting. A run stops ``--extra-trials`` trials after the first
6000-step (10-minute) flight, or after ``--max-flights`` trials without one. One record per run, with the
commit, the machine, the load average, the settings, every flight (``PILCO.flight_log``) and the summary::

    python benchmarks/pilco_learn.py --mdps 0 4 9 --seeds 0 --out benchmarks/results/pilco_learn/part.json
    python benchmarks/pilco_learn.py --sampled-tasks 5 --seeds 0 --out ...   # tasks by sample_wind_params
    python benchmarks/pilco_learn.py --mdps 0 --set cost='"saturating"' --label known-cost --out ...

The file is rewritten after every finished run, so a sweep can be stopped and resumed: a run whose record in
``--out`` is complete, with the same settings, and was made by the same code (the code key of
``benchmarks.suite.records.code_key``: ``sb3_pilco/``, ``heli_gym/`` and this file) is skipped. Run one
process per core and nothing else beside it (``DEVELOPERS.md``: CPU discipline).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback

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
from heli_gym import FULL_FLIGHT_STEPS  # noqa: E402
from heli_gym.tasks.mdps import sample_wind_params  # noqa: E402  (importing heli_gym registers the env)
from sb3_pilco import PILCO  # noqa: E402
from sb3_pilco.common.numerics import resolve_threads  # noqa: E402
from sb3_pilco.pilco.callbacks import (  # noqa: E402
    CheckpointEveryTrial,
    StopTrainingOnFlightLength,
    is_full_flight,
)

SCHEMA = "pilco_learn/run/v1"
FULL_FLIGHT = FULL_FLIGHT_STEPS
#: This benchmark's own code, keyed beside ``sb3_pilco/`` and ``heli_gym/`` (``records.code_key``).
CODE_FILES = ("benchmarks/pilco_learn.py",)
CONTROL_PERIOD_S = 0.1  # HeliCompetition-v0: 10 Hz control (spec/heli_competition.md §4.3)


@dataclasses.dataclass(frozen=True)
class Task:
    """One learning task: a 2009 training MDP, or wind parameters drawn by ``sample_wind_params``."""

    name: str
    mdp: int = 0
    wind_params: tuple[float, ...] | None = None

    def make_env(self) -> gym.Env:
        kwargs: dict[str, Any] = {"mdp": self.mdp}
        if self.wind_params is not None:
            kwargs["wind_params"] = self.wind_params
        return gym.make("heli_gym:HeliCompetition-v0", **kwargs)


def sampled_tasks(count: int, seed: int = 2009) -> list[Task]:
    """``count`` testing tasks drawn as the competition drew its testing MDPs (spec §7.3)."""
    rng = np.random.default_rng(seed)
    return [Task(f"sampled{k}", wind_params=tuple(sample_wind_params(rng, "2009"))) for k in range(count)]


class FlightStopper(StopTrainingOnFlightLength):
    """:class:`~sb3_pilco.StopTrainingOnFlightLength` at a full flight, going on for ``extra`` more trials;
    or stop after ``max_flights`` trials without one. Times the end of every trial."""

    def __init__(self, max_flights: int, extra: int) -> None:
        super().__init__(FULL_FLIGHT)
        self.max_flights, self.extra = max_flights, extra
        self.first_full: int | None = None
        self.flight_end_s: list[float] = []
        self.start = time.perf_counter()

    def _on_trial_end(self, length: int) -> bool:
        self.flight_end_s.append(time.perf_counter() - self.start)
        trials = len(self.flight_end_s)
        if self.first_full is None and not super()._on_trial_end(length):  # the base class stops: full
            self.first_full = trials
        if self.first_full is not None:
            return trials < self.first_full + self.extra
        return trials < self.max_flights


def summarise(flights: list[dict[str, float]], flight_end_s: list[float], first_full: int | None) -> dict:
    """The figures of the data-efficiency issue, from the flight log."""
    out: dict[str, Any] = {"flights": len(flights), "first_full_flight": None}
    if first_full is None:
        out["longest_flight"] = max((f["length"] for f in flights), default=0)
        return out
    i = first_full - 1
    upto = flights[:first_full]
    after = flights[first_full - 1 :]
    out["first_full_flight"] = {
        "flights_to": first_full,
        "optimisations_to": int(flights[i]["optimisation"]),
        "experience_before_s": (flights[i]["timesteps"] - flights[i]["length"]) * CONTROL_PERIOD_S,
        "wall_to_s": flight_end_s[i],
        "wall_by_phase_s": {
            k: float(sum(f[k] for f in upto)) for k in ("model_fit_s", "policy_opt_s", "flight_s")
        },
        "return": flights[i]["return"],
        "best_return_then_5_more": max(
            f["return"] for f in after if is_full_flight(f["length"], FULL_FLIGHT)
        ),
        "full_flights_after": [is_full_flight(f["length"], FULL_FLIGHT) for f in flights[first_full:]],
    }
    return out


def run_one(task: Task, seed: int, overrides: dict[str, Any], args: argparse.Namespace) -> dict[str, Any]:
    """Learn one task with one seed; return the record."""
    env = task.make_env()
    model = PILCO("MlpPolicy", env, seed=seed, verbose=args.verbose, **overrides)
    stopper = FlightStopper(args.max_flights, args.extra_trials)
    callbacks: list[BaseCallback] = [stopper]
    if args.checkpoint_dir is not None:
        folder = args.checkpoint_dir / args.label / task.name / f"seed{seed}"
        callbacks.append(CheckpointEveryTrial(folder, keep_last=None))
    load = LoadMeter()
    model.learn(10**9, callback=callbacks)
    return {
        "status": "complete",
        "wall_s": time.perf_counter() - stopper.start,
        **load.fields(),
        "torch_threads": 1 if model.n_threads is not None else torch.get_num_threads(),
        "kernel_workers": resolve_threads(model.n_threads) or torch.get_num_threads(),
        "summary": summarise(model.flight_log, stopper.flight_end_s, stopper.first_full),
        "flight_end_s": stopper.flight_end_s,
        "flight_log": model.flight_log,
        "num_timesteps": int(model.num_timesteps),
    }


def run_key(task: Task, seed: int, label: str) -> str:
    return f"{label}/{task.name}/seed{seed}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--mdps", type=int, nargs="*", default=[], help="2009 training MDPs (0..9)")
    parser.add_argument("--sampled-tasks", type=int, default=0, help="also this many sampled testing tasks")
    parser.add_argument("--only-sampled", type=int, nargs="*", default=None, help="indices of sampled tasks")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--set", action="append", default=[], metavar="KEY=JSON", help="PILCO setting")
    parser.add_argument("--label", default="defaults", help="name of this configuration in the records")
    parser.add_argument("--max-flights", type=int, default=15, help="give up after this many trials")
    parser.add_argument("--extra-trials", type=int, default=5, help="trials after the first full flight")
    parser.add_argument("--verbose", type=int, default=0)
    parser.add_argument(
        "--checkpoint-dir",
        type=Path,
        default=None,
        help="save the model after every trial to DIR/LABEL/TASK/seedS/ (CheckpointEveryTrial)",
    )
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--allow-dirty", action="store_true", help="run from a work tree with changes")
    args = parser.parse_args(argv)

    revision = clean_revision(parser, args.allow_dirty)
    code = code_key(extra=CODE_FILES)
    overrides = {}
    for item in args.set:
        key, _, value = item.partition("=")
        overrides[key] = json.loads(value)
    tasks = [Task(f"mdp{k}", mdp=k) for k in args.mdps]
    drawn = sampled_tasks(args.sampled_tasks)
    tasks += [t for i, t in enumerate(drawn) if args.only_sampled is None or i in args.only_sampled]
    if not tasks:
        parser.error("nothing to run: give --mdps and/or --sampled-tasks")

    doc: dict[str, Any] = (
        json.loads(args.out.read_text()) if args.out.exists() else {"schema": SCHEMA, "runs": {}}
    )
    settings = {"overrides": overrides, "max_flights": args.max_flights, "extra_trials": args.extra_trials}
    for task in tasks:
        for seed in args.seeds:
            key = run_key(task, seed, args.label)
            if is_current(doc["runs"].get(key), code, {"settings": settings}):
                print(f"skip {key}: complete with this code", flush=True)
                continue
            print(f"run {key}", flush=True)
            record = {
                "commit": revision["commit"],
                "dirty": revision["dirty"],
                "code": code,
                "machine": machine_info(),
                "versions": package_versions(),
                "task": dataclasses.asdict(task),
                "seed": seed,
                "policy": "MlpPolicy",
                "settings": settings,
                **run_one(task, seed, overrides, args),
            }
            doc["runs"][key] = record
            write_json(args.out, doc)
            print(f"done {key}: {json.dumps(record['summary'])}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

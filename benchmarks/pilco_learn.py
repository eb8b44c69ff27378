"""PILCO learning benchmark on HeliCompetition-v0: flights, experience and wall time to the first full flight.

A thin entry point of the benchmark suite (``benchmarks/suite/``): each (task, seed) becomes a suite
``RunSpec`` of ``pilco-linear`` run as a user runs it, ``PILCO("MlpPolicy", ...)`` (the same class as
``"LinearPolicy"``), with the library defaults (no prior knowledge) unless ``--set KEY=JSON`` overrides a
setting, run by the suite's runner (``runners.run_one``) and recorded as a suite record (schema
``heli_suite/run/v2``, ``benchmarks/README.md``)::

    python benchmarks/pilco_learn.py --mdps 0 4 9 --seeds 0 --out benchmarks/results/pilco_learn_runs
    python benchmarks/pilco_learn.py --sampled-tasks 5 --seeds 0 --out ...   # tasks by sample_wind_params
    python benchmarks/pilco_learn.py --mdps 0 --set cost='"saturating"' --label known-cost --out ...

A run stops by the suite's one stop rule (``progress.StopRule``): ``--extra-trials`` trials after the first
6000-step (10-minute) flight, or after ``--max-flights`` trials without one. No evaluation flights are flown
(the curve is empty), torch's threads are left as the process has them, and ``--label`` names the
configuration: it is part of the run id, ``pilco-linear_<label>_<task>_seed<s>``.

``--out`` is a suite output folder (it was one JSON file holding all runs, schema ``pilco_learn/run/v1``,
before): every run is written to ``<out>/runs/<run_id>.json`` when it ends. A run whose record there is
complete, with the same key (algorithm, label, task, seed, settings hash) and made by the same code (the code
key of ``benchmarks.suite.records.code_key``: ``sb3_pilco/``, ``heli_gym/`` and the suite's ``CODE_FILES``) is
skipped (``benchmarks.suite.skip``), so a sweep resumes where it stopped. Old ``pilco_learn/run/v1`` files are
turned into suite records by ``benchmarks/suite/convert.py``. Run one process per core and nothing else
beside it (``DEVELOPERS.md``: CPU discipline).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.suite import runners  # noqa: E402
from benchmarks.suite.config import CODE_FILES, RunSpec  # noqa: E402
from benchmarks.suite.records import clean_revision, code_key  # noqa: E402
from benchmarks.suite.skip import is_complete  # noqa: E402
from benchmarks.suite.tasks import Task, select_tasks  # noqa: E402

#: The suite algorithm of every run: PILCO with its default (linear) policy, named as users name it.
ALGO = "pilco-linear"
POLICY = "MlpPolicy"
#: Step budget of a run: none in practice; the stop rule ends it.
BUDGET_STEPS = 10**9


def parse_overrides(items: Sequence[str]) -> dict[str, Any]:
    """``["horizon=40", 'cost="saturating"']`` (``--set KEY=JSON``) to PILCO constructor kwargs."""
    overrides: dict[str, Any] = {}
    for item in items:
        key, _, value = item.partition("=")
        overrides[key] = json.loads(value)
    return overrides


def build_spec(task: Task, seed: int, overrides: dict[str, Any], args: argparse.Namespace) -> RunSpec:
    """The suite spec of one (task, seed) of the command line."""
    checkpoints = None
    if args.checkpoint_dir is not None:
        checkpoints = str(args.checkpoint_dir / args.label / task.name / f"seed{seed}")
    return RunSpec(
        algo=ALGO,
        mdp=task.mdp,
        seed=seed,
        budget_steps=BUDGET_STEPS,
        eval_every=0,
        eval_episodes=0,
        curve_episodes=0,
        out_dir=str(args.out),
        extra_kwargs={"policy": POLICY, **overrides},
        stop_on_success=True,
        torch_threads=0,
        task=task.name,
        wind_params=task.wind_params,
        label=args.label,
        extra_trials=args.extra_trials,
        max_trials=args.max_flights,
        verbose=args.verbose,
        checkpoint_dir=checkpoints,
    )


def build_parser() -> argparse.ArgumentParser:
    """The command line (unchanged from the benchmark's own runner, but ``--out`` is now a folder)."""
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
    parser.add_argument("--out", type=Path, required=True, help="suite output folder: <out>/runs/*.json")
    parser.add_argument("--allow-dirty", action="store_true", help="run from a work tree with changes")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.out.suffix == ".json" or args.out.is_file():
        parser.error(f"--out is a folder of suite records now (<out>/runs/<run_id>.json), not {args.out}")
    clean_revision(parser, args.allow_dirty)
    code = code_key(extra=CODE_FILES)
    overrides = parse_overrides(args.set)
    tasks = select_tasks(args.mdps, args.sampled_tasks, args.only_sampled)
    if not tasks:
        parser.error("nothing to run: give --mdps and/or --sampled-tasks")
    failed = 0
    for task in tasks:
        for seed in args.seeds:
            spec = build_spec(task, seed, overrides, args)
            if is_complete(spec, code):
                print(f"skip {spec.run_id}: complete with this code", flush=True)
                continue
            print(f"run {spec.run_id}", flush=True)
            record = runners.run_one(spec)
            failed += record["status"] != "ok"
            summary = record.get("pilco", {}).get("summary")
            print(f"done {spec.run_id} ({record['status']}): {json.dumps(summary)}", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Turn ``pilco_learn/run/v1`` files (one JSON holding many runs) into suite records (``heli_suite/run/v2``).

Nothing is lost: every field of an old run is in the new record (:func:`to_v1` gives the old run back), and
the record names where it came from under ``source``: the schema, the file name, the run's key in it
(``label/task/seedS``) and the old fields it lacked. Run from the repository root::

    python -m benchmarks.suite.convert benchmarks/results/pilco_learn/*.json --out DIR

writes ``DIR/runs/<run_id>.json``, one per old run; a file that is already there is left alone. An old file
can hold the same key as another (reruns at other commits), so a converted run's id is the suite run id of
its spec followed by ``__`` and the old file's stem (``pilco-linear_defaults_mdp0_seed0__defaults_seed0_a``).

Where the fields go: ``commit``/``dirty`` to ``git``; ``code``, ``machine``, ``versions``, ``task``,
``seed``, the load and ``cpu_steal``, ``torch_threads`` as they were; ``settings`` to the spec (``overrides``
to ``extra_kwargs``, ``max_flights`` to ``max_trials``, ``extra_trials``); ``status`` ``complete`` to ``ok``;
``wall_s`` to ``total.wall_s``; ``num_timesteps`` to ``total.env_steps``; ``policy``, ``kernel_workers``,
``flight_log``, ``flight_end_s`` and ``summary`` (as recorded, not recomputed) to ``pilco``. The trials become
the training episodes (the random episodes were not recorded: ``total.episodes`` is ``None``).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from benchmarks.suite.config import DT_S, RunSpec
from benchmarks.suite.flight_log import first_full_trial
from benchmarks.suite.progress import TrainingLog
from benchmarks.suite.records import read_json, write_json
from benchmarks.suite.runners import RunOutcome, build_record, flight_steps
from benchmarks.suite.skip import record_path

V1_SCHEMA = "pilco_learn/run/v1"
#: The suite algorithm of every ``pilco_learn.py`` run (its ``"MlpPolicy"`` is ``LinearPolicy``).
ALGO = "pilco-linear"
#: Every field an old run may have; those it lacks are listed in ``source.absent``.
V1_FIELDS = (
    "commit",
    "dirty",
    "code",
    "machine",
    "versions",
    "task",
    "seed",
    "policy",
    "settings",
    "status",
    "wall_s",
    "load_avg_before",
    "load_avg_after",
    "cpu_steal",
    "torch_threads",
    "kernel_workers",
    "summary",
    "flight_end_s",
    "flight_log",
    "num_timesteps",
)


def spec_of(key: str, run: dict[str, Any], out_dir: str = "") -> RunSpec:
    """The suite spec that ``pilco_learn.py`` builds today for the old run ``key`` (``label/task/seedS``)."""
    label = key.split("/")[0]
    task, settings = run["task"], run["settings"]
    wind = task.get("wind_params")
    return RunSpec(
        algo=ALGO,
        mdp=int(task["mdp"]),
        seed=int(run["seed"]),
        budget_steps=10**9,
        eval_every=0,
        eval_episodes=0,
        curve_episodes=0,
        out_dir=out_dir,
        extra_kwargs=dict(settings["overrides"]),
        stop_on_success=True,
        torch_threads=0,
        task=task["name"],
        wind_params=None if wind is None else tuple(wind),
        label=label,
        extra_trials=int(settings["extra_trials"]),
        max_trials=int(settings["max_flights"]),
    )


def _trial_log(run: dict[str, Any], full_steps: int) -> TrainingLog:
    """The old run's trials as the training episodes of a :class:`TrainingLog` (random episodes unknown)."""
    flights, end_s = run["flight_log"], run["flight_end_s"]
    episodes = [
        {
            "episode": None,
            "trial": k + 1,
            "phase": "trial",
            "env_steps": int(f["timesteps"]),
            "experience_s": float(f["timesteps"] * DT_S),
            "wall_s": end_s[k] if k < len(end_s) else None,
            "length": int(f["length"]),
            "return": float(f["return"]),
        }
        for k, f in enumerate(flights)
    ]
    first = first_full_trial(flights, full_steps)
    return TrainingLog(
        episodes=episodes,
        n_episodes=len(episodes),
        n_trials=len(episodes),
        longest=max((int(f["length"]) for f in flights), default=0),
        first_success=None if first is None else episodes[first - 1],
    )


def convert_run(key: str, run: dict[str, Any], file_name: str, out_dir: str = "") -> dict[str, Any]:
    """The suite record of the old run ``key`` of the file ``file_name``."""
    spec = spec_of(key, run, out_dir)
    log = _trial_log(run, flight_steps(spec))
    first = run["summary"]["first_full_flight"]
    overrides = run["settings"]["overrides"]
    outcome = RunOutcome(
        log=log,
        final=None,
        env_steps=int(run["num_timesteps"]),
        train_wall_s=float(run["wall_s"]),
        wall_total_s=float(run["wall_s"]),
        settings={"policy": run["policy"], **overrides},
        stopped_because="success" if first is not None else "max_trials",
        torch_threads=run.get("torch_threads"),
        pilco={
            "policy": run["policy"],
            "kernel_workers": run.get("kernel_workers"),
            "flight_log": run["flight_log"],
            "flight_end_s": run["flight_end_s"],
            "summary": run["summary"],
        },
    )
    made_by = {
        "machine": run["machine"],
        "versions": run["versions"],
        "git": {"commit": run["commit"], "dirty": run["dirty"]},
        "code": run.get("code"),
    }
    record = build_record(spec, outcome, None, None, made_by)  # started_at: not recorded by v1
    record["run_id"] = f"{spec.run_id}__{Path(file_name).stem}"
    record["status"] = "ok" if run["status"] == "complete" else run["status"]
    record["total"]["episodes"] = None
    record.update(
        load_avg_before=run["load_avg_before"],
        load_avg_after=run["load_avg_after"],
        cpu_steal=run.get("cpu_steal"),
        source={
            "schema": V1_SCHEMA,
            "file": Path(file_name).name,
            "key": key,
            "absent": [name for name in V1_FIELDS if name not in run],
        },
    )
    return record


def convert_file(path: Path, out_dir: str = "") -> list[dict[str, Any]]:
    """The suite records of every run of a ``pilco_learn/run/v1`` file.

    :raises ValueError: for a file of another schema.
    """
    doc = read_json(path)
    if doc.get("schema") != V1_SCHEMA:
        raise ValueError(f"{path} is not a {V1_SCHEMA} file (schema {doc.get('schema')!r})")
    return [convert_run(key, run, Path(path).name, out_dir) for key, run in doc["runs"].items()]


def to_v1(record: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    """The old run a converted record came from: its key and its ``pilco_learn/run/v1`` fields."""
    source, pilco, spec, total = record["source"], record["pilco"], record["spec"], record["total"]
    run = {
        "commit": record["git"]["commit"],
        "dirty": record["git"]["dirty"],
        "code": record["code"],
        "machine": record["machine"],
        "versions": record["versions"],
        "task": record["task"],
        "seed": record["seed"],
        "policy": pilco["policy"],
        "settings": {
            "overrides": spec["extra_kwargs"],
            "max_flights": spec["max_trials"],
            "extra_trials": spec["extra_trials"],
        },
        "status": "complete" if record["status"] == "ok" else record["status"],
        "wall_s": total["wall_s"],
        "load_avg_before": record["load_avg_before"],
        "load_avg_after": record["load_avg_after"],
        "cpu_steal": record["cpu_steal"],
        "torch_threads": record["torch_threads"],
        "kernel_workers": pilco["kernel_workers"],
        "summary": pilco["summary"],
        "flight_end_s": pilco["flight_end_s"],
        "flight_log": pilco["flight_log"],
        "num_timesteps": total["env_steps"],
    }
    return source["key"], {k: v for k, v in run.items() if k not in source["absent"]}


def write_converted(paths: Sequence[Path], out: Path) -> list[Path]:
    """Convert the files into ``out/runs/``; returns the records written (existing ones are left alone)."""
    written = []
    for path in paths:
        for record in convert_file(path, str(out)):
            target = record_path(RunSpec.from_dict(record["spec"])).with_name(f"{record['run_id']}.json")
            if target.exists():
                print(f"{target} exists: left alone")
                continue
            written.append(write_json(target, record))
    return written


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("files", type=Path, nargs="+", help="pilco_learn/run/v1 files")
    parser.add_argument("--out", type=Path, required=True, help="suite output folder: <out>/runs/*.json")
    args = parser.parse_args(argv)
    written = write_converted(args.files, args.out)
    print(f"wrote {len(written)} record(s) into {args.out / 'runs'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

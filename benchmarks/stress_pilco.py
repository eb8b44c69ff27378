"""Stress benchmark (issue 22 §1): fit PILCO's dynamics and reward GPs, then optimise the policy.

Usage::

    python benchmarks/stress_pilco.py --runs 100 --seed0 0 --out benchmarks/results/stress_pilco.json
    python benchmarks/stress_pilco.py --runs 100 --seed0 0 --only 0 1 2 --out ...   # a part of the sweep
    python benchmarks/stress_pilco.py --runs 6 --max-n 40 --max-h 3 --set policy_opt_iters=2 --out /tmp/s.json

The plan is a list of ``--runs`` run specs drawn from ``numpy.random.default_rng(seed0)``; run ``i`` has the
seed ``seed0 + i``, and each draws:

* a task: a 2009 training MDP (0..9), or one of 10 testing tasks drawn by ``sample_wind_params``
  (``benchmarks.suite.tasks.sampled_tasks``);
* ``N`` real transitions from {100, 150, 200, 300, 500, 1000} (the sparse GP above 300, the default), of one
  data kind: ``random`` (PILCO's own random collection, ``PILCO(..., n_initial_transitions=N).learn(N)``:
  uniform actions, 2–5 steps per crash), ``flights`` (flights of the competition's weak baseline with
  Gaussian action noise of std U(0.05, 0.15) per flight, each cut to its first 100 transitions as the loop's
  ``ΔN_u`` keeps them: controlled flights near hover that stand in for the learned flights of a run), or
  ``mixed`` (the loop's shape: ``min(100, N/2)`` random transitions, then such flights);
* a horizon ``H`` from {10, 15, ..., 60};
* the settings: two thirds ``defaults`` (the library defaults, ``n_threads=1``), one third adversarial, the
  four kinds in turn: ``tiny_noise_floor`` (the dynamics GP's ``noise_floor`` 1e-12, the default 1e-8),
  ``duplicated_inputs`` (every transition twice, N in all), ``constant_targets`` (one state entry's delta
  ``x'_j − x_j`` the same in every row: its column of ``x'`` set to ``x_j + c``) and ``wide_start`` (20
  visited states of the data added to the observed start states: a start covariance far wider than the
  ``1e-4·I`` of the helicopter's fixed start).

A run is a fresh ``PILCO("MlpPolicy", env, seed=seed, **settings)`` given that data set and those start
states, then ``_fit_models()`` and ``_optimise_policy(H)`` as ``learn()`` runs them (inside
``learning_threads``). Nothing is caught silently: an exception ends the run as not completed, with its type,
message and traceback; every warning is recorded (``simplefilter("always")``: category, message, phase).

Each record holds the spec, whether it completed, ``J_start`` (the first evaluation's J), ``J_end`` (the
best), ``finite``, ``not_worse`` (``J_end <= J_start``; when the first evaluation failed, a finite ``J_end``),
the evaluations, restarts and failed evaluations of the optimiser, the fit's logged figures (SNR, noise added,
Adam fallbacks), ``unwarned`` (each kind of numerical repair the run counted without the
``PILCONumericalWarning`` that reports that kind, :data:`REPAIR_WARNINGS`; the SNR control's noise is a
designed step, counted apart), the warnings, the wall times, the threads, the load average and the CPU steal.
The file is rewritten after every run with a summary; a run already recorded with the same spec and settings
by the same code (the code key of ``benchmarks.suite.records.code_key``: ``sb3_pilco/``, ``heli_gym/`` and
:data:`CODE_FILES`) is skipped (with ``--retry-failed``, not if it failed), so the sweep can be run in parts.
Run it alone or one process per core (``DEVELOPERS.md``: CPU discipline).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
import traceback
import warnings
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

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
from benchmarks.suite.tasks import Task  # noqa: E402
from benchmarks.suite.tasks import task_of as suite_task_of  # noqa: E402

SCHEMA = "stress_pilco/v1"
SIZES = (100, 150, 200, 300, 500, 1000)
HORIZONS = tuple(range(10, 61, 5))
DATA_KINDS = ("random", "flights", "mixed")
ADVERSARIAL = ("tiny_noise_floor", "duplicated_inputs", "constant_targets", "wide_start")
N_MDPS, N_SAMPLED = 10, 10
FLIGHT_CUT = 100  # transitions kept per controlled flight (PILCO's default ΔN_u, the first ones)
RANDOM_PART = 100  # random transitions before the flights of "mixed" (the default n_initial_transitions)
WIDE_EXTRA_STARTS = 20
#: This benchmark's own code, keyed beside ``sb3_pilco/`` and ``heli_gym/`` (``records.code_key``): the
#: script and ``benchmarks/suite/tasks.py``, whose tasks it draws.
CODE_FILES = ("benchmarks/stress_pilco.py", "benchmarks/suite/tasks.py")
TINY_NOISE_FLOOR = 1e-12
BASE_SETTINGS: dict[str, Any] = {"n_threads": 1}


# ------------------------------------------------------------------------------------------------ the plan
@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One run of the plan."""

    index: int
    seed: int
    task: str  # "mdp<k>" or "sampled<k>"
    data: str  # one of DATA_KINDS
    N: int
    H: int
    label: str  # "defaults" or one of ADVERSARIAL

    def capped(self, max_n: int | None, max_h: int | None) -> RunSpec:
        """The spec with ``N`` and ``H`` capped (a smoke run); even ``N`` stays even."""
        n = self.N if max_n is None else min(self.N, max_n)
        h = self.H if max_h is None else min(self.H, max_h)
        return dataclasses.replace(self, N=n, H=h)

    @property
    def key(self) -> str:
        return f"run{self.index:03d}"


def make_plan(runs: int, seed0: int = 0) -> list[RunSpec]:
    """``runs`` specs drawn from ``default_rng(seed0)``: 2/3 defaults, 1/3 adversarial (the kinds in turn)."""
    rng = np.random.default_rng(seed0)
    n_adversarial = round(runs / 3)
    labels = ["defaults"] * (runs - n_adversarial) + [ADVERSARIAL[k % 4] for k in range(n_adversarial)]
    labels = [labels[i] for i in rng.permutation(runs)]
    plan = []
    for i in range(runs):
        sampled = rng.random() < 0.4
        task = f"sampled{rng.integers(N_SAMPLED)}" if sampled else f"mdp{rng.integers(N_MDPS)}"
        plan.append(
            RunSpec(
                index=i,
                seed=seed0 + i,
                task=task,
                data=DATA_KINDS[int(rng.integers(len(DATA_KINDS)))],
                N=int(rng.choice(SIZES)),
                H=int(rng.choice(HORIZONS)),
                label=labels[i],
            )
        )
    return plan


def task_of(name: str) -> Task:
    """The :class:`~benchmarks.suite.tasks.Task` named ``mdp<k>`` or ``sampled<k>`` (of ``N_SAMPLED``)."""
    return suite_task_of(name, N_SAMPLED)


def run_settings(spec: RunSpec, overrides: dict[str, Any]) -> dict[str, Any]:
    """PILCO's settings of a run: the defaults (one thread), then the adversarial one, then the overrides."""
    settings = {**BASE_SETTINGS, **overrides}
    if spec.label == "tiny_noise_floor":
        settings["gp_kwargs"] = {**settings.get("gp_kwargs", {}), "noise_floor": TINY_NOISE_FLOOR}
    return settings


# ------------------------------------------------------------------------------------------------ the data
@dataclasses.dataclass
class RunData:
    """A run's data set and start states (one per episode, ``(K, D)``)."""

    dataset: Any  # TransitionDataset
    starts: np.ndarray


def random_data(task: Task, n: int, seed: int) -> RunData:
    """``n`` transitions of PILCO's own random collection (as ``learn()`` collects its initial data)."""
    from sb3_pilco import PILCO

    collector = PILCO("MlpPolicy", task.make_env(), seed=seed, n_initial_transitions=n, n_threads=1)
    collector.learn(n)  # random data only: learn() stops once n steps are taken, before any fit
    assert collector.dataset_size == n
    return RunData(collector.dataset, collector.start_states)


def flight_data(task: Task, n: int, seed: int) -> RunData:
    """``n`` transitions of weak-baseline flights with action noise, each cut to its first ``FLIGHT_CUT``.

    Each flight starts at a reset (the first one seeded, the others not, as between the loop's flights) and
    draws its noise std from U(0.05, 0.15); the data set has the env's delta indices, as PILCO's.
    """
    from heli_gym.baselines import weak_baseline
    from sb3_pilco.models.data import TransitionDataset

    env = task.make_env()
    rng = np.random.default_rng([seed, 1])
    layout = env.unwrapped.observation_layout  # type: ignore[attr-defined]
    out = TransitionDataset(
        env.observation_space.shape[0],  # type: ignore[index]
        env.action_space.shape[0],  # type: ignore[index]
        delta_indices=layout.delta_indices,
    )
    starts = []
    obs, _ = env.reset(seed=seed + 10_000)
    while len(out) < n:
        std = rng.uniform(0.05, 0.15)
        rows: list[list[Any]] = [[], [], [], []]
        starts.append(np.asarray(obs, dtype=np.float64))
        done = False
        while not done and len(rows[0]) < min(FLIGHT_CUT, n - len(out)):
            action = np.clip(weak_baseline(obs) + std * rng.standard_normal(4), -1.0, 1.0)
            nxt, reward, terminated, truncated, _ = env.step(action)
            for row, value in zip(rows, (obs, action, nxt, reward), strict=True):
                row.append(value)
            obs, done = nxt, terminated or truncated
        out.append(*(np.asarray(r, dtype=np.float64) for r in rows))
        obs, _ = env.reset()
    return RunData(out, np.array(starts))


def collect_data(spec: RunSpec) -> RunData:
    """The run's real data, deterministic in its seed: random, controlled flights, or both (``mixed``)."""
    task = task_of(spec.task)
    if spec.data == "random":
        return random_data(task, spec.N, spec.seed)
    n_random = min(RANDOM_PART, spec.N // 2) if spec.data == "mixed" else 0
    if n_random == 0:
        return flight_data(task, spec.N, spec.seed)
    first = random_data(task, n_random, spec.seed)
    flights = flight_data(task, spec.N - n_random, spec.seed)
    dataset = first.dataset
    for episode_id in np.unique(flights.dataset.episode_ids):
        dataset.extend_episode(flights.dataset.select(flights.dataset.episode_indices(episode_id)))
    return RunData(dataset, np.concatenate((first.starts, flights.starts)))


def duplicate_inputs(data: RunData) -> RunData:
    """Every transition twice, in place of the second half: the same N, each (x, u) and target repeated."""
    n = len(data.dataset)
    rows = np.repeat(np.arange((n + 1) // 2), 2)[:n]
    return RunData(data.dataset.select(rows), data.starts)


def constant_targets(data: RunData, rng: np.random.Generator) -> tuple[RunData, int]:
    """One delta entry ``j`` (drawn) made constant: ``x'_j = x_j + c``, ``c`` its mean delta; and ``j``."""
    from sb3_pilco.models.data import TransitionDataset

    arrays = data.dataset.to_dict()
    j = int(rng.choice(data.dataset.delta_indices))
    delta = arrays["next_observations"][:, j] - arrays["observations"][:, j]
    arrays["next_observations"][:, j] = arrays["observations"][:, j] + delta.mean()
    return RunData(TransitionDataset.from_dict(arrays), data.starts), j


def wide_start(data: RunData, rng: np.random.Generator) -> RunData:
    """The observed starts plus ``WIDE_EXTRA_STARTS`` visited states (drawn from the data set's states)."""
    observations = data.dataset.observations
    extra = observations[rng.choice(len(observations), size=WIDE_EXTRA_STARTS, replace=True)]
    return RunData(data.dataset, np.concatenate((data.starts, extra)))


def adversarial_data(spec: RunSpec, data: RunData) -> tuple[RunData, dict[str, Any]]:
    """The data transform of the run's adversarial kind (none for the others), and what it did."""
    rng = np.random.default_rng([spec.seed, 2])
    if spec.label == "duplicated_inputs":
        return duplicate_inputs(data), {"distinct_rows": (len(data.dataset) + 1) // 2}
    if spec.label == "constant_targets":
        out, j = constant_targets(data, rng)
        return out, {"constant_delta_index": j}
    if spec.label == "wide_start":
        return wide_start(data, rng), {"extra_starts": WIDE_EXTRA_STARTS}
    return data, {}


# ------------------------------------------------------------------------------------------------ one run
def _finite(value: float | None) -> bool:
    return value is not None and math.isfinite(value)


def _warning_record(item: warnings.WarningMessage, phase: str) -> dict[str, Any]:
    return {
        "phase": phase,
        "category": item.category.__name__,
        "message": str(item.message),
        "where": f"{Path(item.filename).name}:{item.lineno}",
    }


def run_one(spec: RunSpec, settings: dict[str, Any]) -> dict[str, Any]:
    """One run: data, fit, optimise; every warning recorded, an exception recorded as a failed run."""
    import torch
    from stable_baselines3.common.logger import configure

    from sb3_pilco import PILCO
    from sb3_pilco.common.numerics import get_kernel_workers, learning_threads

    out: dict[str, Any] = {"completed": False, "error": None}
    recorded: list[dict[str, Any]] = []
    phase = "data"
    start = time.perf_counter()
    load = LoadMeter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            data = collect_data(spec)
            data, out["transform"] = adversarial_data(spec, data)
            out["data_s"] = time.perf_counter() - start
            out["N_data"], out["n_starts"] = len(data.dataset), int(data.starts.shape[0])
            recorded += [_warning_record(w, phase) for w in caught]
            caught.clear()
            phase = "fit"
            model = PILCO("MlpPolicy", task_of(spec.task).make_env(), seed=spec.seed, **settings)
            model.set_logger(configure(None, [""]))
            model.dataset.extend(data.dataset)
            model.start_states = data.starts
            with learning_threads(model.n_threads):
                out["torch_threads"], out["kernel_workers"] = torch.get_num_threads(), get_kernel_workers()
                out["fit_s"] = model._fit_models()
                out["sparse"] = model._fit_state is not None and bool(model._fit_state["sparse"])
                out["noise_floor"] = model.dynamics.noise_floor if model.dynamics is not None else None
                out["fit_log"] = {k: float(v) for k, v in model.logger.name_to_value.items()}
                recorded += [_warning_record(w, phase) for w in caught]
                caught.clear()
                phase = "optimise"
                start_cov = model.start_distribution().cov
                out["start_cov_trace"] = float(np.trace(start_cov))
                result = model._optimise_policy(spec.H)
            out.update(
                completed=True,
                J_start=result.initial_value,
                J_end=result.best_value,
                evaluations=result.evaluations,
                iterations=result.iterations,
                restarts=result.restarts,
                failed_evaluations=result.failed_evaluations,
                stalled=result.stalled,
                optimise_s=result.seconds,
                values=list(result.values),
            )
        except Exception as err:  # noqa: BLE001 - the failure is the record, the sweep goes on
            out["error"] = {
                "phase": phase,
                "type": type(err).__name__,
                "message": str(err),
                "traceback": traceback.format_exc(),
            }
        recorded += [_warning_record(w, phase) for w in caught]
    out["wall_s"] = time.perf_counter() - start
    out.update(load.fields())
    out["warnings"] = recorded
    j_start, j_end = out.get("J_start", math.nan), out.get("J_end", math.nan)
    out["finite"] = out["completed"] and _finite(j_end)
    out["not_worse"] = out["finite"] and (not _finite(j_start) or j_end <= j_start)
    out["unwarned"] = unwarned_problems(out)
    return out


#: Each numerical repair that a run counts, and the text of the ``PILCONumericalWarning`` that must report it
#: (``sb3_pilco.pilco.optimise``: restarts and backed-off line-search points; ``sb3_pilco.models.training``:
#: the Adam fallback of a GP fit).
REPAIR_WARNINGS = {
    "restarts": "policy optimisation hit a numerical failure",
    "failed_evaluations": "evaluations of J failed",
    "train/gp_n_fallback": "the hyperparameter search stopped at a failed evaluation",
    "train/reward_gp_fallback": "the hyperparameter search stopped at a failed evaluation",
}
#: The SNR control's noise (report §4.3.1) is a designed step of every fit, not a failure: it is logged
#: (``train/gp_n_noise_added``) and warned only at ``verbose >= 2``; the summary counts it apart.
SNR_CONTROL_KEYS = ("train/gp_n_noise_added", "train/reward_gp_noise_added")


def unwarned_problems(record: dict[str, Any]) -> list[str]:
    """The numerical repairs the run counted without the ``PILCONumericalWarning`` that reports each kind."""
    counts = {key: record.get(key, 0) for key in ("restarts", "failed_evaluations")}
    counts.update({key: value for key, value in record.get("fit_log", {}).items() if key in REPAIR_WARNINGS})
    messages = [w["message"] for w in record["warnings"] if w["category"] == "PILCONumericalWarning"]
    return [
        f"{key}={value:g}"
        for key, value in counts.items()
        if value and not any(REPAIR_WARNINGS[key] in message for message in messages)
    ]


def snr_control(record: dict[str, Any]) -> float:
    """Outputs whose targets got the SNR control's noise in the run (dynamics and reward GP)."""
    return float(sum(record.get("fit_log", {}).get(key, 0.0) for key in SNR_CONTROL_KEYS))


# ------------------------------------------------------------------------------------------------ summary
def summarise(runs: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Counts over the recorded runs, warnings by category, the runs that missed the target."""
    records = list(runs.values())
    by_category: Counter[str] = Counter()
    runs_with: Counter[str] = Counter()
    for r in records:
        categories = [w["category"] for w in r["warnings"]]
        by_category.update(categories)
        runs_with.update(set(categories))

    def brief(r: dict[str, Any]) -> dict[str, Any]:
        spec = r["spec"]
        return {
            "index": spec["index"],
            "seed": spec["seed"],
            "label": spec["label"],
            "task": spec["task"],
            "data": spec["data"],
            "N": spec["N"],
            "H": spec["H"],
            "error": None if r["error"] is None else f"{r['error']['type']}: {r['error']['message']}",
            "J_start": r.get("J_start"),
            "J_end": r.get("J_end"),
        }

    missed = [r for r in records if not (r["completed"] and r["finite"] and r["not_worse"])]
    return {
        "runs": len(records),
        "completed": sum(r["completed"] for r in records),
        "finite": sum(r["finite"] for r in records),
        "not_worse": sum(r["not_worse"] for r in records),
        "target_met": len(records) - len(missed),
        "warnings_by_category": dict(by_category),
        "runs_with_warning": dict(runs_with),
        "failures": [brief(r) for r in missed],
        "unwarned": [{**brief(r), "unwarned": r["unwarned"]} for r in records if r["unwarned"]],
        "runs_with_snr_control": sum(snr_control(r) > 0 for r in records),
        "wall_s": sum(r["wall_s"] for r in records),
    }


# ------------------------------------------------------------------------------------------------ driver
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=100, help="runs in the plan")
    parser.add_argument("--seed0", type=int, default=0, help="seed of the plan; run i has the seed seed0 + i")
    parser.add_argument("--only", type=int, nargs="+", default=None, metavar="I", help="run these indices")
    parser.add_argument("--max-n", type=int, default=None, help="cap N (a smoke run)")
    parser.add_argument("--max-h", type=int, default=None, help="cap H (a smoke run)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=JSON", help="PILCO setting")
    parser.add_argument("--retry-failed", action="store_true", help="run recorded failures again")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--allow-dirty", action="store_true", help="run from a work tree with changes")
    args = parser.parse_args(argv)

    revision = clean_revision(parser, args.allow_dirty)
    code = code_key(extra=CODE_FILES)
    overrides = {}
    for item in args.set:
        key, _, value = item.partition("=")
        overrides[key] = json.loads(value)
    plan = make_plan(args.runs, args.seed0)
    if args.only is not None:
        unknown = sorted(set(args.only) - set(range(args.runs)))
        if unknown:
            parser.error(f"--only: no runs {unknown} in a plan of {args.runs}")
        plan = [spec for spec in plan if spec.index in set(args.only)]

    doc: dict[str, Any] = (
        json.loads(args.out.read_text()) if args.out.exists() else {"schema": SCHEMA, "runs": {}}
    )
    doc["plan"] = {"runs": args.runs, "seed0": args.seed0, "max_n": args.max_n, "max_h": args.max_h}
    for spec in plan:
        spec = spec.capped(args.max_n, args.max_h)
        settings = run_settings(spec, overrides)
        if is_current(
            doc["runs"].get(spec.key),
            code,
            {"spec": dataclasses.asdict(spec), "settings": settings},
            complete=lambda old: bool(old["completed"]) or not args.retry_failed,
        ):
            print(f"skip {spec.key}: recorded with this code", flush=True)
            continue
        print(f"run {spec.key}: {spec}", flush=True)
        record = {
            "commit": revision["commit"],
            "dirty": revision["dirty"],
            "code": code,
            "machine": machine_info(),
            "versions": package_versions(),
            "spec": dataclasses.asdict(spec),
            "settings": settings,
            **run_one(spec, settings),
        }
        doc["runs"][spec.key] = record
        doc["summary"] = summarise(doc["runs"])
        write_json(args.out, doc)
        print(
            f"done {spec.key}: completed {record['completed']} J {record.get('J_start')} -> "
            f"{record.get('J_end')}, {len(record['warnings'])} warnings, {record['wall_s']:.1f} s",
            flush=True,
        )
    if "summary" in doc:
        print(json.dumps({k: v for k, v in doc["summary"].items() if k not in ("failures", "unwarned")}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Memory and phase times over a long PILCO run (issue 22 §2, nrontsis/PILCO#39): does either grow per trial?

Usage::

    python benchmarks/memory_run.py --out benchmarks/results/memory/defaults_mdp0_seed0.json \
        --plot benchmarks/results/memory/defaults_mdp0_seed0.png
    python benchmarks/memory_run.py --plot-only RECORD.json --plot OUT.png        # the figure of a record

One ``PILCO("MlpPolicy", gym.make("HeliCompetition-v0", mdp=MDP), seed=SEED)`` with the library defaults
(``--set KEY=JSON`` overrides a setting) and one ``learn`` call, stopped after ``--trials`` (30) trials by
:class:`TrialRecorder` (a trial is a flight of a learned policy, re-flights included). PILCO's flight log
holds, per trial, the process's resident set size after the flight (``rss_mb``, the current size, not the
peak: ``sb3_pilco.common.memory.resident_mb``) and the seconds of every phase (``model_fit_s``,
``policy_opt_s``, ``flight_s``), with ``horizon``, ``dataset_size`` and ``policy_opt_evals``.

The record (schema :data:`SCHEMA`) holds the commit (a clean tree unless ``--allow-dirty``) and the code key,
the machine, the package versions, the load average before and after and the CPU steal over the run, the
settings, the RSS before the model was built, the wall time, the whole flight log and :func:`summarise`'s
summary: the RSS after trial 10 and after the last trial, their ratio and whether it is within the target
(1.5×), the trial from which the horizon no longer grows (the first flown at ``max_horizon``) and the seconds
of the policy optimisation (and of the model fit) per trial from then on.

The record is rewritten after every trial (``status: "partial"``, then ``"complete"``), so a run that is cut
off still leaves its trials. There is no resume: a restart starts over and overwrites the record, because the
RSS of a process that loaded a checkpoint is not comparable with that of one that learned all along.
matplotlib is imported only to draw the figure, after the run, so that it is not in the RSS.

Run it alone, or beside at most one other one-thread run with ``OMP_NUM_THREADS=1`` (``DEVELOPERS.md``: CPU
discipline); the times are wall times.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import gymnasium as gym  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402

import heli_gym  # noqa: E402, F401  (registers HeliCompetition-v0)
from benchmarks.pilco_learn import parse_overrides  # noqa: E402
from benchmarks.suite.records import (  # noqa: E402
    LoadMeter,
    clean_revision,
    code_key,
    machine_info,
    package_versions,
    read_json,
    write_json,
)
from sb3_pilco import PILCO  # noqa: E402
from sb3_pilco.common.memory import resident_mb  # noqa: E402

SCHEMA = "memory_run/v1"
POLICY = "MlpPolicy"
#: The trial whose RSS is the reference, and the most the last trial's RSS may be of it (the issue's target).
REFERENCE_TRIAL = 10
TARGET_RATIO = 1.5
#: Step budget of the ``learn`` call: none in practice; :class:`TrialRecorder` ends it.
BUDGET_STEPS = 10**9
#: This benchmark's own code, keyed beside ``sb3_pilco/`` and ``heli_gym/`` (``records.code_key``).
CODE_FILES = ("benchmarks/memory_run.py",)


# ---------------------------------------------------------------------------------------------- the summary
def plateau_trial(flights: Sequence[Mapping[str, float]], max_horizon: int) -> int | None:
    """The first trial flown at ``max_horizon``, from which the horizon no longer grows; None: not yet."""
    return next((int(f["trial"]) for f in flights if f["horizon"] >= max_horizon), None)


def spread(values: Sequence[float]) -> dict[str, Any] | None:
    """``{"n", "min", "median", "max", "last_over_first"}`` of per-trial seconds; None without any.

    ``last_over_first`` is the last value over the first (None when the first is 0): about 1 when the time
    per trial stays bounded.
    """
    if not values:
        return None
    first, last = values[0], values[-1]
    return {
        "n": len(values),
        "min": min(values),
        "median": statistics.median(values),
        "max": max(values),
        "last_over_first": last / first if first > 0 else None,
    }


def summarise(flights: Sequence[Mapping[str, float]], max_horizon: int) -> dict[str, Any]:
    """The figures of the issue, from PILCO's flight log (possibly partial: then some are None).

    :param flights: ``PILCO.flight_log`` (an entry without ``rss_mb``, from before it was recorded, counts
        as not measured).
    :param max_horizon: the run's ``max_horizon``, where the horizon schedule stops growing.
    :returns: ``trials``; ``rss_reference_mb`` (after trial :data:`REFERENCE_TRIAL`) and ``rss_last_mb``
        (after ``last_trial``), in MiB, ``rss_ratio`` (last over reference) and ``rss_target_met``
        (``rss_ratio <= TARGET_RATIO``; None while either is unknown); ``plateau_trial``
        (:func:`plateau_trial`) and, over the first flight of each policy from that trial on (re-flights
        optimise nothing), ``policy_opt_s`` and ``model_fit_s`` (:func:`spread`).
    """
    rss = {int(f["trial"]): f.get("rss_mb") for f in flights}
    last_trial = int(flights[-1]["trial"]) if flights else None
    reference = rss.get(REFERENCE_TRIAL)
    last = rss.get(last_trial) if last_trial is not None else None
    ratio = last / reference if reference and last is not None else None
    plateau = plateau_trial(flights, max_horizon)
    after = [f for f in flights if plateau is not None and f["trial"] >= plateau and f["rerun"] == 0]
    return {
        "trials": len(flights),
        "reference_trial": REFERENCE_TRIAL,
        "rss_reference_mb": reference,
        "last_trial": last_trial,
        "rss_last_mb": last,
        "rss_ratio": ratio,
        "target_ratio": TARGET_RATIO,
        "rss_target_met": None if ratio is None else ratio <= TARGET_RATIO,
        "max_horizon": max_horizon,
        "plateau_trial": plateau,
        "policy_opt_s": spread([f["policy_opt_s"] for f in after]),
        "model_fit_s": spread([f["model_fit_s"] for f in after]),
    }


# ------------------------------------------------------------------------------------------------- the run
class TrialRecorder(BaseCallback):
    """Ends ``learn()`` after ``n`` trials and calls ``on_trial()`` once each trial is in the flight log.

    A trial ends at the step whose ``phase`` is ``"trial"`` and ``dones[0]``; its flight-log entry is written
    before ``on_rollout_end``. After the stop SB3 skips ``on_rollout_end``, so the caller records the last
    trial itself once ``learn`` returns.
    """

    def __init__(self, n: int, on_trial: Callable[[], None]) -> None:
        super().__init__()
        self.n, self.trials, self.on_trial = n, 0, on_trial
        self._seen = 0  # flight-log entries already reported

    def _on_step(self) -> bool:
        if self.locals["phase"] == "trial" and bool(self.locals["dones"][0]):
            self.trials += 1
        return self.trials < self.n

    def _on_rollout_end(self) -> None:
        logged = len(self.model.flight_log)  # type: ignore[attr-defined]
        if logged > self._seen:
            self._seen = logged
            self.on_trial()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--mdp", type=int, default=0, help="2009 training MDP (0..9)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--trials", type=int, default=30, help="stop after this many trials")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=JSON", help="PILCO setting")
    parser.add_argument("--out", type=Path, help="the record (JSON), rewritten after every trial")
    parser.add_argument("--plot", type=Path, help="also draw the record's figure (PNG)")
    parser.add_argument("--plot-only", type=Path, metavar="RECORD", help="only draw the figure of RECORD")
    parser.add_argument("--allow-dirty", action="store_true", help="run from a work tree with changes")
    return parser


def run(args: argparse.Namespace, revision: Mapping[str, Any]) -> dict[str, Any]:
    """Learn for ``args.trials`` trials, writing the record to ``args.out`` after each; returns the record."""
    overrides = parse_overrides(args.set)
    settings = {"mdp": args.mdp, "seed": args.seed, "trials": args.trials, "policy": POLICY, **overrides}
    record: dict[str, Any] = {
        "schema": SCHEMA,
        "status": "partial",
        "settings": settings,
        "commit": revision["commit"],
        "dirty": revision["dirty"],
        "code": code_key(extra=CODE_FILES),
        "machine": machine_info(),
        "versions": package_versions(),
        "rss_before_mb": resident_mb(),  # after the imports, before the model
    }
    meter = LoadMeter()
    model = PILCO(POLICY, gym.make("HeliCompetition-v0", mdp=args.mdp), seed=args.seed, **overrides)
    start = time.perf_counter()

    def write(status: str) -> None:
        flights = [dict(f) for f in model.flight_log]
        record.update(meter.fields())
        record.update(
            status=status,
            wall_s=time.perf_counter() - start,
            flight_log=flights,
            summary=summarise(flights, model.max_horizon),
        )
        write_json(args.out, record)

    write("partial")  # no trials yet: a record that says the run started
    model.learn(total_timesteps=BUDGET_STEPS, callback=TrialRecorder(args.trials, lambda: write("partial")))
    write("complete")
    return record


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.plot_only is not None:
        if args.plot is None:
            parser.error("--plot-only needs --plot OUT.png")
        plot_record(args.plot_only, args.plot)
        return 0
    if args.out is None:
        parser.error("--out RECORD.json is required for a run")
    revision = clean_revision(parser, args.allow_dirty)
    record = run(args, revision)
    summary = record["summary"]
    print(
        f"{summary['trials']} trials; RSS {summary['rss_reference_mb']} MiB after trial {REFERENCE_TRIAL}, "
        f"{summary['rss_last_mb']} MiB after trial {summary['last_trial']} (ratio {summary['rss_ratio']}, "
        f"target met: {summary['rss_target_met']}); the horizon at its maximum from trial "
        f"{summary['plateau_trial']}"
    )
    if args.plot is not None:
        plot_record(args.out, args.plot)
    return 0


# ---------------------------------------------------------------------------------------------- the figure
def plot_record(record_path: Path, out: Path) -> Path:
    """Draw the figure of a record: RSS (MiB) and policy-optimisation seconds against the trial.

    Two panels sharing the trial axis: the RSS after each trial with the target (``TARGET_RATIO`` × the RSS
    after trial ``REFERENCE_TRIAL``, dashed, when there is one), and the seconds of each policy optimisation
    (first flights of a policy; re-flights optimise nothing), both from 0. A dotted line marks the first trial
    at ``max_horizon``. Entries without ``rss_mb`` are left out of the top panel. Returns ``out``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    record = read_json(record_path)
    summary = record["summary"]
    measured = [f for f in record["flight_log"] if f.get("rss_mb") is not None]
    first = [f for f in record["flight_log"] if f["rerun"] == 0]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    rss = [f["rss_mb"] for f in measured]
    top.plot([f["trial"] for f in measured], rss, "o-", color="tab:blue")
    if summary["rss_reference_mb"] is not None:
        target = TARGET_RATIO * summary["rss_reference_mb"]
        label = f"{TARGET_RATIO}× the RSS after trial {REFERENCE_TRIAL}"
        top.axhline(target, ls="--", color="tab:red", label=label)
        rss.append(target)
    top.set_ylabel("RSS after the trial (MiB)")
    seconds = [f["policy_opt_s"] for f in first]
    bottom.plot([f["trial"] for f in first], seconds, "o-", color="tab:green")
    bottom.set_ylabel("policy optimisation (s)")
    bottom.set_xlabel("trial")
    bottom.xaxis.set_major_locator(MaxNLocator(integer=True))
    for ax, values in ((top, rss), (bottom, seconds)):
        ax.set_ylim(0, 1.1 * max(values, default=0.0) or 1.0)  # from 0: growth reads against the whole
        if summary["plateau_trial"] is not None:
            ax.axvline(summary["plateau_trial"], ls=":", color="gray", label="first trial at max_horizon")
    if top.get_legend_handles_labels()[0]:
        top.legend(loc="lower right")
    settings = record["settings"]
    fig.suptitle(f"PILCO on MDP {settings['mdp']}, seed {settings['seed']} ({record['status']})")
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


if __name__ == "__main__":
    raise SystemExit(main())

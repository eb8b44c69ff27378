"""``docs/results.md``: every figure from the run records, beside the published ones of the 2014 report.

The records are sorted into rows by :mod:`benchmarks.suite.selection`: the weak baseline, PILCO's current
defaults (:data:`selection.CURRENT_PILCO`, chosen by their settings and the commit that made them), and SAC
and PPO (their unlabelled records). Every cell is computed from those records; a planned run without a record
reads "not run", and the commands that would make the missing parts are printed with them. The published
numbers are :data:`CITATION`'s Tables 2 and 3 (§4.5) and the generalisation claim of its §4.2; the
weak-baseline reference is spec heli_competition §9.2.
"""

from __future__ import annotations

import json
import shutil
import statistics
from collections import Counter, defaultdict
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from benchmarks.suite.config import ALGOS, DT_S, FLIGHT_STEPS
from benchmarks.suite.selection import PLAN, Group, Record, Selection, overrides_of, run_of

NOT_RUN = "not run"
IMAGE_PREFIX = "heli_suite_"
CITATION = (
    'P. A. Martínez Mediano (2014), "Data-Efficient Reinforcement Learning for Autonomous Helicopters", '
    "MEng project report (supervised by M. Deisenroth and M. Shanahan), 2 December 2014"
)

#: Table 2 of Mediano (2014), §4.5: Koppejan-Whiteson's MLP (direct policy search, with a dynamics model, with
#: a wind model) and the modified PILCO: max. return, training trials, problem-specific prior knowledge.
PUBLISHED_TABLE2 = {
    "KW (DPI)": ("-132.6", "~4 × 10^4", "Baseline policy"),
    "KW (dynamics model)": ("-142.25", "~6 × 10^3", "Baseline policy and dynamics ODE structure"),
    "KW (wind model)": ("-126.6", "~6 × 10^3", "Baseline policy, dynamics and wind ODE structure"),
    "Mod. PILCO (2014)": ("-328.0", "≤ 10", "None"),
}
#: Table 3 of the same report: KBSF (Asbah et al., runner-up 2013) and the modified PILCO: success rate on
#: the 10 training tasks, training trials.
PUBLISHED_TABLE3 = {
    "KBSF": ("8/10", "~10^5"),
    "Mod. PILCO (2014)": ("10/10", "≤ 10"),
}
#: §4.2 of the same report: "80% of the trained policies perform well (i.e. do not crash) in more than 80% of
#: the tasks".
PUBLISHED_GENERALISATION = 0.8
#: Weak baseline with noise, 2009 MDPs, 30 episodes with the Java RNG (spec heli_competition §9.2).
WEAK_REFERENCE = {
    0: (-23264, 362),
    1: (-78007, 647),
    2: (-47724, 487),
    3: (-33411, 585),
    4: (-98008, 672),
    5: (-91997, 496),
    6: (-23572, 300),
    7: (-90724, 620),
    8: (-16096, 317),
    9: (-105599, 680),
}
#: Where the commands printed by the report write: the report's default ``--out``, and PILCO's records.
SUITE_OUT = "benchmarks/results/suite"
PILCO_OUT = "benchmarks/results/pilco_learn_suite"
#: The commands that make the generalisation matrix of PILCO's defaults (the records' settings, with models).
GENERALISE_COMMANDS = (
    "OMP_NUM_THREADS=1 .venv/bin/python benchmarks/heli_suite.py run --algos pilco-linear --mdps all "
    "--seeds 0 1 2 --label defaults_1thread "
    '--algo-kwargs \'pilco-linear={"policy": "MlpPolicy", "n_threads": 1}\' --max-trials 15 '
    "--budget pilco=1000000000 --torch-threads 0 --eval-episodes 0 --curve-episodes 0 --save-models pilco "
    f"--workers 2 --out {SUITE_OUT}",
    ".venv/bin/python benchmarks/heli_suite.py generalise --algos pilco-linear --flights 5 "
    f"--out {SUITE_OUT}",
)
_VERSIONS = ("numpy", "torch", "gymnasium", "stable_baselines3")


# --- formatting ---------------------------------------------------------------------------------
def fmt_num(value: float | None, digits: int = 0) -> str:
    """A number with thousands separators (three significant digits from a million), ``–`` for ``None``."""
    if value is None:
        return "–"
    if abs(value) >= 1e6:
        return f"{value:.3g}"
    return f"{value:,.{digits}f}"


def fmt_pm(mean: float | None, std: float | None) -> str:
    """``mean ± std``."""
    if mean is None:
        return "–"
    return f"{fmt_num(mean)} ± {fmt_num(std)}"


def fmt_stats(values: Sequence[float], digits: int = 0) -> str:
    """``median (min–max)``, the value alone when they are all the same, ``–`` for none."""
    if not values:
        return "–"
    med = fmt_num(float(statistics.median(values)), digits)
    if min(values) == max(values):
        return med
    return f"{med} ({fmt_num(min(values), digits)}–{fmt_num(max(values), digits)})"


def fmt_ints(values: Iterable[int]) -> str:
    """``0–9``, ``0, 4, 9``, ``1, 2``: sorted integers with runs of three or more as ranges."""
    items = sorted(set(values))
    parts: list[str] = []
    i = 0
    while i < len(items):
        j = i
        while j + 1 < len(items) and items[j + 1] == items[j] + 1:
            j += 1
        parts += [f"{items[i]}–{items[j]}"] if j - i >= 2 else [str(v) for v in items[i : j + 1]]
        i = j + 1
    return ", ".join(parts)


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return lines


def _short(commit: str | None) -> str:
    return (commit or "?")[:7]


# --- what a record holds ------------------------------------------------------------------------
def first_full(record: Mapping[str, Any]) -> dict[str, Any] | None:
    """The first 6000-step training flight of a run (``first_success``), ``None`` without one."""
    first = record.get("first_success")
    return dict(first) if isinstance(first, Mapping) else None


def trials_to(first: Mapping[str, Any]) -> int:
    """Trials up to and including the first full flight (PILCO: flights of a learned policy; SAC/PPO:
    training episodes)."""
    return int(first["trial"] if first.get("trial") is not None else first["episode"])


def experience_before_s(first: Mapping[str, Any]) -> float:
    """Real experience before the first full flight (s): its env steps less its own length, × 0.1 s (0 for the
    weak baseline, whose evaluation flights are not training)."""
    return max(0.0, (float(first["env_steps"]) - float(first.get("length") or FLIGHT_STEPS)) * DT_S)


def pilco_summary(record: Mapping[str, Any]) -> dict[str, Any]:
    """PILCO's flight-log summary (``pilco.summary``), ``{}`` for other records."""
    return dict((record.get("pilco") or {}).get("summary") or {})


def best_after(record: Mapping[str, Any]) -> float | None:
    """PILCO: the best return of a full flight, the first one and the trials after it."""
    first = pilco_summary(record).get("first_full_flight")
    return None if not first else float(first["best_return_then_5_more"])


def trials_of(record: Mapping[str, Any]) -> int:
    """The run's trials (training episodes for SAC/PPO; PILCO's random episodes are not trials)."""
    total = record.get("total") or {}
    trials = total.get("trials")
    return int(trials if trials is not None else total.get("episodes") or 0)


def loads(record: Mapping[str, Any]) -> tuple[float | None, float | None]:
    """The 1-min load average when the run started and when it ended (``None``: not recorded)."""
    before, after = record.get("load_avg_before"), record.get("load_avg_after")
    start = before[0] if before else (record.get("machine") or {}).get("load_avg_1m")
    return start, (after[0] if after else None)


def threads_of(record: Mapping[str, Any]) -> str:
    """PILCO's ``n_threads`` (``auto`` when not set) and the moment-matching kernel's workers."""
    n = ((record.get("spec") or {}).get("extra_kwargs") or {}).get("n_threads", "auto")
    workers = (record.get("pilco") or {}).get("kernel_workers")
    return f"{n}; {workers if workers is not None else '?'}"


def record_file(record: Mapping[str, Any]) -> str:
    """Where a record came from, in backticks: its ``pilco_learn/run/v1`` file (marked ``(v1)``), or its own
    JSON file."""
    source = record.get("source")
    if isinstance(source, Mapping) and source.get("file"):
        return f"`{source['file']}` (v1)"
    return f"`{record['run_id']}.json`"


def mdps_seeds(records: Sequence[Mapping[str, Any]]) -> str:
    """``MDPs 0–9; seeds 0–2`` (singular for one)."""
    mdps = sorted({int(r["mdp"]) for r in records})
    seeds = sorted({int(r["seed"]) for r in records})
    return (
        f"MDP{'s' if len(mdps) > 1 else ''} {fmt_ints(mdps)}; seed{'s' if len(seeds) > 1 else ''} "
        f"{fmt_ints(seeds)}"
    )


def run_label(record: Mapping[str, Any]) -> str:
    """``label/task/seedS`` (the algorithm for an unlabelled run)."""
    task, seed = run_of(record)
    return f"{record.get('label') or record['algo']}/{task}/seed{seed}"


# --- machines and setup -------------------------------------------------------------------------
def machine_key(record: Mapping[str, Any]) -> tuple[str, ...]:
    """What tells machines apart in a record: CPU, count, vector kernels, platform, Python."""
    m = record.get("machine") or {}
    return (
        str(m.get("cpu", "?")),
        str(m.get("cpu_count", "?")),
        str(m.get("torch_cpu_capability") or "not recorded"),
        str(m.get("platform", "?")),
        str(m.get("python", "?")),
    )


class Machines:
    """Short names (M1, M2, …) for the machines of the records, in the order first seen."""

    def __init__(self, records: Iterable[Mapping[str, Any]]) -> None:
        self.names: dict[tuple[str, ...], str] = {}
        self.counts: Counter[tuple[str, ...]] = Counter()
        for record in records:
            key = machine_key(record)
            self.names.setdefault(key, f"M{len(self.names) + 1}")
            self.counts[key] += 1

    def name(self, record: Mapping[str, Any]) -> str:
        """The machine's short name."""
        return self.names[machine_key(record)]

    def table(self) -> list[str]:
        """The legend: one row per machine."""
        header = ["machine", "CPU", "logical CPUs", "torch's vector kernels", "platform", "Python", "records"]
        rows = [[name, *key, str(self.counts[key])] for key, name in self.names.items()]
        return _table(header, rows)


def _counted(values: Iterable[str]) -> str:
    counts = Counter(values)
    return ", ".join(f"{v} ({n})" for v, n in sorted(counts.items()))


def _range(values: Sequence[float | None], digits: int = 1) -> str:
    known = [v for v in values if v is not None]
    if not known:
        return "not recorded"
    low, high = min(known), max(known)
    return fmt_num(low, digits) if low == high else f"{fmt_num(low, digits)}–{fmt_num(high, digits)}"


def _dates(records: Sequence[Mapping[str, Any]]) -> str:
    dates = sorted(str(r["started_at"])[:10] for r in records if r.get("started_at"))
    converted = sum(1 for r in records if not r.get("started_at"))
    parts = []
    if dates:
        parts.append(dates[0] if dates[0] == dates[-1] else f"{dates[0]} to {dates[-1]}")
    if converted:
        parts.append(f"not recorded for {converted} (pilco_learn/run/v1)")
    return "; ".join(parts) or "–"


def _versions(records: Sequence[Mapping[str, Any]]) -> str:
    sets = Counter(
        ", ".join(f"{k} {(r.get('versions') or {}).get(k) or '?'}" for k in _VERSIONS) for r in records
    )
    return "; ".join(sets) if sets else "–"


def setup_table(selection: Selection, machines: Machines) -> list[str]:
    """Per row: its records, machines, commits, loads, start dates and package versions."""
    header = [
        "row",
        "records",
        "machines",
        "commits (records)",
        "1-min load at start",
        "1-min load at end",
        "started",
        "versions",
    ]
    rows = []
    for group in selection.groups:
        records = group.records + [r for reps in group.repeats.values() for r in reps]
        if not records:
            rows.append([group.name, NOT_RUN, *["–"] * 6])
            continue
        dirty = sum(1 for r in records if (r.get("git") or {}).get("dirty"))
        rows.append(
            [
                group.name,
                str(len(records)),
                _counted(machines.name(r) for r in records),
                _counted(_short((r.get("git") or {}).get("commit")) for r in records)
                + (f"; {dirty} from a dirty tree" if dirty else ""),
                _range([loads(r)[0] for r in records]),
                _range([loads(r)[1] for r in records]),
                _dates(records),
                _versions(records),
            ]
        )
    return _table(header, rows)


# --- per-row figures ----------------------------------------------------------------------------
def _missing_text(missing: Sequence[tuple[int, int]]) -> str:
    by_seed: dict[int, list[int]] = defaultdict(list)
    for mdp, seed in missing:
        by_seed[seed].append(mdp)
    by_mdps: dict[str, list[int]] = defaultdict(list)
    for seed, mdps in by_seed.items():
        by_mdps[fmt_ints(mdps)].append(seed)
    return "; ".join(
        f"MDP{'s' if ',' in m or '–' in m else ''} {m}, seed{'s' if len(s) > 1 else ''} {fmt_ints(s)}"
        for m, s in by_mdps.items()
    )


def runs_cell(group: Group) -> str:
    """``n (MDPs …; seeds …)`` and the planned runs without a record."""
    text = NOT_RUN
    if group.records:
        text = f"{len(group.records)} ({mdps_seeds(group.records)})"
    if group.missing and group.records:
        text += f"; {NOT_RUN}: {_missing_text(group.missing)}"
    elif group.missing:
        text += f" ({_missing_text(group.missing)})"
    return text


def _firsts(group: Group) -> list[dict[str, Any]]:
    return [f for f in (first_full(r) for r in group.records) if f is not None]


def _flew_text(group: Group) -> str:
    if not group.records:
        return NOT_RUN
    return f"{len(_firsts(group))}/{len(group.records)}"


def _stopped(group: Group) -> str:
    counts = Counter(str(r.get("stopped_because") or "ok") for r in group.records)
    return ", ".join(f"{k} ×{v}" for k, v in sorted(counts.items()))


def algo_table(selection: Selection) -> list[str]:
    """One row per learner: runs, steps, the first 6000-step flight (trials, steps, experience, wall), the
    longest flight of runs without one, the best evaluation."""
    header = [
        "row",
        "runs",
        "env steps done; stopped by",
        f"runs with a {FLIGHT_STEPS}-step training flight",
        "trials to it",
        "env steps to it (incl. it)",
        "experience before it (s)",
        "wall to it (s)",
        "longest training flight of the others (steps)",
        "best evaluation return (mean ± std)",
    ]
    rows = []
    for group in selection.groups:
        if not group.records:
            rows.append([group.name, runs_cell(group), *["–"] * 8])
            continue
        firsts = _firsts(group)
        others = [r for r in group.records if first_full(r) is None]
        evals = [r["best_eval"] for r in group.records if r.get("best_eval")]
        best = max(evals, key=lambda e: e["return_mean"]) if evals else None
        rows.append(
            [
                group.name,
                runs_cell(group),
                f"{fmt_stats([float(r['total']['env_steps']) for r in group.records])}; {_stopped(group)}",
                _flew_text(group),
                fmt_stats([float(trials_to(f)) for f in firsts]),
                fmt_stats([float(f["env_steps"]) for f in firsts]),
                fmt_stats([experience_before_s(f) for f in firsts], 1),
                fmt_stats([float(f["wall_s"]) for f in firsts if f.get("wall_s") is not None], 0),
                fmt_stats([float(r.get("longest_training_flight") or 0) for r in others]),
                "– (no evaluation flights)"
                if best is None
                else f"{fmt_pm(best['return_mean'], best['return_std'])} ({best['n_flights']} flights)",
            ]
        )
    return _table(header, rows)


# --- PILCO per MDP ------------------------------------------------------------------------------
def _pilco_cell(record: Mapping[str, Any] | None) -> str:
    if record is None:
        return NOT_RUN
    summary = pilco_summary(record)
    first = summary.get("first_full_flight")
    if not first:
        return f"none in {summary.get('flights')} (longest {fmt_num(summary.get('longest_flight'))})"
    return (
        f"{first['flights_to']} / {fmt_num(first['experience_before_s'], 1)} / "
        f"{fmt_num(first['best_return_then_5_more'], 1)}"
    )


def pilco_mdp_table(group: Group, seeds: Sequence[int], mdps: Sequence[int]) -> list[str]:
    """One row per MDP: per seed "flights to the first 6000-step flight / experience before it (s) / best
    full-flight return, it and the trials after it", and the medians over the seeds that flew."""
    by_run = {(int(r["mdp"]), int(r["seed"])): r for r in group.records}
    header = [
        "MDP",
        *[f"seed {s}" for s in seeds],
        "flew",
        "flights to it (median)",
        "experience before it (s, median)",
        "best return (over the seeds)",
    ]
    rows = []
    for mdp in mdps:
        cells = [by_run.get((mdp, s)) for s in seeds]
        run = [r for r in cells if r is not None]
        firsts = [
            pilco_summary(r)["first_full_flight"] for r in run if pilco_summary(r).get("first_full_flight")
        ]
        best = max((float(f["best_return_then_5_more"]) for f in firsts), default=None)
        rows.append(
            [
                str(mdp),
                *[_pilco_cell(r) for r in cells],
                f"{len(firsts)}/{len(run)}" if run else NOT_RUN,
                fmt_stats([float(f["flights_to"]) for f in firsts]) if firsts else "–",
                fmt_stats([float(f["experience_before_s"]) for f in firsts], 1) if firsts else "–",
                fmt_num(best, 1),
            ]
        )
    return _table(header, rows)


def pilco_totals(group: Group, target_flights: int = 10) -> list[str]:
    """The figures over all the runs of the row (one record per run)."""
    if not group.records:
        return [f"PILCO's defaults: {NOT_RUN}."]
    summaries = [pilco_summary(r) for r in group.records]
    firsts = [s["first_full_flight"] for s in summaries if s.get("first_full_flight")]
    limits = sorted({int((r.get("spec") or {}).get("max_trials") or 0) for r in group.records})
    within = [f for f in firsts if int(f["flights_to"]) <= target_flights]
    steps = [float(f["env_steps"]) for f in (first_full(r) for r in group.records) if f is not None]
    n = len(group.records)
    return [
        f"- Runs with a {FLIGHT_STEPS}-step flight: **{len(firsts)}/{n}** within the runs' limit of "
        f"{', '.join(map(str, limits))} trials; {len(within)}/{n} within {target_flights} trials "
        f"(the report: ≤ {target_flights}).",
        f"- Flights (trials) to it: median {fmt_stats([float(f['flights_to']) for f in firsts])}; "
        f"experience before it: median {fmt_stats([float(f['experience_before_s']) for f in firsts], 1)} s; "
        f"env steps up to and including it: median {fmt_stats(steps)}; wall time to it: median "
        f"{fmt_stats([float(f['wall_to_s']) for f in firsts])} s.",
        "- Policy optimisations to it: median "
        f"{fmt_stats([float(f['optimisations_to']) for f in firsts])}; trials flown after it: "
        f"{fmt_stats([float(len(f.get('full_flights_after') or [])) for f in firsts])}.",
    ]


def repeats_text(group: Group) -> list[str]:
    """The repeats of a run: which record counts, which do not, and whether their flights are the same."""
    lines = []
    by_id = {str(r["run_id"]): r for r in group.records}
    for run_id, others in sorted(group.repeats.items()):
        kept = by_id[run_id]
        lengths = [f["length"] for f in (kept.get("pilco") or {}).get("flight_log", [])]
        for other in others:
            same = [f["length"] for f in (other.get("pilco") or {}).get("flight_log", [])] == lengths
            lines.append(
                f"- {run_label(kept)} has {1 + len(others)} records: {record_file(kept)} "
                f"({_short(kept['git'].get('commit'))}) counts; {record_file(other)} "
                f"({_short(other['git'].get('commit'))}) is a repeat "
                + ("with the same flight lengths." if same else "with other flights.")
            )
    return lines


def pilco_runs_table(group: Group, machines: Machines) -> list[str]:
    """Every record of the row, repeats included: where and how it ran, and its first full flight."""
    header = [
        "run",
        "record",
        "commit",
        "machine",
        "load (start, end)",
        "n_threads; kernel workers",
        f"flights to {FLIGHT_STEPS} steps",
        "experience before (s)",
        "env steps to it",
        "wall to it (s): GP fits / policy opt. / flights",
        "return of that flight",
        "best full-flight return (trials after)",
        "flight lengths",
    ]
    repeat_ids = {str(r["run_id"]) for reps in group.repeats.values() for r in reps}
    records = sorted(
        [*group.records, *[r for reps in group.repeats.values() for r in reps]],
        key=lambda r: (int(r["mdp"]), int(r["seed"]), str(r["run_id"]) in repeat_ids),
    )
    rows = []
    for r in records:
        summary = pilco_summary(r)
        first = summary.get("first_full_flight")
        start, end = loads(r)
        lengths = ", ".join(str(int(f["length"])) for f in (r.get("pilco") or {}).get("flight_log", []))
        if first:
            phase = first["wall_by_phase_s"]
            cells = [
                str(first["flights_to"]),
                fmt_num(first["experience_before_s"], 1),
                fmt_num((first_full(r) or {}).get("env_steps")),
                f"{fmt_num(first['wall_to_s'])}: {phase['model_fit_s']:.0f} / {phase['policy_opt_s']:.0f} / "
                f"{phase['flight_s']:.0f}",
                fmt_num(first["return"], 1),
                f"{fmt_num(first['best_return_then_5_more'], 1)} "
                f"({len(first.get('full_flights_after') or [])})",
            ]
        else:
            cells = [f"none in {summary.get('flights')}", *["–"] * 5]
        name = run_label(r) + (" (repeat)" if str(r["run_id"]) in repeat_ids else "")
        rows.append(
            [
                name,
                record_file(r),
                _short((r.get("git") or {}).get("commit")),
                machines.name(r),
                f"{fmt_num(start, 1)}, {fmt_num(end, 1)}",
                threads_of(r),
                *cells,
                lengths,
            ]
        )
    return _table(header, rows)


# --- data efficiency ----------------------------------------------------------------------------
def _steps_to_full(records: Iterable[Mapping[str, Any]]) -> list[float]:
    return [float(f["env_steps"]) for f in (first_full(r) for r in records) if f is not None]


def _efficiency_row(group: Group, pilco: Group, text: list[str]) -> list[str]:
    """The table row of one SAC/PPO row against PILCO's runs on its MDPs; appends its sentence to ``text``."""
    if not group.records:
        text.append(f"- {group.name}: {NOT_RUN} ({_missing_text(group.missing)}).")
        return [group.name, "–", "0", NOT_RUN, "–", "–", "–"]
    mdps = sorted({int(r["mdp"]) for r in group.records})
    theirs = [r for r in pilco.records if int(r["mdp"]) in mdps]
    ours = _steps_to_full(theirs)
    hits = _steps_to_full(group.records)
    done = [float(r["total"]["env_steps"]) for r in group.records if first_full(r) is None]
    row = [
        group.name,
        fmt_ints(mdps),
        str(len(group.records)),
        _flew_text(group),
        fmt_stats(hits),
        fmt_stats(done),
    ]
    if not ours:
        text.append(
            f"- {group.name}: PILCO's defaults flew no {FLIGHT_STEPS}-step flight on MDP {fmt_ints(mdps)} "
            f"({len(theirs)} runs), so there is no ratio."
        )
        return [*row, "–"]
    median = float(statistics.median(ours))
    pilco_text = (
        f"PILCO's defaults needed a median of {fmt_num(median)} env steps on MDP {fmt_ints(mdps)}, the "
        f"flight itself included ({len(ours)}/{len(theirs)} runs flew)"
    )
    if not hits:
        longest = max(int(r.get("longest_training_flight") or 0) for r in group.records)
        bound = min(done) / median
        text.append(
            f"- No {group.name} run flew {FLIGHT_STEPS} steps: {len(group.records)} run(s) of "
            f"{fmt_stats(done)} env steps, the longest training flight {fmt_num(longest)} steps. "
            f"{pilco_text}: the ratio is above **{bound:.0f}×** (their fewest env steps over PILCO's median, "
            "a lower bound)."
        )
        return [*row, f"> {bound:.0f}× (lower bound)"]
    factor = float(statistics.median(hits)) / median
    ratio = f"{factor:.1f}×" + ("" if not done else f" (the {len(hits)} runs that flew)")
    text.append(
        f"- {group.name}: {len(hits)}/{len(group.records)} runs flew {FLIGHT_STEPS} steps, after a median of "
        f"{fmt_num(float(statistics.median(hits)))} env steps. {pilco_text}: a ratio of **{ratio}**."
        + ("" if not done else f" The other {len(done)} flew none in {fmt_stats(done)} env steps.")
    )
    return [*row, ratio]


def efficiency(selection: Selection) -> tuple[list[str], list[str]]:
    """Env steps to the first 6000-step flight: PILCO's defaults against each SAC/PPO row, on the MDPs both
    ran. Returns the table and one sentence per SAC/PPO row.

    When every run of a row flew, the ratio is its median over PILCO's; when none did, the row's fewest env
    steps over PILCO's median is a lower bound (each run would have needed more than it took); when some
    did, the ratio is over those runs only, and the sentence says so.
    """
    pilco = selection.group(selection.configuration.name)
    rl = [g for g in selection.groups if g.family in ("sac", "ppo")]
    header = [
        "learner",
        "MDPs",
        "runs",
        f"flew {FLIGHT_STEPS} steps",
        "env steps to the first one (incl. it)",
        "env steps done by the runs without one",
        "ratio to PILCO's median",
    ]
    rows: list[list[str]] = []
    text: list[str] = []
    if pilco is None or not pilco.records:
        return [], [f"PILCO's defaults: {NOT_RUN}, so there is no ratio."]
    all_steps = _steps_to_full(pilco.records)
    rows.append(
        [
            pilco.name,
            fmt_ints(int(r["mdp"]) for r in pilco.records),
            str(len(pilco.records)),
            _flew_text(pilco),
            fmt_stats(all_steps),
            fmt_stats([float(r["total"]["env_steps"]) for r in pilco.records if first_full(r) is None]),
            "–",
        ]
    )
    mdp_sets = [sorted({int(r["mdp"]) for r in g.records}) for g in rl if g.records]
    for mdps in {tuple(m): m for m in mdp_sets}.values():
        theirs = [r for r in pilco.records if int(r["mdp"]) in mdps]
        if len(theirs) == len(pilco.records):
            continue
        rows.append(
            [
                f"{pilco.name}, the same MDPs",
                fmt_ints(mdps),
                str(len(theirs)),
                f"{len(_steps_to_full(theirs))}/{len(theirs)}",
                fmt_stats(_steps_to_full(theirs)),
                fmt_stats([float(r["total"]["env_steps"]) for r in theirs if first_full(r) is None]),
                "1",
            ]
        )
    for group in rl:
        rows.append(_efficiency_row(group, pilco, text))
    return _table(header, rows), text


# --- the report's tables ------------------------------------------------------------------------
def max_return_cell(group: Group) -> str:
    """Table 2's "max. return": PILCO's best single 6000-step training flight over the runs; for the others,
    the best evaluation (mean ± std over its flights)."""
    if not group.records:
        return NOT_RUN
    if group.family == "pilco":
        best = [(b, r) for r in group.records if (b := best_after(r)) is not None]
        if not best:
            return f"no {FLIGHT_STEPS}-step flight in {len(group.records)} runs"
        value, record = max(best, key=lambda x: x[0])
        task, seed = run_of(record)
        return (
            f"{fmt_num(value, 1)} (one {FLIGHT_STEPS}-step training flight, {task} seed {seed}; "
            f"best of {len(best)} runs)"
        )
    evals = [r["best_eval"] for r in group.records if r.get("best_eval")]
    if not evals:
        return "– (no evaluation flights)"
    best_eval = max(evals, key=lambda e: e["return_mean"])
    full = best_eval.get("survival") == 1.0
    return (
        f"{fmt_pm(best_eval['return_mean'], best_eval['return_std'])} (best evaluation, "
        f"{best_eval['n_flights']} flights"
        + (
            ""
            if full
            else f", mean flight {fmt_num(best_eval.get('flight_time_mean_s'), 1)} s, none of 600 s"
        )
        + ")"
    )


def trials_cell(group: Group) -> str:
    """Training trials to the first 6000-step flight: median (min–max) over the runs that flew it."""
    if not group.records:
        return NOT_RUN
    if group.family == "weak":
        return "0 (no training)"
    firsts = _firsts(group)
    if not firsts:
        return (
            f"no {FLIGHT_STEPS}-step flight in {len(group.records)} run(s) "
            f"(up to {fmt_num(max(trials_of(r) for r in group.records))} trials)"
        )
    text = f"{fmt_stats([float(trials_to(f)) for f in firsts])} in {len(firsts)}/{len(group.records)} runs"
    others = [r for r in group.records if first_full(r) is None]
    if others:
        text += f"; none in {fmt_ints(trials_of(r) for r in others)} for the other {len(others)}"
    return text


def success_cell(group: Group) -> str:
    """Table 3's success rate: training MDPs with a 6000-step flight out of those run, per seed."""
    if not group.records:
        return NOT_RUN
    by_seed: dict[int, list[Record]] = defaultdict(list)
    for r in group.records:
        by_seed[int(r["seed"])].append(r)
    parts = [
        f"seed {seed}: {sum(first_full(r) is not None for r in rs)}/{len(rs)}"
        for seed, rs in sorted(by_seed.items())
    ]
    mdps = {int(r["mdp"]) for r in group.records}
    flown = {int(r["mdp"]) for r in group.records if first_full(r) is not None}
    return f"{'; '.join(parts)}; {len(flown)}/{len(mdps)} MDPs flown by some seed"


def _learners(selection: Selection) -> list[Group]:
    return [g for g in selection.groups if g.family != "weak"]


def table2(selection: Selection) -> list[str]:
    """Report Table 2 (max. return, training trials, prior knowledge) with a column per row of ours."""
    ours = selection.groups
    header = ["", *PUBLISHED_TABLE2, *[f"ours: {g.name}" for g in ours]]
    rows = [
        ["Max. return", *[v[0] for v in PUBLISHED_TABLE2.values()], *[max_return_cell(g) for g in ours]],
        ["Training trials", *[v[1] for v in PUBLISHED_TABLE2.values()], *[trials_cell(g) for g in ours]],
        [
            "Problem-specific prior knowledge",
            *[v[2] for v in PUBLISHED_TABLE2.values()],
            *[ALGOS[g.algo].prior_knowledge for g in ours],
        ],
    ]
    return _table(header, rows)


def table3(selection: Selection) -> list[str]:
    """Report Table 3 (success rate on the training MDPs, training trials)."""
    ours = _learners(selection)
    header = ["", *PUBLISHED_TABLE3, *[f"ours: {g.name}" for g in ours]]
    rows = [
        ["Success rate", *[v[0] for v in PUBLISHED_TABLE3.values()], *[success_cell(g) for g in ours]],
        ["Training trials", *[v[1] for v in PUBLISHED_TABLE3.values()], *[trials_cell(g) for g in ours]],
    ]
    return _table(header, rows)


def weak_table(group: Group | None) -> list[str]:
    """Our weak-baseline evaluation per MDP beside the reference of spec heli_competition §9.2."""
    header = ["MDP", "ours: return (mean ± std)", "flights", "survival", "reference (Java RNG, 30 episodes)"]
    ours = {int(r["mdp"]): r.get("final_eval") for r in (group.records if group else [])}
    rows = []
    for mdp, (ref_mean, ref_std) in WEAK_REFERENCE.items():
        final = ours.get(mdp)
        if not final:
            rows.append([str(mdp), NOT_RUN, "–", "–", fmt_pm(ref_mean, ref_std)])
            continue
        rows.append(
            [
                str(mdp),
                fmt_pm(final["return_mean"], final["return_std"]),
                str(final["n_flights"]),
                f"{final['survival']:.0%}",
                fmt_pm(ref_mean, ref_std),
            ]
        )
    return _table(header, rows)


def generalisation_text(result: Mapping[str, Any] | None, group: Group | None) -> list[str]:
    """The matrix of the row's policies (each flown on every MDP), or "not run" and the commands."""
    ids = set()
    if group is not None:
        ids = {str(r["run_id"]) for r in group.records} | {
            str(r["run_id"]) for reps in group.repeats.values() for r in reps
        }
    rows = [r for r in (result or {}).get("rows", []) if str(r["run_id"]) in ids]
    if not rows or result is None:
        found = (
            ""
            if result is None
            else f" (the matrix found holds {len(result.get('rows', []))} other policies)"
        )
        return [
            f"{NOT_RUN}: no saved model of PILCO's defaults{found}. The learning records of `pilco_learn.py` "
            "save no model; these commands learn the same runs again with their models saved and fly each "
            "policy on all ten MDPs:",
            "",
            "```bash",
            *GENERALISE_COMMANDS,
            "```",
        ]
    survived = [r["tasks_survived"] / len(r["cells"]) >= PUBLISHED_GENERALISATION for r in rows]
    header = ["policy", *[f"MDP {c['mdp']}" for c in rows[0]["cells"]], "tasks survived"]
    table_rows = [
        [
            str(r["run_id"]),
            *[f"{c['survival']:.0%}" for c in r["cells"]],
            f"{r['tasks_survived']}/{len(r['cells'])}",
        ]
        for r in rows
    ]
    return [
        f"{len(rows)} policies of PILCO's defaults, each flown {result['n_flights']} times on every MDP "
        f"({result['survival_rule']}). Policies surviving ≥ {PUBLISHED_GENERALISATION:.0%} of the tasks: "
        f"**{sum(survived)}/{len(rows)}** (the report, §4.2: {PUBLISHED_GENERALISATION:.0%} of its "
        "policies).",
        "",
        *_table(header, table_rows),
    ]


def other_runs_table(selection: Selection, machines: Machines) -> list[str]:
    """Every record of the weak, SAC and PPO rows."""
    header = [
        "run",
        "status; stopped by",
        "commit",
        "machine",
        "load (start, end)",
        "env steps",
        "episodes",
        "wall (s)",
        f"first {FLIGHT_STEPS}-step flight: trial / env steps",
        "longest training flight (steps)",
        "best evaluation (env steps)",
        "final evaluation; survival",
    ]
    rows = []
    for group in selection.groups:
        if group.family == "pilco":
            continue
        for r in group.records:
            first = first_full(r)
            best, final = r.get("best_eval"), r.get("final_eval")
            start, end = loads(r)
            rows.append(
                [
                    str(r["run_id"]),
                    f"{r['status']}; {r.get('stopped_because') or '–'}",
                    _short((r.get("git") or {}).get("commit")),
                    machines.name(r),
                    f"{fmt_num(start, 1)}, {fmt_num(end, 1)}",
                    fmt_num(r["total"]["env_steps"]),
                    fmt_num(r["total"].get("episodes")),
                    fmt_num(r["total"].get("wall_s"), 0),
                    "none"
                    if first is None
                    else f"{fmt_num(trials_to(first))} / {fmt_num(first['env_steps'])}",
                    fmt_num(r.get("longest_training_flight")),
                    "–"
                    if not best
                    else f"{fmt_pm(best['return_mean'], best['return_std'])} ({fmt_num(best['env_steps'])})",
                    "–"
                    if not final
                    else f"{fmt_pm(final['return_mean'], final['return_std'])}; {final['survival']:.0%}",
                ]
            )
    return _table(header, rows) if rows else [f"No weak, SAC or PPO record: {NOT_RUN}."]


def history_table(selection: Selection) -> list[str]:
    """The PILCO records of other configurations: one row per (label, overrides, stop rule, commit)."""
    groups: dict[tuple[str, str, str, str], list[Record]] = defaultdict(list)
    for r in selection.history:
        spec = r.get("spec") or {}
        key = (
            str(r.get("label")),
            json.dumps(overrides_of(r, ("policy",)), sort_keys=True),
            f"≤ {spec.get('max_trials')} without, {spec.get('extra_trials')} after",
            _short((r.get("git") or {}).get("commit")),
        )
        groups[key].append(r)
    header = [
        "label",
        "overrides",
        "stop rule (trials)",
        "commit",
        "not the current defaults because",
        "runs (MDPs; seeds)",
        "flew within its limit",
        "flights to it",
        "experience before it (s)",
        "records",
    ]
    rows = []
    for (label, overrides, rule, commit), records in sorted(
        groups.items(), key=lambda kv: (kv[0][0], kv[0][3])
    ):
        firsts = [
            pilco_summary(r)["first_full_flight"]
            for r in records
            if pilco_summary(r).get("first_full_flight")
        ]
        why = "; ".join(selection.configuration.mismatches(records[0], selection.descends)) or "–"
        rows.append(
            [
                label,
                f"`{overrides}`",
                rule,
                commit,
                why,
                f"{len(records)} ({mdps_seeds(records)})",
                f"{len(firsts)}/{len(records)}",
                fmt_stats([float(f["flights_to"]) for f in firsts]),
                fmt_stats([float(f["experience_before_s"]) for f in firsts], 1),
                ", ".join(sorted({record_file(r).removesuffix(" (v1)") for r in records})),
            ]
        )
    return _table(header, rows) if rows else ["No PILCO records of other configurations."]


def todo_commands(selection: Selection) -> list[str]:
    """The commands that make the planned runs without a record."""
    lines = []
    config = selection.configuration
    for group in selection.groups:
        by_mdp: dict[int, list[int]] = defaultdict(list)
        for mdp, seed in group.missing:
            by_mdp[mdp].append(seed)
        by_seeds: dict[tuple[int, ...], list[int]] = defaultdict(list)
        for mdp, mdp_seeds in by_mdp.items():
            by_seeds[tuple(sorted(mdp_seeds))].append(mdp)
        for seeds, mdps in by_seeds.items():
            mdp_arg = "all" if len(mdps) == 10 else " ".join(map(str, sorted(mdps)))
            seed_arg = " ".join(map(str, seeds))
            if group.name == config.name:
                lines.append(
                    f"OMP_NUM_THREADS=1 .venv/bin/python benchmarks/pilco_learn.py --mdps {mdp_arg} "
                    f"--seeds {seed_arg} --label defaults_1thread --set n_threads=1 --max-flights "
                    f"{config.max_trials} --extra-trials {config.extra_trials} --out {PILCO_OUT}"
                )
                continue
            budget = (
                "" if group.family == "weak" else f" --budget {group.algo}={ALGOS[group.algo].default_budget}"
            )
            seeds_opt = "" if group.family == "weak" else f" --seeds {seed_arg}"
            lines.append(
                f"OMP_NUM_THREADS=1 .venv/bin/python benchmarks/heli_suite.py run --algos {group.algo} "
                f"--mdps {mdp_arg}{seeds_opt}{budget} --skip-existing --out {SUITE_OUT}"
            )
    return lines


# --- figures and the whole page -----------------------------------------------------------------
def copy_images(plot_paths: Sequence[Path], images_dir: Path) -> list[str]:
    """Copy the figures into ``images_dir`` (prefixed), remove the prefixed figures of earlier reports that
    this one no longer has, and return the names."""
    images_dir.mkdir(parents=True, exist_ok=True)
    names = []
    for path in plot_paths:
        name = IMAGE_PREFIX + Path(path).name
        shutil.copyfile(path, images_dir / name)
        names.append(name)
    for stale in images_dir.glob(f"{IMAGE_PREFIX}*.png"):
        if stale.name not in names:
            stale.unlink()
    return names


PROTOCOL = [
    f"- A *full flight* is a training episode of {FLIGHT_STEPS} control steps (600 s at 0.1 s a step) "
    "without a crash; experience = env steps × 0.1 s. *Trials*: PILCO's flights of a learned policy (its "
    "random initial episodes are not trials); SAC/PPO's training episodes.",
    '- PILCO\'s records are `benchmarks/pilco_learn.py` runs: PILCO("MlpPolicy") with the library defaults, '
    "stopped at the first full flight (or after 15 trials without one); they fly no evaluation flights, so "
    "their returns are those of their training flights.",
    "- SAC/PPO: `benchmarks/heli_suite.py run` with the settings of `benchmarks/suite/config.py` (SB3 "
    "defaults; *tuned* = sb3_contract §8.3/§9.3), evaluated every K env steps with the deterministic policy, "
    "fresh envs and seeds 1,000,000 + 1000·seed + i; *best* = the best checkpoint, mean ± std over its "
    "flights. The effective settings are in each record under `settings`.",
    "- Wall times depend on the machine's load (recorded per run); compare them only within a row.",
]


def render_results(
    selection: Selection,
    *,
    sources: Sequence[str],
    image_names: Sequence[str] = (),
    images_rel: str = "images",
    generalisation: Mapping[str, Any] | None = None,
) -> str:
    """The whole ``docs/results.md`` text, from the records of ``selection`` only."""
    machines = Machines(
        [r for g in selection.groups for r in [*g.records, *[x for reps in g.repeats.values() for x in reps]]]
    )
    pilco = selection.group(selection.configuration.name)
    pilco_plan = PLAN.get(selection.configuration.name, ((), ()))
    mdps = sorted({*pilco_plan[0], *(int(r["mdp"]) for r in (pilco.records if pilco else []))})
    seeds = sorted({*pilco_plan[1], *(int(r["seed"]) for r in (pilco.records if pilco else []))})
    eff_table, eff_text = efficiency(selection)
    todo = todo_commands(selection)
    read = sum(len(g.records) + sum(map(len, g.repeats.values())) for g in selection.groups)
    lines = [
        "# Benchmark results: PILCO vs SAC vs PPO vs the weak baseline on `HeliCompetition-v0`",
        "",
        "Generated by `benchmarks/heli_suite.py report` from "
        + ", ".join(f"`{s}`" for s in sources)
        + "; do not edit by hand. Every figure of ours below is computed from those run records (the "
        f'published ones are {CITATION}); a planned run without a record reads "{NOT_RUN}".',
        "",
        "## Records",
        "",
        f"- {read} records in the rows below, {len(selection.history)} PILCO records of other configurations "
        f"(*History*, at the end), {len(selection.other)} records of no row (other labels, errors, partial "
        "PILCO runs).",
        f"- *{selection.configuration.name}*: {selection.configuration.describe()}. One record counts per "
        "(task, seed): the earliest; the others are listed as repeats.",
        "- The weak baseline, SAC and PPO: their unlabelled records (the suite's protocol).",
        "",
        "## Setup",
        "",
        *PROTOCOL,
        "",
        *setup_table(selection, machines),
        "",
        "Machines (as the records name them):",
        "",
        *machines.table(),
        "",
        "## Per algorithm",
        "",
        *algo_table(selection),
        "",
        "Cells: median (min–max) over the runs that flew a full flight, unless named otherwise.",
        "",
        f"## PILCO's defaults per MDP (seeds {fmt_ints(seeds)})",
        "",
        f"Each cell: flights (trials) to the first {FLIGHT_STEPS}-step flight / experience before it (s) / "
        "the best return of a full flight, it and the trials after it; or the longest flight of a run "
        "without one.",
        "",
        *(pilco_mdp_table(pilco, seeds, mdps) if pilco else [NOT_RUN]),
        "",
        *(pilco_totals(pilco) if pilco else []),
        *(["", *repeats_text(pilco)] if pilco and pilco.repeats else []),
        "",
        f"## Data efficiency: env steps to the first {FLIGHT_STEPS}-step flight",
        "",
        *eff_table,
        "",
        *eff_text,
        "",
        "## Report Table 2 (Koppejan–Whiteson vs modified PILCO) with ours",
        "",
        *table2(selection),
        "",
        f"Published: {CITATION}, Table 2 (max. return: the total reward of the single best policy in a "
        f"{FLIGHT_STEPS}-step flight on the task it was trained on). Ours: PILCO's best single training "
        "flight of the runs; SAC/PPO/weak: the best evaluation, mean ± std over its flights. Training "
        "trials: up to and including the first full flight.",
        "",
        "## Report Table 3 (KBSF vs modified PILCO) with ours",
        "",
        *table3(selection),
        "",
        f"Published: {CITATION}, Table 3 (success rate on the competition's 10 training tasks). Ours: the "
        f"training MDPs on which a run flew a {FLIGHT_STEPS}-step flight, out of those run, per seed.",
        "",
        "## Generalisation (report §4.2): each policy flown on all ten MDPs",
        "",
        *generalisation_text(generalisation, pilco),
        "",
        "## Weak baseline per MDP",
        "",
        *weak_table(selection.group("weak")),
        "",
    ]
    if image_names:
        lines += ["## Figures", ""]
        for name in image_names:
            lines += [f"![{name}]({images_rel}/{name})", ""]
    lines += [
        "## Every record of PILCO's defaults",
        "",
        *(pilco_runs_table(pilco, machines) if pilco and pilco.records else [NOT_RUN]),
        "",
        "## Every weak, SAC and PPO record",
        "",
        *other_runs_table(selection, machines),
        "",
    ]
    if todo:
        lines += [
            "## Runs still to make",
            "",
            f'The planned runs marked "{NOT_RUN}" above; their records land in `{SUITE_OUT}/runs/` '
            f"(PILCO's in `{PILCO_OUT}/runs/`), which the report reads:",
            "",
            "```bash",
            *todo,
            "```",
            "",
        ]
    lines += [
        "## History: PILCO records of other configurations",
        "",
        "Not the current defaults; from their records, for reference.",
        "",
        *history_table(selection),
        "",
    ]
    return "\n".join(lines)

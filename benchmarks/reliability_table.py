"""The reliability tables of ``docs/reliability.md`` (issue 22), from the stress and memory records only.

Usage::

    python benchmarks/reliability_table.py --stress benchmarks/results/stress/stress_pilco.json \
        --memory benchmarks/results/memory/defaults_mdp0_seed0.json --update-doc docs/reliability.md

``--stress`` takes a ``stress_pilco.py`` record file (schema ``stress_pilco/v1``) and writes the block
``<!-- stress-table -->``: per setting label the runs, how many completed with a finite J that did not get
worse, the numerical repairs (backed-off line-search points, restarts, Adam fallbacks of a GP fit) and the
repairs that no warning reported; then the causes of the repairs, as the warnings name them, and the
commits, load averages and CPU steal of the runs. ``--memory`` takes a ``memory_run.py`` record (schema
``memory_run/v1``) and writes the block ``<!-- memory-table -->``: the RSS against the 1.5x target and the
seconds per trial once the horizon stops growing. Without ``--update-doc`` the blocks are printed.
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import sys
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.pilco_learn_table import update_doc  # noqa: E402

STRESS_SCHEMA = "stress_pilco/v1"
MEMORY_SCHEMA = "memory_run/v1"
STRESS_BLOCK, MEMORY_BLOCK = "stress-table", "memory-table"
STRESS_HEADER = (
    "| settings | runs | completed | finite J | J not worse | with backed-off points | restarts | "
    "with a GP fallback | unwarned repairs | median wall s |"
)
#: ``policy optimisation: k of n evaluations of J failed (3x Cause; 1x Other); ...`` and ``output a: the
#: hyperparameter search stopped at a failed evaluation (1x Cause); ...`` (``sb3_pilco.pilco.optimise``,
#: ``sb3_pilco.models.training``): the counted causes inside the first parentheses.
_CAUSES = {
    "line search": re.compile(r"evaluations of J failed \((?P<causes>.*?)\); each was"),
    "GP fit": re.compile(r"hyperparameter search stopped at a failed evaluation \((?P<causes>.*?)\); Adam"),
}
_COUNTED = re.compile(r"(?:^|; )(?P<count>\d+)x (?P<cause>.*?)(?=; \d+x |$)")


def read(path: Path, schema: str) -> dict[str, Any]:
    """The record file at ``path``; a :class:`ValueError` names another schema."""
    doc = json.loads(path.read_text())
    if doc.get("schema") != schema:
        raise ValueError(f"{path}: schema {doc.get('schema')!r}, expected {schema!r}")
    return doc


def repair_causes(records: Iterable[Mapping[str, Any]]) -> Counter[tuple[str, str]]:
    """``(where, cause) -> count`` over the warnings of ``records`` (where: line search or GP fit)."""
    causes: Counter[tuple[str, str]] = Counter()
    for record in records:
        for warning in record["warnings"]:
            for where, pattern in _CAUSES.items():
                match = pattern.search(warning["message"])
                if match is None:
                    continue
                for item in _COUNTED.finditer(match["causes"]):
                    causes[where, item["cause"]] += int(item["count"])
    return causes


def _fallbacks(record: Mapping[str, Any]) -> float:
    log = record.get("fit_log", {})
    return float(log.get("train/gp_n_fallback", 0.0)) + float(log.get("train/reward_gp_fallback", 0.0))


def stress_rows(runs: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """The table: one row per settings label (``defaults`` first), then all runs."""
    by_label: dict[str, list[Mapping[str, Any]]] = {}
    for record in runs.values():
        by_label.setdefault(record["spec"]["label"], []).append(record)
    order = sorted(by_label, key=lambda label: (label != "defaults", label))
    groups = [(label, by_label[label]) for label in order] + [("**all**", list(runs.values()))]
    rule = "|" + "---|" * (STRESS_HEADER.count("|") - 1)
    rows = [STRESS_HEADER, rule]
    for label, records in groups:
        rows.append(
            f"| {label} | {len(records)} | {sum(bool(r['completed']) for r in records)} | "
            f"{sum(bool(r['finite']) for r in records)} | {sum(bool(r['not_worse']) for r in records)} | "
            f"{sum(r.get('failed_evaluations', 0) > 0 for r in records)} | "
            f"{sum(int(r.get('restarts', 0)) for r in records)} | "
            f"{sum(_fallbacks(r) > 0 for r in records)} | {sum(bool(r['unwarned']) for r in records)} | "
            f"{statistics.median(r['wall_s'] for r in records):.0f} |"
        )
    return rows


def _fmt(value: float | None, spec: str, scale: float = 1.0) -> str:
    """``value * scale`` formatted with ``spec``, or "–" for a missing value."""
    return "–" if value is None else format(scale * value, spec)


def _span(values: Sequence[float], spec: str) -> str:
    return f"{min(values):{spec}}–{max(values):{spec}}" if values else "–"


def stress_block(doc: Mapping[str, Any]) -> str:
    """The Markdown of the stress block: the table, the causes, the failures, the provenance."""
    runs = doc["runs"]
    if not runs:
        raise ValueError("the stress record holds no runs")
    plan = doc.get("plan", {})
    lines = [
        f"{len(runs)} of the plan's {plan.get('runs', '?')} runs (seed0 {plan.get('seed0', '?')}) are "
        "recorded.",
        "",
        *stress_rows(runs),
        "",
    ]
    causes = repair_causes(runs.values())
    if causes:
        lines.append("Causes of the repairs, as the warnings name them (count over all runs):")
        lines.append("")
        for (where, cause), count in sorted(causes.items(), key=lambda item: (-item[1], item[0])):
            lines.append(f"- {where}, {count}×: `{cause}`")
        lines.append("")
    failed = [r for r in runs.values() if not (r["completed"] and r["finite"] and r["not_worse"])]
    for r in failed:
        spec, error = r["spec"], r["error"]
        why = "J got worse" if error is None else f"{error['type']} in {error['phase']}: {error['message']}"
        lines.append(
            f"- **missed**: run {spec['index']} ({spec['label']}, {spec['task']}, N {spec['N']}, "
            f"H {spec['H']}): {why}"
        )
    if failed:
        lines.append("")
    commits = sorted({r["commit"][:7] for r in runs.values()})
    loads = [x for r in runs.values() for x in (r["load_avg_before"][0], r["load_avg_after"][0])]
    steal = [100.0 * r["cpu_steal"] for r in runs.values() if r.get("cpu_steal") is not None]
    threads = sorted({str(r.get("torch_threads")) for r in runs.values()})
    hours = sum(r["wall_s"] for r in runs.values()) / 3600
    lines.append(
        f"Commit {', '.join(commits)}; torch threads {', '.join(threads)}; 1-minute load "
        f"{_span(loads, '.1f')}; CPU steal {_span(steal, '.2f')} %; {hours:.1f} h of runs."
    )
    return "\n".join(lines)


def _seconds(spread: Mapping[str, Any] | None) -> str:
    """A :func:`memory_run.spread` of seconds per trial in words."""
    if not spread:
        return "not reached"
    return (
        f"median {spread['median']:.0f} s (min {spread['min']:.0f}, max {spread['max']:.0f}; last / "
        f"first {_fmt(spread['last_over_first'], '.2f')}) over {spread['n']} trials"
    )


def _per_evaluation(doc: Mapping[str, Any]) -> str:
    """Seconds per evaluation of J + ∇J (``policy_opt_s / policy_opt_evals``) at the plateau's first and
    last optimised trials, with the data set's size: how the cost of one evaluation grows with N."""
    plateau = doc["summary"].get("plateau_trial")
    flights = [
        f
        for f in doc.get("flight_log", [])
        if plateau is not None and f["trial"] >= plateau and f["rerun"] == 0 and f["policy_opt_evals"] > 0
    ]
    if not flights:
        return "–"
    ends = (flights[0], flights[-1])
    first, last = (
        f"{f['policy_opt_s'] / f['policy_opt_evals']:.1f} s at N = {int(f['dataset_size'])} "
        f"(trial {int(f['trial'])})"
        for f in ends
    )
    return f"{first} → {last}"


def memory_block(doc: Mapping[str, Any]) -> str:
    """The Markdown of the memory block: RSS against the target, seconds per trial after the plateau."""
    s = doc["summary"]
    met = s.get("rss_target_met")
    verdict = "not known yet" if met is None else ("met" if met else "**not met**")
    before, after = doc.get("load_avg_before") or [None], doc.get("load_avg_after") or [None]
    return "\n".join(
        [
            "| figure | value |",
            "|---|---|",
            f"| trials recorded | {s['trials']} ({doc.get('status', '?')}) |",
            f"| RSS after trial {s['reference_trial']} | {_fmt(s.get('rss_reference_mb'), '.0f')} MiB |",
            f"| RSS after trial {s.get('last_trial')} | {_fmt(s.get('rss_last_mb'), '.0f')} MiB |",
            f"| ratio (target ≤ {s['target_ratio']}) | {_fmt(s.get('rss_ratio'), '.3f')}: {verdict} |",
            f"| horizon at its cap ({s['max_horizon']}) from trial | {s.get('plateau_trial') or '–'} |",
            f"| policy optimisation per trial from then on | {_seconds(s.get('policy_opt_s'))} |",
            f"| model fit per trial from then on | {_seconds(s.get('model_fit_s'))} |",
            f"| seconds per evaluation of J + ∇J from then on | {_per_evaluation(doc)} |",
            "",
            f"Commit {doc.get('commit', '?')[:7]}; settings {json.dumps(doc.get('settings', {}))}; "
            f"1-minute load {_fmt(before[0], '.1f')} before, {_fmt(after[0], '.1f')} after; CPU steal "
            f"{_fmt(doc.get('cpu_steal'), '.2f', 100.0)} %; {_fmt(doc.get('wall_s'), '.0f')} s in all.",
        ]
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--stress", type=Path, help="a stress_pilco.py record file")
    parser.add_argument("--memory", type=Path, help="a memory_run.py record")
    parser.add_argument("--update-doc", type=Path, help="write the blocks into this Markdown file")
    args = parser.parse_args(argv)
    if args.stress is None and args.memory is None:
        parser.error("give --stress, --memory or both")
    blocks = []
    if args.stress is not None:
        blocks.append((STRESS_BLOCK, stress_block(read(args.stress, STRESS_SCHEMA))))
    if args.memory is not None:
        blocks.append((MEMORY_BLOCK, memory_block(read(args.memory, MEMORY_SCHEMA))))
    for name, text in blocks:
        if args.update_doc is None:
            print(text + "\n")
        else:
            update_doc(args.update_doc, text, block=name)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

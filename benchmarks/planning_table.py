"""Markdown tables from the records of ``benchmarks/planning.py``.

Usage::

    python benchmarks/planning_table.py benchmarks/results/planning/*.json

Up to three tables: the cost of one evaluation (forming the problem, J, J + ∇J, the kernel benchmark's case
of the same size and their ratio, and the profile split); the optimisations (evaluations, J at the start and
at the end, and the evaluations the run needed to reach 90 % and 99 % of its improvement); and, for records
of ``--variant`` runs, each variant against the first one (``--reference`` names another): its evaluations
to the reference's final J, and its wall time as a ratio to the reference's in the same round.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np


def running_best(values: list[float]) -> np.ndarray:
    """``(n,)`` the lowest J seen up to each evaluation."""
    return np.minimum.accumulate(np.asarray(values, dtype=np.float64))


def evaluations_to(values: list[float], target: float) -> int | None:
    """1-based index of the first evaluation whose running best is ≤ ``target`` (None if never)."""
    reached = np.nonzero(running_best(values) <= target)[0]
    return int(reached[0]) + 1 if reached.size else None


def evaluations_to_share(values: list[float], share: float) -> int | None:
    """Evaluations until ``share`` (e.g. 0.9) of the whole improvement ``J_0 − min J`` was made."""
    first, best = values[0], min(values)
    return evaluations_to(values, first - share * (first - best))


def cost_table(records: list[dict[str, Any]]) -> str:
    lines = [
        "| trial | N | M | H | threads | set-up [s] | J [s] | J+∇J [s] | kernel J+∇J [s] | loop / kernel "
        "| controller / dynamics / cost / backward [s] | OMP_WAIT_POLICY | load | steal |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---|---:|---:|",
    ]
    for r in records:
        p = r["profile_s"]
        split = " / ".join(
            f"{p[k]:.2f}" for k in ("controller", "dynamics_moment_matching", "reward_cost", "backward")
        )
        lines.append(
            f"| {r['trial']} | {r['N']} | {r['sparse_M'] or ''} | {r['H']} | {r['threads']} "
            f"| {r['setup_s']:.3f} | {r['J_s']:.2f} | {r['J_grad_s']:.2f} | {r['kernel_J_grad_s']:.2f} "
            f"| {r['loop_over_kernel']:.2f} | {split} | {r.get('omp_wait_policy') or 'unset'} "
            f"| {r['load_avg_1m_before']:.2f} "
            f"| {100 * (r['cpu_steal'] or 0):.1f} % |"
        )
    return "\n".join(lines)


def optimisation_table(records: list[dict[str, Any]]) -> str:
    lines = [
        "| trial | H | threads | start | evaluations | J first | J best | to 90 % | to 99 % | wall [s] "
        "| s / evaluation |",
        "|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in records:
        for start, o in sorted(r.get("optimisations", {}).items(), key=lambda kv: kv[0] != "warm"):
            values = o["values"]
            lines.append(
                f"| {r['trial']} | {r['H']} | {r['threads']} | {start} | {o['evaluations']} "
                f"| {o['initial_J']:.2f} | {o['best_J']:.2f} | {evaluations_to_share(values, 0.9)} "
                f"| {evaluations_to_share(values, 0.99)} | {o['seconds']:.0f} "
                f"| {o['seconds'] / max(o['evaluations'], 1):.2f} |"
            )
    return "\n".join(lines)


def variants_table(records: list[dict[str, Any]], reference: str | None = None) -> str:
    """Per variant of each record (medians over its rounds): J, evaluations, and the ratios to ``reference``.

    ``to reference J`` counts the evaluations until the variant's best J is at or below the reference's final
    (best) J of the same round; ``wall / reference`` divides the wall times of the same round, so both ran on
    the same inputs under the same load.
    """
    lines = [
        "| trial | H | variant | settings | rounds | evaluations | J best | to reference J | wall [s] "
        "| wall / reference | steal |",
        "|---:|---:|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in records:
        variants = r.get("variants") or {}
        if not variants:
            continue
        ref_name = reference if reference is not None else next(iter(variants))
        ref_runs = variants[ref_name]
        for name, runs in variants.items():
            to_ref = [
                evaluations_to(o["values"], ref["best_J"]) for o, ref in zip(runs, ref_runs, strict=True)
            ]
            ratios = [o["seconds"] / ref["seconds"] for o, ref in zip(runs, ref_runs, strict=True)]
            reached = [n for n in to_ref if n is not None]
            to_ref_text = (
                f"{int(np.median(reached))}"
                if len(reached) == len(to_ref)
                else f"not reached in {len(to_ref) - len(reached)} of {len(to_ref)}"
            )
            settings = json.dumps(runs[0]["settings"], sort_keys=True)
            lines.append(
                f"| {r['trial']} | {r['H']} | {name} | `{settings}` | {len(runs)} "
                f"| {np.median([o['evaluations'] for o in runs]):.0f} "
                f"| {np.median([o['best_J'] for o in runs]):.4f} | {to_ref_text} "
                f"| {np.median([o['seconds'] for o in runs]):.0f} | {np.median(ratios):.2f} "
                f"| {100 * (r['cpu_steal'] or 0):.1f} % |"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("files", type=Path, nargs="+")
    parser.add_argument("--reference", help="the variant the others are compared with (default: the first)")
    args = parser.parse_args(argv)
    records = [r for f in args.files for r in json.loads(f.read_text())]
    commits = sorted({r["commit"][:7] for r in records})
    print(f"Records: {', '.join(str(f) for f in args.files)} (commits {', '.join(commits)})\n")
    print(cost_table(records))
    if any(r.get("optimisations") for r in records):
        print()
        print(optimisation_table([r for r in records if r.get("optimisations")]))
    if any(r.get("variants") for r in records):
        print()
        print(variants_table(records, args.reference))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

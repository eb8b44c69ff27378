"""Replay stall rules on recorded optimisation traces: the evaluations each rule spends, and the J it keeps.

``benchmarks/planning.py`` records ``J`` at every evaluation of whole optimisations (``variants.*.values``).
A stall rule ``policy_opt_stall=(evals, rtol)`` only looks at those values, so the evaluation at which it
would have ended an optimisation, and the best ``J`` by then, follow from a trace that spent the whole
budget, without running the optimisation again (:func:`sb3_pilco.common.lbfgs.stall_point`). The rule
itself does not change the path before it fires, so the replay is exact for that optimisation; what a rule
does to a learning run (the next trials start elsewhere) needs ``benchmarks/pilco_learn.py``.

For each trace (a variant that spent its budget) and rule, the JSON holds the evaluations spent, the best
``J`` then, and whether that ``J`` is at least as low as the reference variant's best over its whole budget
(today's search, ``old``)::

    python benchmarks/stall_rules.py benchmarks/results/planning/precondition_t{3,5,7}.json \\
        --out benchmarks/results/planning/stall_rules.json
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.suite.records import clean_revision, read_json, write_json  # noqa: E402
from sb3_pilco.common.lbfgs import stall_point  # noqa: E402

SCHEMA = "stall_rules/v1"
#: the rules replayed unless ``--rules`` names others: (evals, rtol)
RULES = ((3, 1e-3), (5, 1e-3), (5, 3e-4), (5, 1e-4), (8, 1e-3), (10, 1e-3), (10, 3e-4))


def best_so_far(values: Sequence[float]) -> list[float]:
    """``(n,)`` running minimum of ``values`` (a non-finite value counts as +inf)."""
    out, best = [], math.inf
    for value in values:
        best = min(best, value if math.isfinite(value) else math.inf)
        out.append(best)
    return out


def replay(values: Sequence[float], reference: float, rules: Sequence[tuple[int, float]]) -> dict[str, Any]:
    """Each rule's stop on one trace of finite values, against the reference variant's best ``J``."""
    finite = [v for v in values if math.isfinite(v)]
    best = best_so_far(finite)
    reach = next((i + 1 for i, b in enumerate(best) if b <= reference), None)
    rows = []
    for evals, rtol in rules:
        stop = stall_point(finite, evals, rtol)
        rows.append(
            {
                "rule": [evals, rtol],
                "evaluations": stop,
                "best_J": best[stop - 1],
                "reaches_reference": best[stop - 1] <= reference,
            }
        )
    return {
        "evaluations": len(finite),
        "best_J": best[-1],
        "reference_J": reference,
        "evaluations_to_reference": reach,
        "rules": rows,
    }


def traces(record: dict[str, Any], reference: str) -> list[tuple[str, list[float], float]]:
    """``(variant, values, reference J)`` of every variant of a planning record that spent its budget."""
    variants = record["variants"]
    ref = min(v for v in variants[reference][0]["values"] if math.isfinite(v))
    return [
        (name, runs[0]["values"], ref)
        for name, runs in variants.items()
        if name != reference and not runs[0]["stalled"]
    ]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("records", nargs="+", type=Path, help="benchmarks/planning.py JSON files")
    parser.add_argument("--reference", default="old", help="the variant whose best J is the bar")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--allow-dirty", action="store_true")
    args = parser.parse_args(argv)
    revision = clean_revision(parser, args.allow_dirty)
    rows = []
    for path in args.records:
        for record in read_json(path):
            for variant, values, ref in traces(record, args.reference):
                rows.append(
                    {
                        "source": str(path),
                        "source_commit": record["commit"],
                        "trial": record["trial"],
                        "H": record["H"],
                        "variant": variant,
                        "settings": record["variants"][variant][0]["settings"],
                        **replay(values, ref, RULES),
                    }
                )
    write_json(args.out, {"schema": SCHEMA, **revision, "reference": args.reference, "traces": rows})
    for row in rows:
        stops = ", ".join(
            f"{r['rule']}: {r['evaluations']} ({r['best_J']:.4f}{'' if r['reaches_reference'] else ' short'})"
            for r in row["rules"]
        )
        print(f"trial {row['trial']} H {row['H']} {row['variant']} (ref {row['reference_J']:.4f}): {stops}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Markdown table of ``benchmarks/classic_control.py`` records (schema ``classic_control/run/v1``).

Usage::

    python benchmarks/classic_control_table.py benchmarks/results/classic_control/*.json
    python benchmarks/classic_control_table.py --update-doc docs/other_envs.md \\
        benchmarks/results/classic_control/*.json

One row per record (``task/seedS``), in file order: the commit, the load average before and after, the
settings that differ from the script's (``policy_opt_stall`` of the swing-up), solved and at which trial,
the trials flown, the experience and the wall time of learning, the final 10-episode evaluation return
(mean ± std) and every trial's evaluation mean. ``--update-doc FILE`` writes the table between the
``<!-- classic-control-table -->`` markers of ``FILE`` (``pilco_learn_table.update_doc``).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.pilco_learn_table import update_doc  # noqa: E402

SCHEMA = "classic_control/run/v1"
BLOCK = "classic-control-table"
HEADER = (
    "| run | commit | load (before, after) | policy_opt_stall | solved | trials | experience (s) | "
    "wall (s) | evaluation return | evaluation after each trial |"
)


def load_records(paths: Sequence[Path]) -> list[dict[str, Any]]:
    """The records of the files, in order; a file of another schema is an error that names it."""
    records = []
    for path in paths:
        doc = json.loads(path.read_text())
        if doc.get("schema") != SCHEMA:
            raise ValueError(f"{path}: schema {doc.get('schema')!r}, expected {SCHEMA!r}")
        records.extend(doc["runs"].values())
    return records


def _stall(record: Mapping[str, Any]) -> str:
    pilco = record["settings"].get("pilco", {})
    if "policy_opt_stall" not in pilco:
        return "default"
    value = pilco["policy_opt_stall"]
    return "none" if value is None else str(tuple(value))


def _load_1m(load: Sequence[float] | None) -> str:
    """The 1-minute load average of a record's ``(1, 5, 15)`` triple, or "–" when the record has none."""
    return "–" if not load else f"{load[0]:.1f}"


def row(record: Mapping[str, Any]) -> str:
    """One Markdown row of a record."""
    s = record["summary"]
    load = _load_1m(record.get("load_avg_before"))
    after = _load_1m(record.get("load_avg_after"))
    solved = f"yes, trial {s['solved_at_trial']}" if s["solved"] else "no"
    evals = ", ".join(f"{x:.1f}" for x in s["trial_eval_return_means"])
    return (
        f"| {record['task']}/seed{record['seed']} | {record['commit'][:7]} | {load}, {after} | "
        f"{_stall(record)} | {solved} | {s['trials']} | {s['experience_s']:.1f} | {s['wall_s']:.0f} | "
        f"{s['eval_return_mean']:.1f} ± {s['eval_return_std']:.1f} | {evals} |"
    )


def table(records: Sequence[Mapping[str, Any]]) -> str:
    """The Markdown table: the header, its rule and one row per record."""
    rule = "|" + "---|" * (HEADER.count("|") - 1)
    return "\n".join([HEADER, rule, *(row(r) for r in records)])


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("files", type=Path, nargs="+", help="classic_control.py record files")
    parser.add_argument("--update-doc", type=Path, default=None, help="write the table into this file")
    args = parser.parse_args(argv)
    text = table(load_records(args.files))
    if args.update_doc is not None:
        update_doc(args.update_doc, text, BLOCK)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

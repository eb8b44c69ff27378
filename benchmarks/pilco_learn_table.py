"""Markdown tables of PILCO's suite records: one row per run, and the data-efficiency targets.

Every number printed is read from the records given; nothing is typed in. A path is a suite record
(``heli_suite/run/v2``, from ``pilco_learn.py`` or ``heli_suite.py run``), a folder of them (a suite ``--out``
folder: its ``runs/``), or an old ``pilco_learn/run/v1`` file, converted as it is read
(``benchmarks/suite/convert.py``)::

    python benchmarks/pilco_learn_table.py benchmarks/results/pilco_learn_runs
    python benchmarks/pilco_learn_table.py --label defaults --max-flights 10 FOLDER_OR_FILE ...
    python benchmarks/pilco_learn_table.py --update-doc docs/modules/pilco.md FOLDER_OR_FILE ...
    python benchmarks/pilco_learn_table.py --update-doc docs/modules/pilco.md --block new-defaults-table ...

A run *meets* the flight target when its first 6000-step flight came at trial ``--max-flights`` (10) or
earlier; a run that stopped without one shows the longest flight it flew.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script: the repository's benchmarks

from benchmarks.suite import convert  # noqa: E402
from benchmarks.suite.records import load_records  # noqa: E402
from heli_gym import FULL_FLIGHT_STEPS  # noqa: E402


def _records_at(path: Path) -> list[dict[str, Any]]:
    """The suite records of a folder, of one record file, or converted from a ``pilco_learn/run/v1`` file."""
    if path.is_dir():
        return load_records([path])
    data = json.loads(path.read_text())
    if data.get("schema") == convert.V1_SCHEMA:
        return convert.convert_file(path)
    return [data]


def run_name(record: dict[str, Any]) -> str:
    """The row name of a run: ``label/task/seedS`` (as ``pilco_learn/run/v1`` keyed its runs)."""
    return f"{record.get('label') or record['algo']}/{record['task']['name']}/seed{record['seed']}"


def load_runs(paths: Iterable[Path], label: str | None = None) -> list[dict[str, Any]]:
    """The complete PILCO records (status ``ok``, with a flight log) of the paths, optionally of one label,
    each with its row name under ``name`` (:func:`run_name`), sorted by label, task and seed."""
    runs: list[dict[str, Any]] = []
    for path in paths:
        for record in _records_at(Path(path)):
            if record.get("status") != "ok" or "pilco" not in record:
                continue
            if label is not None and record.get("label") != label:
                continue
            runs.append({**record, "name": run_name(record)})
    return sorted(runs, key=lambda r: (r["name"].split("/")[0], _task_order(r), r["seed"]))


def _task_order(record: dict[str, Any]) -> tuple[int, int]:
    name = record["task"]["name"]
    return (
        (0, int(record["task"]["mdp"])) if name.startswith("mdp") else (1, int(name.removeprefix("sampled")))
    )


def _fmt(value: float | None, digits: int = 0) -> str:
    return "–" if value is None else f"{value:,.{digits}f}"


def run_rows(runs: Sequence[dict[str, Any]]) -> list[str]:
    """One Markdown row per run."""
    head = (
        f"| run | commit | load (before, after) | flights to {FULL_FLIGHT_STEPS} steps | optimisations "
        "| experience before (s) | wall to it (s) | GP fits / policy opt. / flights (s) "
        "| return of that flight | best return, ≤ 5 more | lengths of the flights |"
    )
    lines = [head, "|" + "---|" * 11]
    for r in runs:
        summary = r["pilco"]["summary"]
        first = summary["first_full_flight"]
        lengths = ", ".join(str(int(f["length"])) for f in r["pilco"]["flight_log"])
        load = f"{r['load_avg_before'][0]:.1f}, {r['load_avg_after'][0]:.1f}"
        if first is None:
            cells = [f"none in {summary['flights']}", "–", "–", "–", "–", "–", "–"]
        else:
            phase = first["wall_by_phase_s"]
            cells = [
                str(first["flights_to"]),
                str(first["optimisations_to"]),
                _fmt(first["experience_before_s"], 1),
                _fmt(first["wall_to_s"]),
                f"{phase['model_fit_s']:.0f} / {phase['policy_opt_s']:.0f} / {phase['flight_s']:.0f}",
                _fmt(first["return"], 1),
                _fmt(first["best_return_then_5_more"], 1),
            ]
        commit = (r["git"].get("commit") or "?")[:7]
        lines.append(f"| {r['name']} | {commit} | {load} | " + " | ".join(cells) + f" | {lengths} |")
    return lines


def target_lines(runs: Sequence[dict[str, Any]], max_flights: int) -> list[str]:
    """The data-efficiency figures over the runs: successes, median flights, experience and wall time."""
    firsts = [r["pilco"]["summary"]["first_full_flight"] for r in runs]
    flown = [f for f in firsts if f is not None]
    within = [f for f in flown if f["flights_to"] <= max_flights]

    def median(key: str) -> str:
        values = [float(f[key]) for f in flown]
        return (
            f"{statistics.median(values):,.1f} (range {min(values):,.1f}–{max(values):,.1f})"
            if values
            else "–"
        )

    return [
        f"- runs: {len(runs)}; first {FULL_FLIGHT_STEPS}-step flight within {max_flights} flights: "
        f"{len(within)}/{len(runs)}; "
        f"within the runs' own limit: {len(flown)}/{len(runs)}",
        f"- flights to it (runs that flew it): median {median('flights_to')}",
        f"- experience before it: median {median('experience_before_s')} s",
        f"- wall time to it: median {median('wall_to_s')} s",
    ]


#: the name of the default block: ``<!-- pilco-learn-table -->`` ... ``<!-- /pilco-learn-table -->``
BLOCK = "pilco-learn-table"
BEGIN, END = f"<!-- {BLOCK} -->", f"<!-- /{BLOCK} -->"


def update_doc(path: Path, text: str, block: str = BLOCK) -> None:
    """Replace the block between the ``<!-- block -->`` and ``<!-- /block -->`` markers of the Markdown file
    ``path``."""
    begin, end = f"<!-- {block} -->", f"<!-- /{block} -->"
    doc = path.read_text()
    start, stop = doc.find(begin), doc.find(end)
    if start < 0 or stop < start:
        raise ValueError(f"{path} has no {begin} ... {end} block")
    path.write_text(doc[: start + len(begin)] + "\n" + text + "\n" + doc[stop:])


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("files", type=Path, nargs="+", help="suite records, folders of them, or v1 files")
    parser.add_argument("--label", default=None, help="only the runs of this configuration label")
    parser.add_argument("--max-flights", type=int, default=10, help="the flight target")
    parser.add_argument(
        "--update-doc", type=Path, default=None, help="write the tables into this Markdown file"
    )
    parser.add_argument("--block", default=BLOCK, help="with --update-doc: the name of the marked block")
    args = parser.parse_args(argv)
    runs = load_runs(args.files, args.label)
    if not runs:
        parser.error("no complete run records in these files")
    text = "\n".join([*run_rows(runs), "", *target_lines(runs, args.max_flights)])
    if args.update_doc is not None:
        update_doc(args.update_doc, text, args.block)
    else:
        print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

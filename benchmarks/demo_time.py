"""How long ``make demo`` takes: its job (``examples/demo.py``) timed as a user runs it, as a JSON record.

Usage::

    python benchmarks/demo_time.py --out benchmarks/results/demo/demo.json

It runs :func:`examples.demo.demo` (PILCO's defaults on MDP 0, seed 0, at most 10 trials, then the GIF of a
flight of the final policy) in this process, with its outputs in a temporary folder, and records:

* ``wall_s``: the whole job, from the call to the GIF written (what ``make demo`` takes after the install);
* ``summary``: the demo's own summary (trials, experience, learning wall time ``summary.wall_s``, the flight
  lengths, the return);
* the commit (the tree must be clean unless ``--allow-dirty``), the machine, the package versions, the load
  average before and after and the CPU steal over the run (``/proc/stat``).

The README quotes ``make demo``'s time from this record. Run it alone (``DEVELOPERS.md``: CPU discipline).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "examples"))

from benchmarks.suite.records import (  # noqa: E402
    clean_revision,
    cpu_times,
    machine_info,
    package_versions,
    steal_fraction,
)

SCHEMA = "demo_time/v1"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--allow-dirty", action="store_true")
    args = parser.parse_args(argv)
    revision = clean_revision(parser, args.allow_dirty)
    from demo import demo  # examples/demo.py

    load_before, cpu_before = os.getloadavg(), cpu_times()
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        summary = demo(out_dir=tmp)
        wall_s = time.perf_counter() - start
    record = {
        "schema": SCHEMA,
        "wall_s": wall_s,
        "summary": summary,
        "load_avg_before": load_before,
        "load_avg_after": os.getloadavg(),
        "cpu_steal": steal_fraction(cpu_before, cpu_times()),
        "commit": revision["commit"],
        "dirty": revision["dirty"],
        "machine": machine_info(),
        "versions": package_versions(),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(record, indent=1, allow_nan=True) + "\n")
    print(f"make demo's job: {wall_s:.0f} s (learning {summary['wall_s']:.0f} s), trials {summary['trials']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Run records on disk: the machine and package versions, one JSON per run, and the summary JSON."""

from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import subprocess
from pathlib import Path
from typing import Any

RUN_SCHEMA = "heli_suite/run/v1"
SUMMARY_SCHEMA = "heli_suite/summary/v1"
PACKAGES = ("numpy", "torch", "gymnasium", "stable_baselines3", "sb3_pilco", "heli_gym", "matplotlib", "ray")
REPO_ROOT = Path(__file__).resolve().parents[2]


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def machine_info() -> dict[str, Any]:
    """Where the run happened: OS, CPU model and count, Python, the thread settings."""
    return {
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpu": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
        # libgomp's wait policy changes what a second thread is worth (docs/modules/pilco.md, Speed)
        "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"),
        # The load when the run started: other work on a shared machine slows every wall-clock number.
        "load_avg_1m": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
    }


def cpu_times() -> dict[str, int] | None:
    """The machine's aggregate CPU time counters from ``/proc/stat`` (jiffies), None where there is none.

    Keys: ``user nice system idle iowait irq softirq steal``. On a shared VM ``steal`` is the time the host
    gave this machine's virtual CPUs to others; it slows every wall time, so records carry it.
    """
    try:
        first = Path("/proc/stat").read_text().splitlines()[0].split()
    except (OSError, IndexError):
        return None
    names = ("user", "nice", "system", "idle", "iowait", "irq", "softirq", "steal")
    return {name: int(value) for name, value in zip(names, first[1:], strict=False)}


def steal_fraction(before: dict[str, int] | None, after: dict[str, int] | None) -> float | None:
    """Share of the CPU time between two :func:`cpu_times` readings that was stolen (0..1); None: unknown."""
    if before is None or after is None:
        return None
    total = sum(after.values()) - sum(before.values())
    return (after.get("steal", 0) - before.get("steal", 0)) / total if total > 0 else None


def package_versions() -> dict[str, str | None]:
    """Versions of the packages the results depend on (``None`` when one does not import)."""
    versions: dict[str, str | None] = {}
    for name in PACKAGES:
        try:
            module = importlib.import_module(name)
        except Exception:  # noqa: BLE001 - a missing optional package is recorded, not fatal
            versions[name] = None
            continue
        versions[name] = str(getattr(module, "__version__", "unknown"))
    return versions


def git_revision() -> dict[str, Any]:
    """The checkout's commit and whether the work tree had changes (``None`` outside git)."""
    try:
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=REPO_ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain"], cwd=REPO_ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return {"commit": None, "dirty": None}
    return {"commit": head, "dirty": bool(dirty)}


def clean_revision(parser: argparse.ArgumentParser, allow_dirty: bool) -> dict[str, Any]:
    """:func:`git_revision`; ``parser.error`` when the work tree has changes, unless ``allow_dirty``.

    Records must name the clean commit whose code made them.
    """
    revision = git_revision()
    if revision["dirty"] and not allow_dirty:
        parser.error("the work tree has uncommitted changes: commit first (records must name a clean commit)")
    return revision


def write_json(path: Path, data: Any) -> Path:
    """Write ``data`` as indented JSON, creating the folder; returns ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=1, sort_keys=False, allow_nan=True) + "\n")
    return path


def read_json(path: Path) -> Any:
    """Read one JSON file."""
    return json.loads(Path(path).read_text())


def runs_dir(out_dir: Path) -> Path:
    """The folder holding one JSON per run."""
    return Path(out_dir) / "runs"


def load_runs(out_dir: Path) -> list[dict[str, Any]]:
    """All run records under ``out_dir/runs``, sorted by run id."""
    folder = runs_dir(out_dir)
    if not folder.is_dir():
        return []
    return [read_json(p) for p in sorted(folder.glob("*.json"))]

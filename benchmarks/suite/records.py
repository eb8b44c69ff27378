"""Run records on disk: the machine and package versions, one JSON per run, and the summary JSON."""

from __future__ import annotations

import argparse
import functools
import hashlib
import importlib
import json
import os
import platform
import subprocess
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

RUN_SCHEMA = "heli_suite/run/v2"
SUMMARY_SCHEMA = "heli_suite/summary/v2"
PACKAGES = ("numpy", "torch", "gymnasium", "stable_baselines3", "sb3_pilco", "heli_gym", "matplotlib", "ray")
REPO_ROOT = Path(__file__).resolve().parents[2]
#: The code every benchmark's results depend on; a benchmark adds its own files (``code_key(extra=...)``).
CODE_PATHS = ("sb3_pilco", "heli_gym")
#: ``status`` values of a finished record (``pilco_learn``/``classic_control``: complete; ``heli_suite``: ok).
COMPLETE_STATUSES = ("complete", "ok")


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _cpu_flags() -> list[str]:
    """The vector instruction sets of ``/proc/cpuinfo`` that change float sums (``avx2``, ``avx512f``)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                return sorted(f for f in line.split(":", 1)[1].split() if f.startswith(("avx", "fma")))
    except OSError:
        pass
    return []


def _torch_cpu_capability() -> str | None:
    """The vector kernels torch dispatches to (``AVX2``, ``AVX512``); None without torch."""
    try:
        import torch
    except ImportError:
        return None
    return str(torch.backends.cpu.get_cpu_capability())


def _float_path() -> str | None:
    """``sb3_pilco.common.float_path.float_path_fingerprint()``: which float64 kernels this process runs."""
    try:
        from sb3_pilco.common.float_path import float_path_fingerprint
    except ImportError:
        return None
    return float_path_fingerprint()


def machine_info() -> dict[str, Any]:
    """Where the run happened: OS, CPU model, vector instruction sets and count, Python, the thread settings.

    The instruction sets are part of what a seeded run repeats: torch's and MKL's float64 kernels sum in an
    order that depends on the vector width, so the same seed can learn other flights on an AVX-512 machine
    than on an AVX2 one (docs/modules/pilco.md, *Reproducibility across machines*).
    """
    return {
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpu": _cpu_model(),
        "cpu_flags": _cpu_flags(),
        "torch_cpu_capability": _torch_cpu_capability(),
        "mkl_cbwr": os.environ.get("MKL_CBWR"),
        # equal fingerprints: the same sampled float64 kernels (where seeded flights can repeat)
        "float_path": _float_path(),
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


class LoadMeter:
    """The machine's load over a run: the load average before and after, and the CPU steal between.

    ``meter = LoadMeter()`` when the run starts; ``meter.fields()`` when it ends gives the record's
    ``load_avg_before``, ``load_avg_after`` (1, 5 and 15 min) and ``cpu_steal`` (:func:`steal_fraction`).
    """

    def __init__(self) -> None:
        self.load_before = os.getloadavg()
        self.cpu_before = cpu_times()

    def fields(self) -> dict[str, Any]:
        """``{"load_avg_before": (3,), "load_avg_after": (3,), "cpu_steal": float | None}`` up to now."""
        return {
            "load_avg_before": self.load_before,
            "load_avg_after": os.getloadavg(),
            "cpu_steal": steal_fraction(self.cpu_before, cpu_times()),
        }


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


def _git(root: Path, *args: str) -> str:
    return subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, check=True).stdout


@functools.lru_cache(maxsize=256)
def _trees(root: Path, rev: str, paths: tuple[str, ...]) -> dict[str, str | None] | None:
    """``{path: object hash at rev}`` (``None`` for a path that ``rev`` lacks); ``None``: no such ``rev``.

    Cached: a commit's trees never change (``HEAD`` is resolved to its commit before the call).
    """
    try:
        listing = _git(root, "ls-tree", "-z", "--full-tree", rev, "--", *paths)
    except (OSError, subprocess.CalledProcessError):
        return None
    found = {}
    for entry in listing.split("\0"):
        if entry:
            meta, _, name = entry.partition("\t")
            found[name] = meta.split()[2]
    return {path: found.get(path) for path in paths}


def code_key(
    paths: Sequence[str] = CODE_PATHS,
    extra: Sequence[str] = (),
    *,
    rev: str = "HEAD",
    root: Path | None = None,
) -> dict[str, Any]:
    """The code a record depends on: the git object hash of each path at ``rev``, and one hash of them all.

    A directory's hash is its git tree hash (``git rev-parse REV:path``), a file's its blob hash, so the key
    changes with any change under those paths and with nothing else: a commit that touches only docs, tests or
    results leaves it as it was, a change to the maths changes it. Records store it (``"code"``) beside the
    commit; :func:`is_current` compares it.

    :param paths: the packages (default :data:`CODE_PATHS`: ``sb3_pilco/`` and ``heli_gym/``).
    :param extra: the benchmark's own files or folders (its script, the modules it imports).
    :param rev: the commit to read (``HEAD``: the checkout, whose work tree is also checked for changes).
    :param root: the repository (default: this checkout).
    :returns: ``{"trees": {path: hash or None}, "hash": combined hash, "dirty": bool}``. ``dirty`` is true
        when the work tree has changes under those paths (untracked files included, as in
        :func:`git_revision`): the trees then do not describe the code that runs, and no record is current
        against such a key (the clean-tree rule: run with ``--allow-dirty`` only for smokes). For another
        ``rev``, ``dirty`` is false. Outside git, or for an unknown ``rev``, ``hash`` and ``dirty`` are
        ``None``.
    """
    root = REPO_ROOT if root is None else Path(root)
    names = tuple(dict.fromkeys(str(p).rstrip("/") for p in (*paths, *extra)))
    try:
        commit = _git(root, "rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}").strip()
    except (OSError, subprocess.CalledProcessError):
        commit = ""
    trees = _trees(root, commit, names) if commit else None
    if trees is None:
        return {"trees": {}, "hash": None, "dirty": None}
    combined = hashlib.sha256(json.dumps(sorted(trees.items())).encode()).hexdigest()[:20]
    dirty = False
    if rev == "HEAD":
        try:
            dirty = bool(_git(root, "status", "--porcelain", "--", *names).strip())
        except (OSError, subprocess.CalledProcessError):
            dirty = True
    return {"trees": trees, "hash": combined, "dirty": dirty}


def _record_revision(record: Mapping[str, Any]) -> tuple[str | None, bool | None]:
    """A record's commit and dirty flag: top-level (``pilco_learn`` and others) or under ``git`` (suite)."""
    git = record.get("git")
    source = git if isinstance(git, Mapping) else record
    return source.get("commit"), source.get("dirty")


def record_code_hash(
    record: Mapping[str, Any], key: Mapping[str, Any], root: Path | None = None
) -> str | None:
    """The combined code hash of the code that made ``record``, over the paths of ``key``; ``None``: unknown.

    A record that stores a code key over the same paths gives its own hash (``None`` if its keyed paths
    were dirty). An older record without one (or keyed on other paths) is keyed from its commit, when that
    commit is in the repository and the record's tree was clean.
    """
    paths = list(key.get("trees") or ())
    stored = record.get("code")
    if isinstance(stored, Mapping) and set(stored.get("trees") or ()) == set(paths):
        return None if stored.get("dirty") is not False else stored.get("hash")
    commit, dirty = _record_revision(record)
    if not commit or dirty is not False:
        return None
    hash_: str | None = code_key(paths, rev=commit, root=root)["hash"]
    return hash_


def _status_complete(record: Mapping[str, Any]) -> bool:
    return record.get("status") in COMPLETE_STATUSES


def is_current(
    record: Mapping[str, Any] | None,
    key: Mapping[str, Any],
    same: Mapping[str, Any],
    *,
    complete: Callable[[Mapping[str, Any]], bool] = _status_complete,
    root: Path | None = None,
) -> bool:
    """The skip rule of every benchmark: whether ``record`` stands for the run it would be made again.

    It does when it is complete, has the same settings and was made by the same code: the combined hash of
    :func:`code_key` (:func:`record_code_hash` for a record without one: keyed from its commit). The commit
    itself need not match, so a docs-only commit forces no rerun. Nothing is current against a key that is
    dirty or unknown (outside git), nor is a record from a dirty tree.

    :param record: the stored record (``None``: none yet).
    :param key: :func:`code_key` of the checkout, with the benchmark's ``extra`` paths.
    :param same: ``{field: value}`` the record must hold exactly (e.g. ``{"settings": settings}``).
    :param complete: whether the record is finished (default: ``status`` in :data:`COMPLETE_STATUSES`).
    :param root: the repository the old commits are read from (default: this checkout).
    """
    if record is None or key.get("hash") is None or key.get("dirty") is not False:
        return False
    if not complete(record) or any(record.get(name) != value for name, value in same.items()):
        return False
    return record_code_hash(record, key, root) == key["hash"]


def write_json(path: Path, data: Any) -> Path:
    """Write ``data`` as indented JSON, creating the folder; returns ``path``.

    The text goes to ``<path>.tmp`` first and replaces ``path`` in one step, so a run killed while writing
    leaves the previous file whole (the resumable benchmarks rewrite their records after every run).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1, sort_keys=False, allow_nan=True) + "\n")
    os.replace(tmp, path)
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


def load_records(folders: Sequence[Path]) -> list[dict[str, Any]]:
    """The suite run records of several folders, sorted by run id; a missing folder holds none.

    A folder is a suite output folder (its ``runs/`` is read) or a folder of records itself (the committed
    ``benchmarks/results/suite/records/``). A run id found in two folders is taken from the first.
    """
    found: dict[str, dict[str, Any]] = {}
    for folder in folders:
        folder = runs_dir(folder) if runs_dir(folder).is_dir() else Path(folder)
        if not folder.is_dir():
            continue
        for path in sorted(folder.glob("*.json")):
            record = read_json(path)
            if isinstance(record, dict) and "run_id" in record:
                found.setdefault(str(record["run_id"]), record)
    return [found[k] for k in sorted(found)]

"""Scale-out of independent runs: in this process, in a local process pool (default), or on Ray.

Runs share nothing, so any backend gives the same records; each returns them in completion order and the
driver writes every record to ``<out>/runs/`` itself (a Ray worker on another node writes to its own disk).
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

from benchmarks.suite.config import RunSpec
from benchmarks.suite.records import REPO_ROOT, write_json
from benchmarks.suite.runners import run_one

BACKENDS = ("process", "ray")
#: Paths a Ray ``working_dir`` upload leaves out (the venv alone is several GB).
RAY_EXCLUDES = [".venv", ".git", "benchmarks/results", "**/__pycache__", "*.egg-info"]

Reporter = Callable[[dict[str, Any]], None]


def _serial(specs: Sequence[RunSpec]) -> Iterator[dict[str, Any]]:
    for spec in specs:
        yield run_one(spec)


def _process_pool(specs: Sequence[RunSpec], workers: int) -> Iterator[dict[str, Any]]:
    """A ``ProcessPoolExecutor`` with ``spawn`` workers (no forked torch/OpenMP state); one task per run."""
    context = mp.get_context("spawn")
    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        futures = [pool.submit(run_one, spec) for spec in specs]
        for future in cf.as_completed(futures):
            yield future.result()


def ray_init_kwargs(workers: int) -> dict[str, Any]:
    """``ray.init`` kwargs: the cluster at ``RAY_ADDRESS`` (code shipped as a ``working_dir``), else a local
    single-node instance with ``workers`` CPUs (its workers import the suite through ``PYTHONPATH``)."""
    address = os.environ.get("RAY_ADDRESS")
    if address:
        return {
            "address": address,
            "runtime_env": {"working_dir": str(REPO_ROOT), "excludes": RAY_EXCLUDES},
        }
    return {"num_cpus": workers, "include_dashboard": False, "log_to_driver": False}


def _export_pythonpath() -> None:
    """Let local Ray workers, which inherit the driver's environment, import ``benchmarks.suite``."""
    parts = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    if str(REPO_ROOT) not in parts:
        os.environ["PYTHONPATH"] = os.pathsep.join([str(REPO_ROOT), *parts])
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def _ray(specs: Sequence[RunSpec], workers: int) -> Iterator[dict[str, Any]]:
    """Each run is one Ray task with ``num_cpus=1``; the instance is shut down if this call started it."""
    try:
        import ray
    except ImportError as e:
        raise RuntimeError('--backend ray needs Ray: pip install -c constraints.txt "ray>=2.9"') from e
    started = not ray.is_initialized()
    if started:
        _export_pythonpath()
        ray.init(**ray_init_kwargs(workers))
    try:
        remote_run = ray.remote(num_cpus=1)(run_one)
        pending = [remote_run.remote(spec) for spec in specs]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        if started:
            ray.shutdown()


def run_many(
    specs: Iterable[RunSpec],
    workers: int = 1,
    backend: str = "process",
    report: Reporter | None = None,
) -> list[dict[str, Any]]:
    """Run every spec and return the records, writing each one to ``<out>/runs/<run_id>.json``.

    :param specs: the runs.
    :param workers: parallel runs; with ``backend="process"`` and ``workers=1`` runs stay in this process.
    :param backend: ``"process"`` (``concurrent.futures.ProcessPoolExecutor``) or ``"ray"``.
    :param report: called with each record as it completes (progress output).
    """
    specs = list(specs)
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; choose from {BACKENDS}")
    if backend == "ray":
        stream = _ray(specs, max(1, workers))
    elif workers <= 1 or len(specs) <= 1:
        stream = _serial(specs)
    else:
        stream = _process_pool(specs, workers)
    records = []
    for record in stream:
        write_json(Path(record["spec"]["out_dir"]) / "runs" / f"{record['run_id']}.json", record)
        if report is not None:
            report(record)
        records.append(record)
    return records

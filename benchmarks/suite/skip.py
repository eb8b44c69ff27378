"""The skip rule of every suite run (``heli_suite.py run --skip-existing``, ``pilco_learn.py``).

A run's key is its algorithm, configuration label, task, seed and :func:`settings_hash`; a run is skipped when
``<out>/runs/<run_id>.json`` is a complete record (status ``ok``) with the same key, made by the same code
(``records.is_current`` against ``records.code_key(extra=CODE_FILES)``). A ``partial`` or ``error`` record,
other settings or other code run it again (SAC/PPO then go on from their resume state, ``resume.py``).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from benchmarks.suite.config import RunSpec
from benchmarks.suite.records import is_current, read_json, runs_dir

#: ``RunSpec`` fields that change neither what is learned nor what is measured: where the records go, how (not
#: what) a run continues, how much it prints, where PILCO's per-trial checkpoints go.
SKIP_FREE_FIELDS = ("out_dir", "resume", "verbose", "checkpoint_dir")
#: ``RunSpec`` fields that name the run; the key holds them beside the hash of the others.
IDENTITY_FIELDS = ("algo", "label", "task", "seed")


def settings_hash(spec: RunSpec) -> str:
    """A short SHA-256 of the spec's settings: every field but :data:`SKIP_FREE_FIELDS` and the identity."""
    data = json.loads(json.dumps(spec.to_dict()))  # as a record holds it: lists, not tuples
    settings = {k: v for k, v in data.items() if k not in (*SKIP_FREE_FIELDS, *IDENTITY_FIELDS)}
    return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:16]


def run_key(spec: RunSpec) -> dict[str, Any]:
    """The run's resume key: ``{"algo", "label", "task", "seed", "settings_hash"}`` (a record's ``key``)."""
    return {
        "algo": spec.algo,
        "label": spec.label,
        "task": spec.task_name,
        "seed": spec.seed,
        "settings_hash": settings_hash(spec),
    }


def record_key(record: Mapping[str, Any]) -> dict[str, Any] | None:
    """The key of a record: the one it stores, or (a ``heli_suite/run/v1`` record) that of its ``spec``."""
    stored = record.get("key")
    if isinstance(stored, Mapping):
        return dict(stored)
    spec = record.get("spec")
    return run_key(RunSpec.from_dict(dict(spec))) if isinstance(spec, Mapping) else None


def record_path(spec: RunSpec) -> Path:
    """Where the run's record is written: ``<out>/runs/<run_id>.json``."""
    return runs_dir(Path(spec.out_dir)) / f"{spec.run_id}.json"


def is_complete(spec: RunSpec, code: Mapping[str, Any]) -> bool:
    """Whether the run's current final record exists: status ``ok``, the same key, the same code.

    :param code: ``records.code_key(extra=CODE_FILES)`` of the checkout.
    """
    try:
        record = read_json(record_path(spec))
    except (OSError, ValueError):
        return False
    if not isinstance(record, dict):
        return False
    return is_current({**record, "key": record_key(record)}, code, {"key": run_key(spec)})


def pending(specs: Iterable[RunSpec], code: Mapping[str, Any]) -> list[RunSpec]:
    """The specs that :func:`is_complete` does not skip, in their order."""
    return [spec for spec in specs if not is_complete(spec, code)]

"""Resume states of SB3 runs, so that an interrupted SAC or PPO run goes on from its last checkpoint.

Layout of ``<out>/resume/<run_id>/``:

* ``state.json``: the run key and its hash, the step count, the callback's bookkeeping (learning curve,
  training episodes, first full flight, clocks, next checkpoint step) and the parts trained so far; it names
* ``step<N>-<token>/``: ``model.zip``, ``replay_buffer.pkl`` (SAC) and ``vecnormalize.pkl`` (variants that
  normalise).

Every file is written under a temporary name and moved into place with ``os.replace``. ``state.json`` is
replaced only once the folder it names is complete, and older folders are removed only after that, so a run
killed at any moment leaves either the previous complete state or the new one, never a half-written one.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import shutil
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from benchmarks.suite.config import RunSpec

RESUME_SCHEMA = "heli_suite/resume/v1"
STATE_FILE = "state.json"
MODEL_FILE = "model.zip"
BUFFER_FILE = "replay_buffer.pkl"
NORM_FILE = "vecnormalize.pkl"
#: ``RunSpec`` fields that do not change what is learned: the parts of one resumed run may differ in them.
FREE_FIELDS = (
    "out_dir",
    "eval_episodes",
    "max_wall_s",
    "save_model",
    "torch_threads",
    "resume",
    "verbose",
    "checkpoint_dir",
)
#: ``RunSpec`` fields added with the run schema ``heli_suite/run/v2``: a key holds them only when they differ
#: from their defaults, so a state saved before them stays usable.
V2_FIELDS = {"task": "", "wind_params": None, "label": "", "extra_trials": 0, "max_trials": 0}


def resume_dir(spec: RunSpec) -> Path:
    """The run's resume folder, ``<out>/resume/<run_id>``."""
    return Path(spec.out_dir) / "resume" / spec.run_id


def run_key(spec: RunSpec, kwargs: dict[str, Any]) -> dict[str, Any]:
    """What a resume state must share with the run that continues it: the spec without its
    :data:`FREE_FIELDS`, the effective constructor kwargs and the env layout (no commit, no paths).

    :param kwargs: the learner's constructor kwargs (``sb3_kwargs(spec)``).
    """
    key = {
        k: v
        for k, v in spec.to_dict().items()
        if k not in FREE_FIELDS and not (k in V2_FIELDS and v == V2_FIELDS[k])
    }
    key.update(
        run_id=spec.run_id,
        kwargs=json.loads(json.dumps(kwargs, sort_keys=True, default=repr)),
        n_envs=spec.algo_spec.n_envs,
        normalize=spec.algo_spec.normalize,
    )
    return key


def key_hash(key: dict[str, Any]) -> str:
    """A short SHA-256 of the key's canonical JSON."""
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]


@dataclass
class ResumeState:
    """A complete resume state on disk.

    :param folder: the checkpoint folder holding the model (and buffer, normaliser statistics).
    :param num_timesteps: the learner's step count when it was saved.
    :param callback: :meth:`SuiteCallback.state_dict` at that moment.
    :param parts: the parts trained so far (see :class:`PartClock`).
    """

    folder: Path
    num_timesteps: int
    callback: dict[str, Any]
    parts: list[dict[str, Any]] = field(default_factory=list)

    @property
    def model_file(self) -> Path:
        """The saved model."""
        return self.folder / MODEL_FILE

    @property
    def buffer_file(self) -> Path:
        """SAC's saved replay buffer."""
        return self.folder / BUFFER_FILE

    @property
    def norm_file(self) -> Path | None:
        """The saved ``VecNormalize`` statistics, ``None`` for a run that does not normalise."""
        path = self.folder / NORM_FILE
        return path if path.exists() else None


def _mismatch(saved: dict[str, Any], key: dict[str, Any]) -> list[str]:
    names = sorted(set(saved) | set(key))
    return [k for k in names if saved.get(k) != key.get(k)]


def load_state(spec: RunSpec, kwargs: dict[str, Any]) -> ResumeState | None:
    """The run's resume state, or ``None`` (none, or saved with other settings: said on stdout, left alone
    until this run's first save replaces it).

    :param kwargs: the learner's constructor kwargs (``sb3_kwargs(spec)``).
    """
    path = resume_dir(spec) / STATE_FILE
    if not path.exists():
        return None
    data = json.loads(path.read_text())
    key = run_key(spec, kwargs)
    if data.get("schema") != RESUME_SCHEMA or data.get("key_hash") != key_hash(key):
        differing = _mismatch(data.get("key", {}), key) or ["schema"]
        print(f"resume state of {spec.run_id} has other settings ({', '.join(differing)}): starting over")
        return None
    state = ResumeState(
        resume_dir(spec) / data["folder"], int(data["num_timesteps"]), data["callback"], data["parts"]
    )
    if not state.model_file.exists():
        print(f"resume state of {spec.run_id} has no model at {state.model_file}: starting over")
        return None
    print(f"resume {spec.run_id} from step {state.num_timesteps}", flush=True)
    return state


def _atomic(path: Path, write: Callable[[Path], object]) -> None:
    """``write`` to a temporary name beside ``path``, then move it into place."""
    tmp = path.with_name(path.name + ".tmp")
    write(tmp)
    os.replace(tmp, path)


def _save_files(folder: Path, model: Any, norm: Any) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    _atomic(folder / MODEL_FILE, model.save)
    if hasattr(model, "save_replay_buffer") and getattr(model, "replay_buffer", None) is not None:
        _atomic(folder / BUFFER_FILE, model.save_replay_buffer)
    if norm is not None:
        _atomic(folder / NORM_FILE, lambda p: norm.save(str(p)))


def save_state(
    spec: RunSpec,
    kwargs: dict[str, Any],
    model: Any,
    norm: Any,
    callback: dict[str, Any],
    parts: list[dict[str, Any]],
) -> Path:
    """Write a complete resume state (files first, ``state.json`` last), then drop the older ones.

    :param kwargs: the learner's constructor kwargs (``sb3_kwargs(spec)``).
    :param model: the SB3 model, between two rollouts.
    :param norm: its ``VecNormalize`` layer, or ``None``.
    :param callback: :meth:`SuiteCallback.state_dict`, taken before the files are written.
    :param parts: the parts trained so far, the current one up to now.
    :return: the new checkpoint folder.
    """
    root = resume_dir(spec)
    name = f"step{model.num_timesteps}-{uuid.uuid4().hex[:8]}"
    _save_files(root / name, model, norm)
    key = run_key(spec, kwargs)
    state = {
        "schema": RESUME_SCHEMA,
        "key_hash": key_hash(key),
        "key": key,
        "folder": name,
        "num_timesteps": int(model.num_timesteps),
        "saved_at": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "callback": callback,
        "parts": parts,
    }
    text = json.dumps(state, indent=1, allow_nan=True) + "\n"
    _atomic(root / STATE_FILE, lambda p: p.write_text(text))
    for old in root.iterdir():
        if old.is_dir() and old.name != name:
            shutil.rmtree(old, ignore_errors=True)
    return root / name


def clear_state(spec: RunSpec) -> None:
    """Remove the run's resume folder (the run is complete)."""
    shutil.rmtree(resume_dir(spec), ignore_errors=True)
    try:
        resume_dir(spec).parent.rmdir()  # only when no other run has a resume state
    except OSError:
        pass


def clocks(callback: dict[str, Any]) -> tuple[float, float]:
    """The run's training and total wall time in a :meth:`SuiteCallback.state_dict`."""
    total = float(callback["wall_total_s"])
    return total - float(callback["eval_s"]) - float(callback["save_s"]), total


@dataclass
class PartClock:
    """The parts of a run: those before this process (from the resume state) and the one it trains now.

    Each part is ``{"part", "started_at", "env_steps_from", "env_steps_to", "train_wall_s",
    "wall_total_s"}``; a part ends at its last saved state (work after it is lost and done again), so the
    parts' ``train_wall_s`` add up to the run's training wall time.

    :param earlier: the parts before this one.
    :param env_steps_from: the step this part starts at.
    :param train_s0: the run's training wall time when this part started.
    :param total_s0: the run's total wall time when this part started.
    """

    earlier: list[dict[str, Any]] = field(default_factory=list)
    env_steps_from: int = 0
    train_s0: float = 0.0
    total_s0: float = 0.0
    started_at: str = field(
        default_factory=lambda: _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    )

    @classmethod
    def after(cls, state: ResumeState | None) -> PartClock:
        """The clock of a fresh run (``state=None``) or of the part that continues ``state``."""
        if state is None:
            return cls()
        train_s, total_s = clocks(state.callback)
        return cls(list(state.parts), state.num_timesteps, train_s, total_s)

    def parts(self, env_steps: int, train_s: float, total_s: float) -> list[dict[str, Any]]:
        """The parts so far, this one up to ``env_steps`` steps and the run's clocks ``train_s``, ``total_s``
        (training and total wall time)."""
        current = {
            "part": len(self.earlier) + 1,
            "started_at": self.started_at,
            "env_steps_from": self.env_steps_from,
            "env_steps_to": int(env_steps),
            "train_wall_s": train_s - self.train_s0,
            "wall_total_s": total_s - self.total_s0,
        }
        return [*self.earlier, current]

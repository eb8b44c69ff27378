"""Callbacks that are useful with PILCO's episodic loop: stop at a flight length, checkpoint every trial."""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

from stable_baselines3.common.callbacks import BaseCallback

from sb3_pilco.common.files import atomic_save, atomic_write

__all__ = ["CheckpointEveryTrial", "StopTrainingOnFlightLength", "is_full_flight"]


def is_full_flight(length: float, min_length: int) -> bool:
    """Whether an episode of ``length`` steps is a full flight: it lasted at least ``min_length`` steps.

    The one rule of :class:`StopTrainingOnFlightLength` and of the benchmarks that count full flights (for the
    helicopter ``min_length`` is ``heli_gym.FULL_FLIGHT_STEPS``, the episode length of the competition).
    """
    return length >= min_length


class StopTrainingOnFlightLength(BaseCallback):
    """Stop ``learn()`` as soon as a flight of the learned policy lasts at least ``min_length`` steps.

    Random initial episodes never count, only trials (flights of a learned policy). The check runs in
    ``on_step`` on the step that ends the episode, so the whole flight is already recorded; PILCO adds its
    data and returns. For the helicopter, ``min_length=heli_gym.FULL_FLIGHT_STEPS`` (6000) stops at the first
    full 10-minute flight (:func:`is_full_flight`).

    A subclass that decides otherwise at the end of a trial (go on for more trials, time them) overrides
    :meth:`_on_trial_end`, which this class calls once per finished trial with its length.

    :param min_length: episode length (env steps) that counts as success.
    :param verbose: 1 prints a line when training is stopped.
    """

    def __init__(self, min_length: int, verbose: int = 0) -> None:
        super().__init__(verbose=verbose)
        if min_length < 1:
            raise ValueError(f"min_length must be >= 1, got {min_length}")
        self.min_length = int(min_length)
        self.success_length: int | None = None

    def _on_step(self) -> bool:
        if self.locals.get("phase") != "trial":
            return True
        dones = self.locals.get("dones")
        if dones is None or not bool(dones[0]):
            return True
        return self._on_trial_end(int(self.locals.get("episode_length", 0)))

    def _on_trial_end(self, length: int) -> bool:
        """A trial of ``length`` steps ended: ``False`` stops training (a full flight), ``True`` goes on."""
        if is_full_flight(length, self.min_length):
            self.success_length = length
            if self.verbose >= 1:
                print(f"Stopping training: a trial flew {length} >= {self.min_length} steps")
            return False
        return True


class CheckpointEveryTrial(BaseCallback):
    """Save the model after every trial, once that trial's data is in the data set.

    PILCO calls ``on_rollout_end`` after a flight's transitions are added and its ``flight_log`` entry is
    written (:mod:`sb3_pilco.pilco.experience`), so the checkpoint after trial ``k`` holds exactly ``k``
    trials: ``n_trials == len(flight_log) == k``, their data, the models fitted before the flight and the
    policy that flew it. A flight cut short by a callback that stops training has no ``on_rollout_end``; it
    is saved at ``on_training_end``. Random initial data is not a trial and is not saved on its own.

    Each checkpoint is written to ``{name_prefix}_latest.zip``, then copied to
    ``{name_prefix}_{n_trials}_trials.zip`` (SB3's ``CheckpointCallback`` names, with trials for steps), both
    atomically (:func:`~sb3_pilco.common.files.atomic_write`): a process killed while saving leaves the
    previous file intact. Resume with ``PILCO.load(".../pilco_latest.zip", env=env)`` and
    ``learn(n, callback=..., reset_num_timesteps=False)``: ``n_trials``, the flight log and the horizon
    schedule continue. A checkpoint taken after a rejected
    ``ΔN_l`` re-flight (``max_reruns > 0``) resumes with a new iteration (fit, optimise, fly) instead of the
    remaining re-flights of that policy. The random generators are not saved (as in SB3): ``load`` re-seeds
    them and the env with the model's ``seed``, so resuming one checkpoint twice flies the same flights, but
    not the ones the killed run would have flown.

    One run per folder and prefix: at the start of ``learn`` the callback deletes temporary files that a
    killed save of this prefix left behind.

    :param save_path: folder of the checkpoints (created if needed).
    :param name_prefix: prefix of the file names.
    :param keep_last: numbered checkpoints to keep; older ones with this prefix in ``save_path`` are
        deleted, those of an earlier run too. None keeps all; 0 keeps only ``{name_prefix}_latest.zip``.
    :param verbose: 1 prints a line per checkpoint.
    """

    def __init__(
        self,
        save_path: str | os.PathLike[str],
        name_prefix: str = "pilco",
        keep_last: int | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose=verbose)
        if keep_last is not None and keep_last < 0:
            raise ValueError(f"keep_last must be None or >= 0, got {keep_last}")
        self.save_path = Path(save_path)
        self.name_prefix = name_prefix
        self.keep_last = keep_last
        self.saved_trials: int | None = None  # n_trials of the last checkpoint (or of the model at start)
        self._numbered = re.compile(rf"{re.escape(name_prefix)}_(\d+)_trials\.zip")
        self._stale = re.compile(rf"{re.escape(name_prefix)}_(latest|\d+_trials)\.zip\.[0-9a-f]+\.tmp")

    @property
    def latest_path(self) -> Path:
        """``{save_path}/{name_prefix}_latest.zip``, the newest checkpoint."""
        return self.save_path / f"{self.name_prefix}_latest.zip"

    def checkpoint_path(self, n_trials: int) -> Path:
        """``{save_path}/{name_prefix}_{n_trials}_trials.zip``."""
        return self.save_path / f"{self.name_prefix}_{n_trials}_trials.zip"

    def checkpoints(self) -> dict[int, Path]:
        """The numbered checkpoints of this prefix in ``save_path``, by their number of trials."""
        found = (self._numbered.fullmatch(path.name) for path in self.save_path.iterdir())
        return dict(sorted((int(m.group(1)), self.save_path / m.group(0)) for m in found if m))

    def _init_callback(self) -> None:
        if not hasattr(self.model, "n_trials"):
            raise TypeError(f"CheckpointEveryTrial needs a PILCO model, got {type(self.model).__name__}")
        self.save_path.mkdir(parents=True, exist_ok=True)
        for path in self.save_path.iterdir():
            if self._stale.fullmatch(path.name):
                path.unlink(missing_ok=True)
        self.saved_trials = self._n_trials()  # a loaded model's trials are saved already

    def _n_trials(self) -> int:
        return int(self.model.n_trials)  # type: ignore[attr-defined]

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        self._save_new_trials()

    def _on_training_end(self) -> None:
        self._save_new_trials()

    def _save_new_trials(self) -> None:
        n_trials = self._n_trials()
        if n_trials == self.saved_trials:  # the random data, or a stop after the last checkpoint
            return
        latest = self.latest_path
        atomic_save(self.model.save, latest)
        path = latest
        if self.keep_last != 0:
            path = self.checkpoint_path(n_trials)
            with latest.open("rb") as source:
                atomic_write(path, lambda file: shutil.copyfileobj(source, file))
        self.saved_trials = n_trials
        if self.keep_last is not None:
            numbered = list(self.checkpoints().values())
            for old in numbered[: max(len(numbered) - self.keep_last, 0)]:
                old.unlink(missing_ok=True)
        if self.verbose >= 1:
            print(f"Saved the model after trial {n_trials} to {path}")

"""Callbacks that are useful with PILCO's episodic loop."""

from __future__ import annotations

from stable_baselines3.common.callbacks import BaseCallback

__all__ = ["StopTrainingOnFlightLength"]


class StopTrainingOnFlightLength(BaseCallback):
    """Stop ``learn()`` as soon as a flight of the learned policy lasts at least ``min_length`` steps.

    Random initial episodes never count, only trials (flights of a learned policy). The check runs in
    ``on_step`` on the step that ends the episode, so the whole flight is already recorded; PILCO adds its
    data
    and returns. For the helicopter, ``min_length=6000`` stops at the first full 10-minute flight.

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
        length = int(self.locals.get("episode_length", 0))
        if length >= self.min_length:
            self.success_length = length
            if self.verbose >= 1:
                print(f"Stopping training: a trial flew {length} >= {self.min_length} steps")
            return False
        return True

"""``puma-train``'s SB3 callbacks: validation and atomic checkpoints every so many steps.

Composed with SB3's ``CallbackList``; what each one does is the trainer's
(:meth:`~baselines.learning.train.Trainer`): these only decide when.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback


class PeriodicCallback(BaseCallback):
    """Calls ``action(model)`` on the first step at or past ``first``, then every ``every`` steps after it.

    Args:
        every: Policy steps between calls (>= 1).
        first: The step count of the first call (a resumed run continues the schedule).
        action: What to do with the model.
        at_rollout_start: Call it, once due, at the next rollout's start instead of on a step: for ARS,
            whose iteration is one rollout, so the model is between iterations (its weights updated, no
            candidate's episode begun).
    """

    def __init__(self, every: int, first: int, action: Callable[[Any], None], at_rollout_start: bool = False) -> None:
        super().__init__()
        if every < 1:
            raise ValueError(f"every must be >= 1 policy step, got {every}")
        self.every = every
        self.next_call = first
        self._action = action
        self._at_rollout_start = at_rollout_start

    def _due(self) -> None:
        steps = self.model.num_timesteps
        if steps >= self.next_call:
            self._action(self.model)
            self.next_call = (steps // self.every + 1) * self.every

    def _on_step(self) -> bool:
        if not self._at_rollout_start:
            self._due()
        return True

    def _on_rollout_start(self) -> None:
        if self._at_rollout_start:
            self._due()


class ValidationCallback(PeriodicCallback):
    """Validates the model (``action``: the validation episodes, the best checkpoint kept) every ``every`` steps."""


class CheckpointCallback(PeriodicCallback):
    """Saves a resumable checkpoint (``action``: model, buffer, normalization, progress, swapped in whole)."""

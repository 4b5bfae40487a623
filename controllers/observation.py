"""Decode the env's flat observation by its published layout, never by fixed indices."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from puma_envs.constants import N_JOINTS

REQUIRED_KEYS = ("q", "qd", "q_ref", "qd_ref", "qdd_ref", "preview", "time")


@dataclass(frozen=True)
class ObservationLayout:
    """Where each quantity sits in the observation.

    Attributes:
        slices: ``env.unwrapped.obs_slices`` (name -> slice).
        preview_steps: Steps ahead of each preview row (``env.unwrapped.preview_steps``).
        control_dt: The env's control period (s).
    """

    slices: Mapping[str, slice]
    preview_steps: tuple[int, ...]
    control_dt: float

    def __post_init__(self) -> None:
        missing = [k for k in REQUIRED_KEYS if k not in self.slices]
        if missing:
            raise ValueError(f"observation layout lacks {missing}; a puma_envs layout has {list(REQUIRED_KEYS)}")
        size = self.slices["preview"].stop - self.slices["preview"].start
        if size != N_JOINTS * len(self.preview_steps):
            raise ValueError(f"preview slice holds {size} values, expected 6 x {len(self.preview_steps)} preview steps")

    @classmethod
    def from_env(cls, env: Any) -> ObservationLayout:
        """Read the layout from a (possibly wrapped) ``PumaTrackingEnv``."""
        base = getattr(env, "unwrapped", env)
        return cls(dict(base.obs_slices), tuple(base.preview_steps), float(base.control_dt))

    def preview_rows(self, steps: Sequence[int]) -> list[int]:
        """Row indices of the given steps ahead in the preview block.

        Raises:
            ValueError: If a step is not previewed (the message lists what is).
        """
        missing = [s for s in steps if s not in self.preview_steps]
        if missing:
            raise ValueError(
                f"the observation previews steps {list(self.preview_steps)}, but {missing} are needed;"
                f" make the env with preview_steps including {sorted(set(steps))}"
            )
        return [self.preview_steps.index(s) for s in steps]

    def split(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """Views of one observation: q, qd, q_ref, qd_ref, qdd_ref (6,), preview (n, 6), time ()."""
        s = self.slices
        return {
            "q": obs[s["q"]],
            "qd": obs[s["qd"]],
            "q_ref": obs[s["q_ref"]],
            "qd_ref": obs[s["qd_ref"]],
            "qdd_ref": obs[s["qdd_ref"]],
            "preview": obs[s["preview"]].reshape(len(self.preview_steps), N_JOINTS),
            "time": obs[s["time"]][0],
        }

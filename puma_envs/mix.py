"""A training-time episode mix: each episode drawn from one of two scenarios."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from puma_envs.scenario import SCENARIOS


class ScenarioMix(gym.Wrapper[np.ndarray, np.ndarray, np.ndarray, np.ndarray]):
    """Draw each episode from ``scenarios[1]`` with probability ``fraction``, else from ``scenarios[0]``.

    The choice has its own generator, seeded by the first ``reset(seed=...)``, so a
    seeded run makes the same choices every time; the env's RNG draws the episode.
    """

    def __init__(self, env: gym.Env, scenarios: Sequence[str], fraction: float) -> None:
        names = tuple(scenarios)
        if len(names) != 2 or not all(isinstance(n, str) for n in names):
            raise ValueError(f"scenarios must be two scenario names, got {scenarios!r}")
        unknown = [n for n in names if n not in SCENARIOS]
        if unknown:
            raise ValueError(f"unknown scenarios {unknown}; choose from {sorted(SCENARIOS)}")
        if not (isinstance(fraction, (int, float)) and 0.0 <= fraction <= 1.0):
            raise ValueError(f"fraction must be a number in [0, 1], got {fraction!r}")
        super().__init__(env)
        self._scenarios = names
        self._fraction = float(fraction)
        self._choice = np.random.default_rng(0)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        if seed is not None:
            # Not default_rng(seed): that is the env's own stream, and the choice would echo its first draw.
            self._choice = np.random.default_rng([seed, 1])
        name = self._scenarios[1] if self._choice.random() < self._fraction else self._scenarios[0]
        return self.env.reset(seed=seed, options={**(options or {}), "scenario": name})

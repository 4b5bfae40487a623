"""A scenario at a difficulty d in [0, 1], for training curricula: every perturbation's size moved towards none.

d = 1 is the scenario as registered. Below it, each size in :data:`NEUTRAL` moves
linearly towards its neutral value n, x(d) = n + d (x - n), for a number and for
both ends of a ``{"uniform": [low, high]}`` range alike: the payload mass towards
0 kg, an inertia or friction factor towards 1, a disturbance's amplitude and a
noise's standard deviation towards 0. At d = 0 an episode is the scenario's motion
on the exact arm, undisturbed. What is not a perturbation's size (the reference
motion, durations, start times, the noise's bandwidth, the payload's offset, the
nominal model) is left as it is, so a seed draws the same motion at every d: its
ranges shrink, the draws from the generator stay in step.

The held-out evaluation suites never pass through here; training's curriculum
(``puma-train --curriculum-start``) does.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import gymnasium as gym
import numpy as np

from puma_envs.scenario import Scenario, resolve_scenario

NEUTRAL: dict[str, dict[str, float]] = {
    # mismatch
    "payload": {"mass": 0.0},
    "scale_inertia": {"factor": 1.0},
    "friction": {"viscous": 0.0, "coulomb": 0.0},
    "scale_friction": {"factor": 1.0},
    "rotor_inertia": {"factor": 1.0},
    # A different arm, not a size: it stays (its model is usually the nominal one too).
    "realistic_arm": {},
    # disturbances
    "output_step": {"amplitude": 0.0},
    "torque_step": {"amplitude": 0.0},
    "torque_impulse": {"amplitude": 0.0},
    "torque_sine": {"amplitude": 0.0},
    "torque_noise": {"amplitude": 0.0},
    "sensor_noise": {"position_std": 0.0, "velocity_std": 0.0},
    "payload_pickup": {"mass": 0.0},
}
"""Per mismatch or disturbance ``kind``: the fields that size it, and the value each takes at d = 0.
Every kind has an entry (``tests/test_difficulty.py`` checks), so a new kind cannot slip through at full size."""


def check_difficulty(d: Any) -> float:
    """``d`` as a float in [0, 1], or a ValueError naming the range."""
    if isinstance(d, bool) or not isinstance(d, (int, float, np.integer, np.floating)) or not 0.0 <= d <= 1.0:
        raise ValueError(f"difficulty must be a number in [0, 1], got {d!r}")
    return float(d)


def at_difficulty(scenario: Scenario, d: float) -> Scenario:
    """``scenario`` with every perturbation's size at difficulty ``d`` (the module's rule); itself at d = 1.

    Raises:
        ValueError: If ``d`` is not in [0, 1].
    """
    return _at_difficulty(scenario, check_difficulty(d))


@functools.lru_cache(maxsize=64)
def _at_difficulty(scenario: Scenario, d: float) -> Scenario:
    # Cached after the check: True == 1.0 as a key, so a cache in front of it would let True through.
    if d == 1.0:
        return scenario
    raw = scenario.to_json()
    for group in ("mismatch", "disturbances"):
        raw[group] = [_scaled(entry, d) for entry in raw[group]]
    raw["name"] = f"{scenario.name}@d={d:g}"
    raw["description"] = f"{scenario.description} At difficulty {d:g} (puma_envs.difficulty)."
    return Scenario.from_json(raw)


def _scaled(entry: dict[str, Any], d: float) -> dict[str, Any]:
    sizes = NEUTRAL[entry["kind"]]
    return {key: _toward(value, sizes[key], d) if key in sizes else value for key, value in entry.items()}


def _toward(value: Any, neutral: float, d: float) -> Any:
    if isinstance(value, list):
        return [_toward(v, neutral, d) for v in value]
    if isinstance(value, dict):
        low, high = value["uniform"]
        return {"uniform": [_toward(low, neutral, d), _toward(high, neutral, d)]}
    moved = neutral + d * (value - neutral)
    # A factor of 1 +/- 0.2 at d must not leave its range by rounding: clamp to the segment it moves on.
    return min(max(moved, min(neutral, value)), max(neutral, value)) if math.isfinite(moved) else value


class Difficulty(gym.Wrapper[np.ndarray, np.ndarray, np.ndarray, np.ndarray]):
    """Draw each episode from its scenario at the wrapper's difficulty (:func:`at_difficulty`).

    The scenario is the one a reset names (``options["scenario"]``, as
    :class:`~puma_envs.mix.ScenarioMix` gives it), else the env's scenario when the
    wrapper was built. :meth:`set_difficulty` takes effect from the next reset.
    """

    def __init__(self, env: gym.Env, difficulty: float = 1.0) -> None:
        self._difficulty = check_difficulty(difficulty)
        super().__init__(env)
        # Read once: the env's own scenario becomes the scaled one after the first reset.
        self._base: Scenario = env.unwrapped.scenario  # type: ignore[attr-defined]

    @property
    def difficulty(self) -> float:
        """The difficulty of the next episodes, in [0, 1]."""
        return self._difficulty

    def set_difficulty(self, difficulty: float) -> None:
        """Draw the episodes from the next reset on at ``difficulty`` (in [0, 1])."""
        self._difficulty = check_difficulty(difficulty)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        options = dict(options or {})
        base = resolve_scenario(options["scenario"]) if "scenario" in options else self._base
        options["scenario"] = at_difficulty(base, self._difficulty)
        return self.env.reset(seed=seed, options=options)

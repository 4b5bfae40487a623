"""Shared fixtures and helpers for the test suite."""

from __future__ import annotations

import dataclasses
import os
import warnings
from collections.abc import Callable
from typing import Any

# Read when ray is first imported: keeps every local Ray instance of the suite on 127.0.0.1
# (without it Ray 2.60 advertises the machine's interface address, measured).
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")

import gymnasium as gym
import numpy as np
import pytest

import puma_envs
from puma_envs.constants import N_JOINTS
from puma_envs.scenario import Episode, Scenario

ENV_IDS = sorted(puma_envs.ENV_IDS)


@pytest.fixture
def rng() -> np.random.Generator:
    """A fixed-seed generator, so every test is reproducible."""
    return np.random.default_rng(12345)


def make(env_id: str = "PumaTracking-v0", **kwargs: object) -> gym.Env:
    """gym.make with the registered id, returning the wrapped env."""
    return gym.make(env_id, **kwargs)


# The one warning the checkers may give: actions are in physical units (README: RL users
# wrap with gymnasium.wrappers.RescaleAction).
NORMALIZE_ADVICE = "symmetric and normalized"


def unexpected_warnings(caught: list[warnings.WarningMessage]) -> list[str]:
    return [str(w.message) for w in caught if NORMALIZE_ADVICE not in str(w.message)]


def random_actions(env: gym.Env, rng: np.random.Generator, n: int) -> list[np.ndarray]:
    """Actions that move the arm without diverging within a few hundred steps."""
    if env.unwrapped.action_mode == "outer_loop":
        scale = np.full(N_JOINTS, 20.0)  # rad/s^2
    else:
        # The wrist's inertia is tiny (M(0)[5, 5] ~ 4e-5 kg m^2): N m there is a lot.
        scale = np.array([5.0, 5.0, 2.0, 1e-2, 1e-2, 1e-3])
    return [rng.uniform(-1.0, 1.0, N_JOINTS) * scale for _ in range(n)]


def paper_tracking_drawn_by(draw: Callable[[Callable[[], Episode], np.random.Generator], Episode]) -> Scenario:
    """paper-tracking whose episodes come from ``draw(sample, rng)``, ``sample()`` being its own draw.

    For reset paths no registered scenario reaches (another nominal arm, a failing draw).
    """

    @dataclasses.dataclass(frozen=True)
    class Drawn(Scenario):
        def sample(self, rng: np.random.Generator, control_dt: float) -> Episode:
            return draw(lambda: Scenario.sample(self, rng, control_dt), rng)

    paper = puma_envs.SCENARIOS["paper-tracking"]
    return Drawn(**{f.name: getattr(paper, f.name) for f in dataclasses.fields(paper)})


def episode_result(policy: str, scenario: str, seed: int, spec: dict[str, Any], error: float, **fields: Any) -> Any:
    """A synthetic EpisodeResult for report tests: the named fields, a tracked episode's defaults for the rest."""
    from baselines.results import EpisodeResult

    joints = [error] * 6
    values: dict[str, Any] = {
        "key": f"{policy}/{scenario}/{seed}",
        "job": {"policy": spec},
        "policy": policy,
        "scenario": scenario,
        "seed": seed,
        "episode_digest": "",
        "termination_reason": "",
        "steps": 1,
        "payload_kg": 0.0,
        "inertia_scale": 1.0,
        "diverged": False,
        "overall_rms_error": error,
        "overall_max_error": error,
        "rms_error": joints,
        "max_error": joints,
        "itae": joints,
        "rms_torque": joints,
        "peak_torque": joints,
        "saturation": [0.0] * 6,
        "recovery_time": [None] * 6,
    }
    values.update(fields)
    return EpisodeResult(**values)

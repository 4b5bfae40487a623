"""Soak: hundreds of randomized episodes without an exception, a memory leak or a leaked PyBullet client.

Slow, so behind a marker:  .venv/bin/python -m pytest -m soak tests/test_soak.py
"""

from __future__ import annotations

import os

import gymnasium as gym
import numpy as np
import pybullet
import pytest

import puma_envs  # noqa: F401  (registers the environments)
from puma_envs.env import OBSERVATION_EXTRAS

pytestmark = pytest.mark.soak


def _rss_mb() -> float:
    """Resident set size of this process now (MB), from /proc."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * 4096 / 2**20


def _open_files() -> int:
    """File descriptors this process holds (each arm is loaded from an in-memory file)."""
    return len(os.listdir("/proc/self/fd"))


def _open_clients(limit: int = 64) -> int:
    """PyBullet physics clients this process still holds."""
    return sum(pybullet.getConnectionInfo(physicsClientId=i)["isConnected"] for i in range(limit))


@pytest.mark.parametrize("env_id", ["PumaTracking-v0", "PumaTrackingOuterLoop-v0"])
@pytest.mark.parametrize("repeat", [1, 10])
def test_hundreds_of_random_episodes_leak_nothing(env_id: str, repeat: int) -> None:
    """150 train episodes with random actions, and 100 make/close cycles: no growth in RSS, clients or open files."""
    rng = np.random.default_rng(0)
    clients, files = _open_clients(), _open_files()
    env = gym.make(env_id, scenario="train", action_repeat=repeat, observation_extras=OBSERVATION_EXTRAS)
    high = env.action_space.high
    rss = []
    for episode in range(150):
        obs, _ = env.reset(seed=episode)
        for _ in range(2000 // repeat):
            obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 6) * high * 0.01)
            assert np.isfinite(reward)
            assert np.all(np.isfinite(obs)) or (terminated and info["termination_reason"])
            if terminated or truncated:
                break
        if episode in (20, 149):
            rss.append(_rss_mb())
    env.close()
    env.close()  # closing twice is safe
    for _ in range(100):
        gym.make(env_id, scenario="robustness").close()
    assert _open_clients() == clients
    assert _open_files() == files
    assert rss[1] - rss[0] < 30.0, f"RSS grew from {rss[0]:.0f} to {rss[1]:.0f} MB"

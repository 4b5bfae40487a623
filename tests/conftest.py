"""Shared fixtures and helpers for the test suite."""

from __future__ import annotations

import os

# Read when ray is first imported: keeps every local Ray instance of the suite on 127.0.0.1
# (without it Ray 2.60 advertises the machine's interface address, measured).
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")

import gymnasium as gym
import numpy as np
import pytest

import puma_envs

ENV_IDS = sorted(puma_envs.ENV_IDS)


@pytest.fixture
def rng() -> np.random.Generator:
    """A fixed-seed generator, so every test is reproducible."""
    return np.random.default_rng(12345)


def make(env_id: str = "PumaTracking-v0", **kwargs: object) -> gym.Env:
    """gym.make with the registered id, returning the wrapped env."""
    return gym.make(env_id, **kwargs)

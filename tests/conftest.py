"""Shared fixtures and helpers for the test suite."""

from __future__ import annotations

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

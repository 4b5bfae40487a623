"""Policy factories for tests/test_external.py: what an outside user would write."""

from __future__ import annotations

from typing import Any

import numpy as np

from controllers.registry import make_policy


def make_ctc(env: Any) -> Any:
    """The registered ctc law, built by a user's factory."""
    return make_policy("ctc", env)


class _Broken:
    """Acts like ctc except on ``paper-output-disturbance``, where it misbehaves in the chosen way."""

    def __init__(self, env: Any, how: str) -> None:
        self._ctc = make_policy("ctc", env)
        self._how = how
        self._bad = env.unwrapped.scenario.name == "paper-output-disturbance"

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True) -> Any:
        action, state = self._ctc.predict(obs, state, episode_start, deterministic)
        if not self._bad:
            return action, state
        if self._how == "shape":
            return action[:5], state
        if self._how == "nan":
            return np.full_like(action, np.nan), state
        raise RuntimeError("the user's policy broke")


def wrong_shape(env: Any) -> Any:
    return _Broken(env, "shape")


def nan_action(env: Any) -> Any:
    return _Broken(env, "nan")


def raises(env: Any) -> Any:
    return _Broken(env, "raise")


def not_a_policy(env: Any) -> Any:
    return 42

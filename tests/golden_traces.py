"""Golden traces: fixed (scenario, seed, actions) runs whose every bit a speed-up must preserve.

python -m tests.golden_traces   # rewrite tests/golden/traces.npz (only for a deliberate physics change)
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np

import puma_envs  # noqa: F401  (registers the environments)
from puma_envs.env import OBSERVATION_EXTRAS

GOLDEN = Path(__file__).with_name("golden") / "traces.npz"
STEPS = 150

CASES = {
    "torque-paper-output-disturbance": ("PumaTracking-v0", "paper-output-disturbance", 0, 1),
    "outer-robustness-1003": ("PumaTrackingOuterLoop-v0", "robustness", 1003, 1),
    "outer-train-5-repeat10": ("PumaTrackingOuterLoop-v0", "train", 5, 10),
    "torque-train-7-repeat10": ("PumaTracking-v0", "train", 7, 10),
    "outer-realistic-arm": ("PumaTrackingOuterLoop-v0", "realistic-arm", 0, 1),
}
"""name -> (env id, scenario, seed, action_repeat)."""


def _actions(env: gym.Env, n: int) -> np.ndarray:
    """A fixed sequence of moderate actions: gravity-sized torques, or accelerations of tens of rad/s^2."""
    rng = np.random.default_rng(20261214)
    if env.unwrapped.action_mode == "outer_loop":
        scale = np.full(6, 30.0)
    else:
        scale = np.array([5.0, 40.0, 5.0, 0.05, 0.05, 0.005])
    return rng.uniform(-1.0, 1.0, (n, 6)) * scale


def trace(name: str) -> np.ndarray:
    """Observations and rewards of one case, stacked as rows (obs..., reward)."""
    env_id, scenario, seed, repeat = CASES[name]
    env = gym.make(env_id, scenario=scenario, action_repeat=repeat, observation_extras=OBSERVATION_EXTRAS)
    obs, _ = env.reset(seed=seed)
    rows = [np.append(obs, 0.0)]
    for action in _actions(env, STEPS):
        obs, reward, terminated, truncated, _ = env.step(action)
        rows.append(np.append(obs, reward))
        if terminated or truncated:
            break
    env.close()
    return np.array(rows)


if __name__ == "__main__":
    GOLDEN.parent.mkdir(exist_ok=True)
    np.savez_compressed(GOLDEN, **{name: trace(name) for name in CASES})
    print(f"wrote {GOLDEN}")

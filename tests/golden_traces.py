"""Golden traces: fixed (scenario, seed, actions) runs whose every bit a speed-up must preserve.

python -m tests.golden_traces   # rewrite tests/golden/traces.npz (only for a deliberate physics change)

Two kinds of case: :data:`CASES` drive the env with a fixed sequence of
random actions; :data:`LAW_CASES` close the loop with each registered
classical law, so the laws' arithmetic is pinned as well as the env's.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np

import puma_envs  # noqa: F401  (registers the environments)
from controllers.registry import CONTROLLER_NAMES, make_policy
from puma_envs.env import OBSERVATION_EXTRAS

GOLDEN = Path(__file__).with_name("golden") / "traces.npz"
STEPS = 150
LAW_STEPS = 400

CASES = {
    "torque-paper-output-disturbance": ("PumaTracking-v0", "paper-output-disturbance", 0, 1),
    "outer-robustness-1003": ("PumaTrackingOuterLoop-v0", "robustness", 1003, 1),
    "outer-train-5-repeat10": ("PumaTrackingOuterLoop-v0", "train", 5, 10),
    "torque-train-7-repeat10": ("PumaTracking-v0", "train", 7, 10),
    "outer-realistic-arm": ("PumaTrackingOuterLoop-v0", "realistic-arm", 0, 1),
}
"""name -> (env id, scenario, seed, action_repeat)."""

LAW_CASES = {
    f"{law}-{scenario}": (law, env_id, scenario, seed)
    for law in CONTROLLER_NAMES
    for env_id, scenario, seed in (
        ("PumaTrackingOuterLoop-v0", "robustness", 1001),
        ("PumaTracking-v0", "robustness-realistic", 1002),
        ("PumaTrackingOuterLoop-v0", "generalization", 2001),
    )
}
"""name -> (classical law, env id, scenario, seed): the law's first :data:`LAW_STEPS` control periods."""


def _actions(env: gym.Env, n: int) -> np.ndarray:
    """A fixed sequence of moderate actions: gravity-sized torques, or accelerations of tens of rad/s^2."""
    rng = np.random.default_rng(20261214)
    if env.unwrapped.action_mode == "outer_loop":
        scale = np.full(6, 30.0)
    else:
        scale = np.array([5.0, 40.0, 5.0, 0.05, 0.05, 0.005])
    return rng.uniform(-1.0, 1.0, (n, 6)) * scale


def _trace_actions(name: str) -> np.ndarray:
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


def _trace_law(name: str) -> np.ndarray:
    law, env_id, scenario, seed = LAW_CASES[name]
    env = gym.make(env_id, scenario=scenario)
    policy = make_policy(law, env)
    obs, _ = env.reset(seed=seed)
    rows, state = [np.concatenate([obs, np.zeros(7)])], None
    for k in range(LAW_STEPS):
        action, state = policy.predict(obs, state=state, episode_start=np.array([k == 0]), deterministic=True)
        obs, reward, terminated, truncated, info = env.step(action)
        rows.append(np.concatenate([obs, [reward], info["torque"]]))
        if terminated or truncated:
            break
    env.close()
    return np.array(rows)


def trace(name: str) -> np.ndarray:
    """Observations and rewards of one case, stacked as rows (obs..., reward[, applied torque])."""
    return _trace_actions(name) if name in CASES else _trace_law(name)


ALL_CASES = (*CASES, *LAW_CASES)
"""Every case's name."""


if __name__ == "__main__":
    GOLDEN.parent.mkdir(exist_ok=True)
    np.savez_compressed(GOLDEN, **{name: trace(name) for name in ALL_CASES})
    print(f"wrote {GOLDEN}")

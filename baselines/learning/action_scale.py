"""Per-joint action scales for pure learners, from what a classical law needs on the training distribution.

An outer-loop action is a joint acceleration. The env's box (``accel_limits``,
1e4 rad/s^2 on every joint by default) is wide enough for the paper's
high-gain responses, so a network whose output of 1 means the whole box throws
the arm about as soon as it explores. The scale a tracking policy needs is
set by physics: the reference's accelerations, the feedback that rejects the
training disturbances (an output step of up to 0.1 rad times the loop's
stiffness), and the compensation of a payload and inertia the nominal
linearizer does not know. The computed-torque law commands exactly that sum
every period, so the scale is measured from it: the largest acceleration
``ctc`` commands per joint over a set of ``train`` episodes, with headroom.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from controllers.registry import make_policy
from puma_envs import DEFAULT_ENV_ID

ACTION_SCALE_LAW = "ctc"
"""The classical law whose commands size the scale: textbook computed torque, the
pure learner's natural reference (a learner that tracks like it needs what it needs)."""

ACTION_SCALE_SEEDS = tuple(range(10))
"""``train`` seeds the scale is measured on (training seeds, never validation or evaluation)."""

ACTION_SCALE_HEADROOM = 1.5
"""Factor above the law's largest command: room for feedback on larger errors than the law's."""


def commanded_accelerations(
    law: str,
    env_id: str,
    scenario: str,
    seeds: Sequence[int],
    env_kwargs: dict[str, Any] | None = None,
    about_feedforward: bool = False,
) -> np.ndarray:
    """The outer-loop accelerations a classical law commands, every control period.

    Args:
        law: A registered controller name.
        env_id: An outer-loop env id.
        scenario: Scenario name.
        seeds: Reset seeds, one episode each.
        env_kwargs: Extra keyword arguments for ``gym.make``.
        about_feedforward: Subtract the observation's reference acceleration: the feedback the law adds.

    Returns:
        Commands (rad/s^2), shape (periods over all episodes, 6).

    Raises:
        ValueError: If the env is not in outer-loop mode.
    """
    env = gym.make(env_id, scenario=scenario, **(env_kwargs or {}))
    try:
        base: Any = env.unwrapped
        if base.action_mode != "outer_loop":
            raise ValueError(f"commanded accelerations need an outer_loop env, got {env_id!r} ({base.action_mode})")
        policy = make_policy(law, env)
        qdd_ref = base.obs_slices["qdd_ref"]
        rows = []
        for seed in seeds:
            obs, _ = env.reset(seed=int(seed))
            start, done = True, False
            while not done:
                action, _ = policy.predict(obs, episode_start=np.array([start]))
                start = False
                command = np.asarray(action, dtype=np.float64)
                rows.append(command - obs[qdd_ref] if about_feedforward else command)
                obs, _, terminated, truncated, _ = env.step(action)
                done = terminated or truncated
        return np.asarray(rows)
    finally:
        env.close()


def physical_action_scale(
    env_id: str = DEFAULT_ENV_ID,
    scenario: str = "train",
    law: str = ACTION_SCALE_LAW,
    seeds: Sequence[int] = ACTION_SCALE_SEEDS,
    headroom: float = ACTION_SCALE_HEADROOM,
    about_feedforward: bool = False,
) -> np.ndarray:
    """Acceleration per unit network action, per joint (rad/s^2): headroom x the law's largest command.

    With ``about_feedforward``, the largest feedback the law adds to the reference
    acceleration: the scale of a network action centred on the feedforward.

    Returns:
        Shape (6,), capped at the env's action bound.

    Raises:
        ValueError: If ``headroom`` is below 1 (the law's own commands would be clipped).
    """
    if not (np.isfinite(headroom) and headroom >= 1.0):
        raise ValueError(f"headroom must be a number >= 1, got {headroom!r}")
    commands = commanded_accelerations(law, env_id, scenario, seeds, about_feedforward=about_feedforward)
    env = gym.make(env_id)
    bound = np.asarray(env.unwrapped.actuator.action_bound, dtype=np.float64)  # type: ignore[attr-defined]
    env.close()
    return np.minimum(headroom * np.max(np.abs(commands), axis=0), bound)

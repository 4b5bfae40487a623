"""Pickling an env: a fresh env rebuilt from every constructor argument, without episode state."""

from __future__ import annotations

import numpy as np
import pytest

from puma_envs.constants import N_JOINTS
from puma_envs.env import PumaTrackingEnv

# The one warning we accept: actions are in physical units (README: RL users
# wrap with gymnasium.wrappers.RescaleAction).


def test_a_pickled_env_rebuilds_itself_from_every_argument_without_episode_state() -> None:
    """pickle gives a fresh env built from all the original's arguments: the same config, the same first observation."""
    import pickle

    kwargs = {
        "action_mode": "outer_loop",
        "scenario": "robustness",
        "control_dt": 2e-3,
        "substeps": 2,
        "action_repeat": 3,
        "torque_limits": 50.0,
        "accel_limits": 400.0,
        "preview_steps": (5, 10),
        "observation_extras": ("error_integral",),
        "reward_weights": {"velocity": 0.5},
        "render_mode": "rgb_array",
    }
    env = PumaTrackingEnv(**kwargs)
    obs, _ = env.reset(seed=1003)
    env.step(np.zeros(N_JOINTS))
    copy = pickle.loads(pickle.dumps(env))
    assert copy.config == env.config and copy.scenario.name == "robustness" and copy.plant.substeps == 2
    with pytest.raises(RuntimeError, match="reset"):
        copy.step(np.zeros(N_JOINTS))  # no episode state travels
    copy_obs, _ = copy.reset(seed=1003)
    np.testing.assert_array_equal(copy_obs, obs)
    env.close()
    copy.close()

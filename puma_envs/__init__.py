"""puma-envs: a PyBullet PUMA 560 joint-tracking benchmark for Gymnasium.

Importing the package registers the environments (see :data:`ENV_IDS`).
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from puma_envs.env import ACTION_MODES, PumaTrackingEnv
from puma_envs.model import PAPER_ARM, ArmParameters, RigidBodyModel
from puma_envs.scenario import Scenario, list_scenarios
from puma_envs.urdf import shipped_urdf_path

__version__ = "0.1.0"

PUMA560_URDF: str = str(shipped_urdf_path())
"""Path of the shipped URDF (the paper's arm; rotor inertia is added by the plant)."""

ENV_IDS: dict[str, dict[str, object]] = {
    "PumaTracking-v0": {"action_mode": "torque"},
    "PumaTrackingOuterLoop-v0": {"action_mode": "outer_loop"},
}
"""Registered environment ids and the keyword arguments they fix."""

for _env_id, _kwargs in ENV_IDS.items():
    if _env_id not in registry:
        register(id=_env_id, entry_point="puma_envs.env:PumaTrackingEnv", kwargs=dict(_kwargs))

__all__ = [
    "ACTION_MODES",
    "ENV_IDS",
    "PAPER_ARM",
    "PUMA560_URDF",
    "ArmParameters",
    "PumaTrackingEnv",
    "RigidBodyModel",
    "Scenario",
    "list_scenarios",
]

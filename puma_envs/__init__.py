"""puma-envs: a PyBullet PUMA 560 joint-tracking benchmark for Gymnasium.

Importing the package registers the environments (see :data:`ENV_IDS`).
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from puma_envs.env import ACTION_MODES, PumaTrackingEnv
from puma_envs.model import PAPER_ARM, ArmParameters, RigidBodyModel
from puma_envs.scenario import (
    EVALUATION_SUITES,
    SCENARIOS,
    SWEEPS,
    Scenario,
    Suite,
    evaluation_suite,
    list_scenarios,
)
from puma_envs.urdf import shipped_urdf_path

__version__ = "0.1.0"

PUMA560_URDF: str = str(shipped_urdf_path())
"""Path of the shipped URDF (the paper's arm; rotor inertia is added by the plant)."""


def _camel(name: str) -> str:
    return "".join(part.capitalize() for part in name.split("-"))


ENV_ID_OF_MODE: dict[str, str] = {"torque": "PumaTracking-v0", "outer_loop": "PumaTrackingOuterLoop-v0"}
"""The default env id of each action mode (the paper's tracking scenario)."""

DEFAULT_ENV_ID: str = ENV_ID_OF_MODE["outer_loop"]
"""The env id a classical law, a job or a benchmark runs in unless told otherwise: the outer loop."""

ENV_IDS: dict[str, dict[str, object]] = {env_id: {"action_mode": mode} for mode, env_id in ENV_ID_OF_MODE.items()}
_SWEEP_NAMES = {s.name for family in SWEEPS.values() for s in family.values()}
for _name in SCENARIOS:
    # The default ids above already use paper-tracking; sweep points resolve by name only.
    if _name != "paper-tracking" and _name not in _SWEEP_NAMES:
        ENV_IDS[f"PumaTracking{_camel(_name)}-v0"] = {"action_mode": "torque", "scenario": _name}
        ENV_IDS[f"PumaTrackingOuterLoop{_camel(_name)}-v0"] = {"action_mode": "outer_loop", "scenario": _name}
TRAINING_TASK_V1: dict[str, object] = {
    "action_mode": "outer_loop",
    "scenario": "train",
    "action_repeat": 10,
    "observation_extras": ("tracking_error", "error_integral"),
}
"""``PumaTrackingOuterLoopTrain-v1``: the training scenario with the env-side choices RL from scratch tracked
with: the outer loop, a 10 ms policy period (10 control periods per action) and the tracking-error and
error-integral observation blocks offered (a learner may read only some of them, as ``--obs-blocks`` does).
The rest of what worked (fixed observation scales, a feedforward-centred action, nominal episodes) belongs
to the learner and its wrappers (docs/learning.md)."""

ENV_IDS["PumaTrackingOuterLoopTrain-v1"] = TRAINING_TASK_V1
"""Registered environment ids and the keyword arguments they fix: both action modes
for every registered scenario, e.g. ``PumaTrackingPaperOutputDisturbance-v0``, and the
training task's ``-v1`` (:data:`TRAINING_TASK_V1`)."""

for _env_id, _kwargs in ENV_IDS.items():
    if _env_id not in registry:
        register(
            id=_env_id,
            entry_point="puma_envs.env:PumaTrackingEnv",
            vector_entry_point="puma_envs.vector:PumaTrackingVectorEnv",
            kwargs=dict(_kwargs),
        )

__all__ = [
    "ACTION_MODES",
    "DEFAULT_ENV_ID",
    "ENV_IDS",
    "ENV_ID_OF_MODE",
    "EVALUATION_SUITES",
    "PAPER_ARM",
    "PUMA560_URDF",
    "SWEEPS",
    "ArmParameters",
    "PumaTrackingEnv",
    "RigidBodyModel",
    "Scenario",
    "Suite",
    "evaluation_suite",
    "list_scenarios",
]

"""The training-time stack of a learned policy, as data: env, wrappers, normalization.

A :class:`PolicyStack` says how raw env observations become network inputs and
how network outputs become raw env actions. ``puma-train`` builds its training
envs from it and writes it into a model's manifest; :func:`baselines.learning.learned.load_policy`
rebuilds exactly the same stack from the manifest, so a loaded model acts on
raw observations and returns raw actions like any classical controller.
"""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

import puma_envs
from controllers.registry import RESIDUAL_BASES, TRAINABLE_BASES
from controllers.residual import (
    DEFAULT_RESIDUAL_FRACTION,
    ResidualAction,
    attach_residual,
    home_inertia,
    residual_accelerations,
    residual_scale,
    to_raw_action,
)
from puma_envs.env import PumaTrackingEnv

RESIDUAL_CHOICES = TRAINABLE_BASES
"""Classical laws ``puma-train --residual-on`` accepts (:data:`~controllers.registry.TRAINABLE_BASES`)."""


ENV_ARGUMENTS = tuple(name for name in inspect.signature(PumaTrackingEnv.__init__).parameters if name != "self")
"""Keyword arguments a stack may pass to the env (those of :class:`~puma_envs.env.PumaTrackingEnv`)."""


@dataclass(frozen=True)
class PolicyStack:
    """Everything between the env and the network.

    Attributes:
        env_id: Registered env id (its action mode).
        env_kwargs: Keyword arguments for ``gym.make`` (the scenario may be overridden).
        residual_on: A classical law from :data:`~controllers.registry.RESIDUAL_BASES`
            the network's action is added to, or None.
        residual_fraction: The residual bound, one value or one per joint (see
            :func:`~controllers.residual.residual_scale`).
        residual_accel: A residual bound per joint in rad/s^2 (e.g. from
            :func:`~controllers.registry.residual_budget_acceleration`), used instead of
            ``residual_fraction`` when set: the outer-loop residual per unit action,
            or in torque mode its torque at the zero pose, diag(A_hat(0)) * this (N m).
        network_accel: Outer-loop mode without a residual: a network action of 1
            is this acceleration per joint (rad/s^2, e.g. from
            :func:`~baselines.learning.action_scale.physical_action_scale`); None maps
            [-1, 1] to the whole action box.
        torque_accel_scale: Torque mode without a residual: a network action of 1
            is min(torque bound, A_hat_jj(0) * this) N m on joint j, i.e. about
            this acceleration (rad/s^2) on each joint alone; None maps [-1, 1] to
            the whole torque box. Without it the 4e-5 kg m^2 wrist sees
            5e5 rad/s^2 per unit action and no exploring policy survives a step.
        action_center: One of :data:`ACTION_CENTERS`. ``"feedforward"`` (outer loop, no residual):
            the network's action is centred on the reference acceleration of the observation,
            u = qdd_ref + network_accel * a, so a network output of 0 is the feedforward alone and
            its scale can be that of the feedback an accurate law adds (no classical law runs).
    """

    env_id: str
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    residual_on: str | None = None
    residual_fraction: float | tuple[float, ...] = DEFAULT_RESIDUAL_FRACTION
    torque_accel_scale: float | None = None
    residual_accel: tuple[float, ...] | None = None
    network_accel: tuple[float, ...] | None = None
    action_center: str = "none"

    def __post_init__(self) -> None:
        if self.action_center not in ACTION_CENTERS:
            raise ValueError(f"action_center must be one of {ACTION_CENTERS}, got {self.action_center!r}")
        outer = self.env_id in puma_envs.ENV_IDS and puma_envs.ENV_IDS[self.env_id]["action_mode"] == "outer_loop"
        if self.action_center == "feedforward" and (self.residual_on is not None or not outer):
            raise ValueError(
                "action_center='feedforward' needs an outer-loop env id and no residual_on,"
                f" got {self.env_id} with residual_on={self.residual_on!r}"
            )
        if self.env_id not in puma_envs.ENV_IDS:
            raise ValueError(f"unknown env id {self.env_id!r}; choose one of {sorted(puma_envs.ENV_IDS)}")
        if self.residual_on is not None and self.residual_on not in RESIDUAL_BASES:
            raise ValueError(f"residual_on must be one of {RESIDUAL_BASES} or None, got {self.residual_on!r}")
        # A manifest is untrusted data: only the env's own arguments may reach gym.make.
        unknown = sorted(set(self.env_kwargs) - set(ENV_ARGUMENTS))
        if unknown:
            raise ValueError(f"unknown env_kwargs {unknown}; the env takes {list(ENV_ARGUMENTS)}")
        for name, value, residual in (
            ("residual_accel", self.residual_accel, True),
            ("network_accel", self.network_accel, False),
        ):
            if value is None:
                continue
            if (self.residual_on is not None) != residual:
                raise ValueError(
                    f"{name} needs {'a' if residual else 'no'} residual_on, got {value!r} with"
                    f" residual_on={self.residual_on!r}"
                )
            residual_accelerations(name, value)

    def to_json(self) -> dict[str, Any]:
        """The manifest's ``stack`` entry (``action_center`` only when set: older manifests stay as they were)."""
        data = {
            "env_id": self.env_id,
            "env_kwargs": _jsonable(dict(self.env_kwargs)),
            "residual_on": self.residual_on,
            "residual_fraction": _jsonable(self.residual_fraction),
            "torque_accel_scale": self.torque_accel_scale,
            "residual_accel": _jsonable(self.residual_accel),
            "network_accel": _jsonable(self.network_accel),
        }
        if self.action_center != "none":
            data["action_center"] = self.action_center
        return data

    @classmethod
    def from_json(cls, raw: Mapping[str, Any]) -> PolicyStack:
        """Parse a manifest's ``stack`` entry (plain JSON data; nothing is executed)."""
        unknown = set(raw) - set(STACK_FIELDS)
        if unknown or "env_id" not in raw:
            raise ValueError(f"a stack needs env_id and may have {list(STACK_FIELDS[1:])}; got {raw}")
        kwargs = dict(raw.get("env_kwargs", {}))
        for key in ("preview_steps", "observation_extras"):
            if key in kwargs:
                kwargs[key] = tuple(kwargs[key])
        return cls(
            env_id=str(raw["env_id"]),
            env_kwargs=kwargs,
            residual_on=raw.get("residual_on"),
            residual_fraction=_fraction(raw.get("residual_fraction", DEFAULT_RESIDUAL_FRACTION)),
            torque_accel_scale=None if raw.get("torque_accel_scale") is None else float(raw["torque_accel_scale"]),
            residual_accel=_floats(raw.get("residual_accel")),
            network_accel=_floats(raw.get("network_accel")),
            action_center=str(raw.get("action_center", "none")),
        )

    def make_env(self, scenario: str | None = None, **overrides: Any) -> gym.Env:
        """The raw env of this stack (inner loop attached for a residual), optionally on another scenario."""
        kwargs = {**self.env_kwargs, **overrides}
        if scenario is not None:
            kwargs["scenario"] = scenario
        env = gym.make(self.env_id, **kwargs)
        self.prepare_env(env)
        return env

    def network_env(self, env: gym.Env) -> gym.Env:
        """The network's view of a raw env of this stack: actions in [-1, 1]^6.

        A residual stack is :class:`~controllers.residual.ResidualAction` (it
        attaches the law), the same wrapper rl-baselines3-zoo and user code build;
        otherwise :class:`NetworkActions`.
        """
        if self.residual_on is not None:
            return ResidualAction(env, self.residual_on, self.residual_fraction, self.residual_accel)
        return NetworkActions(env, self)

    def raw_env(self) -> gym.Env:
        """``gym.make`` of this stack's env id and kwargs, nothing attached."""
        return gym.make(self.env_id, **self.env_kwargs)

    def prepare_env(self, env: gym.Env) -> None:
        """Attach what must run inside the env every control period (a residual's classical law)."""
        if self.residual_on is not None:
            attach_residual(env, self.residual_on)

    def action_map(self, env: gym.Env) -> tuple[np.ndarray, np.ndarray]:
        """(offset, scale) with raw action = offset + scale * a for a network action a in [-1, 1]^6."""
        if self.residual_on is not None:
            scale = residual_scale(env, self.residual_fraction, self.residual_accel)
            return np.zeros_like(scale), scale
        space: Any = env.action_space
        low, high = np.asarray(space.low, dtype=np.float64), np.asarray(space.high, dtype=np.float64)
        base: Any = env.unwrapped
        if self.torque_accel_scale is not None and base.action_mode == "torque":
            return np.zeros_like(high), np.minimum(high, home_inertia(env) * self.torque_accel_scale)
        if self.network_accel is not None and base.action_mode == "outer_loop":
            return np.zeros_like(high), np.minimum(high, np.asarray(self.network_accel, dtype=np.float64))
        return (high + low) / 2.0, (high - low) / 2.0

    def center(self, env: gym.Env) -> slice | None:
        """Where in a raw observation of ``env`` the action's centre is (``qdd_ref``), or None (no centre)."""
        if self.action_center == "none":
            return None
        base: Any = env.unwrapped
        return base.obs_slices["qdd_ref"]


ACTION_CENTERS = ("none", "feedforward")
"""What a pure learner's network action is centred on: the action box's middle, or the reference acceleration."""

STACK_FIELDS = tuple(f.name for f in dataclasses.fields(PolicyStack))
"""The keys of a manifest's ``stack`` entry."""


class NetworkActions(gym.Wrapper[np.ndarray, np.ndarray, np.ndarray, np.ndarray]):
    """The training-time view of a stack's env: actions in [-1, 1]^6, mapped by :meth:`PolicyStack.action_map`
    (and centred on the last observation's reference acceleration, with ``action_center="feedforward"``)."""

    def __init__(self, env: gym.Env, stack: PolicyStack) -> None:
        super().__init__(env)
        self._offset, self._scale = stack.action_map(env)
        self._center = stack.center(env)
        self._last: np.ndarray | None = None
        self.action_space = gym.spaces.Box(-1.0, 1.0, self._offset.shape, dtype=np.float32)

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._last = obs
        return obs, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(self.action(action))
        self._last = obs
        return obs, reward, terminated, truncated, info

    def action(self, action: np.ndarray) -> np.ndarray:
        """The raw env action of a network action (the last observation gives the centre)."""
        return to_raw_action(action, centered_offset(self._offset, self._center, self._last), self._scale)


def centered_offset(offset: np.ndarray, center: slice | None, obs: np.ndarray | None) -> np.ndarray:
    """The action map's offset plus the raw observation's centre entries (one (6,) or a batch (n, 6))."""
    if center is None:
        return offset
    if obs is None:
        raise RuntimeError("a feedforward-centred action needs an observation first: call reset()")
    return offset + np.asarray(obs, dtype=np.float64)[..., center]


def _floats(raw: Any) -> tuple[float, ...] | None:
    """A per-joint bound from JSON: a list of numbers, or None."""
    return None if raw is None else tuple(float(x) for x in raw)


def _fraction(raw: Any) -> float | tuple[float, ...]:
    """A residual fraction from JSON: one number or a list of per-joint numbers."""
    if isinstance(raw, (list, tuple)):
        return tuple(float(x) for x in raw)
    return float(raw)


def _jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return value

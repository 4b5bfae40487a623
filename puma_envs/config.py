"""What an env is built with, checked once: :class:`EnvConfig`, and the numbers derived from it.

The single env (:class:`~puma_envs.env.PumaTrackingEnv`) and the native vector
env (:class:`~puma_envs.vector.PumaTrackingVectorEnv`) take the same frozen
config, so an argument is validated in one place and every arm of a batch
shares one set of bounds, layouts and weights.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from itertools import pairwise
from typing import Any

import numpy as np
from gymnasium import spaces

from puma_envs import observation
from puma_envs.constants import CONTROL_DT, JOINT_LOWER, JOINT_UPPER, N_JOINTS, PEAK_TORQUES
from puma_envs.disturbance import OUTPUT_AMPLITUDE
from puma_envs.numerics import dot, norm
from puma_envs.observation import OBSERVATION_EXTRAS
from puma_envs.spec import per_joint_array

ACTION_MODES = ("torque", "outer_loop")
"""``torque``: joint torques (N m). ``outer_loop``: joint accelerations u (rad/s^2),
applied as tau = A_hat(q) u + H_hat(q, qd) with the nominal model and the
*measured* state."""

RENDER_MODES = (None, "human", "rgb_array")

REWARD_TERMS = ("tracking", "velocity", "effort", "divergence")
"""Names of the reward terms; ``info["reward_terms"]`` holds one value for each."""

DEFAULT_REWARD_WEIGHTS: dict[str, float] = {"tracking": 1.0, "velocity": 0.0, "effort": 1e-3, "divergence": 1.0}
"""Default weights of :data:`REWARD_TERMS` (see :meth:`~puma_envs.env.PumaTrackingEnv.step`)."""

REWARDS = ("cost", "kernel")
"""What the ``tracking`` term pays each control period. ``cost``: -||y - q_ref|| dt, a cost as large as the
error (capped by :attr:`EnvConfig.tracking_bound`). ``kernel``: +k(||y - q_ref||) dt with a bounded kernel
k in (0, 1] (:data:`KERNEL_WIDTHS`), so a surviving period always earns and an ended episode only loses the
reward it would have earned."""

KERNEL_WIDTHS = (5e-2, 5e-3)
"""Widths sigma (rad) of the ``kernel`` reward: k(e) = (exp(-(e/sigma_1)^2) + exp(-(e/sigma_2)^2)) / 2.
The wide one grades an arm that is still finding the reference (its gradient peaks at 35 mrad), the narrow
one the last millirad (peak at 3.5 mrad), where ``ctc``'s errors lie."""

DEFAULT_PREVIEW_STEPS = (10, 16, 32)
"""Default reference preview (control periods ahead): the paper PFC's coincidence points."""

DEFAULT_ACCEL_LIMIT = 1e4
"""Default outer-loop action bound (rad/s^2, every joint). Wide enough for eq. 18's
response to the paper's output step (``PAPER_OUTPUT_STEP`` times the largest
Table 4 position gain, 18000 1/s^2, is 3600 rad/s^2)."""

UNSATURATED_TORQUE_BOUND = 1e6
"""Torque action bound (N m) when ``torque_limits=None``: effectively no saturation,
but a finite box as RL libraries require. It also caps the effort term."""

DIVERGENCE_MARGIN = np.pi
"""The episode terminates when a joint is this far (rad) beyond its limits in
:data:`~puma_envs.constants.JOINT_LIMITS` ..."""

DIVERGENCE_SPEED = 500.0
"""... or a joint spins faster than this (rad/s), or the state is not finite."""

Q_LOW = np.asarray(JOINT_LOWER) - DIVERGENCE_MARGIN
"""The divergence bound below each joint angle (rad)."""

Q_HIGH = np.asarray(JOINT_UPPER) + DIVERGENCE_MARGIN
"""The divergence bound above each joint angle (rad)."""

MAX_SUBSTEPS = 100
"""Most physics steps per control period."""

MAX_CONTROL_DT = 0.1
"""Longest control period (s)."""

MIN_CONTROL_DT = 1e-4
"""Shortest control period (s), 10 kHz: a shorter one would lay out episodes of millions of periods at reset."""

MAX_PREVIEW = 10_000
"""Farthest preview offset (control periods)."""

MAX_ACTION_REPEAT = 1000
"""Largest ``action_repeat`` (control periods per policy action)."""


def _count(name: str, value: int, maximum: int) -> int:
    """A whole number in [1, maximum], or a ValueError naming the range."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 1 <= value <= maximum:
        raise ValueError(f"{name} must be an integer in [1, {maximum}], got {value!r}")
    return int(value)


def _per_joint(name: str, value: float | Sequence[float]) -> np.ndarray:
    """A positive finite bound per joint from a scalar or 6 numbers."""
    message = f"{name} must be a positive finite number or {N_JOINTS} of them, got {value!r}"
    arr = per_joint_array(value, message)
    if not np.all(arr > 0.0):
        raise ValueError(message)
    return arr


def _preview(steps: Sequence[int]) -> tuple[int, ...]:
    valid_type = isinstance(steps, Sequence) and not isinstance(steps, (str, bytes))
    if valid_type and all(isinstance(k, (int, np.integer)) and not isinstance(k, bool) for k in steps):
        preview = tuple(int(k) for k in steps)
        if all(1 <= k <= MAX_PREVIEW for k in preview) and all(b > a for a, b in pairwise(preview)):
            return preview
    raise ValueError(f"preview_steps must be strictly increasing integers in [1, {MAX_PREVIEW}], got {steps!r}")


def _extras(extras: Sequence[str]) -> tuple[str, ...]:
    if (
        isinstance(extras, (str, bytes))
        or not isinstance(extras, Sequence)
        or any(x not in OBSERVATION_EXTRAS for x in extras)
        or len(set(extras)) != len(extras)
    ):
        raise ValueError(
            f"observation_extras must be a list of distinct names from {OBSERVATION_EXTRAS}, got {extras!r}"
        )
    return tuple(x for x in OBSERVATION_EXTRAS if x in extras)


class ReadOnlyWeights(dict[str, float]):
    """A reward-weight mapping that refuses changes (a frozen config's), picklable as a dict."""

    def _refuse(self, *args: Any, **kwargs: Any) -> None:
        raise TypeError("an EnvConfig's reward_weights are read-only; build another config")

    __setitem__ = __delitem__ = update = pop = popitem = clear = setdefault = _refuse  # type: ignore[assignment]

    def __reduce__(self) -> tuple[Any, ...]:
        return (ReadOnlyWeights, (dict(self),))


def _weights(weights: Mapping[str, float] | None) -> ReadOnlyWeights:
    out = dict(DEFAULT_REWARD_WEIGHTS)
    if weights is not None and not isinstance(weights, Mapping):
        raise ValueError(f"reward_weights must be a mapping from {REWARD_TERMS} to weights, got {weights!r}")
    for key, value in (weights or {}).items():
        if key not in REWARD_TERMS:
            raise ValueError(f"unknown reward term {key!r}; allowed terms: {REWARD_TERMS}")
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float, np.integer, np.floating))
            or not (np.isfinite(value) and value >= 0)
        ):
            raise ValueError(f"reward weight {key!r} must be a finite number >= 0, got {value!r}")
        out[key] = float(value)
    return ReadOnlyWeights(out)


def observation_box(layout: Mapping[str, slice], action_bound: np.ndarray) -> spaces.Box:
    """Finite bounds that hold any observation of a non-diverged episode (as :mod:`puma_envs.observation` declares)."""
    reach = np.maximum(np.abs(JOINT_LOWER), np.abs(JOINT_UPPER)) + 2.0 * DIVERGENCE_MARGIN
    speed = np.full(N_JOINTS, 2.0 * DIVERGENCE_SPEED)
    low, high = observation.bounds(layout, {"reach": reach, "speed": speed, "action": action_bound})
    return spaces.Box(low, high, dtype=np.float64)


@dataclass(frozen=True)
class EnvConfig:
    """An env's arguments, validated and normalized once (the arguments of :class:`~puma_envs.env.PumaTrackingEnv`).

    Construction takes the arguments as users give them (a scalar or 6 values,
    lists, some of the reward weights) and raises the ``ValueError`` that names
    the argument and what is allowed. Afterwards every field holds its
    normalized, immutable form, and the fields after ``render_ghost`` are
    derived.

    Attributes:
        action_mode: One of :data:`ACTION_MODES`.
        control_dt: Control period (s), in [:data:`MIN_CONTROL_DT`, :data:`MAX_CONTROL_DT`].
        substeps: Physics steps per control period, 1 to :data:`MAX_SUBSTEPS`.
        action_repeat: Control periods per policy action, 1 to :data:`MAX_ACTION_REPEAT`.
        torque_limits: Actuator saturation (N m) per joint, 6 floats, or None (no saturation).
        accel_limits: Outer-loop action bound (rad/s^2) per joint, 6 floats.
        preview_steps: Reference preview offsets (control periods), strictly increasing.
        observation_extras: Opt-in blocks, in :data:`OBSERVATION_EXTRAS` order.
        reward_weights: A weight for every one of :data:`REWARD_TERMS` (read-only); given, any of them
            (the others keep :data:`DEFAULT_REWARD_WEIGHTS`).
        render_mode: One of :data:`RENDER_MODES`.
        render_ghost: Draw the reference pose in rendered frames.
        terminate_error: End the episode, charged as a divergence, when the tracking error's norm
            ||y - q_ref|| exceeds this (rad); None: only a divergence ends it.
        reward: One of :data:`REWARDS`: what the tracking term pays.
        saturation: ``torque_limits`` as an array, shape (6,), or None.
        action_bound: The action box's bound per joint (torque or acceleration units).
        obs_slices: The observation layout (:func:`puma_envs.observation.layout`).
        effort_scale: 1 / (6 PEAK_TORQUES^2): the effort term is the dot of tau^2 with it.
        tracking_bound: Largest tracking cost of a period that has not diverged (rad): ``terminate_error``
            when it is set, else the joint range's; 0 under the ``kernel`` reward, which pays, never costs.
        effort_bound: Largest effort cost of a period.
        state_low: Lower divergence bounds of the true state (q, qd), 12 Python floats.
        state_high: Upper divergence bounds, 12 Python floats.
        state_bounds: The same bounds as two (12,) arrays, for batches.
    """

    action_mode: str = "torque"
    control_dt: float = CONTROL_DT
    substeps: int = 1
    action_repeat: int = 1
    torque_limits: float | Sequence[float] | None = PEAK_TORQUES
    accel_limits: float | Sequence[float] = DEFAULT_ACCEL_LIMIT
    preview_steps: Sequence[int] = DEFAULT_PREVIEW_STEPS
    observation_extras: Sequence[str] = ()
    reward_weights: Mapping[str, float] = field(default_factory=dict)
    render_mode: str | None = None
    render_ghost: bool = True
    terminate_error: float | None = None
    reward: str = "cost"
    saturation: np.ndarray | None = field(init=False, repr=False, compare=False)
    action_bound: np.ndarray = field(init=False, repr=False, compare=False)
    obs_slices: dict[str, slice] = field(init=False, repr=False, compare=False)
    effort_scale: np.ndarray = field(init=False, repr=False, compare=False)
    tracking_bound: float = field(init=False, repr=False, compare=False)
    effort_bound: float = field(init=False, repr=False, compare=False)
    state_low: tuple[float, ...] = field(init=False, repr=False, compare=False)
    state_high: tuple[float, ...] = field(init=False, repr=False, compare=False)
    state_bounds: tuple[np.ndarray, np.ndarray] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        # Validate everything before anything is built, so a bad call leaves nothing half-made.
        if self.action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {self.action_mode!r}")
        if self.reward not in REWARDS:
            raise ValueError(f"reward must be one of {REWARDS}, got {self.reward!r}")
        if self.render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be one of {RENDER_MODES}, got {self.render_mode!r}")
        if not isinstance(self.render_ghost, (bool, np.bool_)):
            raise ValueError(f"render_ghost must be True or False, got {self.render_ghost!r}")
        if self.render_mode == "human" and sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
            # PyBullet's GUI calls exit() when it finds no X server; fail politely instead.
            raise ValueError("render_mode='human' needs a display (DISPLAY is not set); use 'rgb_array' or None")
        dt = self.control_dt
        if isinstance(dt, bool) or not isinstance(dt, (int, float, np.integer, np.floating)):
            raise ValueError(
                f"control_dt must be a number of seconds in [{MIN_CONTROL_DT}, {MAX_CONTROL_DT}], got {dt!r}"
            )
        if not (np.isfinite(dt) and MIN_CONTROL_DT <= dt <= MAX_CONTROL_DT):
            raise ValueError(f"control_dt must be in [{MIN_CONTROL_DT}, {MAX_CONTROL_DT}] s, got {dt!r}")
        limit = self.terminate_error
        if limit is not None and (
            isinstance(limit, bool)
            or not isinstance(limit, (int, float, np.integer, np.floating))
            or not (np.isfinite(limit) and limit > 0.0)
        ):
            raise ValueError(f"terminate_error must be None or a finite number of rad > 0, got {limit!r}")
        substeps = _count("substeps", self.substeps, MAX_SUBSTEPS)
        action_repeat = _count("action_repeat", self.action_repeat, MAX_ACTION_REPEAT)
        preview, extras, weights = (
            _preview(self.preview_steps),
            _extras(self.observation_extras),
            _weights(self.reward_weights),
        )
        saturation = None if self.torque_limits is None else _per_joint("torque_limits", self.torque_limits)
        accel = _per_joint("accel_limits", self.accel_limits)
        torque_bound = saturation if saturation is not None else np.full(N_JOINTS, UNSATURATED_TORQUE_BOUND)
        effort_scale = 1.0 / np.asarray(PEAK_TORQUES) ** 2 / N_JOINTS
        speed = np.full(N_JOINTS, DIVERGENCE_SPEED)
        reach = norm(np.asarray(JOINT_UPPER) - np.asarray(JOINT_LOWER) + DIVERGENCE_MARGIN + OUTPUT_AMPLITUDE.high)
        normalized = {
            "control_dt": float(dt),
            "substeps": substeps,
            "action_repeat": action_repeat,
            "torque_limits": None if saturation is None else tuple(saturation.tolist()),
            "accel_limits": tuple(accel.tolist()),
            "preview_steps": preview,
            "observation_extras": extras,
            "reward_weights": weights,
            "render_ghost": bool(self.render_ghost),
            "terminate_error": None if limit is None else float(limit),
            "saturation": saturation,
            "action_bound": accel if self.action_mode == "outer_loop" else torque_bound,
            "obs_slices": observation.layout(len(preview), extras),
            "effort_scale": effort_scale,
            # Per-period bounds of the cost terms (see the env's step): a state that has not
            # diverged cannot cost more, which is what makes dying early never pay. Under
            # terminate_error no surviving period's error exceeds it, so the charge shrinks with it.
            # The kernel's tracking term is a payment, so the worst a surviving period does there is 0.
            "tracking_bound": 0.0 if self.reward == "kernel" else reach if limit is None else min(reach, float(limit)),
            "effort_bound": float(dot(torque_bound * torque_bound, effort_scale)),
            "state_low": tuple(np.concatenate([Q_LOW, -speed]).tolist()),
            "state_high": tuple(np.concatenate([Q_HIGH, speed]).tolist()),
            "state_bounds": (np.concatenate([Q_LOW, -speed]), np.concatenate([Q_HIGH, speed])),
        }
        for name, value in normalized.items():
            object.__setattr__(self, name, value)

    @property
    def linearize(self) -> bool:
        """Outer-loop mode: actions are accelerations, linearized through the nominal model."""
        return self.action_mode == "outer_loop"

    @property
    def policy_dt(self) -> float:
        """Time between two policy actions, ``action_repeat * control_dt`` (s)."""
        return self.action_repeat * self.control_dt

    def observation_space(self) -> spaces.Box:
        """The observation box (:func:`observation_box`)."""
        return observation_box(self.obs_slices, self.action_bound)

    def action_space(self) -> spaces.Box:
        """The float32 action box; its bounds are rounded towards zero, so every action inside passes the clip."""
        high = np.nextafter(self.action_bound.astype(np.float32), np.float32(0.0))
        return spaces.Box(-high, high, dtype=np.float32)


class ConfiguredEnv:
    """The configuration's settings as read-only attributes of an env that holds ``config`` (single or vector).

    So ``env.control_dt`` or ``vector.action_repeat`` read the one frozen :class:`EnvConfig`
    instead of a copy made at construction.
    """

    config: EnvConfig

    @property
    def action_mode(self) -> str:
        """One of :data:`ACTION_MODES`."""
        return self.config.action_mode

    @property
    def control_dt(self) -> float:
        """Control period (s)."""
        return self.config.control_dt

    @property
    def action_repeat(self) -> int:
        """Control periods per policy action."""
        return self.config.action_repeat

    @property
    def policy_dt(self) -> float:
        """Time between two policy actions, ``action_repeat * control_dt`` (s)."""
        return self.config.policy_dt

    @property
    def reward_weights(self) -> Mapping[str, float]:
        """The weight of each of :data:`REWARD_TERMS` (read-only)."""
        return self.config.reward_weights

    @property
    def obs_slices(self) -> dict[str, slice]:
        """The observation layout (:func:`puma_envs.observation.layout`)."""
        return self.config.obs_slices

    @property
    def render_ghost(self) -> bool:
        """Rendered frames draw the reference pose."""
        return self.config.render_ghost

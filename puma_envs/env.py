"""``PumaTracking-v0``: a PUMA 560 following a joint-space reference (1 ms control period by default).

One step reads as a sentence: act -> (linearize) -> saturate -> disturb ->
simulate -> measure -> reward. The env is composed of a plant
(:class:`~puma_envs.plant.BulletPlant`), a nominal model
(:class:`~puma_envs.model.RigidBodyModel`) and a scenario
(:class:`~puma_envs.scenario.Scenario`); it inherits nothing but ``gym.Env``.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping, Sequence
from itertools import pairwise
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from puma_envs.constants import CONTROL_DT, JOINT_LIMITS, N_JOINTS, PEAK_TORQUES
from puma_envs.model import RigidBodyModel
from puma_envs.plant import BulletPlant
from puma_envs.scenario import Episode, Scenario, resolve_scenario

ACTION_MODES = ("torque", "outer_loop")
"""``torque``: joint torques (N m). ``outer_loop``: joint accelerations u (rad/s^2),
applied as tau = A_hat(q) u + H_hat(q, qd) with the nominal model and the
*measured* state."""

RENDER_MODES = (None, "human", "rgb_array")

REWARD_TERMS = ("tracking", "velocity", "effort", "divergence")
"""Names of the reward terms; ``info["reward_terms"]`` holds one value for each."""

DEFAULT_REWARD_WEIGHTS: dict[str, float] = {
    "tracking": 1.0,
    "velocity": 0.0,
    "effort": 1e-3,
    "divergence": 1.0,
}
"""Default weights of :data:`REWARD_TERMS` (see :meth:`PumaTrackingEnv.step`)."""

DEFAULT_PREVIEW_STEPS = (10, 16, 32)
"""Default reference preview (control steps ahead): the paper PFC's coincidence points."""

DEFAULT_ACCEL_LIMIT = 1e4
"""Default outer-loop action bound (rad/s^2, every joint). Wide enough for eq. 18's
response to the paper's output step (``PAPER_OUTPUT_STEP`` times the largest
Table 4 position gain, 18000 1/s^2, is 3600 rad/s^2)."""

UNSATURATED_TORQUE_BOUND = 1e6
"""Torque action bound (N m) when ``torque_limits=None``: effectively no saturation,
but a finite box as RL libraries require."""

DIVERGENCE_MARGIN = np.pi
"""The episode terminates when a joint is this far (rad) beyond its limit in
:data:`~puma_envs.constants.JOINT_LIMITS` ..."""

DIVERGENCE_SPEED = 500.0
"""... or a joint spins faster than this (rad/s), or the state is not finite."""

OBS_ACCEL_BOUND = 1e6
"""Bound of the reference-acceleration entries of the observation space (rad/s^2)."""

OBS_TIME_BOUND = 1e6
"""Bound of the time entry of the observation space (s)."""

_MAX_SUBSTEPS = 100
_MAX_CONTROL_DT = 0.1
_MAX_PREVIEW = 10_000


def _per_joint(name: str, value: float | Sequence[float]) -> np.ndarray:
    """A positive finite bound per joint from a scalar or 6 numbers."""
    message = f"{name} must be a positive finite number or {N_JOINTS} of them, got {value!r}"
    if isinstance(value, (bool, str, bytes)) or (
        isinstance(value, Sequence) and any(isinstance(v, bool) for v in value)
    ):
        raise ValueError(message)
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(message) from exc
    if arr.ndim == 0:
        arr = np.full(N_JOINTS, float(arr))
    if arr.shape != (N_JOINTS,) or not np.all(np.isfinite(arr)) or not np.all(arr > 0.0):
        raise ValueError(message)
    return arr


class PumaTrackingEnv(gym.Env[np.ndarray, np.ndarray]):
    """Joint-space trajectory tracking with a PyBullet PUMA 560.

    Args:
        action_mode: One of :data:`ACTION_MODES`.
        scenario: A registered scenario name (``puma_envs.list_scenarios()``) or a
            :class:`~puma_envs.scenario.Scenario`.
        control_dt: Control period (s), in (0, ``_MAX_CONTROL_DT``]; default
            :data:`~puma_envs.constants.CONTROL_DT`.
        substeps: Physics steps per control period, 1 to ``_MAX_SUBSTEPS``.
        torque_limits: Actuator saturation (N m), a scalar or 6 values; default
            :data:`~puma_envs.constants.PEAK_TORQUES`; ``None`` disables
            saturation (the paper's ideal arm).
        accel_limits: Outer-loop action bound (rad/s^2), scalar or 6 values;
            default :data:`DEFAULT_ACCEL_LIMIT`.
        preview_steps: Strictly increasing positive step offsets at which the
            observation previews the reference position; default
            :data:`DEFAULT_PREVIEW_STEPS`.
        reward_weights: Non-negative weights for some of :data:`REWARD_TERMS`;
            missing terms keep :data:`DEFAULT_REWARD_WEIGHTS`.
        render_mode: One of :data:`RENDER_MODES`.

    Observation (float64, layout in ``obs_slices``): measured q (rad), measured qd
    (rad/s), reference q, qd, qdd now, reference q at each preview step (rad),
    and time in episode (s).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 50}  # noqa: RUF012 (gym.Env's own attribute)

    def __init__(
        self,
        action_mode: str = "torque",
        scenario: str | Scenario = "paper-tracking",
        control_dt: float = CONTROL_DT,
        substeps: int = 1,
        torque_limits: float | Sequence[float] | None = PEAK_TORQUES,
        accel_limits: float | Sequence[float] = DEFAULT_ACCEL_LIMIT,
        preview_steps: Sequence[int] = DEFAULT_PREVIEW_STEPS,
        reward_weights: Mapping[str, float] | None = None,
        render_mode: str | None = None,
    ) -> None:
        # Validate everything before building anything, so a bad call leaves no
        # half-made physics server behind.
        if action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {action_mode!r}")
        if render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be one of {RENDER_MODES}, got {render_mode!r}")
        if render_mode == "human" and sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
            # PyBullet's GUI calls exit() when it finds no X server; fail politely instead.
            raise ValueError("render_mode='human' needs a display (DISPLAY is not set); use 'rgb_array' or None")
        if isinstance(control_dt, bool) or not isinstance(control_dt, (int, float)):
            raise ValueError(f"control_dt must be a number of seconds in (0, {_MAX_CONTROL_DT}], got {control_dt!r}")
        if not (np.isfinite(control_dt) and 0.0 < control_dt <= _MAX_CONTROL_DT):
            raise ValueError(f"control_dt must be in (0, {_MAX_CONTROL_DT}] s, got {control_dt!r}")
        if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)):
            raise ValueError(f"substeps must be an integer in [1, {_MAX_SUBSTEPS}], got {substeps!r}")
        if not 1 <= substeps <= _MAX_SUBSTEPS:
            raise ValueError(f"substeps must be an integer in [1, {_MAX_SUBSTEPS}], got {substeps!r}")
        valid_type = isinstance(preview_steps, Sequence) and not isinstance(preview_steps, (str, bytes))
        if valid_type and all(isinstance(k, (int, np.integer)) and not isinstance(k, bool) for k in preview_steps):
            preview = tuple(int(k) for k in preview_steps)
        else:
            preview = None
        if (
            preview is None
            or any(k < 1 or k > _MAX_PREVIEW for k in preview)
            or any(b <= a for a, b in pairwise(preview))
        ):
            raise ValueError(
                f"preview_steps must be strictly increasing integers in [1, {_MAX_PREVIEW}], got {preview_steps!r}"
            )
        weights = dict(DEFAULT_REWARD_WEIGHTS)
        if reward_weights is not None and not isinstance(reward_weights, Mapping):
            raise ValueError(f"reward_weights must be a mapping from {REWARD_TERMS} to weights, got {reward_weights!r}")
        for key, value in (reward_weights or {}).items():
            if key not in REWARD_TERMS:
                raise ValueError(f"unknown reward term {key!r}; allowed terms: {REWARD_TERMS}")
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, float))
                or not (np.isfinite(value) and value >= 0)
            ):
                raise ValueError(f"reward weight {key!r} must be a finite number >= 0, got {value!r}")
            weights[key] = float(value)
        limits = None if torque_limits is None else _per_joint("torque_limits", torque_limits)
        accel = _per_joint("accel_limits", accel_limits)
        self._scenario = resolve_scenario(scenario)

        self.action_mode = action_mode
        self.render_mode = render_mode
        self.control_dt = float(control_dt)
        self.preview_steps = preview
        self.reward_weights = weights
        self.torque_limits = limits

        bound = (
            accel
            if action_mode == "outer_loop"
            else (limits if limits is not None else np.full(N_JOINTS, UNSATURATED_TORQUE_BOUND))
        )
        # float32 as SB3 asks; its bounds are rounded towards zero so that every
        # action inside the box passes the float64 clip below unchanged.
        box_high = np.nextafter(bound.astype(np.float32), np.float32(0.0))
        self.action_space = spaces.Box(-box_high, box_high, dtype=np.float32)
        self._action_low, self._action_high = -bound, bound
        self.obs_slices = self._layout(len(preview))
        self.observation_space = self._observation_box(self.obs_slices)
        self._observation_box_low = self.observation_space.low
        self._observation_box_high = self.observation_space.high

        self._plant = BulletPlant(control_dt=self.control_dt, substeps=int(substeps), gui=render_mode == "human")
        self._nominal = RigidBodyModel(self._plant.arm)
        self._effort_scale = 1.0 / np.asarray(PEAK_TORQUES) ** 2 / N_JOINTS
        self._state_bound = np.concatenate(
            [np.asarray(JOINT_LIMITS) + DIVERGENCE_MARGIN, np.full(N_JOINTS, DIVERGENCE_SPEED)]
        )
        self._episode: Episode | None = None
        self._step = 0
        self._n_steps = 0
        self._done = True

    # -- layout ---------------------------------------------------------------------
    @staticmethod
    def _layout(n_preview: int) -> dict[str, slice]:
        sizes = {
            "q": N_JOINTS,
            "qd": N_JOINTS,
            "q_ref": N_JOINTS,
            "qd_ref": N_JOINTS,
            "qdd_ref": N_JOINTS,
            "preview": N_JOINTS * n_preview,
            "time": 1,
        }
        out, start = {}, 0
        for name, size in sizes.items():
            out[name] = slice(start, start + size)
            start += size
        return out

    @staticmethod
    def _observation_box(layout: dict[str, slice]) -> spaces.Box:
        """Finite bounds that hold any observation of a non-diverged episode."""
        angle = np.asarray(JOINT_LIMITS) + 2.0 * DIVERGENCE_MARGIN
        n_preview = (layout["preview"].stop - layout["preview"].start) // N_JOINTS
        high = np.concatenate(
            [
                angle,
                np.full(N_JOINTS, 2.0 * DIVERGENCE_SPEED),
                angle,
                np.full(N_JOINTS, 2.0 * DIVERGENCE_SPEED),
                np.full(N_JOINTS, OBS_ACCEL_BOUND),
                np.tile(angle, n_preview),
                [OBS_TIME_BOUND],
            ]
        )
        low = -high
        low[layout["time"]] = 0.0
        return spaces.Box(low, high, dtype=np.float64)

    @property
    def scenario(self) -> Scenario:
        """The scenario episodes are drawn from."""
        return self._scenario

    @property
    def episode(self) -> Episode | None:
        """The current episode's concrete schedule (None before the first reset)."""
        return self._episode

    @property
    def plant(self) -> BulletPlant:
        """The simulated arm (for tests and diagnostics; policies see only observations)."""
        return self._plant

    @property
    def nominal_model(self) -> RigidBodyModel:
        """The model the outer-loop linearizer uses."""
        return self._nominal

    # -- episode ----------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode.

        Args:
            seed: Seeds ``self.np_random``, the only source of randomness.
            options: ``{"scenario": name | path.json | Scenario}`` switches the
                scenario (validated before anything changes).

        Returns:
            The first observation and an info dict with ``scenario``,
            ``scenario_hash``, ``episode_digest`` and ``episode`` (the realized
            schedule, JSON-ready).
        """
        options = options or {}
        unknown = set(options) - {"scenario"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; allowed: ['scenario']")
        scenario = resolve_scenario(options["scenario"]) if "scenario" in options else self._scenario
        previous_rng = (self._np_random, self._np_random_seed)
        super().reset(seed=seed)
        try:
            episode = scenario.sample(self.np_random, self.control_dt)
        except Exception:
            # Nothing half-applied: the generator and the scenario stay as they were.
            self._np_random, self._np_random_seed = previous_rng
            raise
        self._scenario = scenario
        if episode.plant != self._plant.arm:
            self._plant.load_arm(episode.plant)
        if episode.nominal != self._nominal.arm:
            self._nominal = RigidBodyModel(episode.nominal)
        self._episode = episode
        self._n_steps = episode.schedule.n_steps
        self._precompute_reference(episode)
        self._precompute_disturbances(episode)
        self._step = 0
        self._done = False
        self._plant.reset(episode.q0, episode.qd0)
        self._measure()
        summary = episode.summary()
        info = {
            "scenario": scenario.name,
            "scenario_hash": scenario.hash,
            "episode_digest": summary["digest"],
            "episode": summary,
        }
        return self._observation(), info

    def _precompute_reference(self, episode: Episode) -> None:
        """Sample the reference for the whole episode once, with preview rows."""
        horizon = self._n_steps + (self.preview_steps[-1] if self.preview_steps else 0)
        t = np.arange(horizon + 1) * self.control_dt
        q, qd, qdd = episode.reference.sample(t)
        steps = np.arange(self._n_steps + 1)
        preview = [q[steps + k] for k in self.preview_steps]
        # One row per step: everything the observation needs besides the measurement.
        self._ref_rows = np.hstack([q[steps], qd[steps], qdd[steps], *preview, t[steps, None]])
        self._ref_q = q[steps]
        self._ref_qd = qd[steps]

    def _precompute_disturbances(self, episode: Episode) -> None:
        """Lay the schedule out for the hot path: one add per step, skipped when zero."""
        schedule = episode.schedule
        self._input_torque = schedule.input_torque
        self._has_input = bool(np.any(schedule.input_torque))
        self._output_offset = schedule.output_offset
        self._has_output = bool(np.any(schedule.output_offset))
        # The measurement of (q, qd): output offset and noise on q, noise on qd.
        self._measurement_offset = np.hstack(
            [schedule.output_offset + schedule.position_noise, schedule.velocity_noise]
        )
        self._has_measurement_offset = bool(np.any(self._measurement_offset))
        self._payload_events = list(schedule.payload_events)
        self._next_event = self._payload_events[0][0] if self._payload_events else -1

    def _apply_payload_events(self) -> None:
        """The plant picks up the payloads due before this control interval."""
        while self._payload_events and self._payload_events[0][0] == self._step:
            _, mass, offset = self._payload_events.pop(0)
            self._plant.load_arm(self._plant.arm.with_payload(mass, offset))
        self._next_event = self._payload_events[0][0] if self._payload_events else -1

    def _measure(self) -> None:
        """Read the plant; form the controlled output y and the measurement."""
        k = self._step
        self._state_true = self._plant.state_vector()
        self._q_true, self._qd_true = self._plant.joint_state()
        self._y = self._q_true + self._output_offset[k] if self._has_output else self._q_true
        if self._has_measurement_offset:
            self._measurement = self._state_true + self._measurement_offset[k]
        else:
            self._measurement = self._state_true
        self._q_meas = self._measurement[:N_JOINTS]
        self._qd_meas = self._measurement[N_JOINTS:]

    def _observation(self) -> np.ndarray:
        return np.concatenate((self._measurement, self._ref_rows[self._step]))

    # -- the step -------------------------------------------------------------------------
    def step(self, action: np.ndarray) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Advance one control period.

        Reward terms (each weighted by ``reward_weights``): ``tracking`` =
        -||y - q_ref|| (rad), ``velocity`` = -||qd - qd_ref|| (rad/s), ``effort`` =
        -mean((tau / PEAK_TORQUES)^2), ``divergence`` = -(1 + steps left in the
        episode) on the step that diverges (the other terms are then 0), else 0. The reward is their sum.

        Raises:
            ValueError: If the action has the wrong shape or is not finite.
            RuntimeError: If called before ``reset`` or after the episode ended.
        """
        if self._done:
            raise RuntimeError("the episode is over (or never started): call reset() first")
        if getattr(action, "dtype", None) is not None and action.dtype.kind not in "fiu":
            raise ValueError(f"action must hold {N_JOINTS} real numbers, got dtype {action.dtype}")
        try:
            action = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"action must hold {N_JOINTS} real numbers, got {action!r}") from exc
        if action.shape != (N_JOINTS,):
            raise ValueError(f"action must have shape ({N_JOINTS},), got {action.shape}")
        if not np.isfinite(action).all():
            raise ValueError(f"action must be finite, got {action}")

        command = np.minimum(np.maximum(action, self._action_low), self._action_high)
        clipped = command != action
        if self.action_mode == "outer_loop":
            tau = self._nominal.inverse_dynamics(self._q_meas, self._qd_meas, command)
        else:
            tau = command
        if self.torque_limits is not None:
            saturated_tau = np.minimum(np.maximum(tau, -self.torque_limits), self.torque_limits)
            saturated = saturated_tau != tau
            tau = saturated_tau
        else:
            # A fresh array each step: callers keep infos, and shared objects bite.
            saturated = np.zeros(N_JOINTS, dtype=bool)
        disturbance = self._input_torque[self._step]
        if self._step == self._next_event:
            self._apply_payload_events()
        self._plant.step(tau + disturbance if self._has_input else tau)
        self._step += 1
        self._measure()

        error = self._y - self._ref_q[self._step]
        velocity_error = self._qd_true - self._ref_qd[self._step]
        # Written so that NaN compares False and counts as diverged.
        diverged = not (np.abs(self._state_true) <= self._state_bound).all()
        w = self.reward_weights
        if diverged:
            # A diverged state has no meaningful error; charge this step and every
            # step left as one unit each, so dying early never pays.
            terms = {"tracking": 0.0, "velocity": 0.0, "effort": 0.0}
            terms["divergence"] = -w["divergence"] * float(self._n_steps - self._step + 1)
        else:
            terms = {
                "tracking": -w["tracking"] * float(np.sqrt(error @ error)),
                "velocity": -w["velocity"] * float(np.sqrt(velocity_error @ velocity_error)),
                "effort": -w["effort"] * float((tau * tau) @ self._effort_scale),
                "divergence": 0.0,
            }
        reward = sum(terms.values())
        truncated = self._step >= self._n_steps and not diverged
        self._done = diverged or truncated
        info: dict[str, Any] = {
            "error": error,
            "true_error": self._q_true - self._ref_q[self._step],
            "torque": tau,
            "disturbance_torque": disturbance,
            "clipped": clipped,
            "saturated": saturated,
            "reward_terms": terms,
            "time": self._step * self.control_dt,
        }
        if diverged:
            info["termination_reason"] = self._divergence_reason()
            return self._safe_observation(), reward, True, False, info
        return self._observation(), reward, False, truncated, info

    def _divergence_reason(self) -> str:
        if not np.isfinite(self._state_true).all():
            return "non-finite joint state"
        beyond = np.abs(self._q_true) > self._state_bound[:N_JOINTS]
        if beyond.any():
            joints = (np.flatnonzero(beyond) + 1).tolist()
            return f"joint(s) {joints} more than {DIVERGENCE_MARGIN:.3f} rad beyond their limits"
        joints = (np.flatnonzero(np.abs(self._qd_true) > DIVERGENCE_SPEED) + 1).tolist()
        return f"joint(s) {joints} faster than {DIVERGENCE_SPEED} rad/s"

    def _safe_observation(self) -> np.ndarray:
        """The last observation of a diverged episode, made finite and in bounds."""
        obs = np.nan_to_num(self._observation(), nan=0.0)
        return np.clip(obs, self._observation_box_low, self._observation_box_high)

    # -- rendering and teardown ----------------------------------------------------------
    def render(self) -> np.ndarray | None:
        """An RGB frame (``"rgb_array"``), or nothing (``"human"``: the GUI shows it)."""
        if self.render_mode == "rgb_array":
            return self._plant.render_rgb()
        return None

    def close(self) -> None:
        """Shut the physics server down."""
        self._plant.close()

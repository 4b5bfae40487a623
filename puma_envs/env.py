"""``PumaTracking-v0``: a PUMA 560 following a joint-space reference (1 ms control period by default).

One step reads as a sentence: act -> (linearize) -> saturate -> disturb ->
simulate -> measure -> reward. The env is composed of a plant
(:class:`~puma_envs.plant.BulletPlant`), a nominal model
(:class:`~puma_envs.model.RigidBodyModel`) and a scenario
(:class:`~puma_envs.scenario.Scenario`); it inherits only ``gym.Env`` and
Gymnasium's ``EzPickle`` (pickling by constructor arguments).
"""

from __future__ import annotations

import math
import operator
import os
import sys
from collections.abc import Mapping, Sequence
from itertools import pairwise
from typing import Any, Protocol, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle

from puma_envs.actuation import Actuation, Actuator, actuate
from puma_envs.constants import CONTROL_DT, JOINT_LOWER, JOINT_UPPER, N_JOINTS, PEAK_TORQUES
from puma_envs.disturbance import OUTPUT_AMPLITUDE
from puma_envs.model import RigidBodyModel
from puma_envs.numerics import dot, norm
from puma_envs.plant import BulletPlant
from puma_envs.render import Scene
from puma_envs.scenario import Episode, Scenario, resolve_scenario
from puma_envs.spec import per_joint_array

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
"""Default reference preview (control periods ahead): the paper PFC's coincidence points."""

OBSERVATION_EXTRAS = ("tracking_error", "error_integral", "previous_action")
"""Opt-in observation blocks, appended after ``time`` in this order (see
:class:`PumaTrackingEnv`): ``tracking_error`` (measured q - q_ref, qd - qd_ref and
preview - q), ``error_integral`` (time integral of measured q - q_ref since
reset) and ``previous_action`` (the last action given to ``step``, clipped to the box)."""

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

# The divergence bounds of the joint angles (rad).
_Q_LOW = np.asarray(JOINT_LOWER) - DIVERGENCE_MARGIN
_Q_HIGH = np.asarray(JOINT_UPPER) + DIVERGENCE_MARGIN

OBS_ACCEL_BOUND = 1e6
"""Bound of the reference-acceleration entries of the observation space (rad/s^2)."""

OBS_TIME_BOUND = 1e6
"""Bound of the time entry of the observation space (s)."""

OBS_INTEGRAL_BOUND = 1e6
"""Bound of the ``error_integral`` entries of the observation space (rad s)."""

_MAX_SUBSTEPS = 100
_MAX_CONTROL_DT = 0.1
_MAX_PREVIEW = 10_000
MAX_ACTION_REPEAT = 1000
"""Largest ``action_repeat`` (control periods per policy action)."""

_FLAT_REWARD_KEYS = tuple((name, f"reward_{name}", f"return_{name}") for name in REWARD_TERMS)

_TRACE_KEYS = ("error", "true_error", "torque", "disturbance_torque", "clipped", "saturated", "time")


class InnerLoop(Protocol):
    """A law run by the env every control period, between the policy's actions.

    With one attached (:meth:`PumaTrackingEnv.set_inner_loop`), each control
    period applies ``command(observation, action)`` instead of the held action:
    e.g. a classical controller plus a learned residual. The observation is the
    one of the current control period.
    """

    def reset(self, observation: np.ndarray) -> None:
        """Start an episode from its first observation."""
        ...

    def command(self, observation: np.ndarray, action: np.ndarray) -> np.ndarray:
        """The action to apply this control period, shape (6,), in the env's action units."""
        ...


def _per_joint(name: str, value: float | Sequence[float]) -> np.ndarray:
    """A positive finite bound per joint from a scalar or 6 numbers."""
    message = f"{name} must be a positive finite number or {N_JOINTS} of them, got {value!r}"
    arr = per_joint_array(value, message)
    if not np.all(arr > 0.0):
        raise ValueError(message)
    return arr


class PumaTrackingEnv(gym.Env[np.ndarray, np.ndarray], EzPickle):
    """Joint-space trajectory tracking with a PyBullet PUMA 560.

    The environment card (the full version, with tables, is docs/environment.md):

    - **Action space**: ``Box(float32, (6,))`` in physical units, symmetric.
      ``"torque"``: joint torque (N m), bound ``torque_limits``. ``"outer_loop"``:
      joint acceleration u (rad/s^2), bound ``accel_limits``, applied as
      tau = A_hat(q) u + H_hat(q, qd) through the scenario's nominal model at the
      measured state, then saturated at ``torque_limits``. Out-of-range actions are
      clipped and flagged in ``info["clipped"]``; a non-finite or misshapen one raises.
    - **Observation**: below.
    - **Reward**: the sum of :data:`REWARD_TERMS`, each a weighted cost rate
      integrated over the policy period (see :meth:`step`); every term is in
      ``info["reward_<term>"]`` and sums to the reward.
    - **Episode end**: ``truncated`` at the scenario's duration; ``terminated`` when
      a joint is more than :data:`DIVERGENCE_MARGIN` rad past a limit, faster than
      :data:`DIVERGENCE_SPEED` rad/s, or the state is not finite
      (``info["termination_reason"]``).
    - **Arguments**: below.
    - **Reproducibility**: the same (scenario, seed, actions) gives the same bits
      on any x86-64 CPU with AVX2 and FMA, for the same package versions and C
      library: every number the step and the scenarios decide with is computed in
      a fixed order (:mod:`puma_envs.numerics`), never by the BLAS or numpy's
      SIMD-dispatched functions. docs/reliability.md says what is identical where.
    - **Version history**: v0, the first release. An id's version changes when its
      behaviour changes (dynamics, observation, reward, termination or defaults);
      a faster step with the same bits keeps it, and a change of rounding alone
      (the last bits) is listed in the CHANGELOG.

    Args:
        action_mode: One of :data:`ACTION_MODES`.
        scenario: A registered scenario name (``puma_envs.list_scenarios()``), a
            path to a scenario ``.json`` file, or a :class:`~puma_envs.scenario.Scenario`.
        control_dt: Control period (s), in (0, ``_MAX_CONTROL_DT``]; default
            :data:`~puma_envs.constants.CONTROL_DT`. The inner loop (linearize,
            saturate, disturb, simulate) runs once per control period.
        substeps: Physics steps per control period, 1 to ``_MAX_SUBSTEPS``.
        action_repeat: Control periods per ``step`` (the policy period is
            ``action_repeat * control_dt``), 1 to ``MAX_ACTION_REPEAT``. The
            action is held over them; an outer-loop action is re-linearized
            from the measured state every control period.
        torque_limits: Actuator saturation (N m), a scalar or 6 values; default
            :data:`~puma_envs.constants.PEAK_TORQUES`; ``None`` disables
            saturation (the paper's ideal arm).
        accel_limits: Outer-loop action bound (rad/s^2), scalar or 6 values;
            default :data:`DEFAULT_ACCEL_LIMIT`.
        preview_steps: Strictly increasing positive offsets, in control periods,
            at which the observation previews the reference position; default
            :data:`DEFAULT_PREVIEW_STEPS`. They are times (k * control_dt
            seconds ahead), independent of ``action_repeat``.
        observation_extras: Opt-in observation blocks, a subset of
            :data:`OBSERVATION_EXTRAS`.
        reward_weights: Non-negative weights for some of :data:`REWARD_TERMS`;
            missing terms keep :data:`DEFAULT_REWARD_WEIGHTS`.
        render_mode: One of :data:`RENDER_MODES`.
        render_ghost: Draw a translucent arm at the reference pose q_ref in rendered frames.

    Observation (float64, layout in ``obs_slices``): measured q (rad), measured qd
    (rad/s), reference q, qd, qdd now, reference q at each preview step (rad),
    time in episode (s), then the chosen extras: ``tracking_error`` (q - q_ref
    (rad), qd - qd_ref (rad/s), preview - q (rad), all measured),
    ``error_integral`` (integral of measured q - q_ref since reset, rad s) and
    ``previous_action`` (the last action given to ``step``, clipped to the
    action box, action units).

    Pickling an env (e.g. to send it to a worker) pickles its constructor
    arguments; the copy is a fresh env built from them (Gymnasium's ``EzPickle``),
    without the original's episode state or inner loop.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 50}  # noqa: RUF012 (gym.Env's own attribute)

    def __init__(
        self,
        action_mode: str = "torque",
        scenario: str | Scenario = "paper-tracking",
        control_dt: float = CONTROL_DT,
        substeps: int = 1,
        action_repeat: int = 1,
        torque_limits: float | Sequence[float] | None = PEAK_TORQUES,
        accel_limits: float | Sequence[float] = DEFAULT_ACCEL_LIMIT,
        preview_steps: Sequence[int] = DEFAULT_PREVIEW_STEPS,
        observation_extras: Sequence[str] = (),
        reward_weights: Mapping[str, float] | None = None,
        render_mode: str | None = None,
        render_ghost: bool = True,
    ) -> None:
        EzPickle.__init__(
            self,
            action_mode=action_mode,
            scenario=scenario,
            control_dt=control_dt,
            substeps=substeps,
            action_repeat=action_repeat,
            torque_limits=torque_limits,
            accel_limits=accel_limits,
            preview_steps=preview_steps,
            observation_extras=observation_extras,
            reward_weights=reward_weights,
            render_mode=render_mode,
            render_ghost=render_ghost,
        )
        # Validate everything before building anything, so a bad call leaves no
        # half-made physics server behind.
        if action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {action_mode!r}")
        if render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be one of {RENDER_MODES}, got {render_mode!r}")
        if not isinstance(render_ghost, (bool, np.bool_)):
            raise ValueError(f"render_ghost must be True or False, got {render_ghost!r}")
        if render_mode == "human" and sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
            # PyBullet's GUI calls exit() when it finds no X server; fail politely instead.
            raise ValueError("render_mode='human' needs a display (DISPLAY is not set); use 'rgb_array' or None")
        if isinstance(control_dt, bool) or not isinstance(control_dt, (int, float, np.integer, np.floating)):
            raise ValueError(f"control_dt must be a number of seconds in (0, {_MAX_CONTROL_DT}], got {control_dt!r}")
        if not (np.isfinite(control_dt) and 0.0 < control_dt <= _MAX_CONTROL_DT):
            raise ValueError(f"control_dt must be in (0, {_MAX_CONTROL_DT}] s, got {control_dt!r}")
        substeps = _count("substeps", substeps, _MAX_SUBSTEPS)
        action_repeat = _count("action_repeat", action_repeat, MAX_ACTION_REPEAT)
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
        if (
            isinstance(observation_extras, (str, bytes))
            or not isinstance(observation_extras, Sequence)
            or any(x not in OBSERVATION_EXTRAS for x in observation_extras)
            or len(set(observation_extras)) != len(observation_extras)
        ):
            raise ValueError(
                f"observation_extras must be a list of distinct names from {OBSERVATION_EXTRAS},"
                f" got {observation_extras!r}"
            )
        extras = tuple(x for x in OBSERVATION_EXTRAS if x in observation_extras)
        weights = dict(DEFAULT_REWARD_WEIGHTS)
        if reward_weights is not None and not isinstance(reward_weights, Mapping):
            raise ValueError(f"reward_weights must be a mapping from {REWARD_TERMS} to weights, got {reward_weights!r}")
        for key, value in (reward_weights or {}).items():
            if key not in REWARD_TERMS:
                raise ValueError(f"unknown reward term {key!r}; allowed terms: {REWARD_TERMS}")
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, float, np.integer, np.floating))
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
        self.action_repeat = action_repeat
        self.preview_steps = preview
        self.observation_extras = extras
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
        self.actuator = Actuator(action_bound=bound, torque_limits=limits, linearize=action_mode == "outer_loop")
        self.obs_slices = self._layout(len(preview), extras)
        self._extra_blocks = [getattr(self, f"_{name}_block") for name in extras]
        self._error_integral_observed = "error_integral" in extras
        self._previous_action_observed = "previous_action" in extras
        self.observation_space = self._observation_box(self.obs_slices, bound)
        self._observation_box_low = self.observation_space.low
        self._observation_box_high = self.observation_space.high

        self._plant = BulletPlant(control_dt=self.control_dt, substeps=substeps)
        self.render_ghost = bool(render_ghost)
        # The human GUI opens with the env; an rgb_array scene at the first frame.
        self._scene: Scene | None = Scene(gui=True, ghost=self.render_ghost) if render_mode == "human" else None
        self._nominal = RigidBodyModel(self._scenario.nominal_arm)
        self._effort_scale = 1.0 / np.asarray(PEAK_TORQUES) ** 2 / N_JOINTS
        lower, upper = np.asarray(JOINT_LOWER), np.asarray(JOINT_UPPER)
        speed = np.full(N_JOINTS, DIVERGENCE_SPEED)
        # Bounds of the (q, qd) state as Python floats (see _within_bounds).
        self._state_low = np.concatenate([_Q_LOW, -speed]).tolist()
        self._state_high = np.concatenate([_Q_HIGH, speed]).tolist()
        # Per-period bounds of the cost terms (see step): a state that has not
        # diverged cannot cost more, which is what makes dying early never pay.
        self._tracking_bound = norm(upper - lower + DIVERGENCE_MARGIN + OUTPUT_AMPLITUDE.high)
        torque_bound = limits if limits is not None else np.full(N_JOINTS, UNSATURATED_TORQUE_BOUND)
        self._effort_bound = float(dot(torque_bound * torque_bound, self._effort_scale))
        self._velocity_bound = 0.0
        self._inner_loop: InnerLoop | None = None
        self._episode: Episode | None = None
        self._step = 0
        self._n_steps = 0
        self._done = True
        # The episode's tables, laid out by reset() for the hot path (row k = control period k).
        empty = np.zeros((1, N_JOINTS))
        self._ref_rows = np.zeros((1, self.obs_slices["time"].stop - 2 * N_JOINTS))
        self._ref_q, self._ref_qd, self._ref_preview = empty, empty, np.zeros((1, N_JOINTS * len(preview)))
        self._input_torque, self._output_offset = empty, empty
        self._measurement_offset = np.zeros((1, 2 * N_JOINTS))
        self._has_input = self._has_output = self._has_measurement_offset = False
        self._payload_events: list[tuple[int, float, float]] = []
        self._next_event = -1
        # What the last control period measured (see _measure).
        self._state_true = self._measurement = np.zeros(2 * N_JOINTS)
        self._q_true = self._qd_true = self._y = self._q_meas = self._qd_meas = np.zeros(N_JOINTS)
        # Running sums of the episode.
        self._error_integral = np.zeros(N_JOINTS)
        self._previous_action = np.zeros(N_JOINTS)
        self._returns = dict.fromkeys(REWARD_TERMS, 0.0)

    # -- layout ---------------------------------------------------------------------
    @staticmethod
    def _layout(n_preview: int, extras: Sequence[str] = ()) -> dict[str, slice]:
        sizes = {
            "q": N_JOINTS,
            "qd": N_JOINTS,
            "q_ref": N_JOINTS,
            "qd_ref": N_JOINTS,
            "qdd_ref": N_JOINTS,
            "preview": N_JOINTS * n_preview,
            "time": 1,
        }
        extra_sizes = {
            "tracking_error": N_JOINTS * (2 + n_preview),
            "error_integral": N_JOINTS,
            "previous_action": N_JOINTS,
        }
        sizes.update({name: extra_sizes[name] for name in extras})
        out, start = {}, 0
        for name, size in sizes.items():
            out[name] = slice(start, start + size)
            start += size
        return out

    @staticmethod
    def _observation_box(layout: dict[str, slice], action_bound: np.ndarray) -> spaces.Box:
        """Finite bounds that hold any observation of a non-diverged episode."""
        reach = np.maximum(np.abs(JOINT_LOWER), np.abs(JOINT_UPPER)) + 2.0 * DIVERGENCE_MARGIN
        n_preview = (layout["preview"].stop - layout["preview"].start) // N_JOINTS
        speed = np.full(N_JOINTS, 2.0 * DIVERGENCE_SPEED)
        blocks = {
            "q": reach,
            "qd": speed,
            "q_ref": reach,
            "qd_ref": speed,
            "qdd_ref": np.full(N_JOINTS, OBS_ACCEL_BOUND),
            "preview": np.tile(reach, n_preview),
            "time": [OBS_TIME_BOUND],
            "tracking_error": np.concatenate([2.0 * reach, 2.0 * speed, np.tile(2.0 * reach, n_preview)]),
            "error_integral": np.full(N_JOINTS, OBS_INTEGRAL_BOUND),
            "previous_action": action_bound,
        }
        high = np.concatenate([blocks[name] for name in layout])
        low = -high
        low[layout["time"]] = 0.0
        return spaces.Box(low, high, dtype=np.float64)

    @property
    def scenario(self) -> Scenario:
        """The scenario episodes are drawn from."""
        return self._scenario

    @property
    def time(self) -> float:
        """Simulated time since reset (s): control periods done times ``control_dt``."""
        return self._step * self.control_dt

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

    @property
    def policy_dt(self) -> float:
        """Time between two policy actions, ``action_repeat * control_dt`` (s)."""
        return self.action_repeat * self.control_dt

    def __getstate__(self) -> dict[str, Any]:
        if self._inner_loop is not None:
            # A copy would silently run without its classical law, taking residuals as whole actions.
            raise TypeError(
                "a PumaTrackingEnv with an inner loop (e.g. a residual policy's law) cannot be pickled;"
                " pickle the bare env, or rebuild the stack in the worker (PolicyStack.make_env, ResidualAction)"
            )
        return EzPickle.__getstate__(self)

    def set_inner_loop(self, loop: InnerLoop | None) -> None:
        """Run ``loop`` every control period from the next reset on (None: apply actions as given)."""
        self._inner_loop = loop
        self._done = True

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
            ``scenario_hash``, ``episode_digest`` and ``schedule`` (the realized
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
        self._error_integral = np.zeros(N_JOINTS)
        self._previous_action = np.zeros(N_JOINTS)
        self._returns = dict.fromkeys(REWARD_TERMS, 0.0)
        self._plant.reset(episode.q0, episode.qd0)
        self._measure()
        summary = episode.summary()
        info = {
            "scenario": scenario.name,
            "scenario_hash": scenario.hash,
            "episode_digest": summary["digest"],
            "schedule": summary,
        }
        obs = self._observation()
        if self._inner_loop is not None:
            self._inner_loop.reset(obs)
        if self.render_mode == "human":
            self.render()
        return obs, info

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
        self._ref_preview = np.hstack(preview) if preview else np.zeros((len(steps), 0))
        self._velocity_bound = norm(DIVERGENCE_SPEED + np.max(np.abs(qd[steps]), axis=0))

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
        due, self._next_event = due_payloads(self._payload_events, self._step)
        for mass, offset in due:
            self._plant.pick_up(mass, offset)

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
        if not self._extra_blocks:
            return np.concatenate((self._measurement, self._ref_rows[self._step]))
        return np.concatenate([self._measurement, self._ref_rows[self._step], *(b() for b in self._extra_blocks)])

    def _tracking_error_block(self) -> np.ndarray:
        k = self._step
        return np.concatenate(
            [
                self._q_meas - self._ref_q[k],
                self._qd_meas - self._ref_qd[k],
                self._ref_preview[k] - np.tile(self._q_meas, len(self.preview_steps)),
            ]
        )

    def _error_integral_block(self) -> np.ndarray:
        return self._error_integral

    def _previous_action_block(self) -> np.ndarray:
        return self._previous_action

    # -- the step -------------------------------------------------------------------------
    def step(self, action: np.ndarray) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Hold one action for ``action_repeat`` control periods.

        Each control period: command (the action, or the inner loop's command
        from it) -> actuate (clip, linearize, saturate) -> disturb and simulate
        -> measure -> cost. Each cost term c is a rate, weighted by
        ``reward_weights`` and integrated over the period, r = -w c dt, so a
        return is a time integral and compares across policy rates and control
        periods:

        - ``tracking``: c = ||y - q_ref|| (rad)
        - ``velocity``: c = ||qd - qd_ref|| (rad/s)
        - ``effort``: c = mean((tau / PEAK_TORQUES)^2)
        - ``divergence``: on the period that diverges the other terms are 0 and
          this one is -(periods left + 1) dt (C + w_divergence), where C bounds
          the weighted cost of any non-diverged period (joint range + margin +
          output offset; speed bound; saturation). Dying early therefore never
          pays, for any state and any weights.

        The reward is the sum of the terms, each in ``info["reward_terms"]``, in
        flat keys ``info["reward_<term>"]`` and, summed since reset,
        ``info["return_<term>"]``. Other info keys describe the last control
        period; with ``action_repeat > 1``, ``info["trace"]`` holds them for
        every period of the step (arrays with a leading axis of periods). When
        the episode's length is not a multiple of ``action_repeat``, its last
        step holds fewer periods.

        Raises:
            ValueError: If the action has the wrong shape or is not finite.
            RuntimeError: If called before ``reset`` or after the episode ended.
        """
        if self._done:
            raise RuntimeError("the episode is over (or never started): call reset() first")
        action = _checked_action(action)
        terms = dict.fromkeys(REWARD_TERMS, 0.0)
        trace: dict[str, list[Any]] | None = {k: [] for k in _TRACE_KEYS} if self.action_repeat > 1 else None
        for _ in range(self.action_repeat):
            actuation = self._actuate(action)
            disturbance = self._simulate(actuation.torque)
            diverged = not self._within_bounds()
            error = self._charge(terms, actuation.torque, diverged)
            if trace is not None:
                self._record(trace, actuation, disturbance, error)
            if diverged:
                break
            self._integrate_error()
            if self._step >= self._n_steps:
                break  # an episode that ends inside a policy period makes its last step shorter
        self._remember(action)
        truncated = self._step >= self._n_steps and not diverged
        self._done = diverged or truncated
        info = self._step_info(actuation, disturbance, error, terms, trace)
        # Left to right, as written: Python 3.12's sum() of floats compensates its rounding.
        reward = 0.0 + terms["tracking"] + terms["velocity"] + terms["effort"] + terms["divergence"]
        if self.render_mode == "human":
            self.render()  # Gymnasium's convention: the window follows every step
        if diverged:
            info["termination_reason"] = self._divergence_reason()
            return self._safe_observation(), reward, True, False, info
        return self._observation(), reward, False, truncated, info

    def _actuate(self, action: np.ndarray) -> Actuation:
        """This period's command (the action, or the inner loop's command from it), clipped, linearized, saturated."""
        if self._inner_loop is not None:
            action = self._inner_loop.command(self._observation(), action)
        return actuate(self.actuator, action, self._q_meas, self._qd_meas, self._nominal)

    def _simulate(self, tau: np.ndarray) -> np.ndarray:
        """Add the scheduled input disturbance, pick up payloads, step the plant, measure."""
        disturbance = self._input_torque[self._step]
        if self._step == self._next_event:
            self._apply_payload_events()
        self._plant.step(tau + disturbance if self._has_input else tau)
        self._step += 1
        self._measure()
        return disturbance

    def _within_bounds(self) -> bool:
        """Not diverged: angles within the limits' margin, speeds within the bound. NaN compares False."""
        # On 12 Python floats rather than numpy arrays: the same comparisons at half the cost.
        state = self._state_true.tolist()
        low, high = self._state_low, self._state_high
        return all(map(operator.le, low, state)) and all(map(operator.le, state, high))

    def _charge(self, terms: dict[str, float], tau: np.ndarray, diverged: bool) -> np.ndarray:
        """Accumulate one control period's weighted, time-integrated cost terms; returns the error y - q_ref."""
        k = self._step
        error = self._y - self._ref_q[k]
        w, dt = self.reward_weights, self.control_dt
        if diverged:
            # A diverged state has no meaningful error: charge this period and
            # every period left at the bound of any period's cost.
            bound = (
                w["tracking"] * self._tracking_bound
                + w["velocity"] * self._velocity_bound
                + w["effort"] * self._effort_bound
                + w["divergence"]
            )
            terms["divergence"] -= float(self._n_steps - k + 1) * dt * bound
            return error
        # Fixed-order sums (puma_envs.numerics): ndarray.dot's BLAS rounds by CPU.
        tracking = min(math.sqrt(dot(error, error)), self._tracking_bound)
        terms["tracking"] -= w["tracking"] * tracking * dt
        if w["velocity"]:
            # Skipped at weight 0: 0.0 - 0 * v * dt leaves the term at exactly 0.0 anyway.
            velocity_error = self._qd_true - self._ref_qd[k]
            velocity = min(math.sqrt(dot(velocity_error, velocity_error)), self._velocity_bound)
            terms["velocity"] -= w["velocity"] * velocity * dt
        # Only an unsaturated outer loop can exceed the effort bound; the cap keeps the bound true.
        effort = min(float(dot(tau * tau, self._effort_scale)), self._effort_bound)
        terms["effort"] -= w["effort"] * effort * dt
        return error

    def _integrate_error(self) -> None:
        """Advance the ``error_integral`` observation block by one period (when it is observed)."""
        if self._error_integral_observed:
            self._error_integral = self._error_integral + (self._q_meas - self._ref_q[self._step]) * self.control_dt

    def _remember(self, action: np.ndarray) -> None:
        """Keep the action for the ``previous_action`` block, clipped to the box the observation space promises."""
        if self._previous_action_observed:
            # An inner loop's own action, e.g. a residual, is already inside the box.
            bound = self.actuator.action_bound
            self._previous_action = np.minimum(np.maximum(action, -bound), bound)

    def _period_info(self, actuation: Actuation, disturbance: np.ndarray, error: np.ndarray) -> dict[str, Any]:
        """What one control period did, as the info keys report it."""
        return {
            "error": error,
            "true_error": self._q_true - self._ref_q[self._step],
            "torque": actuation.torque,
            "disturbance_torque": disturbance,
            "clipped": actuation.clipped,
            "saturated": actuation.saturated,
            "time": self._step * self.control_dt,
        }

    def _record(
        self, trace: dict[str, list[Any]], actuation: Actuation, disturbance: np.ndarray, error: np.ndarray
    ) -> None:
        """Append one period's info to the step's trace."""
        for key, value in self._period_info(actuation, disturbance, error).items():
            trace[key].append(value)

    def _step_info(
        self,
        actuation: Actuation,
        disturbance: np.ndarray,
        error: np.ndarray,
        terms: dict[str, float],
        trace: dict[str, list[Any]] | None,
    ) -> dict[str, Any]:
        """The step's info: the last period, the reward terms (nested and flat), the trace."""
        info = self._period_info(actuation, disturbance, error)
        info["reward_terms"] = terms
        returns = self._returns
        for name, reward_key, return_key in _FLAT_REWARD_KEYS:
            value = terms[name]
            returns[name] += value
            info[reward_key] = value
            info[return_key] = returns[name]
        if trace is not None:
            info["trace"] = {key: np.asarray(values) for key, values in trace.items()}
        return info

    def _divergence_reason(self) -> str:
        return divergence_reason(self._state_true)

    def _safe_observation(self) -> np.ndarray:
        """The last observation of a diverged episode, made finite and in bounds (NaN -> 0, the rest clipped)."""
        obs = np.nan_to_num(self._observation(), nan=0.0)
        return np.clip(obs, self._observation_box_low, self._observation_box_high)

    # -- rendering and teardown ----------------------------------------------------------
    def render(self) -> np.ndarray | None:
        """The scene at the current state (:mod:`puma_envs.render`).

        Returns:
            ``"rgb_array"``: an RGB frame, uint8 (360, 480, 3), the arm hanging from its
            mount above the floor and, with ``render_ghost``, a translucent arm at the
            reference pose. ``"human"``: None (the GUI window shows the same scene).
        """
        if self.render_mode is None:
            return None
        if self._scene is None:
            self._scene = Scene(ghost=self.render_ghost)
        q, _ = self._plant.joint_state()
        q_ref = self._ref_q[self._step] if self._episode is not None and self.render_ghost else None
        self._scene.pose(q, q_ref)
        return self._scene.rgb() if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        """Shut the physics server (and the render scene) down."""
        self._plant.close()
        if self._scene is not None:
            self._scene.close()
            self._scene = None


def due_payloads(events: list[tuple[int, float, float]], step: int) -> tuple[list[tuple[float, float]], int]:
    """Take the payload events due at control period ``step`` off the front of ``events`` (sorted, in place).

    Returns:
        The (mass kg, offset m) of each, in order, and the step of the next event (-1: none left).
    """
    due = []
    while events and events[0][0] == step:
        _, mass, offset = events.pop(0)
        due.append((mass, offset))
    return due, events[0][0] if events else -1


def divergence_reason(state: np.ndarray) -> str:
    """Why a true state (q, qd), shape (12,), counts as diverged (``info["termination_reason"]``)."""
    q, qd = state[:N_JOINTS], state[N_JOINTS:]
    if not np.isfinite(state).all():
        return "non-finite joint state"
    beyond = (q < _Q_LOW) | (q > _Q_HIGH)
    if beyond.any():
        joints = (np.flatnonzero(beyond) + 1).tolist()
        return f"joint(s) {joints} more than {DIVERGENCE_MARGIN:.3f} rad beyond their limits"
    joints = (np.flatnonzero(np.abs(qd) > DIVERGENCE_SPEED) + 1).tolist()
    return f"joint(s) {joints} faster than {DIVERGENCE_SPEED} rad/s"


def _count(name: str, value: int, maximum: int) -> int:
    """A whole number in [1, maximum], or a ValueError naming the range."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 1 <= value <= maximum:
        raise ValueError(f"{name} must be an integer in [1, {maximum}], got {value!r}")
    return int(value)


def real_array(value: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    """``value`` as float64 of ``shape``, or a ValueError saying what is wrong (finiteness is not checked)."""
    if getattr(value, "dtype", None) is not None and value.dtype.kind not in "fiu":
        raise ValueError(f"{name} must be real numbers of shape {shape}, got dtype {value.dtype}")
    try:
        checked = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be real numbers of shape {shape}, got {value!r}") from exc
    if checked.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {checked.shape}")
    return checked


def _checked_action(action: Any) -> np.ndarray:
    """The action as float64 (6,), or a ValueError saying what is wrong with it."""
    checked = real_array(action, (N_JOINTS,), "action")
    # On 6 Python floats: a quarter of the cost of np.isfinite(x).all().
    if not all(map(math.isfinite, checked.tolist())):
        raise ValueError(f"action must be finite, got {checked}")
    return checked

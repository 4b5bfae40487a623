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
from collections.abc import Mapping, Sequence
from typing import Any, Protocol, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium.utils import EzPickle

from puma_envs import stages
from puma_envs.actuation import Actuator
from puma_envs.config import (
    ACTION_MODES,
    DEFAULT_ACCEL_LIMIT,
    DEFAULT_PREVIEW_STEPS,
    DEFAULT_REWARD_WEIGHTS,
    DIVERGENCE_MARGIN,
    DIVERGENCE_SPEED,
    MAX_ACTION_REPEAT,
    OBSERVATION_EXTRAS,
    RENDER_MODES,
    REWARD_TERMS,
    UNSATURATED_TORQUE_BOUND,
    ConfiguredEnv,
    EnvConfig,
)
from puma_envs.constants import CONTROL_DT, N_JOINTS, PEAK_TORQUES
from puma_envs.model import RigidBodyModel
from puma_envs.period import Arms, Held
from puma_envs.plant import BulletPlant
from puma_envs.render import Scene
from puma_envs.scenario import Episode, Scenario, resolve_scenario
from puma_envs.stages import divergence_reason, due_payloads
from puma_envs.tables import EMPTY_TABLES, EpisodeTables, lay_out

__all__ = [  # the env's names, and the configuration's that users import from here
    "ACTION_MODES",
    "DEFAULT_ACCEL_LIMIT",
    "DEFAULT_PREVIEW_STEPS",
    "DEFAULT_REWARD_WEIGHTS",
    "DIVERGENCE_MARGIN",
    "DIVERGENCE_SPEED",
    "MAX_ACTION_REPEAT",
    "OBSERVATION_EXTRAS",
    "RENDER_MODES",
    "REWARD_TERMS",
    "UNSATURATED_TORQUE_BOUND",
    "InnerLoop",
    "PumaTrackingEnv",
    "divergence_reason",
    "due_payloads",
    "real_array",
]

_FLAT_REWARD_KEYS = tuple((name, f"reward_{name}", f"return_{name}") for name in REWARD_TERMS)
_FLOAT64 = np.dtype(np.float64)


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


class PumaTrackingEnv(ConfiguredEnv, gym.Env[np.ndarray, np.ndarray], EzPickle):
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
        control_dt: Control period (s), in [``MIN_CONTROL_DT``, ``MAX_CONTROL_DT``] of :mod:`puma_envs.config`; default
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
        terminate_error: End the episode, charged as a divergence, on the first
            period whose ||y - q_ref|| exceeds this (rad); None (default): only a
            divergence ends it.
        reward: One of :data:`~puma_envs.config.REWARDS`: ``cost`` (default)
            charges the tracking error, ``kernel`` pays a bounded k(error) in (0, 1] per second.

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
        terminate_error: float | None = None,
        reward: str = "cost",
    ) -> None:
        arguments: dict[str, Any] = {
            "action_mode": action_mode,
            "control_dt": control_dt,
            "substeps": substeps,
            "action_repeat": action_repeat,
            "torque_limits": torque_limits,
            "accel_limits": accel_limits,
            "preview_steps": preview_steps,
            "observation_extras": observation_extras,
            "reward_weights": reward_weights,
            "render_mode": render_mode,
            "render_ghost": render_ghost,
            "terminate_error": terminate_error,
            "reward": reward,
        }
        EzPickle.__init__(self, scenario=scenario, **arguments)
        # Validate everything before building anything, so a bad call leaves no
        # half-made physics server behind.
        config = EnvConfig(**{**arguments, "reward_weights": {} if reward_weights is None else reward_weights})
        self._scenario = resolve_scenario(scenario)
        self.config = config
        self.render_mode = config.render_mode
        # float32 as SB3 asks; its bounds are rounded towards zero so that every
        # action inside the box passes the float64 clip unchanged.
        self.action_space = config.action_space()
        self.observation_space = config.observation_space()
        self.actuator = Actuator(
            action_bound=config.action_bound, torque_limits=config.saturation, linearize=config.linearize
        )
        self._plant = BulletPlant(control_dt=config.control_dt, substeps=config.substeps)
        # The human GUI opens with the env; an rgb_array scene at the first frame.
        self._scene: Scene | None = Scene(gui=True, ghost=config.render_ghost) if render_mode == "human" else None
        self._nominal = RigidBodyModel(self._scenario.nominal_arm)
        self._inner_loop: InnerLoop | None = None
        self._episode: Episode | None = None
        self._tables: EpisodeTables = EMPTY_TABLES
        self._done = True
        # The episode's state and its control period (one arm of puma_envs.period).
        self._arms = Arms(config, self.actuator, self._plant, self.observation_space)

    @property
    def scenario(self) -> Scenario:
        """The scenario episodes are drawn from."""
        return self._scenario

    @property
    def time(self) -> float:
        """Simulated time since reset (s): control periods done times ``control_dt``."""
        return self._arms.k * self.control_dt

    @property
    def periods_done(self) -> int:
        """Control periods since reset."""
        return int(self._arms.k)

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
    def preview_steps(self) -> tuple[int, ...]:
        """Reference preview offsets (control periods)."""
        return tuple(self.config.preview_steps)

    @property
    def observation_extras(self) -> tuple[str, ...]:
        """The opt-in observation blocks, in :data:`OBSERVATION_EXTRAS` order."""
        return tuple(self.config.observation_extras)

    @property
    def torque_limits(self) -> np.ndarray | None:
        """Actuator saturation (N m) per joint, shape (6,), or None (no saturation)."""
        return self.config.saturation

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
        tables = self._tables = lay_out(episode, self.config)
        self._done = False
        self._plant.reset(episode.q0, episode.qd0)
        self._arms.adopt(0, tables, self._nominal, self._plant.state_vector())
        summary = episode.summary()
        info = {
            "scenario": scenario.name,
            "scenario_hash": scenario.hash,
            "episode_digest": summary["digest"],
            "schedule": summary,
        }
        obs = self._arms.observe()
        if self._inner_loop is not None:
            self._inner_loop.reset(obs)
        if self.render_mode == "human":
            self.render()
        return obs, info

    def place(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Put the arm at joint angles q (rad) and speeds qd (rad/s), shape (6,), mid-episode, and measure it there.

        For tests and diagnostics (a state a policy could not reach, such as one beyond the divergence
        bounds); the episode, its period and its schedules go on from where they are.
        """
        self._plant.reset(q, qd)
        self._arms.place(self._plant.state_vector())

    @property
    def tables(self) -> EpisodeTables:
        """The current episode's per-period tables (:class:`~puma_envs.tables.EpisodeTables`)."""
        return self._tables

    @property
    def measurement(self) -> np.ndarray:
        """The last measured (q, qd), shape (12,): the true state plus output offset and sensor noise."""
        return self._arms.measurement

    @property
    def inner_loop(self) -> InnerLoop | None:
        """The law run every control period (:meth:`set_inner_loop`), or None."""
        return self._inner_loop

    # -- the step -------------------------------------------------------------------------
    def step(self, action: np.ndarray) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Hold one action for ``action_repeat`` control periods.

        Each control period: command (the action, or the inner loop's command
        from it) -> actuate (clip, linearize, saturate) -> disturb and simulate
        -> measure -> cost. Each cost term c is a rate, weighted by
        ``reward_weights`` and integrated over the period, r = -w c dt, so a
        return is a time integral and compares across policy rates and control
        periods:

        - ``tracking``: c = ||y - q_ref|| (rad); with ``reward="kernel"`` a payment
          instead, r = +w k(||y - q_ref||) dt with k in (0, 1]
          (:data:`~puma_envs.config.REWARDS`)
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
        arms, loop = self._arms, self._inner_loop
        held = arms.hold(action, command=None if loop is None else lambda a: loop.command(arms.observe(), a))
        _, reward, _, diverged, truncated = held
        self._done = diverged or truncated
        info = self._step_info(held)
        if self.render_mode == "human":
            self.render()  # Gymnasium's convention: the window follows every step
        if diverged:
            info["termination_reason"] = divergence_reason(arms.state, info["error"], self.config.terminate_error)
            return arms.observe(diverged=True), reward, True, False, info
        return arms.observe(), reward, False, truncated, info

    def _step_info(self, held: Held) -> dict[str, Any]:
        """The step's info: the last period, the reward terms (nested and flat), the trace of every period."""
        periods = held.periods
        error, true_error, torque, disturbance, clipped, saturated, time, _, _, _ = periods[-1][1]
        # stages.PERIOD_KEYS spelled out: a dict display costs a third of dict(zip(...)) on the hot path.
        info = {
            "error": error,
            "true_error": true_error,
            "torque": torque,
            "disturbance_torque": disturbance,
            "clipped": clipped,
            "saturated": saturated,
            "time": time,
        }
        terms, returns = held.terms, self._arms.returns
        info["reward_terms"] = terms
        for name, reward_key, return_key in _FLAT_REWARD_KEYS:
            info[reward_key] = terms[name]
            info[return_key] = returns[name]
        if self.config.action_repeat > 1:
            info["trace"] = {
                key: np.asarray([period[index] for _, period in periods])
                for index, key in enumerate(stages.PERIOD_KEYS)
            }
        return info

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
        q_ref = self._tables.ref_q[self._arms.k] if self._episode is not None and self.render_ghost else None
        self._scene.pose(q, q_ref)
        return self._scene.rgb() if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        """Shut the physics server (and the render scene) down."""
        self._plant.close()
        if self._scene is not None:
            self._scene.close()
            self._scene = None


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
    if type(action) is np.ndarray and action.shape == (N_JOINTS,) and action.dtype.kind == "f":
        # A policy's usual action: real_array's result, sooner (a float64 one as it is, as astype(copy=False) gives it).
        checked = action if action.dtype == _FLOAT64 else action.astype(np.float64)
    else:
        checked = real_array(action, (N_JOINTS,), "action")
    # On 6 Python floats: a quarter of the cost of np.isfinite(x).all().
    if not all(map(math.isfinite, checked.tolist())):
        raise ValueError(f"action must be finite, got {checked}")
    return checked

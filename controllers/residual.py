"""Residual control: a classical law every control period, plus a bounded learned correction.

:class:`ResidualAction` wraps a ``PumaTrackingEnv``: the agent's action
a in [-1, 1]^6 becomes a residual ``scale * a`` (env action units) that the env
holds for its ``action_repeat`` control periods, while the classical law
(any of :data:`~controllers.registry.RESIDUAL_BASES`) runs at every period inside
the env (:class:`ResidualInnerLoop`, the env's inner-loop hook). A law with an
internal model (PFC) is driven with the acceleration really applied -- law
plus residual, after clipping and saturation -- so it does not read the
residual as model error and cancel it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from controllers.ctc import non_negative_number
from controllers.policy import ControllerPolicy
from controllers.registry import RESIDUAL_BASES, make_policy, residual_budget_acceleration
from puma_envs.actuation import Actuator, applied_acceleration
from puma_envs.constants import N_JOINTS, PEAK_TORQUES
from puma_envs.env import DEFAULT_ACCEL_LIMIT
from puma_envs.model import RigidBodyModel
from puma_envs.numerics import total
from puma_envs.spec import per_joint_array

BUDGET_SLACK = 1.02
"""How far past its error budget a residual may move the nominal arm's error (x the budget): the bound
|e| <= max|a| / K_P is for the continuous loop; the 1 ms discretization and ``dob-ctc``'s observer
coupling add up to 2 % (a bang-bang residual at full authority, ``tests/test_residual.py``)."""

DEFAULT_RESIDUAL_FRACTION = 0.25
"""Default residual bound as a fraction of :data:`~puma_envs.constants.PEAK_TORQUES`
(torque mode) or of the acceleration that torque gives each joint alone at the
zero pose (outer-loop mode). 0.25 covers the unmodelled gravity of a 5 kg payload
on joint 5 (~4.9 N m against 20.1 N m peak)."""


def residual_fractions(fraction: float | Sequence[float]) -> np.ndarray:
    """Per-joint residual fractions from one number in (0, 1] or 6 numbers in [0, 1], not all 0.

    Raises:
        ValueError: If the value is not allowed (the message says what is).
    """
    message = (
        f"residual fraction must be a number in (0, 1] or {N_JOINTS} numbers in [0, 1], not all 0; got {fraction!r}"
    )
    values = per_joint_array(fraction, message)
    # One number is six equal ones, so "not all 0" is its "> 0".
    if not np.all((values >= 0.0) & (values <= 1.0)) or not values.any():
        raise ValueError(message)
    return values


def residual_accelerations(name: str, value: Sequence[float]) -> np.ndarray:
    """A per-joint acceleration bound: 6 positive finite numbers (rad/s^2), as floats.

    Raises:
        ValueError: Naming ``name``, if the value is not allowed.
    """
    accel = np.asarray(value, dtype=np.float64)
    if accel.shape != (N_JOINTS,) or not np.all(np.isfinite(accel) & (accel > 0)):
        raise ValueError(f"{name} must be {N_JOINTS} positive finite numbers (rad/s^2), got {value!r}")
    return accel


def home_inertia(env: gym.Env) -> np.ndarray:
    """Each joint's nominal inertia at the zero pose, diag(A_hat(0)) (kg m^2), shape (6,): what action scales use."""
    base: Any = env.unwrapped
    return np.diag(base.nominal_model.mass_matrix(np.zeros(N_JOINTS)))


def residual_scale(
    env: gym.Env,
    fraction: float | Sequence[float] = DEFAULT_RESIDUAL_FRACTION,
    accel: Sequence[float] | None = None,
) -> np.ndarray:
    """The residual per unit of agent action, shape (6,), in the env's action units.

    With ``accel`` (rad/s^2 per joint, e.g. from
    :func:`~controllers.registry.residual_budget_acceleration`) the bound is that
    acceleration: itself in outer-loop mode, diag(A_hat(0)) * accel (N m) in
    torque mode; ``fraction`` is then unused. Otherwise:

    Outer-loop mode: ``fraction * PEAK_TORQUES / diag(A_hat(0))`` (rad/s^2),
    capped at the action bound. Torque mode: the torque of that acceleration,
    ``min(fraction * PEAK_TORQUES, diag(A_hat(0)) * action_bound_outer)`` (N m)
    with the default outer-loop bound, so a full residual has the same
    authority over each joint in both modes (the cap binds on the light wrist,
    whose 4e-5 kg m^2 would otherwise see 1e5 rad/s^2).

    Raises:
        ValueError: If ``fraction`` is not allowed (see :func:`residual_fractions`).
    """
    base: Any = env.unwrapped
    inertia = home_inertia(env)
    if accel is not None:
        a = np.asarray(accel, dtype=np.float64)
        return a if base.action_mode == "outer_loop" else inertia * a
    torque = residual_fractions(fraction) * np.asarray(PEAK_TORQUES)
    if base.action_mode == "torque":
        return np.minimum(torque, inertia * DEFAULT_ACCEL_LIMIT)
    return np.minimum(torque / inertia, base.actuator.action_bound)


class ResidualInnerLoop:
    """The env-side half of a residual policy: law + held residual, every control period.

    Args:
        base: The classical policy (built for the env it runs in).
        actuator: The env's actuator (``env.unwrapped.actuator``).
        model: The env's nominal model, for the applied acceleration.
    """

    def __init__(self, base: ControllerPolicy, actuator: Actuator, model: RigidBodyModel) -> None:
        self.base = base
        self._actuator = actuator
        self._model = model
        self._episode_start = True

    def reset(self, observation: np.ndarray) -> None:
        """A new episode: the law is reset at its first control period."""
        self._episode_start = True

    def command(self, observation: np.ndarray, action: np.ndarray) -> np.ndarray:
        """Law action + residual (env action units), shape (6,); drives the law with what is applied."""
        law_action, u = self.base.law_action(observation, episode_start=self._episode_start)
        self._episode_start = False
        total = law_action + action
        layout = self.base.layout
        q, qd = observation[layout.slices["q"]], observation[layout.slices["qd"]]
        if action.any() and self.base.uses_applied:
            u = applied_acceleration(self._actuator, total, q, qd, self._model)
        # A zero residual leaves the law exactly as it runs alone (its own anti-windup included).
        self.base.applied(u)
        return total


def attach_residual(env: gym.Env, base: str) -> ResidualInnerLoop:
    """Run the classical law ``base`` inside ``env`` every control period; actions become residuals.

    Raises:
        ValueError: If ``base`` is not one of :data:`RESIDUAL_BASES`.
    """
    if base not in RESIDUAL_BASES:
        raise ValueError(f"residual base must be one of {RESIDUAL_BASES}, got {base!r}")
    inner: Any = env.unwrapped
    # The law runs every control period inside the env, whatever the policy's period.
    loop = ResidualInnerLoop(make_policy(base, env, period=inner.control_dt), inner.actuator, inner.nominal_model)
    inner.set_inner_loop(loop)
    return loop


def to_raw_action(action: np.ndarray, offset: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Clip a network action to [-1, 1] and map it to env units, offset + scale * a (the one place this is done)."""
    return offset + scale * np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)


class ResidualAction(gym.Wrapper[np.ndarray, np.ndarray, np.ndarray, np.ndarray]):
    """Learn a bounded correction on top of a classical controller.

    The one implementation of a residual's network view: ``puma-train``
    (:meth:`baselines.learning.stack.PolicyStack.network_env`), rl-baselines3-zoo's
    ``env_wrapper`` and user code all build this wrapper. The wrapped env's
    action space becomes ``Box(-1, 1, (6,))``; an action a is clipped to it and
    applied as the residual ``scale * a`` (see :func:`residual_scale`) on top of
    the law, which runs every control period.

    Args:
        env: A ``PumaTrackingEnv`` (possibly wrapped); its inner-loop hook is taken.
        base: One of :data:`RESIDUAL_BASES`.
        fraction: Residual bound, one value or one per joint (see :func:`residual_fractions`);
            default :data:`DEFAULT_RESIDUAL_FRACTION`. Unused with ``accel`` or ``budget``.
        accel: Residual bound per joint in rad/s^2 (see :func:`residual_scale`).
        budget: Residual bound as an error budget (rad) on the nominal arm
            (:func:`~controllers.registry.residual_budget_acceleration`); outer-loop envs only,
            not with ``accel``.

    Raises:
        ValueError: If an argument is not allowed (the message lists what is); the env is then untouched.
    """

    def __init__(
        self,
        env: gym.Env,
        base: str = "pfc-robust",
        fraction: float | Sequence[float] = DEFAULT_RESIDUAL_FRACTION,
        accel: Sequence[float] | None = None,
        budget: float | None = None,
    ) -> None:
        if base not in RESIDUAL_BASES:
            raise ValueError(f"residual base must be one of {RESIDUAL_BASES}, got {base!r}")
        fractions = residual_fractions(fraction)  # checked before anything is attached
        if budget is not None:
            if accel is not None:
                raise ValueError("give the residual bound as accel or as budget, not both")
            if getattr(env.unwrapped, "action_mode", None) != "outer_loop":
                # In torque mode diag(A(0)) a reaches the arm as M(q)^-1 diag(A(0)) a: coupling and pose
                # break the bound (up to ~2.9x, measured), so the budget is an outer-loop bound only.
                raise ValueError("an error budget bounds an outer-loop residual; use an outer_loop env or accel=")
            accel = tuple(residual_budget_acceleration(base, budget).tolist())
        if accel is not None:
            residual_accelerations("accel", accel)
        scale = residual_scale(env, fraction, accel)
        super().__init__(env)
        self.inner_loop = attach_residual(env, base)
        self.scale = scale
        self.base_name = base
        self.accel = None if accel is None else tuple(float(a) for a in accel)
        self.fractions = fractions
        self.action_space = spaces.Box(-1.0, 1.0, (N_JOINTS,), dtype=np.float32)

    def step(self, action: Any) -> tuple[np.ndarray, Any, bool, bool, dict[str, Any]]:
        """Apply ``scale * clip(action, -1, 1)`` as the residual for one policy period."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (N_JOINTS,) or not np.isfinite(a).all():
            raise ValueError(f"residual action must be {N_JOINTS} finite numbers in [-1, 1], got {action!r}")
        return self.env.step(to_raw_action(a, np.zeros(N_JOINTS), self.scale))


class ResidualCost(gym.Wrapper[np.ndarray, np.ndarray, np.ndarray, np.ndarray]):
    """Training-time reward term: a cost on the network's residual action, as a rate over the policy period.

    r_residual = -weight * mean(clip(a, -1, 1)^2) * policy_dt, added to the env's
    reward and reported as ``info["reward_residual"]`` (and summed since reset
    as ``info["return_residual"]``), so the reward terms in ``info`` still sum
    to the reward. Validation and evaluation use the env's reward alone.
    """

    def __init__(self, env: gym.Env, weight: float) -> None:
        checked = non_negative_number("the residual cost weight", weight)
        super().__init__(env)
        self.weight = checked
        base: Any = env.unwrapped
        self._dt = float(base.policy_dt)
        self._return = 0.0

    def reset(self, **kwargs: Any) -> Any:
        self._return = 0.0
        return self.env.reset(**kwargs)

    def step(self, action: Any) -> Any:
        obs, reward, terminated, truncated, info = self.env.step(action)
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        cost = -self.weight * (float(total(a * a)) / a.size) * self._dt  # a fixed-order sum (puma_envs.numerics)
        self._return += cost
        info = {**info, "reward_residual": cost, "return_residual": self._return}
        return obs, float(reward) + cost, terminated, truncated, info

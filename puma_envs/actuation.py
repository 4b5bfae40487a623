"""From a commanded action to the torque the actuators deliver: clip -> linearize -> saturate.

One pure function, :func:`actuate`, so that the env and every controller that
must know what was really applied (PFC's anti-windup, a residual policy's
classical base) compute it the same way.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from puma_envs.model import RigidBodyModel
from puma_envs.numerics import bounded


@dataclass(frozen=True)
class Actuator:
    """What stands between an action and the joints.

    Attributes:
        action_bound: Symmetric action bound per joint (N m in torque mode,
            rad/s^2 in outer-loop mode), shape (6,).
        torque_limits: Actuator saturation (N m), shape (6,), or None (none).
        linearize: True in outer-loop mode: the action is an acceleration u,
            applied as tau = A_hat(q) u + H_hat(q, qd).
        cannot_saturate: Derived: a torque action inside ``action_bound`` is
            always inside ``torque_limits``, so no torque ever saturates.
    """

    action_bound: np.ndarray
    torque_limits: np.ndarray | None
    linearize: bool
    cannot_saturate: bool = field(init=False, repr=False, compare=False)
    _action_low: np.ndarray = field(init=False, repr=False, compare=False)
    _torque_low: np.ndarray | None = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        # The negated bounds once, not on every call.
        object.__setattr__(self, "_action_low", -self.action_bound)
        object.__setattr__(self, "_torque_low", None if self.torque_limits is None else -self.torque_limits)
        # A clipped torque action that the limits cannot saturate (torque mode's usual case) skips
        # the second clip: min(max(c, -l), l) = c whenever |c| <= l, so the result is the same.
        limits = self.torque_limits
        within = not self.linearize and (limits is None or bool(np.all(self.action_bound <= limits)))
        object.__setattr__(self, "cannot_saturate", within)


class Actuation(NamedTuple):
    """The result of :func:`actuate`; arrays of shape (6,).

    Attributes:
        command: The action after clipping to the action bound.
        torque: The actuator torque after saturation (N m).
        clipped: Joints whose action was clipped.
        saturated: Joints whose torque was saturated.
    """

    command: np.ndarray
    torque: np.ndarray
    clipped: np.ndarray
    saturated: np.ndarray

    @property
    def limited(self) -> bool:
        """Whether anything was clipped or saturated."""
        return bool(self.clipped.any() or self.saturated.any())


record = tuple.__new__
"""Builds a NamedTuple from a tuple of its fields in C (``record(Actuation, fields)``): the NamedTuple's own
``__new__`` is a Python frame, which every control period would pay (as would keyword arguments:
``np.zeros(shape, bool)`` below is positional). :mod:`puma_envs.period` builds its records with it too."""


def actuate(
    actuator: Actuator,
    action: np.ndarray,
    q: np.ndarray,
    qd: np.ndarray,
    model: RigidBodyModel | Sequence[RigidBodyModel],
) -> Actuation:
    """Clip the action, linearize it in outer-loop mode, saturate the torque: one arm or a batch.

    Args:
        actuator: The bounds and the action mode.
        action: The commanded action, shape (6,), or (N, 6) for N arms; finite.
        q: Measured joint angles (rad), the action's shape, used by the linearizer.
        qd: Measured joint speeds (rad/s).
        model: The nominal model of the linearizer; for a batch, one per row.

    Returns:
        The clipped command, the saturated torque and which joints were limited;
        row r of a batch has the bits of the arm alone (element-by-element
        arithmetic, each arm's model called on its row).
    """
    return drive(actuator, clip(actuator, action), q, qd, model)


def clip(actuator: Actuator, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The action clipped to the action bound, and which joints were clipped (any leading shape).

    Split from :func:`drive` so that an action held for several control periods is clipped once.
    """
    command = bounded(action, actuator._action_low, actuator.action_bound)
    return command, command != action


def drive(
    actuator: Actuator,
    clipped_command: tuple[np.ndarray, np.ndarray],
    q: np.ndarray,
    qd: np.ndarray,
    model: RigidBodyModel | Sequence[RigidBodyModel],
) -> Actuation:
    """The actuation of a clipped command (:func:`clip`'s result) at the measured state: linearized, saturated."""
    command, clipped = clipped_command
    if actuator.cannot_saturate:
        return record(Actuation, (command, command, clipped, np.zeros(command.shape, bool)))
    if not actuator.linearize:
        tau = command
    elif command.ndim == 1:
        tau = model.inverse_dynamics(q, qd, command)  # type: ignore[union-attr]
    else:
        tau = np.empty(command.shape)
        for row, arm_model in enumerate(model):  # type: ignore[arg-type]
            tau[row] = arm_model.inverse_dynamics(q[row], qd[row], command[row])
    return _saturate(actuator, command, tau, clipped)


def _saturate(actuator: Actuator, command: np.ndarray, tau: np.ndarray, clipped: np.ndarray) -> Actuation:
    """The actuation of torques tau (any leading shape), saturated at the torque limits element by element."""
    limits = actuator.torque_limits
    if limits is None:
        # A fresh array each call: callers keep infos, and shared objects bite.
        return record(Actuation, (command, tau, clipped, np.zeros(tau.shape, bool)))
    low = actuator._torque_low if actuator._torque_low is not None else -limits
    saturated_tau = bounded(tau, low, limits)
    return record(Actuation, (command, saturated_tau, clipped, saturated_tau != tau))


def applied_acceleration(
    actuator: Actuator, action: np.ndarray, q: np.ndarray, qd: np.ndarray, model: RigidBodyModel
) -> np.ndarray:
    """The outer-loop acceleration the actuators really deliver, by the nominal model.

    In outer-loop mode this is the action itself unless it was clipped or the
    torque saturated, then A_hat^-1 (tau - H_hat); in torque mode it is always
    A_hat^-1 (tau - H_hat). Controllers use it to drive internal models with
    what was applied rather than what was asked.

    Returns:
        Acceleration (rad/s^2), shape (6,); the input object itself when an
        outer-loop action passes unchanged.
    """
    if actuator.linearize and actuator.torque_limits is None:
        # Nothing saturates: skip the linearization, only clipping can change u.
        bound = actuator.action_bound
        return action if (np.abs(action) <= bound).all() else bounded(action, -bound, bound)
    actuation = actuate(actuator, action, q, qd, model)
    if actuator.linearize and not actuation.limited:
        return action
    return model.forward_dynamics(q, qd, actuation.torque)

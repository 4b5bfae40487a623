"""The classical controllers by name: one registry for the benchmarks, the jobs and residual bases.

Each entry builds a fresh :class:`~controllers.policy.ControllerPolicy` for an
env, reading only what the env publishes to every policy: its observation
layout, action mode, actuator bounds and nominal model.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np

from controllers.adaptive import AdaptiveComputedTorqueLaw, AdaptiveGains
from controllers.ctc import TEXTBOOK_OMEGA
from controllers.observation import ObservationLayout
from controllers.observer import DOB_OMEGA, DisturbanceObserverLaw, ObserverGains
from controllers.policy import (
    ControllerPolicy,
    ctc_paper_policy,
    ctc_policy,
    nominal_arm,
    pfc_policy,
    pfc_robust_policy,
)
from puma_envs.constants import N_JOINTS


def _layout_mode_nominal(env: Any) -> tuple[ObservationLayout, str, Any]:
    base = getattr(env, "unwrapped", env)
    return ObservationLayout.from_env(env), base.action_mode, nominal_arm(env)


def adaptive_ctc_policy(env: Any, gains: AdaptiveGains | None = None, name: str = "adaptive-ctc") -> ControllerPolicy:
    """``adaptive-ctc``: Slotine-Li adaptive computed torque (:mod:`controllers.adaptive`) for an env."""
    layout, mode, nominal = _layout_mode_nominal(env)
    base = getattr(env, "unwrapped", env)
    make = partial(AdaptiveComputedTorqueLaw, nominal, layout.control_dt, gains)
    return ControllerPolicy(make, layout, mode, nominal, name=name, actuator=base.actuator)


def dob_ctc_policy(env: Any, gains: ObserverGains | None = None, name: str = "dob-ctc") -> ControllerPolicy:
    """``dob-ctc``: computed torque with a momentum disturbance observer (:mod:`controllers.observer`)."""
    layout, mode, nominal = _layout_mode_nominal(env)
    base = getattr(env, "unwrapped", env)
    make = partial(DisturbanceObserverLaw, nominal, layout.control_dt, gains)
    return ControllerPolicy(make, layout, mode, nominal, name=name, actuator=base.actuator)


@dataclass(frozen=True)
class ControllerEntry:
    """A registered classical controller.

    Attributes:
        build: Makes the policy for an env.
        description: One line for reports.
        trainable_base: Whether ``puma-train --residual-on`` offers it.
        stiffness: The law's position gain K_P per joint (1/s^2) on the exact model
            (its error obeys e'' + 2 omega e' + omega^2 e = 0 there, K_P = omega^2),
            or None for a law without a critically damped one (PFC; ``ctc-paper``'s
            Table 4 gains are not critically damped) or whose error dynamics a
            residual changes (``adaptive-ctc`` adapts to it). Sizes residual
            authority (:func:`residual_budget_acceleration`).
    """

    build: Callable[[Any], ControllerPolicy]
    description: str
    trainable_base: bool = True
    stiffness: tuple[float, ...] | None = None


def _squared(omega: float | tuple[float, ...]) -> tuple[float, ...]:
    return tuple(float(w) ** 2 for w in np.broadcast_to(np.asarray(omega, dtype=float), (N_JOINTS,)))


CONTROLLERS: dict[str, ControllerEntry] = {
    "ctc-paper": ControllerEntry(
        lambda env: ctc_paper_policy(*_layout_mode_nominal(env)),
        "the paper's eq. 18: computed torque with Table 4 gains, no feedforward",
    ),
    "ctc": ControllerEntry(
        lambda env: ctc_policy(*_layout_mode_nominal(env)),
        "textbook computed torque with feedforward, critically damped at 60 rad/s",
        stiffness=_squared(TEXTBOOK_OMEGA),
    ),
    "pfc": ControllerEntry(
        lambda env: pfc_policy(*_layout_mode_nominal(env)),
        "the paper's predictive functional control",
        trainable_base=False,  # it diverges under the training distribution's saturation and model error
    ),
    "pfc-robust": ControllerEntry(pfc_robust_policy, "PFC with a degree-1 error fit and anti-windup"),
    "adaptive-ctc": ControllerEntry(
        adaptive_ctc_policy,
        "Slotine-Li adaptive computed torque: payload, link scales and friction adapted",
        # No stiffness: its adaptation answers a residual, so the error bound below does not hold (+22% measured).
    ),
    "dob-ctc": ControllerEntry(
        dob_ctc_policy,
        "computed torque with a generalized-momentum disturbance observer",
        # Its loop inertia is at least the bare arm's, so on the nominal arm it is at least this stiff.
        stiffness=_squared(DOB_OMEGA),
    ),
}
"""The classical controllers, in the order reports list them."""

CONTROLLER_NAMES: tuple[str, ...] = tuple(CONTROLLERS)
"""Names :func:`make_policy` accepts."""

RESIDUAL_BASES: tuple[str, ...] = CONTROLLER_NAMES
"""Classical laws a learned residual may be added to: every registered one."""

TRAINABLE_BASES: tuple[str, ...] = tuple(name for name, entry in CONTROLLERS.items() if entry.trainable_base)
"""The bases ``puma-train --residual-on`` offers."""


def make_policy(name: str, env: Any) -> ControllerPolicy:
    """Build a registered classical controller (:data:`CONTROLLER_NAMES`) for an env.

    Raises:
        ValueError: If the name is unknown (the message lists the controllers).
    """
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; choose one of {list(CONTROLLER_NAMES)}")
    return CONTROLLERS[name].build(env)


STIFF_BASES: tuple[str, ...] = tuple(name for name, entry in CONTROLLERS.items() if entry.stiffness is not None)
"""Laws with a position gain: the bases a residual error budget can be set for."""


def residual_budget_acceleration(base: str, budget: float) -> np.ndarray:
    """Per-joint residual bound (rad/s^2) that moves the nominal arm at most ``budget`` rad: budget * K_P.

    On the exact model a law with stiffness K_P and critical damping leaves the
    error dynamics e'' + 2 omega e' + omega^2 e = a for a residual acceleration a.
    Their impulse response t exp(-omega t) is non-negative, so its L1 norm is the
    DC gain 1 / omega^2 and |e(t)| <= max |a| / K_P for *any* residual signal:
    a residual bounded by budget * K_P cannot move a well-modelled arm by more
    than ``budget`` on any joint, whatever the network outputs.

    Args:
        base: One of :data:`STIFF_BASES`.
        budget: The error budget (rad), > 0.

    Returns:
        The bound per joint (rad/s^2), shape (6,).

    Raises:
        ValueError: If ``base`` has no stiffness or ``budget`` is not a positive finite number.
    """
    if base not in STIFF_BASES:
        raise ValueError(f"an error budget needs a base with position gains, one of {STIFF_BASES}; got {base!r}")
    if not (isinstance(budget, (int, float)) and np.isfinite(budget) and budget > 0):
        raise ValueError(f"the residual error budget must be a positive number of radians, got {budget!r}")
    stiffness = CONTROLLERS[base].stiffness
    assert stiffness is not None  # STIFF_BASES holds only laws with one
    return float(budget) * np.asarray(stiffness)

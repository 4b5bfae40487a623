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

from controllers.adaptive import AdaptiveComputedTorqueLaw, AdaptiveGains
from controllers.observation import ObservationLayout
from controllers.observer import DisturbanceObserverLaw, ObserverGains
from controllers.policy import (
    ControllerPolicy,
    ctc_paper_policy,
    ctc_policy,
    nominal_arm,
    pfc_policy,
    pfc_robust_policy,
)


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
    """

    build: Callable[[Any], ControllerPolicy]
    description: str
    trainable_base: bool = True


CONTROLLERS: dict[str, ControllerEntry] = {
    "ctc-paper": ControllerEntry(
        lambda env: ctc_paper_policy(*_layout_mode_nominal(env)),
        "the paper's eq. 18: computed torque with Table 4 gains, no feedforward",
    ),
    "ctc": ControllerEntry(
        lambda env: ctc_policy(*_layout_mode_nominal(env)),
        "textbook computed torque with feedforward, critically damped at 60 rad/s",
    ),
    "pfc": ControllerEntry(
        lambda env: pfc_policy(*_layout_mode_nominal(env)),
        "the paper's predictive functional control",
        trainable_base=False,  # it diverges under the training distribution's saturation and model error
    ),
    "pfc-robust": ControllerEntry(pfc_robust_policy, "PFC with a degree-1 error fit and anti-windup"),
    "adaptive-ctc": ControllerEntry(
        adaptive_ctc_policy, "Slotine-Li adaptive computed torque: payload, link scales and friction adapted"
    ),
    "dob-ctc": ControllerEntry(dob_ctc_policy, "computed torque with a generalized-momentum disturbance observer"),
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

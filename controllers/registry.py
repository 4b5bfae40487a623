"""The classical controllers by name: one registry for the benchmarks, the jobs and residual bases.

Each entry builds a fresh :class:`~controllers.policy.ControllerPolicy` for an
env, reading only what the env publishes to every policy: its observation
layout, action mode, actuator bounds and nominal model.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np

from controllers.adaptive import ADAPTATION_RATE, ADAPTIVE_OMEGA, AdaptiveComputedTorqueLaw, AdaptiveGains
from controllers.ctc import TEXTBOOK_OMEGA, sampled_omega
from controllers.integral import IntegralComputedTorqueLaw, design
from controllers.observation import ObservationLayout
from controllers.observer import DOB_OMEGA, DisturbanceObserverLaw, ObserverGains
from controllers.pfc import PAPER_SMOOTHING, PFCDesign
from controllers.policy import (
    AchievableAcceleration,
    ControllerPolicy,
    ctc_paper_policy,
    ctc_policy,
    nominal_arm,
    pfc_policy,
    pfc_robust_policy,
)
from puma_envs.constants import N_JOINTS
from puma_envs.model import RigidBodyModel


def _layout_mode_nominal(env: Any) -> tuple[ObservationLayout, str, Any]:
    base = getattr(env, "unwrapped", env)
    return ObservationLayout.from_env(env), base.action_mode, nominal_arm(env)


ADAPTIVE_MAX_OMEGA_PERIOD = 0.3
"""adaptive-ctc's largest omega T at a sampled period (half ``ctc``'s): see :func:`adaptive_ctc_policy`."""


def policy_period(env: Any) -> float:
    """The time between two actions of a policy in ``env`` (s): ``action_repeat`` control periods."""
    base = getattr(env, "unwrapped", env)
    return float(base.policy_dt)


def adaptive_ctc_policy(
    env: Any, gains: AdaptiveGains | None = None, name: str = "adaptive-ctc", period: float | None = None
) -> ControllerPolicy:
    """``adaptive-ctc``: Slotine-Li adaptive computed torque (:mod:`controllers.adaptive`) for an env.

    ``period`` (default: the env's policy period) is the law's sample time: its adaptation
    integrates over it. At a period T longer than the env's control period the law is made
    slower in two ways. Its bandwidth is cut to omega T <= :data:`ADAPTIVE_MAX_OMEGA_PERIOD`,
    and its adaptation rate scales by control_dt / T. With ``ctc``'s 0.6 and the full rate, the
    wrist joints diverged on 2 of 12 robustness pairs at 10 ms, and on 1 at 5 ms with the
    bandwidth cut alone.
    """
    layout, mode, nominal = _layout_mode_nominal(env)
    base = getattr(env, "unwrapped", env)
    period = policy_period(env) if period is None else period
    slower = min(1.0, float(base.control_dt) / period)
    gains = gains or AdaptiveGains(
        omega=sampled_omega(ADAPTIVE_OMEGA, period, ADAPTIVE_MAX_OMEGA_PERIOD), rate=ADAPTATION_RATE * slower
    )
    make = partial(AdaptiveComputedTorqueLaw, nominal, period, gains)
    return ControllerPolicy(make, layout, mode, nominal, name=name, actuator=base.actuator)


def dob_ctc_policy(
    env: Any, gains: ObserverGains | None = None, name: str = "dob-ctc", period: float | None = None
) -> ControllerPolicy:
    """``dob-ctc``: computed torque with a momentum disturbance observer (:mod:`controllers.observer`).

    ``period`` (default: the env's policy period) is the law's sample time: the observer is
    discretized for it (its gain K_O scales as 1 / period), and the loop's bandwidth is cut to
    :func:`~controllers.ctc.sampled_omega`.
    """
    layout, mode, nominal = _layout_mode_nominal(env)
    base = getattr(env, "unwrapped", env)
    period = policy_period(env) if period is None else period
    gains = gains or ObserverGains(omega=sampled_omega(DOB_OMEGA, period))
    make = partial(DisturbanceObserverLaw, nominal, period, gains)
    return ControllerPolicy(make, layout, mode, nominal, name=name, actuator=base.actuator)


def ictc_policy(env: Any, name: str = "ictc", period: float | None = None) -> ControllerPolicy:
    """``ictc``: computed torque with integral action (:mod:`controllers.integral`), designed for ``period``.

    ``period`` (default: the env's policy period) is the law's sample time: its gains are chosen on
    the loop sampled at that period, over the train scenario's range of inertia.
    """
    layout, mode, nominal = _layout_mode_nominal(env)
    base = getattr(env, "unwrapped", env)
    gains = design(nominal, policy_period(env) if period is None else period)
    accel = None if mode == "torque" else np.asarray(base.action_space.high, dtype=float)
    achievable = AchievableAcceleration(RigidBodyModel(nominal), base.torque_limits, accel)
    make = partial(IntegralComputedTorqueLaw, gains, achievable)
    return ControllerPolicy(make, layout, mode, nominal, name=name, actuator=base.actuator)


def _ctc(env: Any, period: float) -> ControllerPolicy:
    return ctc_policy(*_layout_mode_nominal(env), omega=sampled_omega(TEXTBOOK_OMEGA, period))


PFC_DESIGN_OPTIONS = ("smoothing", "error_window", "error_degree")
"""The :class:`~controllers.pfc.PFCDesign` fields a caller may change on ``pfc`` (the rest keep the paper's)."""


def _pfc_designed(env: Any, period: float, options: Mapping[str, float]) -> ControllerPolicy:
    """``pfc`` with some of :data:`PFC_DESIGN_OPTIONS` changed, designed at the env's control period."""
    layout, mode, nominal = _layout_mode_nominal(env)
    design = PFCDesign(
        ts=layout.control_dt,
        smoothing=float(options.get("smoothing", PAPER_SMOOTHING)),
        error_window=int(options.get("error_window", PFCDesign.error_window)),
        error_degree=int(options.get("error_degree", PFCDesign.error_degree)),
    )
    return pfc_policy(layout, mode, nominal, design=design)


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
        control_period_only: Whether the law acts every control period only (not redesigned for longer ones).
        model_based: Whether the law learns or estimates what its model misses (adaptation, an observer).
        design_options: The design fields a caller may change (:func:`make_policy`'s ``options``).
        build_designed: Makes the policy with changed design options (for a law that has any).
        paper: Whether it is one of the paper's own two laws (``puma-bench paper`` draws its figures from them).
    """

    build: Callable[[Any, float], ControllerPolicy]
    description: str
    trainable_base: bool = True
    stiffness: tuple[float, ...] | None = None
    control_period_only: bool = False
    model_based: bool = False
    design_options: tuple[str, ...] = ()
    build_designed: Callable[[Any, float, Mapping[str, float]], ControllerPolicy] | None = None
    paper: bool = False


def _squared(omega: float | tuple[float, ...]) -> tuple[float, ...]:
    return tuple(float(w) ** 2 for w in np.broadcast_to(np.asarray(omega, dtype=float), (N_JOINTS,)))


CONTROLLERS: dict[str, ControllerEntry] = {
    "ctc-paper": ControllerEntry(
        lambda env, period: ctc_paper_policy(*_layout_mode_nominal(env)),
        "the paper's eq. 18: computed torque with Table 4 gains, no feedforward",
        # The paper's gains are the paper's, for its 1 ms loop: not redesigned for other periods.
        control_period_only=True,
        paper=True,
    ),
    "ctc": ControllerEntry(
        _ctc,
        "textbook computed torque with feedforward, critically damped at 60 rad/s",
        stiffness=_squared(TEXTBOOK_OMEGA),
    ),
    "pfc": ControllerEntry(
        lambda env, period: pfc_policy(*_layout_mode_nominal(env)),
        "the paper's predictive functional control",
        trainable_base=False,  # it diverges under the training distribution's saturation and model error
        # Its model and coincidence points are 1 ms steps, read from the 1 ms preview.
        control_period_only=True,
        design_options=PFC_DESIGN_OPTIONS,
        build_designed=_pfc_designed,
        paper=True,
    ),
    "pfc-robust": ControllerEntry(
        lambda env, period: pfc_robust_policy(env),
        "PFC with a degree-1 error fit and anti-windup",
        # As pfc; built for 1 ms and run every 5 ms it diverged on every generalization pair tried.
        control_period_only=True,
    ),
    "adaptive-ctc": ControllerEntry(
        lambda env, period: adaptive_ctc_policy(env, period=period),
        "Slotine-Li adaptive computed torque: payload, link scales and friction adapted",
        # No stiffness: its adaptation answers a residual, so the error bound below does not hold (+22% measured).
        # Redesigned for 5 ms (bandwidth and rate cut, adapt_ctc_policy) it still diverged on 8 of 8 generalization
        # pairs; at 2 ms it tracked. Not offered at longer periods until it is sound there.
        control_period_only=True,
        model_based=True,
    ),
    "dob-ctc": ControllerEntry(
        lambda env, period: dob_ctc_policy(env, period=period),
        "computed torque with a generalized-momentum disturbance observer",
        # Its loop inertia is at least the bare arm's, so on the nominal arm it is at least this stiff.
        stiffness=_squared(DOB_OMEGA),
        # Discretized for 5 or 10 ms, its payload-centred loop model leaves 0.10 / 0.25 rad median RMS on the
        # nominal arm (generalization, 8 pairs; ctc there: 2e-4); with the bare model and a slower observer it
        # trails ctc at 10 ms (2.5e-4 against 2.0e-4). Not offered at longer periods until it is sound there.
        control_period_only=True,
        model_based=True,
    ),
    "ictc": ControllerEntry(
        lambda env, period: ictc_policy(env, period=period),
        "computed torque with integral action, designed at the policy period over the train scenario's inertia range",
        # Not a residual base: the error-budget bound is derived for a critically damped PD loop.
        trainable_base=False,
    ),
}
"""The classical controllers, in the order reports list them."""

CONTROLLER_NAMES: tuple[str, ...] = tuple(CONTROLLERS)
"""Names :func:`make_policy` accepts."""

RATE_AWARE: tuple[str, ...] = tuple(name for name, entry in CONTROLLERS.items() if not entry.control_period_only)
"""The laws designed for whatever policy period they run at (the others act every control period only)."""

RESIDUAL_BASES: tuple[str, ...] = CONTROLLER_NAMES
"""Classical laws a learned residual may be added to: every registered one."""

TRAINABLE_BASES: tuple[str, ...] = tuple(name for name, entry in CONTROLLERS.items() if entry.trainable_base)
"""The bases ``puma-train --residual-on`` offers."""

PAPER_LAWS: tuple[str, ...] = tuple(name for name, entry in CONTROLLERS.items() if entry.paper)
"""The paper's computed torque and PFC, in the registry's order."""

MODEL_BASED: tuple[str, ...] = tuple(name for name, entry in CONTROLLERS.items() if entry.model_based)
"""The laws that learn or estimate what the model misses (the verdict's classical line judges them)."""


def check_design_options(name: str, options: Mapping[str, Any]) -> None:
    """Refuse design options the registered law ``name`` does not declare, or that are not finite numbers.

    Raises:
        ValueError: Naming the law, the refused options and the ones it allows.
    """
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; choose one of {list(CONTROLLER_NAMES)}")
    allowed = CONTROLLERS[name].design_options
    if options and not allowed:
        with_options = [n for n, e in CONTROLLERS.items() if e.design_options]
        raise ValueError(f"{name!r} has no design options (got {sorted(options)}); laws with some: {with_options}")
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ValueError(f"unknown {name} design options {unknown}; allowed: {list(allowed)}")
    for key, value in options.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
            raise ValueError(f"{name} design option {key!r} must be a finite number, got {value!r}")


def make_policy(
    name: str, env: Any, period: float | None = None, options: Mapping[str, float] | None = None
) -> ControllerPolicy:
    """Build a registered classical controller (:data:`CONTROLLER_NAMES`) for an env, designed for its period.

    Args:
        name: The controller.
        env: The env it acts in.
        period: The law's sample period (s); default the env's policy period (``action_repeat``
            control periods). An inner loop run every control period passes ``control_dt``.
        options: Changed design fields, among the law's ``design_options`` (none: its own design).

    Raises:
        ValueError: If the name is unknown (the message lists the controllers), an option is not the
            law's (the message lists its options), or the law is not sound at the period (the message
            names the law, the period and the longest it supports).
    """
    check_design_options(name, options or {})
    entry = CONTROLLERS[name]
    period = policy_period(env) if period is None else float(period)
    control_dt = float(getattr(env, "unwrapped", env).control_dt)
    if entry.control_period_only and period > control_dt * (1.0 + 1e-9):
        raise ValueError(
            f"{name} is not designed for a {period * 1e3:g} ms policy period; it supports periods up to"
            f" the env's control period, {control_dt * 1e3:g} ms (use action_repeat=1, or a law that follows"
            f" the period: {list(RATE_AWARE)})"
        )
    if options and entry.build_designed is not None:
        return entry.build_designed(env, period, options)
    return entry.build(env, period)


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

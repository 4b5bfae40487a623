"""Computed torque with a generalized-momentum disturbance observer (De Luca & Mattone 2003).

The observer (``docs/adaptive.md`` has the derivation and the gain sweep)::

    p = A(q) q',   p' = tau + tau_ext + C(q, q')' q' - g(q)
    r(t) = K_O [p(t) - p(0) - int_0^t (tau + C' q' - g + r) dt]

obeys r' = K_O (tau_ext - r): a first-order filter, per joint, of the lumped
torque tau_ext the model does not explain (payload, friction, inertia error,
input disturbances), and it needs no acceleration measurement. It runs here
in the discrete form that matches the plant's integrator
(:class:`MomentumObserver`). The law
(``dob-ctc``) is textbook computed torque plus the estimate fed forward::

    tau = A(q) (q_d'' - K_v e' - K_p e) + C(q, q') q' + g(q) + F(q_d') - r - L (q_d'' - lag(q_d''))

A and C are the loop model's: the nominal model plus the loop inertia L =
:func:`~controllers.ctc.loop_inertia` on the diagonal, which centres the loop on
the payload range. On an exact plant r tracks L q'' with the observer's lag;
the last term feeds L q_d'' through the same first-order lag, so L changes the
response to disturbances and not to the reference.

The model's friction is compensated at the reference speed and left out of
the observer's momentum balance, so the observer estimates the friction the
model gets wrong without the chatter of tanh(q'/v0) on a noisy speed.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from controllers.ctc import LOOP_DESIGN_POSE, PUMA_RATED_PAYLOAD, loop_inertia, non_negative_number, positive_per_joint
from puma_envs.constants import N_JOINTS
from puma_envs.model import ArmParameters, RigidBodyModel, symmetric_from_upper
from puma_envs.numerics import matvec

DOB_OMEGA: tuple[float, ...] = (80.0, 80.0, 80.0, 80.0, 80.0, 160.0)
"""Per-joint bandwidth (rad/s) of the computed-torque loop, Kp = omega^2, Kv = 2 omega;
twice as fast on joint 6, the lightest joint (4e-5 kg m^2 on the paper arm), which the
same torque disturbance moves most. Chosen with :data:`OBSERVER_MARGIN` by the rule of
``puma-bench gains`` on training seeds (docs/gains/gains.md)."""

OBSERVER_STEP = 0.5
"""Largest K_O dt: the estimate's discrete pole 1 - K_O dt stays at or above 0.5 (K_O <= 500/s at 1 kHz)."""

OBSERVER_MARGIN = 0.5
"""Largest K_O dt rho, with rho = (loop inertia) / (bare inertia) of a joint: the
observer's effective gain on a plant rho times lighter than its loop model. With
:data:`DOB_OMEGA` it is half the margin at which the exact-model loop goes unstable at
this bandwidth and at the next faster one on the grid of ``puma-bench gains``."""


def default_observer_gain(
    nominal: ArmParameters, dt: float, extra_inertia: np.ndarray, margin: float = OBSERVER_MARGIN
) -> tuple[float, ...]:
    """K_O per joint (1/s): min(OBSERVER_STEP, margin / rho) / dt, rho at :data:`LOOP_DESIGN_POSE`.

    Args:
        nominal: The controller's model.
        dt: Control period (s).
        extra_inertia: The loop inertia added to the model (kg m^2), shape (6,).
        margin: Largest K_O dt rho (> 0).
    """
    if not (np.isfinite(margin) and margin > 0.0):
        raise ValueError(f"observer margin must be a finite number > 0, got {margin!r}")
    bare = np.diag(RigidBodyModel(nominal).mass_matrix(np.asarray(LOOP_DESIGN_POSE)))
    rho = (bare + extra_inertia) / bare
    return tuple((np.minimum(OBSERVER_STEP, margin / rho) / dt).tolist())


class MomentumObserver:
    """The generalized-momentum observer of the lumped external torque, in discrete time.

    Discretized the way the plant integrates (semi-implicit Euler: the speed
    changes by dt A(q_k)^-1 (tau_k + tau_ext - n(q_k, q'_k)) over period k),
    the momentum balance of period k is

        A(q_k) (q'_{k+1} - q'_k) = dt (tau_k + tau_ext - n(q_k, q'_k)),

    with n = C(q, q') q' + g(q). The observer accumulates its residual,

        eps_{k+1} = eps_k + A(q_k)(q'_{k+1} - q'_k) - dt (tau_k - n_k + r_k),   r_k = K_O eps_k,

    so r_{k+1} = r_k + K_O dt (tau_ext - r_k): the first-order filter of the
    continuous observer with pole 1 - K_O dt, exactly zero on an exact model
    (no O(dt) bias along a fast motion), and still without an acceleration:
    only speeds enter, and their noise enters r as K_O A(q) times the noise.

    Args:
        model: The model the observer believes (its friction is ignored here).
        gain: K_O per joint (1/s), each in (0, 1/dt].
        dt: Control period (s).
    """

    def __init__(self, model: RigidBodyModel, gain: Sequence[float] | float, dt: float) -> None:
        if not (np.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        self.gain = np.asarray(positive_per_joint("observer gain K_O (1/s)", gain, upper=1.0 / dt))
        self.dt = float(dt)
        self._model = model.pinocchio_model
        self._data = self._model.createData()
        self._zero = np.zeros(N_JOINTS)
        self.estimate = np.zeros(N_JOINTS)
        self.mass_matrix = np.eye(N_JOINTS)
        self.bias = np.zeros(N_JOINTS)
        self._residual = np.zeros(N_JOINTS)
        self._qd = np.zeros(N_JOINTS)
        self._applied: np.ndarray | None = None
        self._started = False

    def reset(self) -> None:
        """A new episode: r = 0; the first :meth:`update` only records the state."""
        self.estimate = np.zeros(N_JOINTS)
        self._residual = np.zeros(N_JOINTS)
        self._applied = None
        self._started = False

    def update(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """The estimate r (N m), shape (6,), after this period's measurement.

        Also leaves A(q) in :attr:`mass_matrix` and n(q, q') = C q' + g in
        :attr:`bias` for the law, so nothing is computed twice.
        """
        if self._started:
            # Close the previous period with the torque last reported for it.
            applied = self._applied if self._applied is not None else self._zero
            self._residual = self._residual + (
                matvec(self.mass_matrix, qd - self._qd) - self.dt * (applied - self.bias + self.estimate)
            )
            self.estimate = self.gain * self._residual
        model, data = self._model, self._data
        self.mass_matrix = symmetric_from_upper(pin.crba(model, data, q))
        self.bias = pin.rnea(model, data, q, qd, self._zero).copy()
        self._qd = np.array(qd, dtype=float)
        self._applied = None
        self._started = True
        return self.estimate

    def applied_torque(self, tau: np.ndarray) -> None:
        """The torque applied over the period since the last update (N m); a later report replaces it."""
        self._applied = np.asarray(tau, dtype=float)


@dataclass(frozen=True)
class ObserverGains:
    """Gains of :class:`DisturbanceObserverLaw`.

    Attributes:
        omega: Computed-torque bandwidth per joint (rad/s): Kp = omega^2, Kv = 2 omega.
        observer: Observer gain K_O per joint (1/s); None = :func:`default_observer_gain`.
        design_payload: Payload (kg) the loop's inertia is centred on
            (:func:`~controllers.ctc.loop_inertia`); 0 = the bare model.
    """

    omega: tuple[float, ...] = DOB_OMEGA
    observer: tuple[float, ...] | None = None
    design_payload: float = PUMA_RATED_PAYLOAD

    def __post_init__(self) -> None:
        object.__setattr__(self, "omega", positive_per_joint("omega (rad/s)", self.omega))
        if self.observer is not None:
            object.__setattr__(self, "observer", positive_per_joint("observer gain K_O (1/s)", self.observer))
        non_negative_number("design_payload", self.design_payload)


class DisturbanceObserverLaw:
    """Computed torque with the momentum observer's estimate fed forward (a torque law).

    Args:
        nominal: The controller's model.
        dt: Control period (s).
        gains: Loop and observer gains.

    The observer integrates the torque reported by :meth:`applied_torque`
    (the policy adapter reports what the actuators deliver, so saturation
    does not wind the estimate up); without a report it assumes the torque
    it asked for.
    """

    OUTPUT = "torque"
    USES_APPLIED = True
    """The observer must integrate the torque really applied (:meth:`applied_torque`)."""

    def __init__(
        self,
        nominal: ArmParameters,
        dt: float,
        gains: ObserverGains | None = None,
    ) -> None:
        self.gains = gains or ObserverGains()
        self._nominal = RigidBodyModel(nominal)
        # The disturbance observer makes the arm behave like its loop model: the nominal
        # model with the inertia that centres it on the payload range (docs/adaptive.md).
        extra = loop_inertia(nominal, self.gains.design_payload)
        loop = dataclasses.replace(nominal, rotor_inertia=tuple((np.asarray(nominal.rotor_inertia) + extra).tolist()))
        gain = self.gains.observer or default_observer_gain(nominal, dt, extra)
        self.observer = MomentumObserver(RigidBodyModel(loop), gain, dt)
        self._kp = np.asarray(self.gains.omega) ** 2
        self._kv = 2.0 * np.asarray(self.gains.omega)
        self._friction = self._nominal.has_friction
        self._extra = extra
        self._pole = 1.0 - self.observer.gain * self.observer.dt
        self._friction_ff = np.zeros(N_JOINTS)
        self._lagged_reference = np.zeros(N_JOINTS)
        self._last_reference: np.ndarray | None = None

    @property
    def estimate(self) -> np.ndarray:
        """The observer's current estimate of the lumped disturbance torque (N m), shape (6,)."""
        return self.observer.estimate

    def reset(self, parts: dict[str, np.ndarray]) -> None:
        """A new episode: the observer starts from the first measurement with r = 0."""
        self.observer.reset()
        self._lagged_reference = np.zeros(N_JOINTS)
        self._last_reference = None

    def torque(self, parts: dict[str, np.ndarray]) -> np.ndarray:
        """Joint torque (N m), shape (6,), for this control period."""
        q, qd, qdd_d = parts["q"], parts["qd"], parts["qdd_ref"]
        observer = self.observer
        r = observer.update(q, qd)
        if self._last_reference is not None:
            # The observer's own lag applied to the reference acceleration, in step with r.
            self._lagged_reference = self._pole * self._lagged_reference + (1.0 - self._pole) * self._last_reference
        self._last_reference = qdd_d
        u = qdd_d + self._kv * (parts["qd_ref"] - qd) + self._kp * (parts["q_ref"] - q)
        # On an exact plant r tracks the loop inertia's share F q'' with the observer's lag;
        # feeding F forward through the same lag cancels it, so the loop inertia changes
        # the response to disturbances, not to the reference.
        # A fixed-order product (puma_envs.numerics): the BLAS's rounding depends on the CPU.
        tau = matvec(observer.mass_matrix, u) + observer.bias - r - self._extra * (qdd_d - self._lagged_reference)
        if self._friction:
            # The model's friction, compensated at the reference speed; the observer is told
            # it is spent on friction, so it estimates only the friction the model gets wrong.
            self._friction_ff = self._nominal.friction_torque(parts["qd_ref"])
            tau = tau + self._friction_ff
        observer.applied_torque(tau - self._friction_ff)  # until the adapter reports what was applied
        return tau

    def applied_torque(self, tau: np.ndarray) -> None:
        """The torque really applied this period (N m): the observer integrates it, less the friction compensation."""
        self.observer.applied_torque(tau - self._friction_ff)

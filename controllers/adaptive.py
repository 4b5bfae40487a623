"""Adaptive computed torque (Slotine & Li 1987) on pinocchio's inertial-parameter regressor.

The law (``adaptive-ctc``; derivation and gain choices in ``docs/adaptive.md``)::

    e = q - q_d,  q_r' = q_d' - L e,  q_r'' = q_d'' - L e',  s = e' + L e
    tau = Y_SL(q, q', q_r', q_r'') theta_hat + IA q_r'' + F_hat(q_d') - K_D(q) s
    theta_hat' = -Gamma Y_SL' s, then projected onto the physically consistent set

with the *Christoffel* Coriolis term C(q, q') q_r', never pinocchio's
C(q, q_r') q_r' (which breaks the Lyapunov argument). Because
B(x, y) = C(q, x) y is symmetric and bilinear, and the regressor at zero
acceleration Y0(v) = Y(q, v, 0) is B(v, v) + gravity,

    C(q, q') q_r' = 1/4 [Y0(q' + q_r') - Y0(q' - q_r')] theta,

so the whole Slotine-Li regressor costs three regressor calls. K_D is
(A_nominal(q) + F) diag(omega), F the loop inertia
(:func:`~controllers.ctc.loop_inertia`).

What is adapted is what a tool change and wear leave unknown, nothing else:

- the tool payload. By default (``payload_model="point"``) a point mass
  m_hat >= 0 at the tool point, which adds m_hat times a unit point mass to
  link 6's ten parameters (Steiner), physical exactly when m_hat >= 0; the law
  then computes Y_SL theta_hat by RNEA on two models (the nominal arm, a unit
  payload) instead of the regressor, at half the cost. With
  ``payload_model="rigid-body"`` all ten parameters of link 6 adapt, kept as
  its pseudo-inertia J'' = D J D projected onto J'' >= 0 (eigenvalue
  clipping): exactly the physically consistent set, and with a scalar gain in
  J'' coordinates the clipping is the metric projection of the Lyapunov
  function. That option is general but poorly conditioned on this arm;
- optionally one mass/inertia scale per link 1..5, kept in [SCALE_MIN, SCALE_MAX];
- viscous and Coulomb friction changes per joint, kept so that the total
  friction stays >= 0. Friction is compensated at the reference speed q_d'
  (desired compensation): the measured speed's noise is as large as the
  friction model's smoothing speed, so tanh(q'/v0) would chatter at rest.

Rotor inertia IA is known (it is a motor property, not a load).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from controllers.ctc import PUMA_RATED_PAYLOAD, loop_inertia, non_negative_number, positive_per_joint
from puma_envs import numerics
from puma_envs.constants import FRICTION_SMOOTHING_SPEED, N_JOINTS, PAYLOAD_OFFSET
from puma_envs.model import ArmParameters, RigidBodyModel
from puma_envs.numerics import dot, matmul, matvec

ADAPTIVE_OMEGA: tuple[float, ...] = (60.0, 60.0, 60.0, 60.0, 60.0, 120.0)
"""Per-joint bandwidth (rad/s) of the error dynamics: Lambda = omega and
K_D = diag(omega (A_hat_jj(q) + loop inertia)), so on the exact model each joint's
error obeys (d/dt + omega)^2 e ~ 0 up to the inertia coupling, the critically damped
loop of ``ctc``;
joint 6, the lightest (4e-5 kg m^2 on the paper arm), gets 120 rad/s as in ``dob-ctc``."""

ADAPTATION_RATE = 10.0
"""Target rate (1/s) at which each parameter's error decays under the design excitation
(see :func:`design_adaptation`): well below the loop bandwidth omega, so the
estimate moves slower than the errors it feeds on, and far below 1/dt."""

FRICTION_RATE = 0.1
"""Design rate (1/s) of the friction parameters, a hundred times slower than the
payload's. Their regressor (q_d' and tanh(q_d'/v0), nearly a sign) is what a brief
error at a speed reversal excites most, so fast friction adaptation chases those
transients. Chosen on training seeds 0-5 of ``generalization-realistic`` and
``robustness``: the largest of 0.1, 1 and 10 /s whose worst realistic-arm episode
stays within 2x of no friction adaptation (1 /s: 8x; 10 /s: one diverged)."""

DEAD_ZONE = 0.03
"""Adaptation dead zone on each joint's |s| (rad/s): about 3 sigma of s under the
suites' sensor noise (1e-2 rad/s on q', 1e-4 rad on q times omega). Inside it the
estimate holds still, so noise and the sampled loop's one-step lag never make it drift."""

DESIGN_SPEED = 1.0
"""Speed (rad/s) and acceleration (rad/s^2) of every joint in the design excitation."""

PAYLOAD_MODELS = ("point", "rigid-body")
"""How :class:`AdaptiveComputedTorqueLaw` parametrizes the unknown payload."""

SCALE_MIN, SCALE_MAX = 0.1, 10.0
"""Allowed link scale factors (the scenario language's own range for ``scale_inertia``)."""


@dataclass(frozen=True)
class AdaptiveGains:
    """Gains of :class:`AdaptiveComputedTorqueLaw`.

    Attributes:
        omega: Error-dynamics bandwidth per joint (rad/s), 6 values > 0.
        rate: Adaptation rate (1/s) each parameter is designed for, >= 0 (0: no adaptation).
        dead_zone: Adaptation dead zone on |s| per joint (rad/s), >= 0.
        design_payload: Payload (kg) the feedback K_D is centred on
            (:func:`~controllers.ctc.loop_inertia`); 0 = the bare model.
        payload_model: ``"point"``: the payload is a point mass of unknown mass at the
            tool point (``PAYLOAD_OFFSET`` along z6), one parameter kept >= 0;
            ``"rigid-body"``: link 6's ten parameters as a pseudo-inertia kept >= 0
            (general, but poorly conditioned: see docs/adaptive.md).
        adapt_friction: Adapt viscous and Coulomb friction per joint.
        friction_rate: Design rate of the friction parameters (1/s), >= 0.
        adapt_link_scales: Also adapt one mass/inertia scale per link 1..5. Off by
            default: link 5's scale and a payload load joint 5 almost alike, and
            with both free the estimate puts the payload into link 5 and drifts.
    """

    omega: tuple[float, ...] = ADAPTIVE_OMEGA
    rate: float = ADAPTATION_RATE
    dead_zone: float = DEAD_ZONE
    design_payload: float = PUMA_RATED_PAYLOAD
    adapt_link_scales: bool = False
    adapt_friction: bool = True
    payload_model: str = "point"
    friction_rate: float = FRICTION_RATE

    def __post_init__(self) -> None:
        object.__setattr__(self, "omega", positive_per_joint("omega (rad/s)", self.omega))
        if self.payload_model not in PAYLOAD_MODELS:
            raise ValueError(f"payload_model must be one of {PAYLOAD_MODELS}, got {self.payload_model!r}")
        for name in ("rate", "dead_zone", "design_payload", "friction_rate"):
            non_negative_number(name, getattr(self, name))

    def without_adaptation(self) -> AdaptiveGains:
        """The same loop with adaptation off (a fixed-model Slotine-Li controller)."""
        return dataclasses.replace(self, rate=0.0)


# -- link 6 as a scaled pseudo-inertia -------------------------------------------------------


def pseudo_inertia(theta: np.ndarray) -> np.ndarray:
    """Pseudo-inertia J (4, 4) of pinocchio dynamic parameters.

    Args:
        theta: (m, m c_x, m c_y, m c_z, Ixx, Ixy, Iyy, Ixz, Iyz, Izz), inertia
            about the body frame's origin (pinocchio's ``toDynamicParameters``).

    Returns:
        J = [[Sigma, h], [h', m]], Sigma = tr(I)/2 1 - I, h = m c. The body is
        physically consistent exactly when J >= 0 (Wensing, Kim & Slotine 2017).
    """
    m, hx, hy, hz, ixx, ixy, iyy, ixz, iyz, izz = np.asarray(theta, dtype=float)
    inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    out = np.empty((4, 4))
    out[:3, :3] = 0.5 * (ixx + iyy + izz) * np.eye(3) - inertia
    out[:3, 3] = out[3, :3] = np.array([hx, hy, hz])
    out[3, 3] = m
    return out


def dynamic_parameters(J: np.ndarray) -> np.ndarray:
    """The inverse of :func:`pseudo_inertia`: the ten dynamic parameters of J, shape (10,)."""
    sigma = J[:3, :3]
    inertia = (sigma[0, 0] + sigma[1, 1] + sigma[2, 2]) * np.eye(3) - sigma
    h = J[:3, 3]
    return np.array(
        [
            J[3, 3],
            h[0],
            h[1],
            h[2],
            inertia[0, 0],
            inertia[0, 1],
            inertia[1, 1],
            inertia[0, 2],
            inertia[1, 2],
            inertia[2, 2],
        ]
    )


def pseudo_inertia_gradient(y: np.ndarray) -> np.ndarray:
    """G (4, 4, symmetric) with y' theta(J) = <G, J>_F for a 10-vector y on the dynamic parameters."""
    y_m, yx, yy, yz, y_xx, y_xy, y_yy, y_xz, y_yz, y_zz = y
    g = np.empty((4, 4))
    # I = tr(Sigma) 1 - Sigma: Ixx = Syy + Szz, Ixy = -Sxy, ...
    g[0, 0] = y_yy + y_zz
    g[1, 1] = y_xx + y_zz
    g[2, 2] = y_xx + y_yy
    g[0, 1] = g[1, 0] = -0.5 * y_xy
    g[0, 2] = g[2, 0] = -0.5 * y_xz
    g[1, 2] = g[2, 1] = -0.5 * y_yz
    g[:3, 3] = g[3, :3] = 0.5 * np.array([yx, yy, yz])
    g[3, 3] = y_m
    return g


def project_psd(J: np.ndarray) -> np.ndarray:
    """The nearest (Frobenius) positive semi-definite matrix: negative eigenvalues set to 0."""
    # Fixed-order factorizations (puma_envs.numerics): LAPACK's rounding depends on the CPU.
    if numerics.is_positive_definite(J):  # the common case: no eigendecomposition
        return J
    w, v = numerics.symmetric_eigen(0.5 * (J + J.T))
    return matmul(v * np.maximum(w, 0.0), v.T)


def is_physically_consistent(theta: np.ndarray, tol: float = 1e-12) -> bool:
    """Whether ten dynamic parameters belong to a real rigid body (pseudo-inertia >= 0)."""
    return bool(numerics.symmetric_eigen(pseudo_inertia(theta))[0].min() >= -tol)


# -- gain design -----------------------------------------------------------------------------

DESIGN_POSES: tuple[tuple[float, ...], ...] = (
    (0.0,) * N_JOINTS,
    (0.5,) * N_JOINTS,
    (-0.5,) * N_JOINTS,
    (0.5, -0.5, 0.5, -0.5, 0.5, -0.5),
)
"""Poses (rad) of the design excitation: inside every joint's range, and not the
suites' motions, so the gains are not fitted to the episodes they are scored on."""


@dataclass(frozen=True)
class AdaptationDesign:
    """Adaptation gains, designed once from the nominal model (:func:`design_adaptation`).

    Attributes:
        link6_scaling: D, shape (4,), of link 6's adapted coordinates J'' = D J D.
        gamma_link6: Scalar gain on J'' (so PSD clipping is the metric projection).
        gamma_scale: Gains of the link 1..5 scale factors, shape (5,).
        gamma_viscous: Gains of the viscous friction changes, shape (6,).
        gamma_coulomb: Gains of the Coulomb friction changes, shape (6,).
        gamma_payload: Gain of the point payload's mass.
    """

    link6_scaling: np.ndarray
    gamma_link6: float
    gamma_scale: np.ndarray
    gamma_viscous: np.ndarray
    gamma_coulomb: np.ndarray
    gamma_payload: float = 0.0


def point_mass_parameters(offset: float = PAYLOAD_OFFSET) -> np.ndarray:
    """Dynamic parameters of 1 kg at ``offset`` (m) along z6, shape (10,): a payload of m kg adds m times this."""
    return np.array([1.0, 0.0, 0.0, offset, offset**2, 0.0, offset**2, 0.0, 0.0, 0.0])


def _symmetric_basis() -> list[tuple[int, int]]:
    return [(i, j) for i in range(4) for j in range(i, 4)]


def design_adaptation(
    nominal: ArmParameters, omega: Sequence[float], rate: float, extra_inertia: np.ndarray | None = None
) -> AdaptationDesign:
    """Adaptation gains that make every parameter's error decay at about ``rate`` (1/s).

    With slow adaptation the sliding variable settles at s = K_D^-1 Y theta_err,
    so theta_err' = -Gamma Y' K_D^-1 Y theta_err: a parameter with regressor
    column y decays at Gamma y' K_D^-1 y. Constant gains are set from the mean
    of y' K_D^-1 y over :data:`DESIGN_POSES` with every speed and acceleration at
    :data:`DESIGN_SPEED` (a diagonal, constant Gamma keeps the Lyapunov argument).
    Link 6 gets one scalar gain on J'' = D J D; D is the least-squares choice
    that brings its ten entries' rates closest to ``rate``, and the gain is then
    lowered until none is faster than ``rate``.

    Args:
        nominal: The controller's model.
        omega: Loop bandwidth per joint (rad/s), shape (6,).
        rate: Target adaptation rate (1/s), >= 0.
        extra_inertia: Inertia (kg m^2) added to the diagonal of A_hat in K_D, shape (6,).

    Returns:
        The gains (all zero when ``rate`` is 0).
    """
    model = RigidBodyModel(nominal)
    pm, data = model.pinocchio_model, model.pinocchio_model.createData()
    theta = np.concatenate([pm.inertias[k].toDynamicParameters() for k in range(1, N_JOINTS + 1)])
    v = np.full(N_JOINTS, DESIGN_SPEED)
    zero = np.zeros(N_JOINTS)
    extra = np.zeros(N_JOINTS) if extra_inertia is None else np.asarray(extra_inertia, dtype=float)
    basis = _symmetric_basis()
    s_links, s_j6 = np.zeros(5), np.zeros(len(basis))
    s_viscous, s_coulomb = np.zeros(N_JOINTS), np.zeros(N_JOINTS)
    s_payload = 0.0
    payload = point_mass_parameters()
    for pose in DESIGN_POSES:
        q = np.asarray(pose)
        Y = pin.computeJointTorqueRegressor(pm, data, q, zero, v).copy()
        Y += 0.25 * (
            pin.computeJointTorqueRegressor(pm, data, q, 2.0 * v, zero)
            - pin.computeJointTorqueRegressor(pm, data, q, zero, zero)
        )
        # The law's K_D = (A_hat + F) diag(omega).
        # Fixed-order linear algebra (puma_envs.numerics): these gains decide every action.
        KD_inv = numerics.inv((model.mass_matrix(q) + np.diag(extra)) * np.asarray(omega, dtype=float)[None, :])

        def rate_of(c: np.ndarray, KD_inv: np.ndarray = KD_inv) -> float:
            return float(dot(c, matvec(KD_inv, c)))

        for k in range(5):
            s_links[k] += rate_of(matvec(Y[:, 10 * k : 10 * k + 10], theta[10 * k : 10 * k + 10]))
        s_payload += rate_of(matvec(Y[:, 50:], payload))
        for n, (i, j) in enumerate(basis):
            E = np.zeros((4, 4))
            E[i, j] = E[j, i] = 1.0
            s_j6[n] += rate_of(matvec(Y[:, 50:], dynamic_parameters(E)))
        s_viscous += DESIGN_SPEED**2 * np.diag(KD_inv)
        s_coulomb += np.diag(KD_inv)  # tanh(DESIGN_SPEED / v0) = 1 to machine precision
    n_poses = len(DESIGN_POSES)
    s_links, s_j6, s_viscous, s_coulomb = (x / n_poses for x in (s_links, s_j6, s_viscous, s_coulomb))
    s_payload /= n_poses
    if rate == 0.0:
        z6, z5 = np.zeros(N_JOINTS), np.zeros(5)
        return AdaptationDesign(np.ones(4), 0.0, z5, z6, z6.copy())
    # log-least squares for D: rate_ij = s_ij / (d_i d_j)^2 ~ rate over the excited entries.
    excited = s_j6 > 1e-12 * s_j6.max()
    rows = []
    for i, j in np.asarray(basis)[excited]:
        row = np.zeros(4)
        row[i] += 2.0
        row[j] += 2.0
        rows.append(row)
    x = matvec(numerics.pinv(np.array(rows)), numerics.log(s_j6[excited] / rate))
    d = numerics.exp(x)
    rates = np.array([s_j6[n] / ((d[i] * d[j]) * (d[i] * d[j])) for n, (i, j) in enumerate(basis)])
    gamma6 = rate / rates.max()
    return AdaptationDesign(
        d, float(gamma6), rate / s_links, rate / s_viscous, rate / s_coulomb, float(rate / s_payload)
    )


# -- the law ---------------------------------------------------------------------------------


class AdaptiveComputedTorqueLaw:
    """Slotine-Li adaptive computed torque: a torque law with a parameter estimate.

    Call :meth:`reset` at episode start (the estimate returns to the nominal
    model), then :meth:`torque` once per control period. The estimate is
    updated with the period's regressor and sliding variable after the torque
    is computed (explicit Euler over ``dt``).

    Args:
        nominal: The controller's model (its links and friction are the initial estimate).
        dt: Control period (s).
        gains: Loop and adaptation gains (default :class:`AdaptiveGains`).
    """

    OUTPUT = "torque"
    USES_APPLIED = False
    """The adaptation uses the tracking errors only, not the applied torque."""

    def __init__(self, nominal: ArmParameters, dt: float, gains: AdaptiveGains | None = None) -> None:
        if not (np.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        self.gains = gains or AdaptiveGains()
        self.dt = float(dt)
        self._nominal = RigidBodyModel(nominal)
        self._model = self._nominal.pinocchio_model
        self._data = self._model.createData()
        self._rotor = self._nominal.rotor_inertia
        self._theta_nominal = np.concatenate(
            [self._model.inertias[k].toDynamicParameters() for k in range(1, N_JOINTS + 1)]
        )
        self._theta_links = self._theta_nominal[:50].reshape(5, 10)
        self._viscous_nominal = np.asarray(nominal.viscous_friction, dtype=float)
        self._coulomb_pos = np.asarray(nominal.coulomb_friction, dtype=float)
        self._coulomb_neg = np.asarray(
            nominal.coulomb_friction if nominal.coulomb_friction_negative is None else nominal.coulomb_friction_negative
        )
        self._coulomb_floor = -np.minimum(self._coulomb_pos, self._coulomb_neg)
        self._omega = np.asarray(self.gains.omega)
        self._loop_inertia = loop_inertia(nominal, self.gains.design_payload)
        self.design = design_adaptation(nominal, self.gains.omega, self.gains.rate, self._loop_inertia)
        friction_scale = self.gains.friction_rate / self.gains.rate if self.gains.rate > 0.0 else 0.0
        self._gamma_viscous = friction_scale * self.design.gamma_viscous
        self._gamma_coulomb = friction_scale * self.design.gamma_coulomb
        d = self.design.link6_scaling
        self._d, self._d_inv = d, 1.0 / d
        self._adapting = self.gains.rate > 0.0
        self._point = self.gains.payload_model == "point"
        self._payload_direction = point_mass_parameters()
        # Columns: links 1..5 (nominal, scaled by self.scales), link 6 nominal, the unit payload.
        self._basis = np.zeros((60, 7))
        for k in range(5):
            self._basis[10 * k : 10 * k + 10, k] = self._theta_links[k]
        self._basis[50:, 5] = self._theta_nominal[50:]
        self._basis[50:, 6] = self._payload_direction
        # The fast path (point payload, no link scales): a model of 1 kg at the tool point alone.
        self._fast = self._point and not self.gains.adapt_link_scales
        self._unit_payload = pin.Model(self._model)
        for k in range(1, N_JOINTS):
            self._unit_payload.inertias[k] = pin.Inertia.Zero()
        self._unit_payload.inertias[N_JOINTS] = pin.Inertia(1.0, np.array([0.0, 0.0, PAYLOAD_OFFSET]), np.zeros((3, 3)))
        self._unit_payload.armature = np.zeros(N_JOINTS)
        self._unit_payload_data = self._unit_payload.createData()
        self._payload_step = self.dt * self.design.gamma_payload
        self._friction_step = self.dt * np.array([self._gamma_viscous, self._gamma_coulomb])
        self._friction_floor = np.array([-self._viscous_nominal, self._coulomb_floor])
        self._friction_regressor = np.zeros((2, N_JOINTS))
        self._inv_smoothing = 1.0 / FRICTION_SMOOTHING_SPEED
        self._zero = np.zeros(N_JOINTS)
        self.reset_estimate()

    # -- estimate ---------------------------------------------------------------------------
    def reset_estimate(self) -> None:
        """Estimate = the nominal model."""
        self._J6_scaled = self._d[:, None] * pseudo_inertia(self._theta_nominal[50:]) * self._d[None, :]
        self._payload_mass = 0.0
        self.scales = np.ones(5)
        self._friction_delta = np.zeros((2, N_JOINTS))
        self._refresh_friction()

    @property
    def link6_pseudo_inertia(self) -> np.ndarray:
        """Estimated pseudo-inertia J of link 6 with whatever it carries, (4, 4); always >= 0."""
        if self._point:
            return pseudo_inertia(self.link6_parameters)
        return self._d_inv[:, None] * self._J6_scaled * self._d_inv[None, :]

    @property
    def link6_parameters(self) -> np.ndarray:
        """Estimated dynamic parameters of link 6 with whatever it carries, shape (10,)."""
        if self._point:
            return self._theta_nominal[50:] + self.payload_mass * self._payload_direction
        return dynamic_parameters(self.link6_pseudo_inertia)

    @property
    def link6_mass(self) -> float:
        """Estimated mass of link 6 plus its payload (kg)."""
        return float(self.link6_pseudo_inertia[3, 3])

    @property
    def parameters(self) -> np.ndarray:
        """The estimated rigid-body parameter vector theta_hat, 10 per link, shape (60,)."""
        return np.concatenate([(self._theta_links * self.scales[:, None]).reshape(-1), self.link6_parameters])

    @property
    def viscous_friction(self) -> np.ndarray:
        """Estimated viscous friction per joint (N m s/rad), shape (6,)."""
        return self._viscous_hat.copy()

    @property
    def coulomb_friction(self) -> tuple[np.ndarray, np.ndarray]:
        """Estimated Coulomb friction magnitudes (for q' > 0, for q' < 0) per joint (N m)."""
        return self._coulomb_hat_pos.copy(), self._coulomb_hat_neg.copy()

    # -- the law ----------------------------------------------------------------------------
    def reset(self, parts: dict[str, np.ndarray]) -> None:
        """A new episode: the estimate starts again from the nominal model."""
        self.reset_estimate()

    def applied_torque(self, tau: np.ndarray) -> None:
        """Nothing to drive: the adaptation reads the tracking errors only."""

    def torque(self, parts: dict[str, np.ndarray]) -> np.ndarray:
        """Joint torque (N m), shape (6,), for this control period; then one adaptation step."""
        q, qd = parts["q"], parts["qd"]
        qd_d = parts["qd_ref"]
        lam = self._omega
        e = q - parts["q_ref"]
        ed = qd - qd_d
        qd_r = qd_d - lam * e
        qdd_r = parts["qdd_ref"] - lam * ed
        s = ed + lam * e
        if self._fast:
            return self._torque_point_payload(q, qd, qd_d, qd_r, qdd_r, s)
        model, data, basis = self._model, self._data, self._basis
        # The general path: pinocchio's regressor, Y_SL (6, 60), with the Christoffel Coriolis term.
        Y = pin.computeJointTorqueRegressor(model, data, q, self._zero, qdd_r).copy()  # M q_r'' + g
        Y += 0.25 * pin.computeJointTorqueRegressor(model, data, q, qd + qd_r, self._zero)
        Y -= 0.25 * pin.computeJointTorqueRegressor(model, data, q, qd - qd_r, self._zero)
        theta = self.parameters
        ks = self._omega * s
        # K_D s = (A_nominal(q) + F) omega s, as the fast path folds it.
        inertia = pin.computeJointTorqueRegressor(model, data, q, self._zero, ks).copy()
        inertia -= pin.computeJointTorqueRegressor(model, data, q, self._zero, self._zero)
        # Products in a fixed order (puma_envs.numerics): the BLAS's rounding depends on the CPU.
        damping = matvec(inertia, self._theta_nominal) + (self._rotor + self._loop_inertia) * ks
        coulomb, tanh = self._coulomb(qd_d)
        friction = self._viscous_hat * qd_d + coulomb * tanh
        tau = matvec(Y, theta) + self._rotor * qdd_r + friction - damping
        if self._adapting:
            self._adapt(matmul(Y, basis), None if self._point else Y[:, 50:], qd_d, tanh, s)
        return tau

    def _slotine_li(
        self, model: pin.Model, data: pin.Data, q: np.ndarray, plus: np.ndarray, minus: np.ndarray, qdd_r: np.ndarray
    ) -> np.ndarray:
        """Y_SL theta of a model by RNEA: M q_r'' + g + C(q, q') q_r', the last by polarization.

        ``plus`` and ``minus`` are q' + q_r' and q' - q_r'.
        """
        zero = self._zero
        inertia = pin.rnea(model, data, q, zero, qdd_r).copy()
        coriolis = pin.rnea(model, data, q, plus, zero).copy()
        coriolis -= pin.rnea(model, data, q, minus, zero)
        coriolis *= 0.25
        coriolis += inertia
        return coriolis

    def _torque_point_payload(
        self, q: np.ndarray, qd: np.ndarray, qd_d: np.ndarray, qd_r: np.ndarray, qdd_r: np.ndarray, s: np.ndarray
    ) -> np.ndarray:
        """The law when only the point payload and friction adapt: two models' RNEA instead of the regressor.

        Y_SL theta_hat = Y_SL theta_nominal + m_hat Y_SL phi, each a Slotine-Li torque of a
        model (the nominal arm, rotor inertia included; a unit point mass at the tool),
        equal to the regressor path to round-off (tested) at half its cost.
        """
        plus, minus = qd + qd_r, qd - qd_r
        ks = self._omega * s
        # K_D s = (A_nominal(q) + F) omega s folds into the nominal arm's inertia term,
        # A_nominal (q_r'' - omega s): a gain that does not move with the estimate.
        tau = self._slotine_li(self._model, self._data, q, plus, minus, qdd_r - ks)
        unit = self._slotine_li(self._unit_payload, self._unit_payload_data, q, plus, minus, qdd_r)
        coulomb, tanh = self._coulomb(qd_d)
        tau += self._payload_mass * unit + self._viscous_hat * qd_d + coulomb * tanh - self._loop_inertia * ks
        if self._adapting:
            s_dz = self._dead_zone(s)
            if s_dz.any():  # inside the dead zone nothing moves
                step = self._payload_step * float(dot(unit, s_dz))
                self._payload_mass = max(0.0, self._payload_mass - step)
                if self.gains.adapt_friction:
                    self._adapt_friction(qd_d, tanh, s_dz)
        return tau

    def _coulomb(self, qd_d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The estimated Coulomb magnitude for the direction of q_d' (N m), and tanh(q_d' / v0), its regressor."""
        tanh = numerics.tanh(qd_d * self._inv_smoothing)
        return np.where(tanh >= 0.0, self._coulomb_hat_pos, self._coulomb_hat_neg), tanh

    def _dead_zone(self, s: np.ndarray) -> np.ndarray:
        """s with the dead zone taken off each joint, sign(s) max(|s| - zone, 0): continuous at the zone's edge."""
        zone = self.gains.dead_zone
        return s - np.clip(s, -zone, zone)

    @property
    def payload_mass(self) -> float:
        """The estimated payload at the tool point (kg), >= 0 (``payload_model="point"``)."""
        return self._payload_mass

    @payload_mass.setter
    def payload_mass(self, mass: float) -> None:
        if not (np.isfinite(mass) and mass >= 0.0):
            raise ValueError(f"payload mass must be a finite number >= 0 kg, got {mass!r}")
        self._payload_mass = float(mass)

    def _adapt_friction(self, qd_d: np.ndarray, tanh: np.ndarray, s: np.ndarray) -> None:
        """Friction changes, the totals kept >= 0 (viscous, and Coulomb in both directions)."""
        regressor = self._friction_regressor  # rows: viscous (q_d'), Coulomb (tanh)
        regressor[0] = qd_d
        regressor[1] = tanh
        regressor *= s
        regressor *= self._friction_step
        self._friction_delta = np.maximum(self._friction_delta - regressor, self._friction_floor)
        self._refresh_friction()

    @property
    def delta_viscous(self) -> np.ndarray:
        """Estimated change of viscous friction per joint (N m s/rad), shape (6,)."""
        return self._friction_delta[0]

    @property
    def delta_coulomb(self) -> np.ndarray:
        """Estimated change of Coulomb friction magnitude per joint (N m), shape (6,)."""
        return self._friction_delta[1]

    def set_friction_change(self, viscous: np.ndarray, coulomb: np.ndarray) -> None:
        """Set the friction estimate's changes from the nominal model (for tests and warm starts)."""
        self._friction_delta = np.maximum(np.array([viscous, coulomb], dtype=float), self._friction_floor)
        self._refresh_friction()

    def _refresh_friction(self) -> None:
        """The estimated friction totals the law uses, from the nominal values and the changes."""
        self._viscous_hat = self._viscous_nominal + self._friction_delta[0]
        self._coulomb_hat_pos = self._coulomb_pos + self._friction_delta[1]
        self._coulomb_hat_neg = self._coulomb_neg + self._friction_delta[1]

    def _adapt(self, Yb: np.ndarray, Y6: np.ndarray | None, qd_d: np.ndarray, tanh: np.ndarray, s: np.ndarray) -> None:
        """theta_hat += -dt Gamma Y' s_dz, each group projected onto its physical set.

        s_dz is s with the dead zone taken off each joint (:meth:`_dead_zone`).
        """
        s = self._dead_zone(s)
        if not s.any():
            return
        design, dt = self.design, self.dt
        if Y6 is None:
            # The payload's mass alone; m >= 0 keeps link 6 physical (a point mass adds a PSD term).
            self.payload_mass = max(0.0, self.payload_mass - dt * design.gamma_payload * float(dot(Yb[:, 6], s)))
        else:
            # Link 6 in J'' = D J D: y' theta = <G, J> = <D^-1 G D^-1, J''>.
            G = pseudo_inertia_gradient(matvec(Y6.T, s))
            step = (dt * design.gamma_link6) * (self._d_inv[:, None] * G * self._d_inv[None, :])
            self._J6_scaled = project_psd(self._J6_scaled - step)
        if self.gains.adapt_link_scales:
            step = dt * design.gamma_scale * matvec(Yb[:, :5].T, s)
            self.scales = np.clip(self.scales - step, SCALE_MIN, SCALE_MAX)
        if self.gains.adapt_friction:
            self._adapt_friction(qd_d, tanh, s)

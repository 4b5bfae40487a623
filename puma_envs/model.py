"""Rigid-body model of the arm (pinocchio): the nominal model and the plant's mirror.

The same :class:`ArmParameters` describe a plant (what PyBullet simulates) and a
nominal model (what the outer-loop linearizer and the controllers believe).
Model mismatch is simply two different parameter sets.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from puma_envs.constants import (
    FRICTION_SMOOTHING_SPEED,
    GRAVITY,
    LINK_INERTIALS,
    N_JOINTS,
    PAYLOAD_OFFSET,
    REALISTIC_COULOMB_FRICTION,
    REALISTIC_GEAR_RATIO,
    REALISTIC_MOTOR_INERTIA,
    REALISTIC_VISCOUS_FRICTION,
    ROTOR_INERTIA,
    LinkInertial,
)
from puma_envs.urdf import build_urdf


def inertia_matrix(link: LinkInertial) -> np.ndarray:
    """The link's rotational inertia about its centre of mass, (3, 3) in link-frame axes (kg m^2)."""
    ixx, iyy, izz, ixy, ixz, iyz = link.inertia
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def spatial_inertia(link: LinkInertial) -> pin.Inertia:
    """The link as a pinocchio spatial inertia (mass, centre of mass, inertia about it)."""
    return pin.Inertia(link.mass, np.array(link.com), inertia_matrix(link))


def add_point_mass(link: LinkInertial, mass: float, position: Sequence[float]) -> LinkInertial:
    """The inertial parameters of a link carrying a point mass.

    Args:
        link: The bare link.
        mass: Point mass (kg), >= 0.
        position: Its position in the link frame (m), 3 entries.

    Returns:
        Combined mass, centre of mass and inertia about the new centre of mass.
    """
    if mass == 0.0:
        return link
    total = spatial_inertia(link) + pin.Inertia(mass, np.asarray(position, dtype=float), np.zeros((3, 3)))
    inertia = total.inertia
    return LinkInertial(
        mass=float(total.mass),
        com=(float(total.lever[0]), float(total.lever[1]), float(total.lever[2])),
        inertia=(
            float(inertia[0, 0]),
            float(inertia[1, 1]),
            float(inertia[2, 2]),
            float(inertia[0, 1]),
            float(inertia[0, 2]),
            float(inertia[1, 2]),
        ),
    )


def _six(name: str, values: Sequence[float]) -> tuple[float, ...]:
    out = tuple(float(v) for v in values)
    if len(out) != N_JOINTS or not all(np.isfinite(out)) or any(v < 0.0 for v in out):
        raise ValueError(f"{name} needs {N_JOINTS} finite values >= 0, got {values}")
    return out


@dataclass(frozen=True)
class ArmParameters:
    """Everything that defines the arm's joint-space dynamics.

    Attributes:
        links: Inertial parameters of links 1..6 (see ``LinkInertial``).
        rotor_inertia: Rotor inertia on each joint, joint side (kg m^2).
        viscous_friction: Viscous friction B per joint, joint side (N m s/rad).
        coulomb_friction: Coulomb friction magnitude for qd > 0, joint side (N m).
        coulomb_friction_negative: Magnitude for qd < 0 (N m); ``None`` = same as
            ``coulomb_friction``.

    Friction torque opposing motion: B qd + Tc tanh(qd / v0), Tc the magnitude for
    the direction of qd and v0 = ``FRICTION_SMOOTHING_SPEED``.
    """

    links: tuple[LinkInertial, ...] = LINK_INERTIALS
    rotor_inertia: tuple[float, ...] = ROTOR_INERTIA
    viscous_friction: tuple[float, ...] = (0.0,) * N_JOINTS
    coulomb_friction: tuple[float, ...] = (0.0,) * N_JOINTS
    coulomb_friction_negative: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if len(self.links) != N_JOINTS:
            raise ValueError(f"ArmParameters needs {N_JOINTS} links, got {len(self.links)}")
        _six("rotor_inertia", self.rotor_inertia)
        _six("viscous_friction", self.viscous_friction)
        _six("coulomb_friction", self.coulomb_friction)
        if self.coulomb_friction_negative is not None:
            _six("coulomb_friction_negative", self.coulomb_friction_negative)

    @property
    def has_friction(self) -> bool:
        """Whether any joint has viscous or Coulomb friction."""
        negative = self.coulomb_friction_negative or ()
        return any(v > 0.0 for v in (*self.viscous_friction, *self.coulomb_friction, *negative))

    def urdf(self, visuals: bool = True) -> str:
        """The URDF text of this arm (rotor inertia and friction are not part of it)."""
        return build_urdf(self.links, visuals=visuals)

    def with_payload(self, mass: float, offset: float = PAYLOAD_OFFSET) -> ArmParameters:
        """This arm holding a point mass (kg) at ``offset`` (m) along z6 from the wrist centre."""
        links = (*self.links[:-1], add_point_mass(self.links[-1], mass, (0.0, 0.0, offset)))
        return dataclasses.replace(self, links=links)

    def with_scaled_links(self, factors: Sequence[float]) -> ArmParameters:
        """Each link's mass and inertia scaled by its factor (centres of mass unchanged)."""
        links = tuple(
            LinkInertial(
                mass=link.mass * f,
                com=link.com,
                inertia=(
                    link.inertia[0] * f,
                    link.inertia[1] * f,
                    link.inertia[2] * f,
                    link.inertia[3] * f,
                    link.inertia[4] * f,
                    link.inertia[5] * f,
                ),
            )
            for link, f in zip(self.links, (float(x) for x in factors), strict=True)
        )
        return dataclasses.replace(self, links=links)

    def to_dict(self) -> dict[str, object]:
        """A JSON-ready description (for episode summaries and hashes)."""
        return {
            "links": [{"mass": k.mass, "com": list(k.com), "inertia": list(k.inertia)} for k in self.links],
            "rotor_inertia": list(self.rotor_inertia),
            "viscous_friction": list(self.viscous_friction),
            "coulomb_friction": list(self.coulomb_friction),
            "coulomb_friction_negative": (
                None if self.coulomb_friction_negative is None else list(self.coulomb_friction_negative)
            ),
        }


PAPER_ARM = ArmParameters()
"""The paper's arm: Table 3 dynamics (ZZG5 corrected) with rotor inertia, no friction."""


def realistic_arm(links: tuple[LinkInertial, ...] = LINK_INERTIALS) -> ArmParameters:
    """The realistic-arm variant: reflected rotor inertia and friction of [CA94].

    Joint-side values from the motor-side constants: G^2 Jm, B G^2, Tc |G|. The
    links stay the paper's, so against the paper's nominal model the mismatch is
    the drive train alone.
    """
    gear = np.abs(np.asarray(REALISTIC_GEAR_RATIO))
    coulomb = np.abs(np.asarray(REALISTIC_COULOMB_FRICTION))
    return ArmParameters(
        links=links,
        rotor_inertia=tuple((gear**2 * np.asarray(REALISTIC_MOTOR_INERTIA)).tolist()),
        viscous_friction=tuple((gear**2 * np.asarray(REALISTIC_VISCOUS_FRICTION)).tolist()),
        coulomb_friction=tuple((gear * coulomb[:, 0]).tolist()),
        coulomb_friction_negative=tuple((gear * coulomb[:, 1]).tolist()),
    )


_STRICT_UPPER = np.triu_indices(N_JOINTS, 1)
_STRICT_LOWER = (_STRICT_UPPER[1], _STRICT_UPPER[0])


def symmetric_from_upper(upper: np.ndarray) -> np.ndarray:
    """A copy of a (6, 6) matrix whose strict lower triangle is overwritten by its upper one.

    pinocchio's ``crba`` fills only the upper triangle (the lower holds stale values);
    two index operations are several times cheaper than ``np.triu`` twice.
    """
    out = np.array(upper, dtype=float)
    out[_STRICT_LOWER] = out[_STRICT_UPPER]
    return out


class RigidBodyModel:
    """Joint-space dynamics tau = A(q) qdd + H(q, qd), rotor inertia included.

    A thin, allocation-light wrapper around pinocchio. All arrays are float64 of
    shape (6,) (or (6, 6) for the mass matrix); angles in rad, torques in N m.

    Args:
        arm: The parameters to model.
        gravity: Gravity magnitude (m/s^2) along -z of the base frame.
    """

    def __init__(self, arm: ArmParameters = PAPER_ARM, gravity: float = GRAVITY) -> None:
        self.arm = arm
        # Visual shapes mean nothing to the dynamics and a third more text to parse.
        self._model = pin.buildModelFromXML(arm.urdf(visuals=False))
        self._model.gravity.linear = np.array([0.0, 0.0, -gravity])
        # pinocchio adds armature to the diagonal in crba, rnea and aba.
        self._model.armature = np.asarray(arm.rotor_inertia, dtype=float)
        self._armature = np.asarray(arm.rotor_inertia, dtype=float)  # pinocchio's getter copies
        self._inertia_row = self._armature.tolist()
        self._data = self._model.createData()
        self._viscous = np.asarray(arm.viscous_friction)
        self._coulomb_pos = np.asarray(arm.coulomb_friction)
        self._coulomb_neg = np.asarray(
            arm.coulomb_friction if arm.coulomb_friction_negative is None else arm.coulomb_friction_negative
        )
        self.has_friction = arm.has_friction
        # Per joint, for _friction: viscous b, then (Coulomb c, c / v0) for each sign of the speed. c / v0 is
        # the quotient the slope's c / v0 * (1 - tanh^2) forms first, so computing it once keeps the bits.
        v0 = FRICTION_SMOOTHING_SPEED
        self._friction_rows = tuple(
            (b, (pos, pos / v0), (neg, neg / v0))
            for b, pos, neg in zip(
                self._viscous.tolist(), self._coulomb_pos.tolist(), self._coulomb_neg.tolist(), strict=True
            )
        )
        # A second model whose armature carries the implicit friction terms, so
        # the public methods keep the true rotor inertia.
        self._implicit = pin.Model(self._model) if self.has_friction else None
        self._implicit_data = self._implicit.createData() if self._implicit is not None else None

    @property
    def pinocchio_model(self) -> pin.Model:
        """The underlying pinocchio model (armature set to the rotor inertia)."""
        return self._model

    @property
    def pinocchio_data(self) -> pin.Data:
        """The pinocchio workspace the methods compute in (shared: results it holds are overwritten)."""
        return self._data

    @property
    def rotor_inertia(self) -> np.ndarray:
        """Rotor inertia per joint (kg m^2), shape (6,)."""
        return self._armature.copy()

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Joint-space inertia A(q) including rotor inertia (kg m^2), shape (6, 6)."""
        upper = pin.crba(self._model, self._data, q)
        return np.triu(upper) + np.triu(upper, 1).T

    def _friction(self, qd: np.ndarray, dt: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Friction torque for joint speeds qd, shape (6,), and its slope d/d(qd), sharing one tanh.

        Given ``dt``, the second array is the implicit step's diagonal, rotor inertia + dt * slope,
        instead of the slope: the same operations numpy would apply, done here per joint.

        math's tanh, not numpy's, whose rounding depends on the instruction set
        (:mod:`puma_envs.numerics`), on Python floats: a joint vector per physics
        step is the plant's hot path, where numpy's small-array calls cost more
        than the arithmetic.
        """
        v0, tanh = FRICTION_SMOOTHING_SPEED, math.tanh
        force, second = [], []
        for v, (b, positive, negative), inertia in zip(
            qd.tolist(), self._friction_rows, self._inertia_row, strict=True
        ):
            c, c_v0 = positive if v >= 0.0 else negative
            th = tanh(v / v0)
            force.append(b * v + c * th)
            # 1 - tanh^2 = sech^2 without cosh's overflow at high speed.
            slope = b + c_v0 * (1.0 - th * th)
            second.append(slope if dt is None else inertia + dt * slope)
        return np.array(force), np.array(second)

    def friction_torque(self, qd: np.ndarray) -> np.ndarray:
        """Friction torque opposing motion, B qd + Tc tanh(qd / v0) (N m), shape (6,)."""
        if not self.has_friction:
            return np.zeros(N_JOINTS)
        return self._friction(qd)[0]

    def friction_slope(self, qd: np.ndarray) -> np.ndarray:
        """d(friction_torque)/d(qd) per joint (N m s/rad), shape (6,)."""
        return self._friction(qd)[1]

    def bias_torque(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Everything but A(q) qdd: Coriolis, centrifugal, gravity and friction H(q, qd) (N m), shape (6,)."""
        h = pin.nle(self._model, self._data, q, qd).copy()
        return h + self.friction_torque(qd) if self.has_friction else h

    def gravity_torque(self, q: np.ndarray) -> np.ndarray:
        """Gravity torque g(q) (N m), shape (6,)."""
        return pin.computeGeneralizedGravity(self._model, self._data, q).copy()

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Torque A(q) qdd + H(q, qd) (N m), shape (6,), via one RNEA pass.

        This is also the outer-loop linearization tau = A_hat u + H_hat with qdd = u.
        """
        if self.has_friction:
            # The sum is a fresh array: no copy of pinocchio's buffer needed.
            return pin.rnea(self._model, self._data, q, qd, qdd) + self.friction_torque(qd)
        return pin.rnea(self._model, self._data, q, qd, qdd).copy()

    def forward_dynamics(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Joint acceleration A(q)^-1 (tau - H(q, qd)) (rad/s^2), shape (6,), via ABA."""
        if self.has_friction:
            tau = tau - self.friction_torque(qd)
        return pin.aba(self._model, self._data, q, qd, tau).copy()

    def step_acceleration(
        self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """The acceleration of one semi-implicit Euler step, friction linearly implicit.

        Solves (A(q) + diag(d)) qdd = tau - H(q, qd) with d = dt * friction_slope(qd),
        i.e. friction evaluated at the step's *new* speed to first order, which keeps
        stiff Coulomb friction on the light wrist stable at any step length.
        Without friction this is :meth:`forward_dynamics`.

        Args:
            q: Joint angles (rad), shape (6,).
            qd: Joint speeds (rad/s), shape (6,).
            tau: Joint torques (N m), shape (6,).
            dt: Step length (s).

        Returns:
            (qdd, extra): the acceleration (rad/s^2) and the torque that friction
            and rotor inertia take from the rigid links, tau - A_links qdd - h (N m).
        """
        if not self.has_friction:
            qdd = pin.aba(self._model, self._data, q, qd, tau).copy()
            return qdd, self._armature * qdd
        assert self._implicit is not None  # built whenever has_friction; an invariant, not input
        friction, implicit = self._friction(qd, dt)
        self._implicit.armature = implicit
        qdd = pin.aba(self._implicit, self._implicit_data, q, qd, tau - friction).copy()
        return qdd, friction + implicit * qdd

"""Rigid-body model of the arm (pinocchio): the nominal model and the plant's mirror.

The same :class:`ArmParameters` describe a plant (what PyBullet simulates) and a
nominal model (what the outer-loop linearizer and the controllers believe).
Model mismatch is simply two different parameter sets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from puma_envs.constants import GRAVITY, LINK_INERTIALS, N_JOINTS, ROTOR_INERTIA, LinkInertial
from puma_envs.urdf import build_urdf


@dataclass(frozen=True)
class ArmParameters:
    """Everything that defines the arm's rigid-body dynamics.

    Attributes:
        links: Inertial parameters of links 1..6 (see ``LinkInertial``).
        rotor_inertia: Rotor inertia on each joint (kg m^2), 6 entries.
    """

    links: tuple[LinkInertial, ...] = LINK_INERTIALS
    rotor_inertia: tuple[float, ...] = ROTOR_INERTIA

    def __post_init__(self) -> None:
        if len(self.links) != N_JOINTS or len(self.rotor_inertia) != N_JOINTS:
            raise ValueError(f"ArmParameters needs {N_JOINTS} links and {N_JOINTS} rotor inertias")
        if any(not np.isfinite(ia) or ia < 0.0 for ia in self.rotor_inertia):
            raise ValueError(f"rotor_inertia must be finite and >= 0, got {self.rotor_inertia}")

    def urdf(self) -> str:
        """The URDF text of this arm (rotor inertia is not part of URDF)."""
        return build_urdf(self.links)


PAPER_ARM = ArmParameters()
"""The paper's arm: Table 3 dynamics (ZZG5 corrected) with rotor inertia."""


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
        self._model = pin.buildModelFromXML(arm.urdf())
        self._model.gravity.linear = np.array([0.0, 0.0, -gravity])
        # pinocchio adds armature to the diagonal in crba, rnea and aba.
        self._model.armature = np.asarray(arm.rotor_inertia, dtype=float)
        self._data = self._model.createData()
        self._zeros = np.zeros(N_JOINTS)

    @property
    def pinocchio_model(self) -> pin.Model:
        """The underlying pinocchio model (armature set to the rotor inertia)."""
        return self._model

    @property
    def rotor_inertia(self) -> np.ndarray:
        """Rotor inertia per joint (kg m^2), shape (6,)."""
        return self._model.armature.copy()

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Joint-space inertia A(q) including rotor inertia (kg m^2), shape (6, 6)."""
        upper = pin.crba(self._model, self._data, q)
        return np.triu(upper) + np.triu(upper, 1).T

    def bias_torque(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Coriolis, centrifugal and gravity torque H(q, qd) (N m), shape (6,)."""
        return pin.nle(self._model, self._data, q, qd).copy()

    def gravity_torque(self, q: np.ndarray) -> np.ndarray:
        """Gravity torque g(q) (N m), shape (6,)."""
        return pin.computeGeneralizedGravity(self._model, self._data, q).copy()

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Torque A(q) qdd + H(q, qd) (N m), shape (6,), via one RNEA pass.

        This is also the outer-loop linearization tau = A_hat u + H_hat with qdd = u.
        """
        return pin.rnea(self._model, self._data, q, qd, qdd).copy()

    def forward_dynamics(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Joint acceleration A(q)^-1 (tau - H(q, qd)) (rad/s^2), shape (6,), via ABA."""
        return pin.aba(self._model, self._data, q, qd, tau).copy()

"""Base-parameter identification: which Table 3 values does a set of links give?

The paper's model [VM05 Table 3] is written in Khalil's grouped *base*
parameters. Grouping is exact, so a set of standard (per-link) parameters
reproduces Table 3 iff the joint torques it produces equal those of the Table 3
base model for every (q, qd, qdd). We check that numerically: stack pinocchio's
joint-torque regressor over random samples, keep the columns of the Table 3
parameters (plus rotor-inertia columns), and solve for the base parameters by
least squares. A zero residual proves every base parameter Table 3 omits is
zero; the solution gives the value of every one it lists.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pinocchio as pin

from puma_envs.constants import N_JOINTS, TABLE3_BASE_PARAMETERS, LinkInertial
from puma_envs.model import inertia_matrix, spatial_inertia

# Pinocchio's per-link dynamic-parameter order (about the joint frame origin):
# m, mx, my, mz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz.
_PARAM_INDEX = {"M": 0, "MX": 1, "MY": 2, "MZ": 3, "XX": 4, "XY": 5, "YY": 6, "XZ": 7, "YZ": 8, "ZZ": 9}
_N_LINK_PARAMS = 10


def _slot(name: str) -> tuple[str, int]:
    """Split a Table 3 name such as 'XXG2', 'MY2', 'ZZ6' or 'IA3' into (kind, joint)."""
    return name[:2], int(name[-1])


def standard_parameters(links: Sequence[LinkInertial]) -> np.ndarray:
    """Stack the standard inertial parameters of the links.

    Args:
        links: Inertial parameters of links 1..n (COM frame inertia).

    Returns:
        Array (10 n,) in pinocchio's order per link: m, m c (3), and the inertia
        about the link frame origin (Ixx, Ixy, Iyy, Ixz, Iyz, Izz).
    """
    out = []
    for link in links:
        out.append(spatial_inertia(link).toDynamicParameters())
    return np.concatenate(out)


def table3_standard_parameters(
    base: Mapping[str, float] = TABLE3_BASE_PARAMETERS,
) -> tuple[np.ndarray, np.ndarray]:
    """Standard-parameter vector holding only the Table 3 values.

    Every grouped-away parameter (YY_j, MZ_j, M_j, ...) is zero; grouped values sit
    in the slot of the parameter they are grouped into (e.g. XXG2 in XX2).

    Args:
        base: Table 3 names -> values (defaults to the corrected Table 3).

    Returns:
        (pi, rotor): pi (60,) in :func:`standard_parameters` order, and the rotor
        inertias (6,) Table 3 keeps separate (IA3..IA6; IA1, IA2 are inside ZZG1, ZZG2).
    """
    pi = np.zeros(_N_LINK_PARAMS * N_JOINTS)
    rotor = np.zeros(N_JOINTS)
    for name, value in base.items():
        parameter, joint = _slot(name)
        if parameter == "IA":
            rotor[joint - 1] = value
        else:
            pi[_N_LINK_PARAMS * (joint - 1) + _PARAM_INDEX[parameter]] = value
    return pi, rotor


def table3_columns(regressor: np.ndarray, qdd: np.ndarray, names: Sequence[str]) -> np.ndarray:
    """Columns of the base regressor for the named Table 3 parameters.

    Args:
        regressor: Pinocchio joint-torque regressor, shape (6, 60).
        qdd: Joint accelerations of that sample (rad/s^2), shape (6,).
        names: Table 3 parameter names.

    Returns:
        Array (6, len(names)); rotor-inertia columns are qdd_j on joint j.
    """
    cols = np.zeros((N_JOINTS, len(names)))
    for i, name in enumerate(names):
        parameter, joint = _slot(name)
        if parameter == "IA":
            cols[joint - 1, i] = qdd[joint - 1]
        else:
            cols[:, i] = regressor[:, _N_LINK_PARAMS * (joint - 1) + _PARAM_INDEX[parameter]]
    return cols


def identify_base_parameters(
    model: pin.Model,
    rotor_inertia: Sequence[float],
    rng: np.random.Generator,
    n_samples: int = 100,
) -> tuple[dict[str, float], float]:
    """Identify the Table 3 base parameters of a pinocchio model plus rotor inertia.

    Args:
        model: Pinocchio model of the 6-joint arm (no armature is read from it).
        rotor_inertia: Rotor inertia per joint (kg m^2), shape (6,).
        rng: Source of the random (q, qd, qdd) samples.
        n_samples: Number of random samples stacked.

    Returns:
        (params, residual): the least-squares value of every Table 3 parameter,
        and the relative residual ||W beta - tau|| / ||tau|| (0 iff the model's
        dynamics are exactly a Table 3 base model).
    """
    data = model.createData()
    names = list(TABLE3_BASE_PARAMETERS)
    rotor = np.asarray(rotor_inertia, dtype=float)
    rows, taus = [], []
    for _ in range(n_samples):
        q, qd, qdd = (rng.uniform(-np.pi, np.pi, N_JOINTS) * s for s in (1.0, 2.0, 10.0))
        regressor = pin.computeJointTorqueRegressor(model, data, q, qd, qdd)
        pi = np.concatenate([model.inertias[j].toDynamicParameters() for j in range(1, N_JOINTS + 1)])
        rows.append(table3_columns(regressor, qdd, names))
        taus.append(regressor @ pi + rotor * qdd)
    w, tau = np.vstack(rows), np.concatenate(taus)
    beta = np.linalg.lstsq(w, tau, rcond=None)[0]
    residual = float(np.linalg.norm(w @ beta - tau) / np.linalg.norm(tau))
    return dict(zip(names, beta.tolist(), strict=True)), residual


def is_physically_consistent(link: LinkInertial) -> bool:
    """Whether a link's mass and inertia can belong to a real rigid body.

    Positive mass, positive principal moments and the triangle inequality
    (each principal moment at most the sum of the other two).
    """
    moments = np.linalg.eigvalsh(inertia_matrix(link))
    tol = 1e-12 * max(1.0, float(np.max(np.abs(moments))))
    return bool(link.mass > 0.0 and np.all(moments > 0.0) and np.all(moments.sum() - 2.0 * moments >= -tol))

"""Re-derive the derived entries of LINK_INERTIALS to full float precision.

docs/model.md gives a physically consistent link set that reproduces Table 3 to the
10 digits it prints. The entries that the grouping equations tie to Table 3
(COMs from first moments, inertias from grouped moments, products of inertia
that must cancel) are solved here by Gauss-Newton so that the torques equal the
Table 3 base model's to machine precision. The chosen entries (masses, link 1's
Ixx = Iyy, link 2's Ixx and cz, link 3's Iyy and cz, links 4 and 5) are kept.

Run:  python scripts/derive_paper_arm.py   and paste the printed tuples into
puma_envs/constants.py.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin

from puma_envs.constants import LINK_INERTIALS, ROTOR_INERTIA
from puma_envs.identification import standard_parameters, table3_standard_parameters
from puma_envs.urdf import build_urdf

# (link index 0..5, field, component index) of every solved entry.
UNKNOWNS = [
    (0, "inertia", 2),  # Izz1 <- ZZG1
    (1, "com", 0),  # cx2 <- MXG2
    (1, "com", 1),  # cy2 <- MY2
    (1, "inertia", 1),  # Iyy2 <- XXG2
    (1, "inertia", 2),  # Izz2 <- ZZG2
    (1, "inertia", 3),  # Ixy2 <- XYR2 = 0
    (1, "inertia", 4),  # Ixz2 <- XZR2 = 0
    (1, "inertia", 5),  # Iyz2 <- YZR2 = 0
    (2, "com", 0),  # cx3 <- MXR3 = 0
    (2, "com", 1),  # cy3 <- MYG3
    (2, "inertia", 0),  # Ixx3 <- XXG3
    (2, "inertia", 2),  # Izz3 <- ZZG3
    (2, "inertia", 3),  # Ixy3 <- XYR3 = 0
    (5, "com", 2),  # cz6 <- MYG5
]


def with_unknowns(x: np.ndarray) -> list:
    links = [[list(link.com), list(link.inertia)] for link in LINK_INERTIALS]
    for value, (j, field, k) in zip(x, UNKNOWNS, strict=True):
        links[j][0 if field == "com" else 1][k] = value
    return [
        dataclasses.replace(link, com=tuple(c), inertia=tuple(i))
        for link, (c, i) in zip(LINK_INERTIALS, links, strict=True)
    ]


def main() -> None:
    model = pin.buildModelFromXML(build_urdf())
    data = model.createData()
    rng = np.random.default_rng(0)
    samples = [rng.uniform(-3, 3, (3, 6)) * [[1], [2], [10]] for _ in range(60)]
    regs = [pin.computeJointTorqueRegressor(model, data, *s).copy() for s in samples]
    pi_t, ia_t = table3_standard_parameters()
    ia = np.array(ROTOR_INERTIA)

    def residual(x: np.ndarray) -> np.ndarray:
        pi = standard_parameters(with_unknowns(x))
        return np.concatenate([y @ (pi - pi_t) + (ia - ia_t) * s[2] for y, s in zip(regs, samples, strict=True)])

    x = np.array([getattr(LINK_INERTIALS[j], f)[k] for j, f, k in UNKNOWNS])
    for it in range(6):
        r = residual(x)
        jac = np.column_stack([(residual(x + h) - r) / 1e-7 for h in np.eye(len(x)) * 1e-7])
        x = x - np.linalg.lstsq(jac, r, rcond=None)[0]
        print(f"iteration {it}: max |tau - tau_table| = {np.max(np.abs(residual(x))):.3e} N m")
    for link in with_unknowns(x):
        print(dataclasses.replace(link, com=tuple(map(float, link.com)), inertia=tuple(map(float, link.inertia))))


if __name__ == "__main__":
    main()

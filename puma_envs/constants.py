"""Every physical number of the PUMA 560 model, in one place, with its source.

Units are SI throughout: m, kg, kg m^2 (inertia), kg m (first moments), rad,
N m, s. Other modules and docstrings refer to the names defined here instead of
repeating values.

Sources:
    [VM05] Vivas & Mosquera, "Predictive functional control of a PUMA robot",
        ACSE 2005 (Table 3: grouped base parameters; Table 4: CTC gains).
    [KD02] Khalil & Dombre, "Modeling, Identification and Control of Robots"
        (modified Denavit-Hartenberg convention and parameter grouping).
    [AKB86] Armstrong, Khatib & Burdick, "The explicit dynamic model and
        inertial parameters of the PUMA 560 arm", ICRA 1986 (link masses).
    [CA94] Corke & Armstrong-Helouvry, "A search for consensus among model
        parameters reported for the PUMA 560 robot", ICRA 1994 (the
        realistic-arm variant's gear ratios, rotor inertias and friction).
    [RTB] Corke, Robotics Toolbox for Python 1.5.0, ``models.DH.Puma560``
        (standard-DH geometry and joint limits ``qlim``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

N_JOINTS = 6
"""Number of revolute joints of the arm."""

GRAVITY = 9.81
"""Magnitude of gravity (m/s^2), acting along -z of the base frame (frame 0)."""

CONTROL_DT = 1e-3
"""The paper's sampling period [VM05, Sec. 5] (s): the env's default control step."""


@dataclass(frozen=True)
class MDHJoint:
    """One row of the modified Denavit-Hartenberg table [KD02].

    The transform from frame j-1 to frame j is Rx(alpha) Tx(d) Rz(theta) Tz(r),
    with theta the joint variable.

    Attributes:
        alpha: Twist about x_{j-1} (rad).
        d: Distance along x_{j-1} (m).
        r: Offset along z_j (m).
    """

    alpha: float
    d: float
    r: float


# The shoulder offset sits in r2 (not r3) so that the grouped parameters the
# paper sets to zero (XZR2, XYR3, MXR3) really are zero for this frame choice.
MDH_GEOMETRY: tuple[MDHJoint, ...] = (
    MDHJoint(alpha=0.0, d=0.0, r=0.0),
    MDHJoint(alpha=-math.pi / 2, d=0.0, r=0.15005),
    MDHJoint(alpha=0.0, d=0.4318, r=0.0),
    MDHJoint(alpha=-math.pi / 2, d=0.0203, r=0.4318),
    MDHJoint(alpha=math.pi / 2, d=0.0, r=0.0),
    MDHJoint(alpha=-math.pi / 2, d=0.0, r=0.0),
)
"""PUMA 560 geometry in modified DH form [KD02], frames 1..6."""


@dataclass(frozen=True)
class LinkInertial:
    """Inertial parameters of one link, expressed in its MDH frame.

    Attributes:
        mass: Link mass (kg).
        com: Centre of mass (x, y, z) in the link frame (m).
        inertia: Inertia about the centre of mass in link-frame axes,
            (Ixx, Iyy, Izz, Ixy, Ixz, Iyz) (kg m^2).
    """

    mass: float
    com: tuple[float, float, float]
    inertia: tuple[float, float, float, float, float, float]


# A physically consistent set of standard parameters that reproduces every entry
# of [VM05] Table 3 exactly (with ZZG5 read as 6.9e-4, see TABLE3_ZZG5_PRINTED).
# Masses of links 2..6 are [AKB86]; link 1's mass and COM have no dynamic effect
# (its axis is vertical) and are chosen only to make the inertia plausible.
# The entries that [KD02]'s grouping ties to Table 3 (COMs from first moments,
# grouped moments, products of inertia that must cancel) were solved to full
# precision by scripts/derive_paper_arm.py, starting from the 10-digit set in
# docs/model.md; tests/test_model.py re-identifies the base parameters from
# pinocchio's regressor and checks them against Table 3.
LINK_INERTIALS: tuple[LinkInertial, ...] = (
    LinkInertial(
        mass=10.0,
        com=(0.0, 0.0, -0.15),
        inertia=(0.0761661077, 0.0761661077, 0.05233221545456187, 0.0, 0.0, 0.0),
    ),
    LinkInertial(
        mass=17.4,
        com=(0.15495459770114942, 0.006436781609195412, -0.08),
        inertia=(
            0.3,
            0.6115007816724141,
            0.7090589425919537,
            0.017354914942528846,
            -0.2156968000000002,
            -0.008959999999999881,
        ),
    ),
    LinkInertial(
        mass=4.8,
        com=(-0.005286458333333323, -0.03795208333333332, 0.0),
        inertia=(0.09093034335937503, 0.012, 0.08573183059895836, 0.011603685114583312, 0.0, 0.0),
    ),
    LinkInertial(
        mass=0.82,
        com=(0.0, 0.0, -0.019),
        inertia=(0.00205, 0.0018, 0.00355, 0.0, 0.0, 0.0),
    ),
    LinkInertial(
        mass=0.34,
        com=(0.0, 0.0, 0.0),
        inertia=(4.34e-4, 3.5e-4, 6.54e-4, 0.0, 0.0, 0.0),
    ),
    LinkInertial(
        mass=0.09,
        com=(0.0, 0.0, 0.013333333333333195),
        inertia=(2e-5, 2e-5, 5.8e-6, 0.0, 0.0, 0.0),
    ),
)
"""Standard inertial parameters of links 1..6 (the paper's arm, Table 3 dynamics)."""

ROTOR_INERTIA: tuple[float, ...] = (2e-4, 2e-4, 2e-4, 3.3e-5, 3.3e-5, 3.3e-5)
"""Rotor inertia Ia_j on each joint (kg m^2). Ia3..Ia6 are [VM05] Table 3's IA3..IA6
(motor-side values, not multiplied by the gear ratio squared, so the simulated
wrist is very light); Ia1 and Ia2 are folded into Table 3's ZZG1 and ZZG2."""

TABLE3_ZZG5_PRINTED = 6.9e-6
"""ZZG5 as printed in [VM05] Table 3 (kg m^2). Not physical: link 5's triangle
inequality forces XXR5 <= ZZR5, but XXG5 = 1.2e-4 > 6.9e-6. We read it as a typo
for 6.9e-4 (also what [AKB86]'s data gives) and use that value everywhere."""

TABLE3_BASE_PARAMETERS: dict[str, float] = {
    "ZZG1": 2.4441,
    "XXG2": -1.8566,
    "ZZG2": 2.2558,
    "MXG2": 5.3086,
    "MY2": 0.1120,
    "XXG3": 0.3069,
    "ZZG3": 0.3150,
    "MYG3": 0.3420,
    "IA3": 200e-6,
    "XXG4": 6.0e-4,
    "ZZG4": 0.0039,
    "IA4": 3.3e-5,
    "XXG5": 1.2e-4,
    "ZZG5": 6.9e-4,  # printed as TABLE3_ZZG5_PRINTED; corrected, see there
    "MYG5": 0.0012,
    "IA5": 3.3e-5,
    "XXG6": 0.0,
    "ZZ6": 5.8e-6,
    "IA6": 3.3e-5,
}
"""[VM05] Table 3 grouped base parameters (kg m^2 and kg m), ZZG5 corrected.
Every base parameter not listed is zero."""

JOINT_LIMITS_DEG: tuple[tuple[float, float], ...] = (
    (-160.0, 160.0),
    (-45.0, 225.0),
    (-225.0, 45.0),
    (-110.0, 170.0),
    (-100.0, 100.0),
    (-266.0, 266.0),
)
"""Joint position limits (lower, upper) in degrees, from [RTB] (``models.DH.Puma560``'s
``qlim``), in our convention. Our tool pose is Rx(pi) times that model's at
(-q1, q2, ..., q6) (tests/test_model.py): the same arm mounted upside down,
joint 1 counted the other way. Joints 2-6 share its angles, and joint 1's range
is symmetric, so its limits apply as they stand. The symmetric +/-160, 110,
135, 266, 100, 266 deg often quoted do not: they put joints 2 and 3 past their
stops."""

JOINT_LIMITS: tuple[tuple[float, float], ...] = tuple(
    (math.radians(low), math.radians(high)) for low, high in JOINT_LIMITS_DEG
)
"""Joint position limits (lower, upper) (rad); see :data:`JOINT_LIMITS_DEG`."""

JOINT_LOWER: tuple[float, ...] = tuple(low for low, _ in JOINT_LIMITS)
"""Lower joint limits (rad)."""

JOINT_UPPER: tuple[float, ...] = tuple(high for _, high in JOINT_LIMITS)
"""Upper joint limits (rad)."""

PEAK_TORQUES: tuple[float, ...] = (97.6, 186.4, 89.4, 24.2, 20.1, 21.3)
"""Peak joint torques often quoted for the PUMA 560 (N m). An assumption, not a
measured value of any particular arm: the env's default saturation limits."""

PAPER_TARGET: tuple[float, ...] = (1.2, 0.7, 0.5, 0.3, 0.65, 0.35)
"""Final joint positions of the paper's tracking test [VM05, Sec. 5] (rad)."""

PAPER_EPISODE_DURATION = 2.0
"""Length of the paper's simulations [VM05, Figs. 5-10] (s)."""

PAPER_MOVE_DURATION = 1.0
"""Duration of the paper-reference motion (s). Our choice, not the paper's: a
1 s move makes eq. 18's predicted CTC error peak near 2e-3 rad, which fits the
3e-3 rad axis of [VM05] Fig. 5; a 2 s move would peak near 1.2e-3 rad."""

PAPER_BLEND_DURATION = 0.25
"""Duration of each acceleration/deceleration blend of the paper reference (s).
Our choice (the paper gives none)."""

PAPER_OUTPUT_STEP = 0.2
"""Output disturbance of the paper's rejection test [VM05, Sec. 5] (rad, all joints)."""

PAPER_OUTPUT_STEP_TIME = 0.3
"""Time the paper's output disturbance is applied (s)."""

PAYLOAD_OFFSET = 0.1
"""Distance of a payload's centre of mass along z6 from the wrist centre (m).
Our choice (a gripper-held load); [CA94]'s model defines no tool frame."""

# The realistic-arm variant [CA94], as stored in Corke's Robotics Toolbox PUMA
# 560 model (motor-referred values). Joint-side values: rotor inertia G^2 Jm,
# viscous friction B G^2, Coulomb friction Tc |G|.
REALISTIC_MOTOR_INERTIA: tuple[float, ...] = (200e-6, 200e-6, 200e-6, 33e-6, 33e-6, 33e-6)
"""Motor rotor inertia Jm (kg m^2), motor side [CA94]."""

REALISTIC_GEAR_RATIO: tuple[float, ...] = (-62.6111, 107.815, -53.7063, 76.0364, 71.923, 76.686)
"""Gear ratio G (motor angle / joint angle) [CA94]."""

REALISTIC_VISCOUS_FRICTION: tuple[float, ...] = (1.48e-3, 0.817e-3, 1.38e-3, 71.2e-6, 82.6e-6, 36.7e-6)
"""Viscous friction B (N m s/rad), motor side [CA94]."""

REALISTIC_COULOMB_FRICTION: tuple[tuple[float, float], ...] = (
    (0.395, -0.435),
    (0.126, -0.071),
    (0.132, -0.105),
    (11.2e-3, -16.9e-3),
    (9.26e-3, -14.5e-3),
    (3.96e-3, -10.5e-3),
)
"""Coulomb friction (Tc+ for qd > 0, Tc- for qd < 0) (N m), motor side [CA94]."""

FRICTION_SMOOTHING_SPEED = 0.01
"""Coulomb friction is modelled as Tc tanh(qd / v0) with this v0 (rad/s): a
continuous stand-in for the sign function that the plant integrates implicitly."""

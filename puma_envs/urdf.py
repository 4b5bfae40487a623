"""Generate the PUMA 560 URDF from the parameters in :mod:`puma_envs.constants`.

The shipped file ``assets/puma560.urdf`` is the output of :func:`build_urdf` for
the paper's arm; ``tests/test_model.py`` checks the two agree, so the constants
module stays the one source of every number. Mismatched plants (scaled links,
payloads) are generated the same way from modified parameters.

Rotor inertia is not part of URDF: the plant and the model add it separately.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

from puma_envs.constants import JOINT_LIMITS, LINK_INERTIALS, MDH_GEOMETRY, PEAK_TORQUES, LinkInertial, MDHJoint

ROBOT_NAME = "puma560"
JOINT_NAMES: tuple[str, ...] = tuple(f"joint{j}" for j in range(1, 7))
LINK_NAMES: tuple[str, ...] = ("base", *(f"link{j}" for j in range(1, 7)))

# Visual-only geometry (m): the shapes never touch the dynamics because the
# plant loads inertia from file and there are no collision shapes.
_PEDESTAL_HEIGHT = 0.6718
_LINK_RADIUS = 0.05


def _num(x: float) -> str:
    # repr() round-trips a float exactly; the tests need full precision.
    return repr(float(x))


def _vec(xs: Sequence[float]) -> str:
    return " ".join(_num(x) for x in xs)


def _joint_origin(mdh: MDHJoint) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """URDF origin (xyz, rpy) of Rx(alpha) Tx(d) Rz(theta) Tz(r) at theta = 0."""
    xyz = (mdh.d, -mdh.r * math.sin(mdh.alpha), mdh.r * math.cos(mdh.alpha))
    return xyz, (mdh.alpha, 0.0, 0.0)


def _inertial(link: LinkInertial) -> str:
    ixx, iyy, izz, ixy, ixz, iyz = link.inertia
    return (
        "    <inertial>\n"
        f'      <origin xyz="{_vec(link.com)}" rpy="0 0 0"/>\n'
        f'      <mass value="{_num(link.mass)}"/>\n'
        f'      <inertia ixx="{_num(ixx)}" ixy="{_num(ixy)}" ixz="{_num(ixz)}"'
        f' iyy="{_num(iyy)}" iyz="{_num(iyz)}" izz="{_num(izz)}"/>\n'
        "    </inertial>\n"
    )


def _cylinder(xyz: Sequence[float], rpy: Sequence[float], length: float, rgba: str) -> str:
    return (
        "    <visual>\n"
        f'      <origin xyz="{_vec(xyz)}" rpy="{_vec(rpy)}"/>\n'
        f'      <geometry><cylinder radius="{_num(_LINK_RADIUS)}" length="{_num(length)}"/></geometry>\n'
        f'      <material name="m{rgba.replace(" ", "_")}"><color rgba="{rgba}"/></material>\n'
        "    </visual>\n"
    )


def _link_visual(j: int) -> str:
    """A cylinder from frame j towards frame j+1 (rough, for rendering only)."""
    grey, orange = "0.6 0.6 0.6 1", "0.9 0.5 0.1 1"
    if j == 1:
        # The shoulder offset: frame 2 sits r2 along y1.
        length = MDH_GEOMETRY[1].r
        return _cylinder((0, length / 2, 0), (math.pi / 2, 0, 0), length, grey)
    if j == 2:
        length = MDH_GEOMETRY[2].d
        return _cylinder((length / 2, 0, 0), (0, math.pi / 2, 0), length, orange)
    if j == 3:
        length = MDH_GEOMETRY[3].r
        return _cylinder((0, length / 2, 0), (math.pi / 2, 0, 0), length, orange)
    return _cylinder((0, 0, 0), (0, 0, 0), 0.06, grey)


def build_urdf(
    links: Sequence[LinkInertial] = LINK_INERTIALS,
    geometry: Sequence[MDHJoint] = MDH_GEOMETRY,
    joint_limits: Sequence[tuple[float, float]] = JOINT_LIMITS,
    effort_limits: Sequence[float] = PEAK_TORQUES,
    hard_stops: bool = True,
    visuals: bool = True,
    pedestal: bool = True,
) -> str:
    """Build the URDF text of a 6-joint arm in modified-DH form.

    Args:
        links: Inertial parameters of links 1..6 (6 entries).
        geometry: MDH rows of joints 1..6 (6 entries).
        joint_limits: Position limits (lower, upper) (rad), 6 entries.
        effort_limits: Torque limits written to the URDF (N m), 6 entries; the
            plant does not enforce them (the env saturates).
        hard_stops: Write revolute joints with ``joint_limits``. ``False`` writes
            continuous joints, without position limits: the plant's PyBullet body,
            which must not stop at the limits. PyBullet keeps a limit constraint
            for every revolute joint, and even switched off it costs about 5 us
            per step whenever a joint is beyond its limit (measured on 3.2.7).
        visuals: Write the visual shapes. PyBullet takes about 3 ms to load them,
            ten times the rest of the arm, so the plant never loads them.
        pedestal: With ``visuals``, draw Corke's 0.67 m pedestal below the base; the
            rendered scene (:mod:`puma_envs.render`) hangs the arm from a ceiling mount instead.

    Returns:
        The URDF document as a string. Link j's frame is MDH frame j.

    Raises:
        ValueError: If any sequence does not have 6 entries.
    """
    for name, seq in (
        ("links", links),
        ("geometry", geometry),
        ("joint_limits", joint_limits),
        ("effort_limits", effort_limits),
    ):
        if len(seq) != len(JOINT_NAMES):
            raise ValueError(f"{name} must have {len(JOINT_NAMES)} entries, got {len(seq)}")
    frame = _frame(
        tuple(geometry),
        tuple((float(lo), float(hi)) for lo, hi in joint_limits),
        tuple(float(e) for e in effort_limits),
        hard_stops,
        visuals,
        pedestal,
    )
    # Only the inertials vary from arm to arm; they go between the frame's fixed pieces.
    parts = [frame[0]]
    for link, piece in zip(links, frame[1:], strict=True):
        parts += [_inertial(link), piece]
    return "".join(parts)


@functools.lru_cache(maxsize=16)
def _frame(
    geometry: tuple[MDHJoint, ...],
    joint_limits: tuple[tuple[float, float], ...],
    effort_limits: tuple[float, ...],
    hard_stops: bool,
    visuals: bool,
    pedestal: bool = True,
) -> tuple[str, ...]:
    """The URDF around the six link inertials: 7 pieces, link j's inertial goes after piece j - 1.

    Cached: a randomized reset rebuilds the text of a new arm, and formatting
    these fixed pieces every time was most of that cost.
    """
    head = [f'<?xml version="1.0"?>\n<robot name="{ROBOT_NAME}">\n']
    # The base carries a visual pedestal; it is fixed to the world, so its
    # (nominal) inertial has no dynamic effect and only silences PyBullet.
    head.append(
        '  <link name="base">\n'
        + _inertial(LinkInertial(mass=1.0, com=(0.0, 0.0, 0.0), inertia=(1e-3, 1e-3, 1e-3, 0.0, 0.0, 0.0)))
        + (
            _cylinder((0, 0, -_PEDESTAL_HEIGHT / 2), (0, 0, 0), _PEDESTAL_HEIGHT, "0.3 0.3 0.3 1")
            if visuals and pedestal
            else ""
        )
        + "  </link>\n"
    )
    pieces = []
    opening = f'  <link name="{LINK_NAMES[1]}">\n'
    for j in range(len(JOINT_NAMES)):
        xyz, rpy = _joint_origin(geometry[j])
        after = (
            (_link_visual(j + 1) if visuals else "")
            + "  </link>\n"
            + f'  <joint name="{JOINT_NAMES[j]}" type="{"revolute" if hard_stops else "continuous"}">\n'
            f'    <parent link="{LINK_NAMES[j]}"/>\n'
            f'    <child link="{LINK_NAMES[j + 1]}"/>\n'
            f'    <origin xyz="{_vec(xyz)}" rpy="{_vec(rpy)}"/>\n'
            '    <axis xyz="0 0 1"/>\n'
            + (
                f'    <limit lower="{_num(joint_limits[j][0])}" upper="{_num(joint_limits[j][1])}"'
                if hard_stops
                else "    <limit"
            )
            + f' effort="{_num(effort_limits[j])}" velocity="10.0"/>\n'
            '    <dynamics damping="0" friction="0"/>\n'
            "  </joint>\n"
        )
        following = f'  <link name="{LINK_NAMES[j + 2]}">\n' if j + 1 < len(JOINT_NAMES) else "</robot>\n"
        pieces.append(after + following)
    return ("".join(head) + opening, *pieces)


def shipped_urdf_path() -> Path:
    """Path of the URDF shipped as package data (the paper's arm)."""
    return Path(str(resources.files("puma_envs") / "assets" / "puma560.urdf"))

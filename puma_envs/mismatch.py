"""Model mismatch: how the simulated plant differs from the nominal model.

Each mismatch entry transforms the *plant's*
:class:`~puma_envs.model.ArmParameters`, in list order, with numbers drawn at
reset from the env's RNG. The same entries, with fixed numbers, also describe
a scenario's nominal model (what the outer-loop linearizer and the controllers
use; the paper's arm unless the scenario says otherwise).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from puma_envs.constants import N_JOINTS, PAYLOAD_OFFSET
from puma_envs.disturbance import PAYLOAD_DISTANCE, PAYLOAD_MASS
from puma_envs.model import ArmParameters, realistic_arm
from puma_envs.spec import (
    Bounds,
    ScenarioError,
    Value,
    draw,
    draw_joints,
    joints_to_json,
    parse_joint_values,
    parse_value,
    require_keys,
    value_to_json,
)

SCALE = Bounds(0.1, 10.0, "")
ROTOR_SCALE = Bounds(0.0, 100.0, "")
VISCOUS = Bounds(0.0, 100.0, "N m s/rad")
COULOMB = Bounds(0.0, 100.0, "N m")
FRICTION_SCALE = Bounds(0.0, 10.0, "")


@dataclass(frozen=True)
class Payload:
    """A point mass (kg) carried at ``offset`` (m) along z6 from the wrist centre, all episode."""

    mass: Value
    offset: Value = PAYLOAD_OFFSET
    kind: ClassVar[str] = "payload"

    @classmethod
    def from_json(cls, raw: Any, field: str) -> Payload:
        raw = require_keys(raw, field, {"kind", "mass"}, {"offset"})
        return cls(
            mass=parse_value(raw["mass"], f"{field}.mass", PAYLOAD_MASS),
            offset=parse_value(raw.get("offset", PAYLOAD_OFFSET), f"{field}.offset", PAYLOAD_DISTANCE),
        )

    def to_json(self) -> dict[str, Any]:
        return {"kind": self.kind, "mass": value_to_json(self.mass), "offset": value_to_json(self.offset)}

    def apply(self, arm: ArmParameters, rng: np.random.Generator) -> tuple[ArmParameters, dict[str, Any]]:
        mass, offset = draw(self.mass, rng), draw(self.offset, rng)
        return arm.with_payload(mass, offset), {"kind": self.kind, "mass": mass, "offset": offset}


@dataclass(frozen=True)
class ScaleInertia:
    """Each link's mass and inertia scaled by a factor (per link; centres of mass kept)."""

    factor: tuple[Value, ...]
    kind: ClassVar[str] = "scale_inertia"

    @classmethod
    def from_json(cls, raw: Any, field: str) -> ScaleInertia:
        raw = require_keys(raw, field, {"kind", "factor"}, set())
        return cls(factor=parse_joint_values(raw["factor"], f"{field}.factor", SCALE))

    def to_json(self) -> dict[str, Any]:
        return {"kind": self.kind, "factor": joints_to_json(self.factor)}

    def apply(self, arm: ArmParameters, rng: np.random.Generator) -> tuple[ArmParameters, dict[str, Any]]:
        factor = draw_joints(self.factor, rng)
        return arm.with_scaled_links(factor.tolist()), {"kind": self.kind, "factor": factor.tolist()}


@dataclass(frozen=True)
class Friction:
    """Viscous (N m s/rad) and Coulomb (N m) joint friction added to the plant only."""

    viscous: tuple[Value, ...] = (0.0,) * N_JOINTS
    coulomb: tuple[Value, ...] = (0.0,) * N_JOINTS
    kind: ClassVar[str] = "friction"

    @classmethod
    def from_json(cls, raw: Any, field: str) -> Friction:
        raw = require_keys(raw, field, {"kind"}, {"viscous", "coulomb"})
        return cls(
            viscous=parse_joint_values(raw.get("viscous", 0.0), f"{field}.viscous", VISCOUS),
            coulomb=parse_joint_values(raw.get("coulomb", 0.0), f"{field}.coulomb", COULOMB),
        )

    def to_json(self) -> dict[str, Any]:
        return {"kind": self.kind, "viscous": joints_to_json(self.viscous), "coulomb": joints_to_json(self.coulomb)}

    def apply(self, arm: ArmParameters, rng: np.random.Generator) -> tuple[ArmParameters, dict[str, Any]]:
        viscous, coulomb = draw_joints(self.viscous, rng), draw_joints(self.coulomb, rng)
        negative = arm.coulomb_friction if arm.coulomb_friction_negative is None else arm.coulomb_friction_negative
        plant = dataclasses.replace(
            arm,
            viscous_friction=tuple((np.asarray(arm.viscous_friction) + viscous).tolist()),
            coulomb_friction=tuple((np.asarray(arm.coulomb_friction) + coulomb).tolist()),
            coulomb_friction_negative=tuple((np.asarray(negative) + coulomb).tolist()),
        )
        return plant, {"kind": self.kind, "viscous": viscous.tolist(), "coulomb": coulomb.tolist()}


@dataclass(frozen=True)
class ScaleFriction:
    """The plant's viscous and Coulomb friction (both directions) scaled per joint."""

    factor: tuple[Value, ...]
    kind: ClassVar[str] = "scale_friction"

    @classmethod
    def from_json(cls, raw: Any, field: str) -> ScaleFriction:
        raw = require_keys(raw, field, {"kind", "factor"}, set())
        return cls(factor=parse_joint_values(raw["factor"], f"{field}.factor", FRICTION_SCALE))

    def to_json(self) -> dict[str, Any]:
        return {"kind": self.kind, "factor": joints_to_json(self.factor)}

    def apply(self, arm: ArmParameters, rng: np.random.Generator) -> tuple[ArmParameters, dict[str, Any]]:
        factor = draw_joints(self.factor, rng)
        negative = arm.coulomb_friction if arm.coulomb_friction_negative is None else arm.coulomb_friction_negative
        plant = dataclasses.replace(
            arm,
            viscous_friction=tuple((np.asarray(arm.viscous_friction) * factor).tolist()),
            coulomb_friction=tuple((np.asarray(arm.coulomb_friction) * factor).tolist()),
            coulomb_friction_negative=tuple((np.asarray(negative) * factor).tolist()),
        )
        return plant, {"kind": self.kind, "factor": factor.tolist()}


@dataclass(frozen=True)
class RotorInertia:
    """The plant's rotor inertia scaled per joint (0 = no rotor inertia at all)."""

    factor: tuple[Value, ...]
    kind: ClassVar[str] = "rotor_inertia"

    @classmethod
    def from_json(cls, raw: Any, field: str) -> RotorInertia:
        raw = require_keys(raw, field, {"kind", "factor"}, set())
        return cls(factor=parse_joint_values(raw["factor"], f"{field}.factor", ROTOR_SCALE))

    def to_json(self) -> dict[str, Any]:
        return {"kind": self.kind, "factor": joints_to_json(self.factor)}

    def apply(self, arm: ArmParameters, rng: np.random.Generator) -> tuple[ArmParameters, dict[str, Any]]:
        factor = draw_joints(self.factor, rng)
        rotor = tuple((np.asarray(arm.rotor_inertia) * factor).tolist())
        return dataclasses.replace(arm, rotor_inertia=rotor), {"kind": self.kind, "factor": factor.tolist()}


@dataclass(frozen=True)
class RealisticArm:
    """The plant becomes the realistic arm (reflected rotor inertia and friction of [CA94])."""

    kind: ClassVar[str] = "realistic_arm"

    @classmethod
    def from_json(cls, raw: Any, field: str) -> RealisticArm:
        require_keys(raw, field, {"kind"}, set())
        return cls()

    def to_json(self) -> dict[str, Any]:
        return {"kind": self.kind}

    def apply(self, arm: ArmParameters, rng: np.random.Generator) -> tuple[ArmParameters, dict[str, Any]]:
        return realistic_arm(arm.links), {"kind": self.kind}


Mismatch = Payload | ScaleInertia | Friction | ScaleFriction | RotorInertia | RealisticArm
MISMATCH_KINDS: dict[str, Any] = {
    c.kind: c for c in (Payload, ScaleInertia, Friction, ScaleFriction, RotorInertia, RealisticArm)
}
"""Mismatch classes by their JSON ``kind``."""


def mismatch_from_json(raw: Any, field: str) -> Mismatch:
    """Parse one mismatch description, dispatching on its ``kind``."""
    kind = raw.get("kind") if isinstance(raw, Mapping) else None
    if kind not in MISMATCH_KINDS:
        raise ScenarioError(f"{field}.kind: must be one of {sorted(MISMATCH_KINDS)}, got {kind!r}")
    return MISMATCH_KINDS[kind].from_json(raw, field)

"""Scenarios: what happens in an episode, described once, replayed identically.

A :class:`Scenario` is a frozen, validated description (reference, duration,
disturbances, plant mismatch; any number may be a range) that round-trips
through JSON a user can write by hand. Sampling it with the env's RNG gives an
:class:`Episode`: the concrete schedule one episode follows. The same
(scenario, seed, control_dt) gives the same episode -- bit for bit -- in every
process and for every policy, because nothing the policy does enters the draw.

JSON form::

    {"name": "my-test", "description": "...", "duration": 2.0,
     "reference": {"kind": "point_to_point", "target": [1.2, 0.7, 0.5, 0.3, 0.65, 0.35]},
     "disturbances": [{"kind": "output_step", "start": 0.3, "amplitude": 0.2}],
     "mismatch": [{"kind": "payload", "mass": {"uniform": [0, 5]}}]}
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from puma_envs.constants import (
    N_JOINTS,
    PAPER_BLEND_DURATION,
    PAPER_EPISODE_DURATION,
    PAPER_MOVE_DURATION,
    PAPER_OUTPUT_STEP,
    PAPER_OUTPUT_STEP_TIME,
    PAPER_TARGET,
)
from puma_envs.disturbance import (
    OUTPUT_AMPLITUDE,
    Disturbance,
    OutputStep,
    Schedule,
    SensorNoise,
    TorqueNoise,
    TorqueSine,
    TorqueStep,
    disturbance_from_json,
)
from puma_envs.mismatch import (
    Friction,
    Mismatch,
    Payload,
    RealisticArm,
    ScaleFriction,
    ScaleInertia,
    mismatch_from_json,
)
from puma_envs.model import PAPER_ARM, ArmParameters
from puma_envs.reference import (
    MultiSineSpec,
    PointToPointSpec,
    RandomPointToPointSpec,
    Reference,
    ReferenceSpec,
    reference_from_json,
)
from puma_envs.spec import Bounds, ScenarioError, Uniform, parse_value, require_keys, value_high, value_low

DURATION = Bounds(0.0, 600.0, "s", open_low=True)
"""Allowed episode duration."""


def _canonical(data: Any) -> str:
    return json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)


@dataclass(frozen=True)
class Episode:
    """The concrete schedule of one episode (a sampled scenario).

    Attributes:
        scenario: Name of the scenario it was drawn from.
        scenario_hash: That scenario's :attr:`Scenario.hash`.
        reference: The joint trajectory to follow.
        duration: Episode length (s).
        plant: Parameters of the simulated arm at the start of the episode.
        nominal: Parameters of the model the linearizer and controllers use.
        q0: Initial joint angles (rad), shape (6,).
        qd0: Initial joint speeds (rad/s), shape (6,).
        schedule: Per-step disturbance arrays and payload events.
        realized: What was drawn, JSON-ready: ``reference``, ``disturbances``, ``mismatch``.
    """

    scenario: str
    scenario_hash: str
    reference: Reference
    duration: float
    plant: ArmParameters
    nominal: ArmParameters
    q0: np.ndarray
    qd0: np.ndarray
    schedule: Schedule
    realized: dict[str, Any] = field(repr=False)

    def summary(self) -> dict[str, Any]:
        """A printable, JSON-ready record of the realization (for reports and logs)."""
        return {
            "scenario": self.scenario,
            "scenario_hash": self.scenario_hash,
            "duration": self.duration,
            "control_dt": self.schedule.control_dt,
            **self.realized,
            "digest": self.digest,
        }

    @property
    def digest(self) -> str:
        """SHA-256 (first 16 hex digits) of everything realized, arrays included."""
        h = hashlib.sha256(_canonical({k: v for k, v in self.realized.items()}).encode())
        s = self.schedule
        for array in (s.input_torque, s.output_offset, s.position_noise, s.velocity_noise):
            h.update(np.ascontiguousarray(array).tobytes())
        h.update(_canonical(s.payload_events).encode())
        h.update(_canonical(self.plant.to_dict()).encode())
        return h.hexdigest()[:16]


@dataclass(frozen=True)
class Scenario:
    """A frozen description of an episode.

    Attributes:
        name: Registry or file name.
        reference: The reference motion (a spec; may be random).
        duration: Episode length (s), in (0, 600].
        disturbances: Disturbance events (see :mod:`puma_envs.disturbance`).
        mismatch: Plant mismatch, applied in order (see :mod:`puma_envs.mismatch`).
        description: One line for reports and the README.
        nominal: The nominal model the linearizer and the controllers are given,
            as mismatch entries with fixed numbers applied to the paper's arm
            (empty: the paper's arm). The plant starts from the same arm before
            its own mismatch, so ``nominal=(RealisticArm(),)`` with
            ``mismatch=(RealisticArm(), Payload(...))`` is a realistic arm whose
            model knows everything but the payload.
    """

    name: str
    reference: ReferenceSpec
    duration: float
    disturbances: tuple[Disturbance, ...] = ()
    mismatch: tuple[Mismatch, ...] = ()
    description: str = ""
    nominal: tuple[Mismatch, ...] = ()

    def __post_init__(self) -> None:
        # Re-parse our own JSON: one validation path for code and files alike,
        # and keep the parsed fields, so a scenario built in code (a one-element
        # factor, an int duration) is the same object its file would give.
        for key, value in _parse(self.to_json()).items():
            object.__setattr__(self, key, value)

    # -- serialization -------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        """The JSON-ready form (``Scenario.from_json(s.to_json()) == s``)."""
        return {
            "name": self.name,
            "description": self.description,
            "duration": self.duration,
            "reference": self.reference.to_json(),
            "disturbances": [d.to_json() for d in self.disturbances],
            "mismatch": [m.to_json() for m in self.mismatch],
            # Only when set, so the hashes of scenarios on the paper's model stay what they were.
            **({"nominal": [m.to_json() for m in self.nominal]} if self.nominal else {}),
        }

    @classmethod
    def from_json(cls, raw: Any) -> Scenario:
        """Parse and validate a scenario description (the form :meth:`to_json` writes).

        Raises:
            ScenarioError: Naming the first bad field and its allowed values.
        """
        return cls(**_parse(raw))

    @classmethod
    def from_file(cls, path: str | Path) -> Scenario:
        """Load a scenario from a JSON file (errors name the file and the field)."""
        path = Path(path)
        try:
            raw = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ScenarioError(f"{path}: cannot read a scenario (a UTF-8 JSON file): {exc}") from exc
        try:
            return cls.from_json(raw)
        except ScenarioError as exc:
            raise ScenarioError(f"{path}: {exc}") from exc

    def to_file(self, path: str | Path) -> None:
        """Write the scenario as indented JSON."""
        Path(path).write_text(json.dumps(self.to_json(), indent=2, allow_nan=False) + "\n")

    @property
    def hash(self) -> str:
        """Stable content hash (16 hex digits): what happens, not the name or description."""
        content = {k: v for k, v in self.to_json().items() if k not in ("name", "description")}
        return hashlib.sha256(_canonical(content).encode()).hexdigest()[:16]

    @property
    def nominal_arm(self) -> ArmParameters:
        """The nominal model's parameters (fixed: a controller is built for one model)."""
        arm = PAPER_ARM
        for entry in self.nominal:
            arm, _ = entry.apply(arm, _NO_DRAWS)
        return arm

    # -- sampling ---------------------------------------------------------------------
    def sample(self, rng: np.random.Generator, control_dt: float) -> Episode:
        """Draw this scenario's concrete episode.

        Draw order (fixed, so equal seeds give equal episodes): the reference,
        then each mismatch entry, then each disturbance, in list order.

        Args:
            rng: The env's generator (``env.np_random``); the only source of randomness.
            control_dt: Control period (s) the per-step arrays are laid out on.

        Returns:
            The episode schedule.
        """
        reference = self.reference.draw(rng, self.duration)
        nominal = self.nominal_arm
        plant, mismatch = PAPER_ARM, []
        for entry in self.mismatch:
            plant, realized = entry.apply(plant, rng)
            mismatch.append(realized)
        schedule = Schedule(control_dt=control_dt, n_steps=max(1, round(self.duration / control_dt)))
        disturbances = [d.realize(schedule, rng) for d in self.disturbances]
        schedule.payload_events.sort()
        schedule.freeze()
        q0, qd0, _ = reference.sample(np.zeros(1))
        return Episode(
            scenario=self.name,
            scenario_hash=self.hash,
            reference=reference,
            duration=self.duration,
            plant=plant,
            nominal=nominal,
            q0=q0[0],
            qd0=qd0[0],
            schedule=schedule,
            realized={
                "reference": {"type": type(reference).__name__, **dataclasses.asdict(reference)},
                "mismatch": mismatch,
                "disturbances": disturbances,
                **({"nominal": [m.to_json() for m in self.nominal]} if self.nominal else {}),
            },
        )


def _parse(raw: Any) -> dict[str, Any]:
    """Validate a scenario's JSON form and return the constructor arguments."""
    raw = require_keys(
        raw, "scenario", {"name", "reference", "duration"}, {"description", "disturbances", "mismatch", "nominal"}
    )
    name, description = raw["name"], raw.get("description", "")
    if not isinstance(name, str) or not name:
        raise ScenarioError(f"name: expected a non-empty string, got {name!r}")
    if not isinstance(description, str):
        raise ScenarioError(f"description: expected a string, got {description!r}")
    duration = parse_value(raw["duration"], "duration", DURATION)
    if isinstance(duration, Uniform):
        raise ScenarioError("duration: must be a number, not a range")
    reference = reference_from_json(raw["reference"])
    disturbances = tuple(
        disturbance_from_json(d, f"disturbances[{i}]") for i, d in enumerate(_list(raw, "disturbances"))
    )
    for i, d in enumerate(disturbances):
        if value_high(d.start) >= duration:
            raise ScenarioError(
                f"disturbances[{i}].start: may reach {value_high(d.start):g} s, outside the episode [0, {duration:g}) s"
            )
    # Output steps add up; their total must stay within one step's range so the
    # observation stays inside its Box.
    total = np.zeros(N_JOINTS)
    for d in disturbances:
        if isinstance(d, OutputStep):
            total += [max(abs(value_low(a)), abs(value_high(a))) for a in d.amplitude]
    if np.any(total > OUTPUT_AMPLITUDE.high):
        j = int(np.argmax(total))
        raise ScenarioError(
            f"disturbances: output steps may add up to {total[j]:g} rad on joint {j + 1};"
            f" allowed total {OUTPUT_AMPLITUDE.describe()}"
        )
    mismatch = tuple(mismatch_from_json(m, f"mismatch[{i}]") for i, m in enumerate(_list(raw, "mismatch")))
    nominal = tuple(mismatch_from_json(m, f"nominal[{i}]") for i, m in enumerate(_list(raw, "nominal")))
    for i, entry in enumerate(nominal):
        if _has_range(entry.to_json()):
            raise ScenarioError(f"nominal[{i}]: the nominal model takes fixed numbers, not ranges")
    return {
        "name": name,
        "reference": reference,
        "duration": float(duration),
        "disturbances": disturbances,
        "mismatch": mismatch,
        "description": description,
        "nominal": nominal,
    }


def _has_range(data: Any) -> bool:
    """Whether a JSON form holds a ``{"uniform": ...}`` range anywhere."""
    if isinstance(data, Mapping):
        return "uniform" in data or any(_has_range(v) for v in data.values())
    if isinstance(data, list):
        return any(_has_range(v) for v in data)
    return False


# Nominal entries hold fixed numbers (checked when parsed), so applying them never draws from this.
_NO_DRAWS = np.random.default_rng(0)


def _list(raw: Mapping[str, Any], key: str) -> Sequence[Any]:
    value = raw.get(key, [])
    if not isinstance(value, Sequence) or isinstance(value, str):
        raise ScenarioError(f"{key}: expected a list, got {type(value).__name__}")
    return value


# -- the registry --------------------------------------------------------------------------

PAPER_REFERENCE = PointToPointSpec(
    start=(0.0,) * N_JOINTS,
    target=PAPER_TARGET,
    t_start=0.0,
    move_duration=PAPER_MOVE_DURATION,
    blend_fraction=PAPER_BLEND_DURATION / PAPER_MOVE_DURATION,
    profile="trapezoid",
)
"""The paper's tracking motion [VM05 Sec. 5]; profile and timing are our choice
(see ``PAPER_MOVE_DURATION`` in :mod:`puma_envs.constants`)."""

PAPER_MODEL_ERROR_SCALE = 1.2
"""``paper-model-error``: plant link masses and inertias x this factor (our choice;
the paper's text for this test is lost)."""

PAPER_MODEL_ERROR_PAYLOAD = 1.0
"""``paper-model-error``: payload the plant carries and the model ignores (kg)."""

_PER_JOINT_TORQUE = (5.0, 5.0, 2.0, 0.05, 0.05, 0.02)  # N m: sized to each joint's inertia

REALISTIC_PER_JOINT_TORQUE = (5.0, 5.0, 2.0, 0.5, 0.5, 0.5)
"""``robustness-realistic``: torque step and sine amplitudes (N m). The realistic
wrist's reflected rotor inertia (0.17-0.19 kg m^2) is about 200x the paper
wrist's, so its disturbances are 10-25x those of ``robustness``; joints 1-3 keep
``robustness``'s."""

REALISTIC_FRICTION_SCALE = (0.5, 1.5)
"""``robustness-realistic``: the plant's friction x a factor per joint drawn from this
range (wear, temperature and lubrication move friction by tens of percent)."""

TRAIN_TARGET_FRACTION = 0.7
"""``train``: targets within this fraction of each joint limit (measured from the zero
pose). 0.7 is the smallest round fraction whose range holds the paper target:
joint 3's upper limit is only 45 deg (0.785 rad) and the paper asks for 0.5 rad."""

GENERALIZATION_OFFSETS = (
    Uniform(-0.3, 0.3),
    Uniform(-0.15, 0.45),
    Uniform(-0.15, 0.15),
    Uniform(-0.3, 0.3),
    Uniform(-0.3, 0.3),
    Uniform(-0.3, 0.3),
)
"""``generalization``: centres of the multi-sine motions (rad). A motion reaches
offset +/- 0.6 rad. Joint 2's range starts at -45 deg (-0.785 rad) and joint 3's
ends at +45 deg, so joint 2's centre stays above -0.185 rad and joint 3's below
+0.185 rad; joint 2 leans upwards, towards the paper's motion."""


def _robustness_disturbances(torque: Sequence[float]) -> tuple[Disturbance, ...]:
    """The robustness suites' disturbances, sized by a per-joint torque (N m): a 0.2 s torque
    step of up to +/- that torque starting at 0.2-1.5 s, a 1-10 Hz torque sine of that
    amplitude, and sensor noise of 1e-4 rad and 1e-2 rad/s."""
    return (
        TorqueStep(amplitude=tuple(Uniform(-a, a) for a in torque), start=Uniform(0.2, 1.5), duration=0.2),
        TorqueSine(amplitude=tuple(torque), frequency=Uniform(1.0, 10.0), phase=Uniform(0.0, 2.0 * np.pi)),
        SensorNoise(position_std=(1e-4,) * N_JOINTS, velocity_std=(1e-2,) * N_JOINTS),
    )


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario(
            name="paper-tracking",
            reference=PAPER_REFERENCE,
            duration=PAPER_EPISODE_DURATION,
            description="Paper Sec. 5 tracking test: exact model, no disturbance.",
        ),
        Scenario(
            name="paper-output-disturbance",
            reference=PAPER_REFERENCE,
            duration=PAPER_EPISODE_DURATION,
            disturbances=(OutputStep(amplitude=(PAPER_OUTPUT_STEP,) * N_JOINTS, start=PAPER_OUTPUT_STEP_TIME),),
            description="Paper Sec. 5 rejection test: +0.2 rad output step on every joint at 0.3 s.",
        ),
        Scenario(
            name="paper-model-error",
            reference=PAPER_REFERENCE,
            duration=PAPER_EPISODE_DURATION,
            mismatch=(
                ScaleInertia(factor=(PAPER_MODEL_ERROR_SCALE,) * N_JOINTS),
                Payload(mass=PAPER_MODEL_ERROR_PAYLOAD),
            ),
            description="Paper tracking test on a plant with +20% link inertia and an unmodelled 1 kg payload.",
        ),
        Scenario(
            name="realistic-arm",
            reference=PAPER_REFERENCE,
            duration=PAPER_EPISODE_DURATION,
            mismatch=(RealisticArm(),),
            description="Paper tracking test on the realistic arm (Corke's gear-reflected rotor inertia and friction).",
        ),
        Scenario(
            name="train",
            reference=RandomPointToPointSpec(
                target_fraction=TRAIN_TARGET_FRACTION, move_duration=Uniform(1.0, 2.5), dwell=Uniform(0.0, 0.5)
            ),
            duration=4.0,
            mismatch=(Payload(mass=Uniform(0.0, 3.0)), ScaleInertia(factor=(Uniform(0.8, 1.2),) * N_JOINTS)),
            disturbances=(
                OutputStep(amplitude=(Uniform(-0.1, 0.1),) * N_JOINTS, start=Uniform(0.3, 3.5)),
                TorqueNoise(amplitude=tuple(0.2 * a for a in _PER_JOINT_TORQUE), bandwidth=20.0),
                SensorNoise(position_std=(1e-5,) * N_JOINTS, velocity_std=(1e-3,) * N_JOINTS),
            ),
            description=(
                "Randomized training distribution: random moves within 70% of the joint limits, payload 0-3 kg,"
                " +/-20% inertia, disturbances."
            ),
        ),
        Scenario(
            name="train-nominal",
            reference=RandomPointToPointSpec(
                target_fraction=TRAIN_TARGET_FRACTION, move_duration=Uniform(1.0, 2.5), dwell=Uniform(0.0, 0.5)
            ),
            duration=4.0,
            disturbances=(SensorNoise(position_std=(1e-5,) * N_JOINTS, velocity_std=(1e-3,) * N_JOINTS),),
            description="The train motions on the exact model, with the train sensor noise only (nominal episodes).",
        ),
        Scenario(
            name="robustness",
            reference=PAPER_REFERENCE,
            duration=PAPER_EPISODE_DURATION,
            mismatch=(
                Payload(mass=Uniform(0.0, 5.0)),
                ScaleInertia(factor=(Uniform(0.7, 1.3),) * N_JOINTS),
                Friction(
                    viscous=tuple(Uniform(0.0, a) for a in _PER_JOINT_TORQUE),
                    coulomb=tuple(Uniform(0.0, a) for a in _PER_JOINT_TORQUE),
                ),
            ),
            disturbances=_robustness_disturbances(_PER_JOINT_TORQUE),
            description=(
                "Held-out robustness suite: payload 0-5 kg, inertia +/-30%, friction,"
                " torque step and sine, sensor noise."
            ),
        ),
        Scenario(
            name="generalization",
            reference=MultiSineSpec(
                offset=GENERALIZATION_OFFSETS,
                amplitude=(0.1,) * N_JOINTS,
                frequencies=(Uniform(0.1, 0.5), Uniform(0.5, 1.5), Uniform(1.5, 3.0)),
                ramp_duration=0.5,
            ),
            duration=4.0,
            description="Held-out generalization suite: multi-sine references never seen in training, exact model.",
        ),
    )
}
"""Registered scenarios by name."""

SCENARIOS.update(
    {
        s.name: s
        for s in (
            Scenario(
                name="robustness-realistic",
                reference=PAPER_REFERENCE,
                duration=PAPER_EPISODE_DURATION,
                nominal=(RealisticArm(),),
                mismatch=(
                    RealisticArm(),
                    Payload(mass=Uniform(0.0, 5.0)),
                    ScaleInertia(factor=(Uniform(0.7, 1.3),) * N_JOINTS),
                    ScaleFriction(factor=(Uniform(*REALISTIC_FRICTION_SCALE),) * N_JOINTS),
                ),
                disturbances=_robustness_disturbances(REALISTIC_PER_JOINT_TORQUE),
                description=(
                    "Held-out robustness suite on the realistic arm, whose model the controllers get: payload 0-5 kg,"
                    " inertia +/-30%, friction x0.5-1.5, torque step and sine, sensor noise."
                ),
            ),
            Scenario(
                name="generalization-realistic",
                reference=SCENARIOS["generalization"].reference,
                duration=SCENARIOS["generalization"].duration,
                nominal=(RealisticArm(),),
                mismatch=(RealisticArm(),),
                description="The generalization suite's multi-sine references on the realistic arm, exact model.",
            ),
        )
    }
)

SWEEP_PAYLOADS = (0.0, 1.0, 2.0, 3.0, 4.0, 5.0)
"""``sweep-payload`` grid: payload at the tool (kg), the robustness suite's range."""

SWEEP_INERTIA_SCALES = (0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3)
"""``sweep-inertia`` grid: every link's mass and inertia x this factor, the robustness suite's range."""


def _sweep(name: str, value: float, mismatch: Mismatch, what: str) -> Scenario:
    return Scenario(
        name=f"{name}-{value:g}",
        reference=PAPER_REFERENCE,
        duration=PAPER_EPISODE_DURATION,
        mismatch=(mismatch,),
        description=f"Paper motion on a plant with {what} (the model is not told); a fixed grid point.",
    )


SWEEPS: dict[str, dict[float, Scenario]] = {
    "sweep-payload": {m: _sweep("sweep-payload", m, Payload(mass=m), f"a {m:g} kg payload") for m in SWEEP_PAYLOADS},
    "sweep-inertia": {
        f: _sweep("sweep-inertia", f, ScaleInertia(factor=(f,) * N_JOINTS), f"link inertia x {f:g}")
        for f in SWEEP_INERTIA_SCALES
    },
}
"""Scenario families at fixed grid points (parameter value -> scenario, named e.g.
``sweep-payload-3``), for robustness curves. They resolve by name like the
registry's scenarios but get no env ids of their own."""

for _family in SWEEPS.values():
    SCENARIOS.update({_s.name: _s for _s in _family.values()})


@dataclass(frozen=True)
class Suite:
    """An evaluation suite: fixed (scenario, seed) pairs, and what they are for.

    Attributes:
        name: The suite's name.
        pairs: Its (scenario name, reset seed) pairs.
        purpose: One line on what it measures.
        held_out: Drawn from distributions (and seeds) training never sees: each gets a table of its own
            and the verdict judges on them.
        perturbed: With model error and disturbances (a robustness suite), not the exact arm.
        realistic: On the realistic arm (gear-reflected inertia, friction), not the paper's.
    """

    name: str
    pairs: tuple[tuple[str, int], ...]
    purpose: str
    held_out: bool = False
    perturbed: bool = False
    realistic: bool = False


def _seeded(name: str, first: int) -> tuple[tuple[str, int], ...]:
    return tuple((name, seed) for seed in range(first, first + 20))


EVALUATION_SUITES: dict[str, Suite] = {
    suite.name: suite
    for suite in (
        Suite(
            "paper",
            tuple((name, 0) for name in ("paper-tracking", "paper-output-disturbance", "paper-model-error")),
            "the paper's three experiments",
        ),
        Suite("robustness", _seeded("robustness", 1000), "the perturbed paper arm", held_out=True, perturbed=True),
        Suite("generalization", _seeded("generalization", 2000), "the paper arm, modelled exactly", held_out=True),
        Suite(
            "robustness-realistic",
            _seeded("robustness-realistic", 3000),
            "the perturbed realistic arm",
            held_out=True,
            perturbed=True,
            realistic=True,
        ),
        Suite(
            "generalization-realistic",
            _seeded("generalization-realistic", 4000),
            "the realistic arm, modelled exactly",
            held_out=True,
            realistic=True,
        ),
        *(
            Suite(
                family,
                tuple((s.name, 0) for s in points.values()),
                f"the {family.removeprefix('sweep-')} grid of the robustness curves",
            )
            for family, points in SWEEPS.items()
        ),
    )
}
"""The evaluation suites by name: fixed (scenario, seed) pairs and their roles. Training scripts should use
the ``train`` scenario with seeds below 1000, so evaluation seeds stay held out."""


def list_scenarios() -> list[str]:
    """Names of the registered scenarios, sorted."""
    return sorted(SCENARIOS)


def resolve_scenario(scenario: str | Path | Scenario) -> Scenario:
    """Turn a registry name, a JSON file path or a ``Scenario`` into a ``Scenario``.

    Raises:
        ValueError: If the name is neither registered nor an existing ``.json``
            file (the message lists the registered names), or the file is invalid.
    """
    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, str) and scenario in SCENARIOS:
        return SCENARIOS[scenario]
    if isinstance(scenario, (str, Path)) and str(scenario).endswith(".json") and Path(scenario).is_file():
        return Scenario.from_file(scenario)
    raise ValueError(
        f"unknown scenario {scenario!r}; give a registered name {list_scenarios()},"
        " a Scenario, or a path to a .json file"
    )


def evaluation_suite(name: str) -> tuple[tuple[str, int], ...]:
    """The fixed (scenario name, seed) pairs of an evaluation suite.

    Raises:
        ValueError: If the suite is unknown (the message lists the suites).
    """
    if name not in EVALUATION_SUITES:
        raise ValueError(f"unknown evaluation suite {name!r}; suites: {sorted(EVALUATION_SUITES)}")
    return EVALUATION_SUITES[name].pairs

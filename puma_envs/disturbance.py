"""Disturbances: what the world does to the arm during an episode.

Each kind is a frozen, JSON-serializable description whose numbers may be
ranges. At reset, :meth:`realize` draws its numbers from the env's RNG and writes
its effect into a :class:`Schedule`: per-step arrays the env adds in its hot path
(no per-step sampling, so every policy sees the same realization).

Index conventions (dt = control period, t_k = k dt):
    ``input_torque[k]`` acts during the control interval [t_k, t_k+1), k < n;
    ``output_offset[k]``, ``position_noise[k]``, ``velocity_noise[k]`` affect the
    measurement at t_k, k <= n. An event active on [start, start + duration)
    covers the indices k with t_k in that window.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from puma_envs import numerics
from puma_envs.constants import N_JOINTS, PAYLOAD_OFFSET
from puma_envs.spec import (
    Bounds,
    ScenarioError,
    Value,
    draw,
    draw_joints,
    joints_to_json,
    parse_joint_values,
    parse_optional,
    parse_value,
    require_keys,
    value_to_json,
)

START = Bounds(0.0, 600.0, "s")
DURATION = Bounds(0.0, 600.0, "s", open_low=True)
OUTPUT_AMPLITUDE = Bounds(-1.0, 1.0, "rad")
TORQUE_AMPLITUDE = Bounds(-1000.0, 1000.0, "N m")
TORQUE_STD = Bounds(0.0, 1000.0, "N m")
IMPULSE = Bounds(-100.0, 100.0, "N m s")
FREQUENCY = Bounds(0.0, 500.0, "Hz", open_low=True)
PHASE = Bounds(-2.0 * math.pi, 2.0 * math.pi, "rad")
POSITION_STD = Bounds(0.0, 0.1, "rad")
VELOCITY_STD = Bounds(0.0, 10.0, "rad/s")
PAYLOAD_MASS = Bounds(0.0, 10.0, "kg")
PAYLOAD_DISTANCE = Bounds(0.0, 0.5, "m")


@dataclass
class Schedule:
    """The per-step effect of all disturbances of one episode (see module docstring).

    Attributes:
        control_dt: Control period (s).
        n_steps: Number of control steps in the episode.
        input_torque: (n, 6) torque added to the actuator torque (N m).
        output_offset: (n + 1, 6) offset on the controlled output y = q + offset (rad).
        position_noise: (n + 1, 6) sensor noise on the measured angles (rad).
        velocity_noise: (n + 1, 6) sensor noise on the measured speeds (rad/s).
        payload_events: (step, mass kg, offset m): the plant picks up a payload
            before control interval ``step``.
    """

    control_dt: float
    n_steps: int
    input_torque: np.ndarray = field(init=False)
    output_offset: np.ndarray = field(init=False)
    position_noise: np.ndarray = field(init=False)
    velocity_noise: np.ndarray = field(init=False)
    payload_events: list[tuple[int, float, float]] = field(default_factory=list)

    def __post_init__(self) -> None:
        n = self.n_steps
        self.input_torque = np.zeros((n, N_JOINTS))
        self.output_offset = np.zeros((n + 1, N_JOINTS))
        self.position_noise = np.zeros((n + 1, N_JOINTS))
        self.velocity_noise = np.zeros((n + 1, N_JOINTS))

    def freeze(self) -> None:
        """Make the arrays read-only: the env hands out views of them in ``info``."""
        for array in (self.input_torque, self.output_offset, self.position_noise, self.velocity_noise):
            array.flags.writeable = False

    def window(self, start: float, duration: float | None, measurement: bool) -> slice:
        """Indices k whose time t_k lies in [start, start + duration) (None = to the end)."""
        last = self.n_steps + 1 if measurement else self.n_steps
        first = min(last, math.ceil(start / self.control_dt - 1e-9))
        if duration is None:
            return slice(first, last)
        return slice(first, min(last, math.ceil((start + duration) / self.control_dt - 1e-9)))

    def times(self, window: slice) -> np.ndarray:
        """Times t_k (s) of a window's indices."""
        return np.arange(window.start, window.stop) * self.control_dt


def _timing(raw: Mapping[str, Any], field_name: str, with_duration: bool = True) -> dict[str, Any]:
    out: dict[str, Any] = {"start": parse_value(raw.get("start", 0.0), f"{field_name}.start", START)}
    if with_duration:
        out["duration"] = parse_optional(raw.get("duration"), f"{field_name}.duration", DURATION)
    return out


def _realize_timing(spec: Any, rng: np.random.Generator) -> tuple[float, float | None]:
    start = draw(spec.start, rng)
    duration = None if spec.duration is None else draw(spec.duration, rng)
    return start, duration


def _parse_step(cls: type, raw: Any, field_name: str, bounds: Bounds) -> Any:
    """Parse a step-shaped event: per-joint ``amplitude`` within ``bounds`` over a window."""
    raw = require_keys(raw, field_name, {"kind", "amplitude"}, {"start", "duration"})
    amplitude = parse_joint_values(raw["amplitude"], f"{field_name}.amplitude", bounds)
    return cls(amplitude=amplitude, **_timing(raw, field_name))


def _step_json(event: Any) -> dict[str, Any]:
    """The JSON form of a step-shaped event (kind, window, amplitude)."""
    return {
        "kind": event.kind,
        "start": value_to_json(event.start),
        "duration": value_to_json(event.duration),
        "amplitude": joints_to_json(event.amplitude),
    }


def _realize_step(
    event: Any, schedule: Schedule, rng: np.random.Generator, target: np.ndarray, measurement: bool
) -> dict[str, Any]:
    """Draw a step's window and amplitude and add it to ``target`` over the window."""
    start, duration = _realize_timing(event, rng)
    amplitude = draw_joints(event.amplitude, rng)
    target[schedule.window(start, duration, measurement=measurement)] += amplitude
    return {"kind": event.kind, "start": start, "duration": duration, "amplitude": amplitude.tolist()}


@dataclass(frozen=True)
class OutputStep:
    """A step on the controlled output y = q + d (the paper's disturbance); q itself is untouched.

    Attributes: start (s), duration (s, None = to the end), amplitude per joint (rad).
    """

    amplitude: tuple[Value, ...]
    start: Value = 0.0
    duration: Value | None = None
    kind: ClassVar[str] = "output_step"

    @classmethod
    def from_json(cls, raw: Any, field_name: str) -> OutputStep:
        return _parse_step(cls, raw, field_name, OUTPUT_AMPLITUDE)

    def to_json(self) -> dict[str, Any]:
        return _step_json(self)

    def realize(self, schedule: Schedule, rng: np.random.Generator) -> dict[str, Any]:
        return _realize_step(self, schedule, rng, schedule.output_offset, measurement=True)


@dataclass(frozen=True)
class TorqueStep:
    """A constant torque added to the actuators' (N m per joint) over a window."""

    amplitude: tuple[Value, ...]
    start: Value = 0.0
    duration: Value | None = None
    kind: ClassVar[str] = "torque_step"

    @classmethod
    def from_json(cls, raw: Any, field_name: str) -> TorqueStep:
        return _parse_step(cls, raw, field_name, TORQUE_AMPLITUDE)

    def to_json(self) -> dict[str, Any]:
        return _step_json(self)

    def realize(self, schedule: Schedule, rng: np.random.Generator) -> dict[str, Any]:
        return _realize_step(self, schedule, rng, schedule.input_torque, measurement=False)


@dataclass(frozen=True)
class TorqueImpulse:
    """An angular impulse (N m s per joint) delivered within the control step at ``start``."""

    amplitude: tuple[Value, ...]
    start: Value = 0.0
    kind: ClassVar[str] = "torque_impulse"

    @classmethod
    def from_json(cls, raw: Any, field_name: str) -> TorqueImpulse:
        raw = require_keys(raw, field_name, {"kind", "amplitude"}, {"start"})
        amplitude = parse_joint_values(raw["amplitude"], f"{field_name}.amplitude", IMPULSE)
        return cls(amplitude=amplitude, **_timing(raw, field_name, with_duration=False))

    def to_json(self) -> dict[str, Any]:
        return {"kind": self.kind, "start": value_to_json(self.start), "amplitude": joints_to_json(self.amplitude)}

    def realize(self, schedule: Schedule, rng: np.random.Generator) -> dict[str, Any]:
        start = draw(self.start, rng)
        amplitude = draw_joints(self.amplitude, rng)
        window = schedule.window(start, schedule.control_dt, measurement=False)
        schedule.input_torque[window] += amplitude / schedule.control_dt
        return {"kind": self.kind, "start": start, "amplitude": amplitude.tolist()}


@dataclass(frozen=True)
class TorqueSine:
    """A sinusoidal torque A sin(2 pi f (t - start) + phase) on the actuators over a window."""

    amplitude: tuple[Value, ...]
    frequency: Value
    phase: Value = 0.0
    start: Value = 0.0
    duration: Value | None = None
    kind: ClassVar[str] = "torque_sine"

    @classmethod
    def from_json(cls, raw: Any, field_name: str) -> TorqueSine:
        raw = require_keys(raw, field_name, {"kind", "amplitude", "frequency"}, {"phase", "start", "duration"})
        return cls(
            amplitude=parse_joint_values(raw["amplitude"], f"{field_name}.amplitude", TORQUE_AMPLITUDE),
            frequency=parse_value(raw["frequency"], f"{field_name}.frequency", FREQUENCY),
            phase=parse_value(raw.get("phase", 0.0), f"{field_name}.phase", PHASE),
            **_timing(raw, field_name),
        )

    def to_json(self) -> dict[str, Any]:
        return {
            **_step_json(self),
            "frequency": value_to_json(self.frequency),
            "phase": value_to_json(self.phase),
        }

    def realize(self, schedule: Schedule, rng: np.random.Generator) -> dict[str, Any]:
        start, duration = _realize_timing(self, rng)
        amplitude = draw_joints(self.amplitude, rng)
        frequency, phase = draw(self.frequency, rng), draw(self.phase, rng)
        window = schedule.window(start, duration, measurement=False)
        # math's sine (puma_envs.numerics): numpy's rounds by instruction set.
        wave = numerics.sin(2.0 * np.pi * frequency * (schedule.times(window) - start) + phase)
        schedule.input_torque[window] += wave[:, None] * amplitude
        return {
            "kind": self.kind,
            "start": start,
            "duration": duration,
            "amplitude": amplitude.tolist(),
            "frequency": frequency,
            "phase": phase,
        }


def _unit_ar1(white: np.ndarray, a: float) -> np.ndarray:
    """Unit-variance AR(1) noise x_k = a x_{k-1} + sqrt(1 - a^2) w_k from white w, shape (n, 6).

    It starts stationary (x_0 = w_0). The recursion runs on Python floats, one
    joint at a time: a third of the cost of stepping (6,) arrays, with the same
    operations in the same order, so the same bits. The products
    sqrt(1 - a^2) w_k are taken vectorized.
    """
    n = len(white)
    if n == 0:
        return np.empty((0, N_JOINTS))
    driven = math.sqrt(1.0 - a * a) * white
    driven[0] = white[0]
    columns = driven.T.tolist()
    for column in columns:
        x = column[0]
        for k in range(1, n):
            x = a * x + column[k]
            column[k] = x
    return np.array(columns).T


@dataclass(frozen=True)
class TorqueNoise:
    """Band-limited Gaussian torque noise: white noise through a first-order low-pass.

    The stationary standard deviation is ``amplitude`` (N m per joint) and the
    -3 dB bandwidth ``bandwidth`` (Hz); the filter starts in its stationary state.
    """

    amplitude: tuple[Value, ...]
    bandwidth: Value
    start: Value = 0.0
    duration: Value | None = None
    kind: ClassVar[str] = "torque_noise"

    @classmethod
    def from_json(cls, raw: Any, field_name: str) -> TorqueNoise:
        raw = require_keys(raw, field_name, {"kind", "amplitude", "bandwidth"}, {"start", "duration"})
        return cls(
            amplitude=parse_joint_values(raw["amplitude"], f"{field_name}.amplitude", TORQUE_STD),
            bandwidth=parse_value(raw["bandwidth"], f"{field_name}.bandwidth", FREQUENCY),
            **_timing(raw, field_name),
        )

    def to_json(self) -> dict[str, Any]:
        return {**_step_json(self), "bandwidth": value_to_json(self.bandwidth)}

    def realize(self, schedule: Schedule, rng: np.random.Generator) -> dict[str, Any]:
        start, duration = _realize_timing(self, rng)
        std = draw_joints(self.amplitude, rng)
        bandwidth = draw(self.bandwidth, rng)
        window = schedule.window(start, duration, measurement=False)
        n = window.stop - window.start
        white = rng.standard_normal((n, N_JOINTS))
        a = math.exp(-2.0 * math.pi * bandwidth * schedule.control_dt)
        schedule.input_torque[window] += _unit_ar1(white, a) * std
        return {
            "kind": self.kind,
            "start": start,
            "duration": duration,
            "amplitude": std.tolist(),
            "bandwidth": bandwidth,
        }


@dataclass(frozen=True)
class SensorNoise:
    """White Gaussian noise on the measured angles and speeds only (not on y, not on q)."""

    position_std: tuple[Value, ...] = (0.0,) * N_JOINTS
    velocity_std: tuple[Value, ...] = (0.0,) * N_JOINTS
    start: Value = 0.0
    duration: Value | None = None
    kind: ClassVar[str] = "sensor_noise"

    @classmethod
    def from_json(cls, raw: Any, field_name: str) -> SensorNoise:
        raw = require_keys(raw, field_name, {"kind"}, {"position_std", "velocity_std", "start", "duration"})
        return cls(
            position_std=parse_joint_values(raw.get("position_std", 0.0), f"{field_name}.position_std", POSITION_STD),
            velocity_std=parse_joint_values(raw.get("velocity_std", 0.0), f"{field_name}.velocity_std", VELOCITY_STD),
            **_timing(raw, field_name),
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "start": value_to_json(self.start),
            "duration": value_to_json(self.duration),
            "position_std": joints_to_json(self.position_std),
            "velocity_std": joints_to_json(self.velocity_std),
        }

    def realize(self, schedule: Schedule, rng: np.random.Generator) -> dict[str, Any]:
        start, duration = _realize_timing(self, rng)
        position_std, velocity_std = draw_joints(self.position_std, rng), draw_joints(self.velocity_std, rng)
        window = schedule.window(start, duration, measurement=True)
        n = window.stop - window.start
        schedule.position_noise[window] += rng.standard_normal((n, N_JOINTS)) * position_std
        schedule.velocity_noise[window] += rng.standard_normal((n, N_JOINTS)) * velocity_std
        return {
            "kind": self.kind,
            "start": start,
            "duration": duration,
            "position_std": position_std.tolist(),
            "velocity_std": velocity_std.tolist(),
        }


@dataclass(frozen=True)
class PayloadPickup:
    """The plant picks up a point mass at ``start`` (held to the end); the nominal model is not told."""

    mass: Value
    offset: Value = PAYLOAD_OFFSET
    start: Value = 0.0
    kind: ClassVar[str] = "payload_pickup"

    @classmethod
    def from_json(cls, raw: Any, field_name: str) -> PayloadPickup:
        raw = require_keys(raw, field_name, {"kind", "mass"}, {"offset", "start"})
        return cls(
            mass=parse_value(raw["mass"], f"{field_name}.mass", PAYLOAD_MASS),
            offset=parse_value(raw.get("offset", PAYLOAD_OFFSET), f"{field_name}.offset", PAYLOAD_DISTANCE),
            **_timing(raw, field_name, with_duration=False),
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "start": value_to_json(self.start),
            "mass": value_to_json(self.mass),
            "offset": value_to_json(self.offset),
        }

    def realize(self, schedule: Schedule, rng: np.random.Generator) -> dict[str, Any]:
        start, mass, offset = draw(self.start, rng), draw(self.mass, rng), draw(self.offset, rng)
        step = schedule.window(start, None, measurement=False).start
        if step < schedule.n_steps:
            schedule.payload_events.append((step, mass, offset))
        return {"kind": self.kind, "start": start, "mass": mass, "offset": offset}


Disturbance = OutputStep | TorqueStep | TorqueImpulse | TorqueSine | TorqueNoise | SensorNoise | PayloadPickup
DISTURBANCE_KINDS: dict[str, Any] = {
    c.kind: c for c in (OutputStep, TorqueStep, TorqueImpulse, TorqueSine, TorqueNoise, SensorNoise, PayloadPickup)
}
"""Disturbance classes by their JSON ``kind``."""


def disturbance_from_json(raw: Any, field_name: str) -> Disturbance:
    """Parse one disturbance description, dispatching on its ``kind``."""
    kind = raw.get("kind") if isinstance(raw, Mapping) else None
    if kind not in DISTURBANCE_KINDS:
        raise ScenarioError(f"{field_name}.kind: must be one of {sorted(DISTURBANCE_KINDS)}, got {kind!r}")
    return DISTURBANCE_KINDS[kind].from_json(raw, field_name)

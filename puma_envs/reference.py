"""Joint-space reference trajectories: consistent q, qd, qdd at any time.

A reference is anything with ``sample(t) -> (q, qd, qdd)``. The env samples the
whole episode once at reset, so references are evaluated vectorized over time.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from puma_envs import numerics
from puma_envs.constants import JOINT_LOWER, JOINT_UPPER, N_JOINTS
from puma_envs.spec import (
    Bounds,
    ScenarioError,
    Uniform,
    Value,
    draw,
    draw_joints,
    joints_to_json,
    parse_joint_values,
    parse_value,
    require_keys,
    value_high,
    value_low,
    value_to_json,
)

PROFILES = ("trapezoid", "quintic")
"""Time-scaling profiles of :class:`PointToPoint`."""


@runtime_checkable
class Reference(Protocol):
    """A joint-space trajectory."""

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Evaluate the trajectory.

        Args:
            t: Times (s), shape (T,).

        Returns:
            (q, qd, qdd) in rad, rad/s, rad/s^2, each of shape (T, 6).
        """
        ...


def _trapezoid(tau: np.ndarray, blend: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normalized trapezoidal-velocity time scaling s(tau), tau in [0, 1].

    Each blend is the polynomial of degree <= 5 that leaves rest (s' = s'' = 0)
    and meets the constant-velocity line with zero acceleration, symmetric
    about its midpoint; that polynomial turns out quartic, s = V b (x^3 - x^4/2)
    with x = tau / b, so the velocity is a smoothstep and the acceleration is
    continuous. The cruise velocity is V = 1 / (1 - b).
    """
    v = 1.0 / (1.0 - blend)
    # Evaluate the acceleration blend on the mirrored time for the deceleration.
    mirrored = tau > 0.5
    x = np.where(mirrored, 1.0 - tau, tau)
    in_blend = x < blend
    xb = np.clip(x / blend, 0.0, 1.0)
    # Powers as products: numpy's power ufunc rounds differently by instruction set.
    xb2 = xb * xb
    xb3 = xb2 * xb
    s = np.where(in_blend, v * blend * (xb3 - 0.5 * (xb2 * xb2)), v * blend / 2.0 + v * (x - blend))
    sd = np.where(in_blend, v * (3.0 * xb2 - 2.0 * xb3), v)
    sdd = np.where(in_blend, (v / blend) * (6.0 * xb - 6.0 * xb2), 0.0)
    s = np.where(mirrored, 1.0 - s, s)
    sdd = np.where(mirrored, -sdd, sdd)
    return s, sd, sdd


def _quintic(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normalized rest-to-rest quintic s = 10 tau^3 - 15 tau^4 + 6 tau^5."""
    tau2 = tau * tau
    rest = (1.0 - tau) * (1.0 - tau)
    s = tau2 * tau * (10.0 - 15.0 * tau + 6.0 * tau2)
    sd = 30.0 * tau2 * rest
    sdd = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau)
    return s, sd, sdd


@dataclass(frozen=True)
class PointToPoint:
    """Synchronized rest-to-rest motion of all joints from ``start`` to ``target``.

    Attributes:
        start: Initial joint angles (rad), 6 entries.
        target: Final joint angles (rad), 6 entries.
        t_start: Time the motion begins (s).
        move_duration: Duration of the motion (s); the arm rests afterwards.
        blend_duration: Acceleration (and deceleration) time of the
            ``"trapezoid"`` profile (s), at most half the move; ignored by ``"quintic"``.
        profile: One of :data:`PROFILES`.
    """

    start: tuple[float, ...]
    target: tuple[float, ...]
    t_start: float
    move_duration: float
    blend_duration: float
    profile: str = "trapezoid"

    def __post_init__(self) -> None:
        if len(self.start) != N_JOINTS or len(self.target) != N_JOINTS:
            raise ValueError(f"start and target need {N_JOINTS} joint angles")
        if not all(np.isfinite(self.start)) or not all(np.isfinite(self.target)):
            raise ValueError("start and target must be finite")
        if self.profile not in PROFILES:
            raise ValueError(f"profile must be one of {PROFILES}, got {self.profile!r}")
        if not (np.isfinite(self.t_start) and self.t_start >= 0.0):
            raise ValueError(f"t_start must be >= 0 s, got {self.t_start}")
        if not (np.isfinite(self.move_duration) and self.move_duration > 0.0):
            raise ValueError(f"move_duration must be > 0 s, got {self.move_duration}")
        if self.profile == "trapezoid" and not (0.0 < self.blend_duration <= self.move_duration / 2):
            raise ValueError(
                f"blend_duration must be in (0, move_duration/2] = (0, {self.move_duration / 2}] s,"
                f" got {self.blend_duration}"
            )

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """See :meth:`Reference.sample`."""
        duration = self.move_duration
        tau = np.clip((np.asarray(t, dtype=float) - self.t_start) / duration, 0.0, 1.0)
        if self.profile == "trapezoid":
            s, sd, sdd = _trapezoid(tau, self.blend_duration / duration)
        else:
            s, sd, sdd = _quintic(tau)
        # Outside the motion the arm rests: zero velocity and acceleration.
        moving = ((tau > 0.0) & (tau < 1.0))[:, None]
        delta = np.asarray(self.target) - np.asarray(self.start)
        q = np.asarray(self.start) + s[:, None] * delta
        qd = np.where(moving, sd[:, None] * delta / duration, 0.0)
        qdd = np.where(moving, sdd[:, None] * delta / (duration * duration), 0.0)
        return q, qd, qdd


@dataclass(frozen=True)
class Waypoints:
    """A sequence of point-to-point moves; each segment starts where the last ended.

    Attributes:
        segments: The moves in time order (non-overlapping); before the first
            and after the last the arm rests.
    """

    segments: tuple[PointToPoint, ...]

    def __post_init__(self) -> None:
        if not self.segments:
            raise ValueError("Waypoints needs at least one segment")

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """See :meth:`Reference.sample`."""
        t = np.asarray(t, dtype=float)
        starts = np.array([s.t_start for s in self.segments])
        which = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(self.segments) - 1)
        q, qd, qdd = (np.empty((len(t), N_JOINTS)) for _ in range(3))
        for i, segment in enumerate(self.segments):
            mask = which == i
            if mask.any():
                q[mask], qd[mask], qdd[mask] = segment.sample(t[mask])
        return q, qd, qdd


def _smoothstep5(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """w = 10 tau^3 - 15 tau^4 + 6 tau^5 on [0, 1], held at 1 after (with d/dtau, d2/dtau2)."""
    inside = tau < 1.0
    tau = np.clip(tau, 0.0, 1.0)
    w, wd, wdd = _quintic(tau)
    return w, np.where(inside, wd, 0.0), np.where(inside, wdd, 0.0)


@dataclass(frozen=True)
class MultiSine:
    """Sum-of-sines excitation around an offset, faded in from rest.

    q(t) = offset + w(t) sum_i a_i sin(2 pi f_i t + phi_i) - w(t) sum_i a_i sin(phi_i),
    with w a quintic ramp from 0 to 1 over ``ramp_duration``; so the motion starts at
    rest at ``offset`` and |q - offset| <= 2 sum_i |a_i|.

    Attributes:
        offset: Centre of the motion (rad), 6 entries.
        amplitudes: a_i per frequency and joint (rad), shape (n_f, 6).
        frequencies: f_i (Hz), n_f entries.
        phases: phi_i per frequency and joint (rad), shape (n_f, 6).
        ramp_duration: Fade-in time (s), > 0.
    """

    offset: tuple[float, ...]
    amplitudes: tuple[tuple[float, ...], ...]
    frequencies: tuple[float, ...]
    phases: tuple[tuple[float, ...], ...]
    ramp_duration: float

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """See :meth:`Reference.sample`."""
        t = np.asarray(t, dtype=float)[:, None, None]
        a = np.asarray(self.amplitudes)[None]
        omega = 2.0 * np.pi * np.asarray(self.frequencies)[None, :, None]
        phase = omega * t + np.asarray(self.phases)[None]
        # math's sin and cos, and sums over the frequencies in a fixed order (puma_envs.numerics):
        # numpy's own sin, cos and axis sums round by instruction set.
        sine = numerics.sin(phase)
        s = numerics.total(np.moveaxis(a * (sine - numerics.sin(np.asarray(self.phases))[None]), 1, -1))
        sd = numerics.total(np.moveaxis(a * omega * numerics.cos(phase), 1, -1))
        sdd = numerics.total(np.moveaxis(-a * (omega * omega) * sine, 1, -1))
        w, wd, wdd = _smoothstep5(t[:, 0, 0] / self.ramp_duration)
        ramp = self.ramp_duration
        w, wd, wdd = w[:, None], wd[:, None] / ramp, wdd[:, None] / (ramp * ramp)
        q = np.asarray(self.offset) + w * s
        qd = wd * s + w * sd
        qdd = wdd * s + 2.0 * wd * sd + w * sdd
        return q, qd, qdd


# -- scenario descriptions of references ------------------------------------------------------
# Each spec is the JSON-serializable, possibly random description of a reference;
# ``draw`` realizes it with the env's RNG, consuming draws in field order.

_ANGLE = Bounds(-2.0 * np.pi, 2.0 * np.pi, "rad")
_TIME = Bounds(0.0, 600.0, "s")
_DURATION = Bounds(0.0, 600.0, "s", open_low=True)
_MOVE = Bounds(0.05, 600.0, "s")  # a floor keeps accelerations and segment counts sane
_BLEND = Bounds(0.0, 0.5, "", open_low=True)
_FRACTION = Bounds(0.0, 1.0, "", open_low=True)
_FREQUENCY = Bounds(0.0, 20.0, "Hz", open_low=True)


def _check_within_limits(field: str, centre: Sequence[Value], reach: Sequence[float]) -> None:
    """Raise unless centre +/- reach stays inside the joint limits for every joint and draw."""
    for j, (c, r) in enumerate(zip(centre, reach, strict=True)):
        low, high = value_low(c) - r, value_high(c) + r
        if low < JOINT_LOWER[j] - 1e-12 or high > JOINT_UPPER[j] + 1e-12:
            raise ScenarioError(
                f"{field}[{j}]: the reference can reach [{low:.4g}, {high:.4g}] rad, beyond joint {j + 1}'s"
                f" limits [{JOINT_LOWER[j]:.4g}, {JOINT_UPPER[j]:.4g}] rad"
            )


@dataclass(frozen=True)
class PointToPointSpec:
    """One synchronized move (``kind: point_to_point``); any field may be a range.

    Attributes:
        start: Start angles (rad), within the joint limits.
        target: Target angles (rad), within the joint limits.
        t_start: Start of the move (s).
        move_duration: Duration of the move (s).
        blend_fraction: Blend time as a fraction of the move, in (0, 0.5].
        profile: One of :data:`PROFILES`.
    """

    start: tuple[Value, ...]
    target: tuple[Value, ...]
    t_start: Value = 0.0
    move_duration: Value = 1.0
    blend_fraction: Value = 0.25
    profile: str = "trapezoid"
    kind: ClassVar[str] = "point_to_point"

    @classmethod
    def from_json(cls, raw: Any, field: str) -> PointToPointSpec:
        keys = {"start", "target", "t_start", "move_duration", "blend_fraction", "profile"}
        raw = require_keys(raw, field, {"kind", "target"}, keys - {"target"})
        profile = raw.get("profile", "trapezoid")
        if profile not in PROFILES:
            raise ScenarioError(f"{field}.profile: must be one of {PROFILES}, got {profile!r}")
        spec = cls(
            start=parse_joint_values(raw.get("start", 0.0), f"{field}.start", _ANGLE),
            target=parse_joint_values(raw["target"], f"{field}.target", _ANGLE),
            t_start=parse_value(raw.get("t_start", 0.0), f"{field}.t_start", _TIME),
            move_duration=parse_value(raw.get("move_duration", 1.0), f"{field}.move_duration", _MOVE),
            blend_fraction=parse_value(raw.get("blend_fraction", 0.25), f"{field}.blend_fraction", _BLEND),
            profile=profile,
        )
        _check_within_limits(f"{field}.start", spec.start, [0.0] * N_JOINTS)
        _check_within_limits(f"{field}.target", spec.target, [0.0] * N_JOINTS)
        return spec

    def to_json(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "start": joints_to_json(self.start),
            "target": joints_to_json(self.target),
            "t_start": value_to_json(self.t_start),
            "move_duration": value_to_json(self.move_duration),
            "blend_fraction": value_to_json(self.blend_fraction),
            "profile": self.profile,
        }

    def draw(self, rng: np.random.Generator, duration: float) -> PointToPoint:
        """Realize the move (``duration`` is the episode's; unused here)."""
        start, target = draw_joints(self.start, rng), draw_joints(self.target, rng)
        t_start, move = draw(self.t_start, rng), draw(self.move_duration, rng)
        blend = draw(self.blend_fraction, rng) * move
        return PointToPoint(tuple(start), tuple(target), t_start, move, blend, self.profile)


_DEFAULT_MOVE = Uniform(0.5, 2.0)
_DEFAULT_DWELL = Uniform(0.0, 0.5)


@dataclass(frozen=True)
class RandomPointToPointSpec:
    """Random moves between targets within the joint limits (``kind: random_point_to_point``).

    Moves follow each other until the episode ends: each goes to a target drawn
    uniformly from [f lower_j, f upper_j] with f = ``target_fraction`` (each
    limit scaled towards the zero pose, which lies inside every joint's range),
    takes ``move_duration`` and then rests for ``dwell``.

    Attributes:
        start: Start angles (rad).
        target_fraction: Fraction of each joint limit, measured from the zero pose, the targets stay within, (0, 1].
        move_duration: Duration of each move (s), drawn per move.
        dwell: Rest after each move (s), drawn per move.
        blend_fraction: Blend time as a fraction of each move, in (0, 0.5].
        profile: One of :data:`PROFILES`.
    """

    start: tuple[Value, ...] = (0.0,) * N_JOINTS
    target_fraction: float = 0.8
    move_duration: Value = _DEFAULT_MOVE
    dwell: Value = _DEFAULT_DWELL
    blend_fraction: Value = 0.25
    profile: str = "trapezoid"
    kind: ClassVar[str] = "random_point_to_point"

    @classmethod
    def from_json(cls, raw: Any, field: str) -> RandomPointToPointSpec:
        keys = {"start", "target_fraction", "move_duration", "dwell", "blend_fraction", "profile"}
        raw = require_keys(raw, field, {"kind"}, keys)
        profile = raw.get("profile", "trapezoid")
        if profile not in PROFILES:
            raise ScenarioError(f"{field}.profile: must be one of {PROFILES}, got {profile!r}")
        fraction = parse_value(raw.get("target_fraction", 0.8), f"{field}.target_fraction", _FRACTION)
        if isinstance(fraction, Uniform):
            raise ScenarioError(f"{field}.target_fraction: must be a number, not a range")
        spec = cls(
            start=parse_joint_values(raw.get("start", 0.0), f"{field}.start", _ANGLE),
            target_fraction=fraction,
            move_duration=parse_value(
                raw.get("move_duration", _DEFAULT_MOVE.to_json()), f"{field}.move_duration", _MOVE
            ),
            dwell=parse_value(raw.get("dwell", _DEFAULT_DWELL.to_json()), f"{field}.dwell", _TIME),
            blend_fraction=parse_value(raw.get("blend_fraction", 0.25), f"{field}.blend_fraction", _BLEND),
            profile=profile,
        )
        _check_within_limits(f"{field}.start", spec.start, [0.0] * N_JOINTS)
        return spec

    def to_json(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "start": joints_to_json(self.start),
            "target_fraction": self.target_fraction,
            "move_duration": value_to_json(self.move_duration),
            "dwell": value_to_json(self.dwell),
            "blend_fraction": value_to_json(self.blend_fraction),
            "profile": self.profile,
        }

    def draw(self, rng: np.random.Generator, duration: float) -> Waypoints:
        """Realize enough moves to cover ``duration`` seconds."""
        low = self.target_fraction * np.asarray(JOINT_LOWER)
        high = self.target_fraction * np.asarray(JOINT_UPPER)
        here, t, segments = draw_joints(self.start, rng), 0.0, []
        while t < duration:
            target = rng.uniform(low, high)
            move = draw(self.move_duration, rng)
            blend = draw(self.blend_fraction, rng) * move
            segments.append(PointToPoint(tuple(here), tuple(target), t, move, blend, self.profile))
            t += move + draw(self.dwell, rng)
            here = target
        return Waypoints(tuple(segments))


@dataclass(frozen=True)
class MultiSineSpec:
    """Sum-of-sines excitation (``kind: multisine``); phases are drawn uniformly in [0, 2 pi).

    Attributes:
        offset: Centre of the motion (rad).
        amplitude: Amplitude per joint and frequency (rad); the motion stays
            within offset +/- 2 n_f amplitude, which must fit the joint limits.
        frequencies: Frequencies (Hz), each in (0, 20].
        ramp_duration: Fade-in time (s).
    """

    offset: tuple[Value, ...] = (0.0,) * N_JOINTS
    amplitude: tuple[Value, ...] = (0.1,) * N_JOINTS
    frequencies: tuple[Value, ...] = (0.2, 0.5, 1.1)
    ramp_duration: Value = 0.5
    kind: ClassVar[str] = "multisine"

    @classmethod
    def from_json(cls, raw: Any, field: str) -> MultiSineSpec:
        raw = require_keys(raw, field, {"kind"}, {"offset", "amplitude", "frequencies", "ramp_duration"})
        freqs = raw.get("frequencies", list(cls.frequencies))
        if not isinstance(freqs, Sequence) or isinstance(freqs, str) or not 1 <= len(freqs) <= 16:
            raise ScenarioError(f"{field}.frequencies: expected a list of 1 to 16 frequencies, got {freqs!r}")
        spec = cls(
            offset=parse_joint_values(raw.get("offset", 0.0), f"{field}.offset", _ANGLE),
            amplitude=parse_joint_values(raw.get("amplitude", 0.1), f"{field}.amplitude", Bounds(0.0, np.pi, "rad")),
            frequencies=tuple(parse_value(f, f"{field}.frequencies[{i}]", _FREQUENCY) for i, f in enumerate(freqs)),
            ramp_duration=parse_value(raw.get("ramp_duration", 0.5), f"{field}.ramp_duration", _DURATION),
        )
        reach = [2.0 * len(spec.frequencies) * value_high(a) for a in spec.amplitude]
        _check_within_limits(f"{field}.offset", spec.offset, reach)
        return spec

    def to_json(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "offset": joints_to_json(self.offset),
            "amplitude": joints_to_json(self.amplitude),
            "frequencies": [value_to_json(f) for f in self.frequencies],
            "ramp_duration": value_to_json(self.ramp_duration),
        }

    def draw(self, rng: np.random.Generator, duration: float) -> MultiSine:
        """Realize the excitation: offsets, amplitudes, frequencies, ramp, then phases."""
        offset, amplitude = draw_joints(self.offset, rng), draw_joints(self.amplitude, rng)
        freqs = tuple(draw(f, rng) for f in self.frequencies)
        ramp = draw(self.ramp_duration, rng)
        phases = rng.uniform(0.0, 2.0 * np.pi, (len(freqs), N_JOINTS))
        amps = np.tile(amplitude, (len(freqs), 1))
        return MultiSine(
            offset=tuple(offset),
            amplitudes=tuple(map(tuple, amps.tolist())),
            frequencies=freqs,
            phases=tuple(map(tuple, phases.tolist())),
            ramp_duration=ramp,
        )


ReferenceSpec = PointToPointSpec | RandomPointToPointSpec | MultiSineSpec
REFERENCE_KINDS: dict[str, Any] = {c.kind: c for c in (PointToPointSpec, RandomPointToPointSpec, MultiSineSpec)}
"""Reference spec classes by their JSON ``kind``."""


def reference_from_json(raw: Any, field: str = "reference") -> ReferenceSpec:
    """Parse a reference description, dispatching on its ``kind``."""
    kind = raw.get("kind") if isinstance(raw, Mapping) else None
    if kind not in REFERENCE_KINDS:
        raise ScenarioError(f"{field}.kind: must be one of {sorted(REFERENCE_KINDS)}, got {kind!r}")
    return REFERENCE_KINDS[kind].from_json(raw, field)

"""The value language of scenario files: numbers, ranges and per-joint lists.

A scenario field holds either a number or ``{"uniform": [low, high]}`` (drawn
once per episode from the env's RNG). Per-joint fields take one such value
(applied to every joint) or a list of six. Every field has an allowed interval;
a value outside it raises :class:`ScenarioError`, which names the field path
(e.g. ``disturbances[1].amplitude[3]``), the allowed interval and the unit.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from puma_envs.constants import N_JOINTS


class ScenarioError(ValueError):
    """A scenario description is malformed or out of range."""


@dataclass(frozen=True)
class Uniform:
    """A value drawn uniformly from [low, high] once per episode."""

    low: float
    high: float

    def to_json(self) -> dict[str, list[float]]:
        """The ``{"uniform": [low, high]}`` form."""
        return {"uniform": [self.low, self.high]}


Value = float | Uniform
"""A number or a :class:`Uniform` range."""


@dataclass(frozen=True)
class Bounds:
    """The allowed interval of a field, with its unit for messages."""

    low: float
    high: float
    unit: str
    open_low: bool = False

    def contains(self, x: float) -> bool:
        above = x > self.low if self.open_low else x >= self.low
        return math.isfinite(x) and above and x <= self.high

    def describe(self) -> str:
        left = "(" if self.open_low else "["
        unit = f" {self.unit}" if self.unit else ""
        return f"{left}{self.low:g}, {self.high:g}]{unit}"


def _number(raw: Any, field: str) -> float:
    if isinstance(raw, bool) or not isinstance(raw, (int, float)):
        raise ScenarioError(f"{field}: expected a number, got {raw!r}")
    return float(raw)


def parse_value(raw: Any, field: str, bounds: Bounds) -> Value:
    """Parse and check a number or ``{"uniform": [low, high]}``.

    Raises:
        ScenarioError: Naming ``field`` and ``bounds`` if the value is malformed
            or outside them.
    """
    if isinstance(raw, Uniform):
        raw = raw.to_json()
    if isinstance(raw, Mapping):
        if set(raw) != {"uniform"}:
            raise ScenarioError(f"{field}: a range must be {{'uniform': [low, high]}}, got {dict(raw)!r}")
        pair = raw["uniform"]
        if not isinstance(pair, Sequence) or isinstance(pair, str) or len(pair) != 2:
            raise ScenarioError(f"{field}: 'uniform' needs [low, high], got {pair!r}")
        low, high = _number(pair[0], field), _number(pair[1], field)
        if not (bounds.contains(low) and bounds.contains(high) and low <= high):
            raise ScenarioError(
                f"{field}: range [{low:g}, {high:g}] must satisfy low <= high within {bounds.describe()}"
            )
        return Uniform(low, high)
    x = _number(raw, field)
    if not bounds.contains(x):
        raise ScenarioError(f"{field}: {x:g} is outside the allowed range {bounds.describe()}")
    return x


def parse_joint_values(raw: Any, field: str, bounds: Bounds) -> tuple[Value, ...]:
    """Parse one value for every joint, or a list of six values."""
    if isinstance(raw, Sequence) and not isinstance(raw, str):
        if len(raw) != N_JOINTS:
            raise ScenarioError(f"{field}: expected one value or a list of {N_JOINTS}, got {len(raw)} values")
        return tuple(parse_value(v, f"{field}[{j}]", bounds) for j, v in enumerate(raw))
    value = parse_value(raw, field, bounds)
    return (value,) * N_JOINTS


def parse_optional(raw: Any, field: str, bounds: Bounds) -> Value | None:
    """``None`` (meaning "not set", e.g. "until the end") or a value."""
    return None if raw is None else parse_value(raw, field, bounds)


def value_to_json(value: Value | None) -> Any:
    """The JSON form of a value."""
    return value.to_json() if isinstance(value, Uniform) else value


def joints_to_json(values: Sequence[Value]) -> Any:
    """The JSON form of per-joint values (one value when all six are equal)."""
    first = values[0]
    if all(v == first for v in values):
        return value_to_json(first)
    return [value_to_json(v) for v in values]


def value_high(value: Value) -> float:
    """The largest value a field can take."""
    return value.high if isinstance(value, Uniform) else value


def value_low(value: Value) -> float:
    """The smallest value a field can take."""
    return value.low if isinstance(value, Uniform) else value


def draw(value: Value, rng: np.random.Generator) -> float:
    """Realize a value: numbers stay, ranges consume one uniform draw."""
    if isinstance(value, Uniform):
        return float(rng.uniform(value.low, value.high))
    return float(value)


def draw_joints(values: Sequence[Value], rng: np.random.Generator) -> np.ndarray:
    """Realize per-joint values, joint 1 first."""
    return np.array([draw(v, rng) for v in values])


def require_keys(raw: Any, field: str, required: set[str], optional: set[str]) -> Mapping[str, Any]:
    """Check that ``raw`` is an object with the required keys and no unknown ones."""
    if not isinstance(raw, Mapping):
        raise ScenarioError(f"{field}: expected an object, got {type(raw).__name__}")
    missing = required - set(raw)
    if missing:
        raise ScenarioError(f"{field}: missing {sorted(missing)}")
    unknown = set(raw) - required - optional
    if unknown:
        raise ScenarioError(f"{field}: unknown keys {sorted(unknown)}; allowed: {sorted(required | optional)}")
    return raw


def per_joint_array(value: Any, message: str) -> np.ndarray:
    """One number or one per joint, as a float array of shape (6,); anything else raises ValueError(message).

    Booleans and strings are refused (numpy would turn them into numbers). The
    caller checks the range it allows.
    """
    if isinstance(value, (bool, str, bytes)) or (
        isinstance(value, Sequence) and any(isinstance(v, (bool, str, bytes)) for v in value)
    ):
        raise ValueError(message)
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(message) from exc
    if arr.ndim == 0:
        arr = np.full(N_JOINTS, float(arr))
    if arr.shape != (N_JOINTS,) or not np.all(np.isfinite(arr)):
        raise ValueError(message)
    return arr

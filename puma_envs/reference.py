"""Joint-space reference trajectories: consistent q, qd, qdd at any time.

A reference is anything with ``sample(t) -> (q, qd, qdd)``. The env samples the
whole episode once at reset, so references are evaluated vectorized over time.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from puma_envs.constants import N_JOINTS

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
    s = np.where(in_blend, v * blend * (xb**3 - 0.5 * xb**4), v * blend / 2.0 + v * (x - blend))
    sd = np.where(in_blend, v * (3.0 * xb**2 - 2.0 * xb**3), v)
    sdd = np.where(in_blend, (v / blend) * (6.0 * xb - 6.0 * xb**2), 0.0)
    s = np.where(mirrored, 1.0 - s, s)
    sdd = np.where(mirrored, -sdd, sdd)
    return s, sd, sdd


def _quintic(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normalized rest-to-rest quintic s = 10 tau^3 - 15 tau^4 + 6 tau^5."""
    s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
    sd = 30.0 * tau**2 * (1.0 - tau) ** 2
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
        qdd = np.where(moving, sdd[:, None] * delta / duration**2, 0.0)
        return q, qd, qdd

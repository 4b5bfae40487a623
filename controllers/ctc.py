"""Computed torque control: the outer-loop laws of the paper's eq. 18 and the textbook.

Both return the outer-loop acceleration u (rad/s^2); the linearizer
tau = A_hat(q) u + H_hat(q, qd) is the env's (outer-loop mode) or the policy
adapter's (torque mode).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from puma_envs.constants import N_JOINTS
from puma_envs.model import ArmParameters, RigidBodyModel
from puma_envs.spec import per_joint_array

PAPER_KP: tuple[float, ...] = (18000.0, 10000.0, 8900.0, 6200.0, 10500.0, 5500.0)
"""Position gains of [VM05] Table 4 (1/s^2)."""

PAPER_KV: tuple[float, ...] = (19.0, 16.0, 16.0, 14.0, 18.0, 16.0)
"""Velocity gains of [VM05] Table 4 (1/s). With PAPER_KP they give a damping
ratio of only ~0.07-0.11 per joint: the paper's CTC rings after a disturbance."""

TEXTBOOK_OMEGA = 60.0
"""Natural frequency of the textbook CTC's critically damped error dynamics (rad/s);
our choice, ~6 % of the 1 kHz sampling rate."""

MAX_OMEGA_PERIOD = 0.6
"""Largest omega T of a computed-torque loop sampled every T: ``ctc``'s 60 rad/s at a 10 ms
policy period. A law run at a longer period has its bandwidth cut to this over T, so the
sampled loop keeps the margin measured at 10 ms (at 1-10 ms no registered gain changes but
``dob-ctc``'s and ``adaptive-ctc``'s faster joints)."""


def sampled_omega(omega: float | Sequence[float], period: float, limit: float = MAX_OMEGA_PERIOD) -> tuple[float, ...]:
    """Per-joint bandwidth (rad/s) for a loop sampled every ``period`` s: min(omega, limit / period)."""
    w = np.broadcast_to(np.asarray(omega, dtype=float), (N_JOINTS,))
    return tuple(np.minimum(w, limit / period).tolist())


@dataclass(frozen=True)
class ComputedTorqueGains:
    """Gains of w = [qdd_ref] + Kv ([qd_ref] - qd) + Kp (q_ref - q).

    Attributes:
        kp: Position gains per joint (1/s^2).
        kv: Velocity gains per joint (1/s).
        feedforward: Include qdd_ref and qd_ref (textbook). Without it the law is
            the paper's eq. 18, w = Kp (q_ref - q) - Kv qd.
    """

    kp: tuple[float, ...]
    kv: tuple[float, ...]
    feedforward: bool

    def __post_init__(self) -> None:
        for name, gains in (("kp", self.kp), ("kv", self.kv)):
            if len(gains) != N_JOINTS or not all(np.isfinite(gains)) or any(g < 0 for g in gains):
                raise ValueError(f"{name} needs {N_JOINTS} finite non-negative gains, got {gains}")

    @classmethod
    def paper(cls) -> ComputedTorqueGains:
        """[VM05] eq. 18 with Table 4 gains, no feedforward (``ctc-paper``)."""
        return cls(PAPER_KP, PAPER_KV, feedforward=False)

    @classmethod
    def critically_damped(cls, omega: float | Sequence[float] = TEXTBOOK_OMEGA) -> ComputedTorqueGains:
        """Textbook CTC with feedforward and Kp = omega^2, Kv = 2 omega (``ctc``)."""
        w = np.broadcast_to(np.asarray(omega, dtype=float), (N_JOINTS,))
        if not np.all(np.isfinite(w)) or np.any(w <= 0):
            raise ValueError(f"omega must be positive and finite, got {omega}")
        return cls(tuple((w**2).tolist()), tuple((2.0 * w).tolist()), feedforward=True)

    def damping_ratio(self) -> np.ndarray:
        """zeta = Kv / (2 sqrt(Kp)) per joint, for the exactly linearized arm."""
        return np.asarray(self.kv) / (2.0 * np.sqrt(np.asarray(self.kp)))

    def natural_frequency(self) -> np.ndarray:
        """omega_n = sqrt(Kp) per joint (rad/s)."""
        return np.sqrt(np.asarray(self.kp))


class ComputedTorqueLaw:
    """Stateless outer-loop law; see :class:`ComputedTorqueGains`."""

    USES_APPLIED = False
    """No internal model: :meth:`applied` does nothing, so callers may skip computing it."""

    def __init__(self, gains: ComputedTorqueGains) -> None:
        self.gains = gains
        self._kp = np.asarray(gains.kp)
        self._kv = np.asarray(gains.kv)

    def reset(self, parts: dict[str, np.ndarray]) -> None:
        """Nothing to reset: the law has no memory."""

    def applied(self, u: np.ndarray) -> None:
        """Nothing to drive: the law has no internal model."""

    def acceleration(self, parts: dict[str, np.ndarray]) -> np.ndarray:
        """Outer-loop acceleration u (rad/s^2), shape (6,), from decoded observation parts."""
        q, qd, q_ref = parts["q"], parts["qd"], parts["q_ref"]
        if self.gains.feedforward:
            return parts["qdd_ref"] + self._kv * (parts["qd_ref"] - qd) + self._kp * (q_ref - q)
        return self._kp * (q_ref - q) - self._kv * qd


def positive_per_joint(name: str, values: float | Sequence[float], upper: float = np.inf) -> tuple[float, ...]:
    """A gain given as one value or one per joint, each in (0, upper], as 6 floats.

    Raises:
        ValueError: Naming ``name`` and the allowed range, if the value is not allowed.
    """
    message = f"{name} needs one or {N_JOINTS} finite values in (0, {upper:g}], got {values!r}"
    array = per_joint_array(values, message)
    if not np.all((array > 0.0) & (array <= upper)):
        raise ValueError(message)
    return tuple(array.tolist())


def non_negative_number(name: str, value: Any) -> float:
    """A finite number >= 0 (not a bool), as a float.

    Raises:
        ValueError: Naming ``name``, if the value is not allowed.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (np.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return float(value)


PUMA_RATED_PAYLOAD = 2.5
"""The PUMA 560's rated payload (kg), as commonly quoted for the arm; a design value for
:func:`loop_inertia`, not a measurement (sources quote 2.5 kg; treat it as approximate)."""

LOOP_DESIGN_POSE: tuple[float, ...] = (0.0, 0.5, -0.5, 0.5, 0.5, 0.5)
"""Pose (rad) at which :func:`loop_inertia` compares the arm with and without its
rated payload: wrist bent, so the payload loads joints 4 and 5 as in use."""


LOOP_RATIO_THRESHOLD = 2.0
"""A joint whose inertia the design payload at least doubles gets :func:`loop_inertia`;
one that stays within 2x of its model is left to the feedback and the observer."""


def loop_inertia(
    nominal: ArmParameters, payload: float = PUMA_RATED_PAYLOAD, pose: Sequence[float] = LOOP_DESIGN_POSE
) -> np.ndarray:
    """Extra joint inertia (kg m^2), shape (6,), that centres a model-based loop on the payload range.

    A loop built on the bare model sees a plant up to M_loaded / M_bare heavier
    (70x on the paper arm's joint 5 with 5 kg). Designing the loop for
    sqrt(M_bare M_loaded) per joint instead, the geometric mean of the bare arm
    and the arm with ``payload`` at the tool, splits that ratio evenly between
    a lighter and a heavier plant. The returned value is that mean minus the
    bare inertia, on the joints the payload makes at least
    :data:`LOOP_RATIO_THRESHOLD` times heavier; elsewhere (joints 1 and 2, and
    joint 6, which the payload on its axis does not load) it is 0 and the
    loop keeps the model as it is.

    Args:
        nominal: The controller's model.
        payload: Design payload (kg) at the default tool offset, >= 0.
        pose: Joint angles (rad) of the comparison, 6 values.
    """
    non_negative_number("design payload (kg)", payload)
    q = np.asarray(pose, dtype=float)
    bare = np.diag(RigidBodyModel(nominal).mass_matrix(q))
    loaded = np.diag(RigidBodyModel(nominal.with_payload(payload)).mass_matrix(q))
    return np.where(loaded >= LOOP_RATIO_THRESHOLD * bare, np.sqrt(bare * loaded) - bare, 0.0)

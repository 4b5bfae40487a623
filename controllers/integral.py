"""``ictc``: computed torque with integral action, designed for the policy period over the inertia range.

Why ``ctc`` is not enough at 10 ms. Through the nominal linearizer the
outer-loop command u reaches joint j as q''_j = g_j u_j + w_j, with the loop
gain g_j = A_hat_jj / M_jj and w_j what the model misses (an unmodelled
payload's gravity, friction, torque disturbances). ``ctc`` has no integral
action, so a constant w_j leaves a steady error w_j / (g_j K_P); and a payload
lowers g_j on the light wrist by up to about 40x (the train scenario's 3 kg on
joint 5), so that error is large exactly where the payload sits.

Why the textbook PID fails. The triple-pole design K_P = 3 w^2, K_D = 3 w,
K_I = w^3 gives the loop s^3 + g K_D s^2 + g K_P s + g K_I, which Routh's
criterion makes stable only for g K_D K_P > K_I, that is g > 1/9: on a
heavily loaded wrist it is unstable at any w (measured: 4 of 6 robustness pairs
diverged at w = 50 rad/s). The integral gain must respect the lightest loop
gain, K_I < g_min K_P K_D, while the stiffest loop (g_max, the lightest arm)
bounds K_P and K_D through the sampling.

The design, per joint, on the sampled loop. With the error e = q - q_ref, its
rate and the integral z (z_{k+1} = z_k + T e_k), the law
u_k = qdd_ref - (K_P e_k + K_D e'_k + K_I z_k), held for the policy period T,
gives the closed loop x_{k+1} = F(g) x_k, x = (z, e, e'), on a double
integrator with zero-order hold (:func:`closed_loop_coefficients`). The gains
are picked from a grid (K_P = w^2, K_D = 2 zeta w, K_I = kappa w^3) as the
candidate with the smallest worst-case integrated absolute error after a unit
step of w (IAE, the payload's sag), over loop gains g spread from g_min to
g_max, among those whose every closed-loop root lies within exp(-r T) for every
g of that spread (Jury's test, r = :data:`MIN_DECAY_RATE`). g_min and g_max
come from the nominal model at :data:`~controllers.ctc.LOOP_DESIGN_POSE`: the
design range is the train scenario's (payload up to :data:`DESIGN_PAYLOAD`,
link inertia x :data:`DESIGN_INERTIA`), the information a learner trained there
gets. The search is elementwise IEEE arithmetic on a fixed grid, so every CPU
picks the same gains.

What was tried first. ``ctc``'s sampling margin (K_P g_max T^2 <= 0.36) on top
of the stability test gave a robustness median of 0.12 rad at 10 ms on 8 pairs
(``ctc@10ms``: 0.15); dropping it, with stability over the whole range as the
only constraint, 0.016. The stiff gains that follow wind up while a joint
saturates (1 of 20 generalization pairs diverged at 1 and at 5 ms), hence the
conditional integration of :class:`IntegralComputedTorqueLaw`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from controllers.ctc import LOOP_DESIGN_POSE
from puma_envs.constants import N_JOINTS
from puma_envs.model import ArmParameters, RigidBodyModel

DESIGN_PAYLOAD = 3.0
"""Heaviest payload (kg, at the default tool offset) the design covers: the train scenario's."""

DESIGN_INERTIA = (0.8, 1.2)
"""Link mass and inertia scales the design covers: the train scenario's +/-20 %."""

OMEGAS: tuple[float, ...] = (
    1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 12.0, 15.0, 18.0, 22.0, 27.0, 33.0,
    40.0, 48.0, 58.0, 70.0, 85.0, 100.0, 120.0, 150.0, 180.0, 220.0, 270.0, 330.0, 400.0,
)  # fmt: skip
"""Candidate bandwidths w (rad/s): K_P = w^2."""

ZETAS: tuple[float, ...] = (0.5, 0.7, 1.0, 1.4, 2.0, 2.8, 4.0, 5.6)
"""Candidate damping ratios: K_D = 2 zeta w."""

KAPPAS: tuple[float, ...] = (0.0, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.35, 0.5, 0.7, 1.0)
"""Candidate integral weights: K_I = kappa w^3."""

LOOP_GAINS = 12
"""Loop gains g on whose step responses the candidates are ranked, spread geometrically from g_min to g_max."""

STABILITY_GAINS = 64
"""Loop gains g, spread the same way, on which a candidate must be stable (a denser check than the ranking's)."""

MIN_DECAY_RATE = 0.2
"""Slowest decay (1/s) any closed-loop mode may have at any g of the range: roots within exp(-rate T).

Without it the least-IAE gains leave the heaviest plant a mode of 14 s at 10 ms; with it every mode
decays within 5 s. Measured on the 20 robustness pairs at 10 ms: median 0.019 rad without, 0.025 with
(``ctc@10ms``: 0.18), the same generalization median; the margin is kept for the plants past the range."""

HORIZON = 2.0
"""Length (s) of the simulated step response whose IAE ranks the candidates."""


@dataclass(frozen=True)
class IntegralGains:
    """Gains of u = qdd_ref - (K_P e + K_D e' + K_I z) per joint, and the loop-gain range they were made for.

    Attributes:
        kp: Position gains (1/s^2). kd: rate gains (1/s). ki: integral gains (1/s^3).
        g_min, g_max: The loop gains A_hat_jj / M_jj the design covers, per joint.
        period: The sample time (s) they were designed for.
    """

    kp: tuple[float, ...]
    kd: tuple[float, ...]
    ki: tuple[float, ...]
    g_min: tuple[float, ...]
    g_max: tuple[float, ...]
    period: float


def loop_gain_range(nominal: ArmParameters) -> tuple[np.ndarray, np.ndarray]:
    """(g_min, g_max) per joint: A_hat_jj / M_jj for the heaviest and the lightest plant of the design range.

    Args:
        nominal: The controller's model.
    """
    q = np.asarray(LOOP_DESIGN_POSE, dtype=float)
    bare = np.diag(RigidBodyModel(nominal).mass_matrix(q))
    payload = np.diag(RigidBodyModel(nominal.with_payload(DESIGN_PAYLOAD)).mass_matrix(q)) - bare
    low, high = DESIGN_INERTIA
    return bare / (high * bare + payload), np.full(N_JOINTS, 1.0 / low)


def closed_loop_coefficients(
    kp: np.ndarray, kd: np.ndarray, ki: np.ndarray, g: np.ndarray, period: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(c2, c1, c0) of det(zI - F(g)) = z^3 + c2 z^2 + c1 z + c0, elementwise over the arrays.

    F is the sampled loop of (z, e, e'): z' = z + T e,
    e' = -a K_I z + (1 - a K_P) e + (T - a K_D) e', e'' = -b K_I z - b K_P e + (1 - b K_D) e',
    with a = g T^2 / 2 and b = g T.
    """
    t = period
    a, b = 0.5 * g * t * t, g * t
    f11, f12, f10 = 1.0 - a * kp, t - a * kd, -a * ki
    f22, f21, f20 = 1.0 - b * kd, -b * kp, -b * ki
    trace = 1.0 + f11 + f22
    minor_e = f11 * f22 - f12 * f21
    minors = (f11 - t * f10) + f22 + minor_e
    det = minor_e - t * (f10 * f22 - f12 * f20)
    return -trace, minors, -det


def jury_stable(c2: np.ndarray, c1: np.ndarray, c0: np.ndarray, radius: float = 1.0) -> np.ndarray:
    """Whether z^3 + c2 z^2 + c1 z + c0 has every root strictly inside the circle of ``radius`` (Jury's test).

    The roots of p(z) lie within r when those of p(r z) / r^3 lie within 1.
    """
    c2, c1, c0 = c2 / radius, c1 / (radius * radius), c0 / (radius * radius * radius)
    at_one = 1.0 + c2 + c1 + c0
    at_minus_one = 1.0 - c2 + c1 - c0
    return (at_one > 0.0) & (at_minus_one > 0.0) & (np.abs(c0) < 1.0) & (np.abs(c0 * c0 - 1.0) > np.abs(c0 * c2 - c1))


def step_iae(kp: np.ndarray, kd: np.ndarray, ki: np.ndarray, g: np.ndarray, period: float) -> np.ndarray:
    """Integrated |e| (rad s) over :data:`HORIZON` after a unit step of the missed acceleration w, elementwise."""
    t = period
    z, e, de = np.zeros_like(g), np.zeros_like(g), np.zeros_like(g)
    iae = np.zeros_like(g)
    for _ in range(round(HORIZON / t)):
        accel = 1.0 - g * (kp * e + kd * de + ki * z)
        z, e, de = z + t * e, e + t * de + 0.5 * t * t * accel, de + t * accel
        iae = iae + t * np.abs(e)
    return iae


def _spread(low: float, high: float, count: int) -> list[float]:
    # math.pow element by element (the C library's): the same grid on every CPU.
    return [low * math.pow(high / low, i / (count - 1)) for i in range(count)]


def design_joint(g_min: float, g_max: float, period: float) -> tuple[float, float, float]:
    """(K_P, K_D, K_I) of one joint: the least worst-case step IAE, stable over [g_min, g_max] (module docstring).

    Raises:
        ValueError: If no candidate is stable over the range (not the case for any registered arm).
    """
    grid = np.array([(w * w, 2.0 * z * w, k * w * w * w) for w in OMEGAS for z in ZETAS for k in KAPPAS])
    kp, kd, ki = grid[:, 0:1], grid[:, 1:2], grid[:, 2:3]
    g = np.array([_spread(g_min, g_max, LOOP_GAINS)])
    dense = np.array([_spread(g_min, g_max, STABILITY_GAINS)])
    radius = math.exp(-MIN_DECAY_RATE * period)
    stable = jury_stable(*closed_loop_coefficients(kp, kd, ki, dense, period), radius=radius).all(axis=1)
    allowed = np.flatnonzero(stable)
    if allowed.size == 0:
        raise ValueError(f"no integral gains are stable for loop gains {g_min:.3g}-{g_max:.3g} at {period} s")
    worst = step_iae(kp[allowed], kd[allowed], ki[allowed], g, period).max(axis=1)
    best = allowed[int(np.argmin(worst))]
    return float(kp[best, 0]), float(kd[best, 0]), float(ki[best, 0])


@functools.lru_cache(maxsize=16)
def design(nominal: ArmParameters, period: float) -> IntegralGains:
    """Each joint's :func:`design_joint` for a nominal model and a sample time (s); cached per (model, period)."""
    g_min, g_max = loop_gain_range(nominal)
    gains = [design_joint(float(lo), float(hi), period) for lo, hi in zip(g_min, g_max, strict=True)]
    kp, kd, ki = (tuple(column) for column in zip(*gains, strict=True))
    return IntegralGains(kp, kd, ki, tuple(g_min.tolist()), tuple(g_max.tolist()), period)


SATURATION_TOLERANCE = 1e-9
"""Relative difference between commanded and deliverable acceleration above which a joint counts as saturated."""


class IntegralComputedTorqueLaw:
    """The outer-loop law u = qdd_ref - (K_P e + K_D e' + K_I z), z the sampled integral of e; one per episode.

    Anti-windup by conditional integration: a joint whose command the actuators cannot deliver
    (``achievable``, the env's clip and torque saturation replayed on the nominal model) does not
    integrate that sample. Without it the stiff gains this design picks wind up while a joint
    saturates and the arm diverges (measured: 1 of 20 generalization pairs at 1 and at 5 ms).
    """

    USES_APPLIED = False
    """Its only memory is the error integral, and it computes what is deliverable itself."""

    def __init__(
        self, gains: IntegralGains, achievable: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray] | None = None
    ) -> None:
        self.gains = gains
        self._kp, self._kd, self._ki = (np.asarray(v) for v in (gains.kp, gains.kd, gains.ki))
        self._achievable = achievable
        self._z = np.zeros(N_JOINTS)

    def reset(self, parts: dict[str, np.ndarray]) -> None:
        """Start a new episode: the integral is 0."""
        self._z = np.zeros(N_JOINTS)

    def applied(self, u: np.ndarray) -> None:
        """Nothing to drive: the law has no internal model."""

    def acceleration(self, parts: dict[str, np.ndarray]) -> np.ndarray:
        """Outer-loop acceleration u (rad/s^2), shape (6,), then the integral one sample on."""
        e = parts["q"] - parts["q_ref"]
        de = parts["qd"] - parts["qd_ref"]
        u = parts["qdd_ref"] - (self._kp * e + self._kd * de + self._ki * self._z)
        step = self.gains.period * e
        if self._achievable is not None:
            delivered = self._achievable(parts["q"], parts["qd"], u)
            if delivered is not u:  # the same object when nothing limits it
                limited = np.abs(delivered - u) > SATURATION_TOLERANCE * (1.0 + np.abs(u))
                step = np.where(limited, 0.0, step)
        self._z = self._z + step
        return u

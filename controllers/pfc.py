"""Predictive functional control (Richalet), one SISO controller per joint, as in [VM05].

The plant PFC sees is the linearized arm with a stabilizing inner loop,
u = v - a0 y - a1 y' (u the outer-loop acceleration, v the PFC output), so each
joint behaves like the internal model y'' = v - a1 y' - a0 y (a0 = 2, a1 = 7 in
the paper), discretized with a zero-order hold at Ts.

Design (offline, :func:`design_pfc`): base functions u_Bk(i) = i^(k-1), k = 1..nB;
their forced responses Y_jk = y_Bk(h_j) at the coincidence points h_j; the
reference trajectory c(n+i) - y_R(n+i) = alpha^i (c(n) - y_P(n)) with
alpha = exp(-3 Ts / CLTR) (95 % settling in CLTR); minimizing
sum_j (y_hat(n+h_j) - y_R(n+h_j))^2 + lambda_raw (v(n) - v(n-1))^2 gives, with
g = e1 and M = Y'Y + lambda_raw g g',

    v(n) = k0 eps(n) + sum_j w_j [dc(h_j) - de(h_j)] + Vx' x_M(n) + k_u v(n-1),
    w' = g' M^-1 Y',  k0 = sum_j w_j (1 - alpha^h_j),
    Vx' = -sum_j w_j (C F^h_j - C),  k_u = lambda_raw g' M^-1 g,

where eps = c - y_P, dc(h) = c(n+h) - c(n) (the set point is known in advance:
the observation previews it) and de(h) is the predicted growth of the
process/model error e = y_P - y_M, from a least-squares polynomial fit over the
last ``error_window`` samples. (The paper's eq. 14 lacks the exponent: the
free response is C F^i x_M.)

Smoothing normalization: the paper's lambda = 0.35 has no unit, and as an SI
weight on (rad/s^2)^2 against rad^2 it would freeze the arm. We normalize by the
sensitivity of the unsmoothed solution, lambda_raw = lambda / p with
p = g' (Y'Y)^-1 g. By Sherman-Morrison the smoothed law is then exactly

    v(n) = v_0(n) / (1 + lambda) + v(n-1) lambda / (1 + lambda),

an exponential smoothing of the unsmoothed PFC output v_0 with k_u = lambda / (1 + lambda)
(0.35 -> k_u = 0.26, a time constant of ~1.3 samples). The naive alternative,
scaling by the step response (lambda_raw = lambda mean_j y_B1(h_j)^2), puts
k_u above 0.97 for lambda >= 0.1 and destabilizes the loop (see
:func:`naive_lambda_raw` and the tests).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from itertools import pairwise

import numpy as np

from puma_envs import numerics
from puma_envs.constants import CONTROL_DT, N_JOINTS
from puma_envs.numerics import dot, integer_power, matmul, matvec, total

PAPER_COINCIDENCE = (10, 16, 32)
"""Coincidence points h_j (samples); the paper uses three, these are the ones docs/pfc.md designs with."""

PAPER_CLTR_STEPS = 32
"""Closed-loop response time CLTR in samples (32 Ts)."""

PAPER_SMOOTHING = 0.35
"""The paper's smoothing weight, read under our normalization (see module docstring)."""

PAPER_INNER_LOOP = (2.0, 7.0)
"""(a0, a1) of the stabilizing loop u = v - a0 y - a1 y' (1/s^2, 1/s)."""

DEFAULT_ERROR_WINDOW = 20
"""Samples in the error-extrapolation fit (3 diverges on a semi-implicit Euler plant)."""


def _zoh(a0: float, a1: float, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretization of y'' = v - a1 y' - a0 y, state (y, y')."""
    a = np.array([[0.0, 1.0], [-a0, -a1]])
    b = np.array([0.0, 1.0])
    aug = np.zeros((3, 3))
    aug[:2, :2], aug[:2, 2] = a * ts, b * ts
    # exp(aug) by scaling and squaring of a Taylor series (aug is tiny and 3x3).
    # Every product in a fixed order (puma_envs.numerics), so the gains have the same bits on every CPU.
    one_norm = float(np.max(total(np.abs(aug).T)))
    squarings = max(0, math.ceil(math.log2(max(one_norm, 1e-300))) + 4)
    x = aug / 2.0**squarings
    term, series = np.eye(3), np.eye(3)
    for k in range(1, 18):
        term = matmul(term, x) / k
        series = series + term
    for _ in range(squarings):
        series = matmul(series, series)
    return series[:2, :2], series[:2, 2]


@dataclass(frozen=True)
class PFCDesign:
    """Design parameters of one joint's PFC (the same for every joint here).

    Attributes:
        ts: Sampling period (s).
        coincidence: Coincidence points h_j (samples), increasing.
        cltr_steps: Closed-loop response time (samples).
        n_base: Number of polynomial base functions (1 = step, 2 = +ramp, 3 = +parabola).
        smoothing: Normalized smoothing weight lambda (>= 0).
        inner_loop: (a0, a1) of the stabilizing loop and internal model.
        error_window: Samples in the error fit (>= error_degree + 1).
        error_degree: Degree of the error polynomial (0 = constant error prediction).
    """

    ts: float = CONTROL_DT
    coincidence: tuple[int, ...] = PAPER_COINCIDENCE
    cltr_steps: float = PAPER_CLTR_STEPS
    n_base: int = 3
    smoothing: float = 0.0
    inner_loop: tuple[float, float] = PAPER_INNER_LOOP
    error_window: int = DEFAULT_ERROR_WINDOW
    error_degree: int = 2

    def __post_init__(self) -> None:
        h = self.coincidence
        if not h or any(int(x) != x or x < 1 for x in h) or any(b <= a for a, b in pairwise(h)):
            raise ValueError(f"coincidence must be increasing positive integers, got {h}")
        if not 1 <= self.n_base <= len(h):
            raise ValueError(f"n_base must be in [1, {len(h)}] (at most one per coincidence point), got {self.n_base}")
        if not (np.isfinite(self.ts) and self.ts > 0 and np.isfinite(self.cltr_steps) and self.cltr_steps > 0):
            raise ValueError(f"ts and cltr_steps must be positive, got {self.ts}, {self.cltr_steps}")
        if not (np.isfinite(self.smoothing) and self.smoothing >= 0):
            raise ValueError(f"smoothing must be finite and >= 0, got {self.smoothing}")
        if not (0 <= self.error_degree <= 3 and self.error_window >= self.error_degree + 1):
            raise ValueError(
                f"error_degree must be in [0, 3] and error_window >= degree + 1,"
                f" got {self.error_degree}, {self.error_window}"
            )


@dataclass(frozen=True)
class PFCGains:
    """Offline gains of :class:`PFCDesign` (see the module docstring for the symbols).

    Attributes:
        design: What they were computed from.
        F, G, C: Internal model x(n+1) = F x(n) + G v(n), y = C x.
        Y: Forced base responses at the coincidence points, (n_h, n_base).
        alpha: Reference-trajectory decay per sample.
        w: Weights of the coincidence-point terms, (n_h,).
        k0: Gain on eps(n) = c(n) - y_P(n).
        Vx: Gain on the model state, (2,).
        k_u: Gain on v(n-1).
        lambda_raw: The smoothing weight in SI units ((rad / (rad/s^2))^2).
        error_map: (n_h, window) map from recent errors minus e(n) (oldest
            first) to the predicted error growth de(h_j).
    """

    design: PFCDesign
    F: np.ndarray
    G: np.ndarray
    C: np.ndarray
    Y: np.ndarray
    alpha: float
    w: np.ndarray
    k0: float
    Vx: np.ndarray
    k_u: float
    lambda_raw: float
    error_map: np.ndarray = field(repr=False)

    def closed_loop_matrix(self) -> np.ndarray:
        """Loop matrix on (x, v_prev) with the internal model as plant and c constant."""
        k = -self.k0 * self.C + self.Vx
        top = np.hstack([self.F + np.outer(self.G, k), (self.G * self.k_u)[:, None]])
        bottom = np.hstack([k, [self.k_u]])
        return np.vstack([top, bottom])

    def closed_loop_poles(self) -> np.ndarray:
        """Eigenvalues of :meth:`closed_loop_matrix`, sorted by magnitude (largest first).

        The (x, v_prev) loop has one more pole than the model; it sits at 0 when
        ``k_u`` is 0 (no smoothing).
        """
        poles = np.linalg.eigvals(self.closed_loop_matrix())
        return poles[np.argsort(-np.abs(poles))]


def design_pfc(design: PFCDesign = PFCDesign(), lambda_raw: float | None = None) -> PFCGains:
    """Compute the PFC gains offline from the design parameters.

    Args:
        design: The design parameters.
        lambda_raw: Override the normalized smoothing with this SI weight (for
            studying other normalizations); None uses ``design.smoothing``.
    """
    a0, a1 = design.inner_loop
    F, G = _zoh(a0, a1, design.ts)
    C = np.array([1.0, 0.0])
    h = np.asarray(design.coincidence, dtype=int)

    def forced(k: int, horizon: int) -> float:
        x = np.zeros(2)
        for i in range(horizon):
            x = matvec(F, x) + G * float(i ** (k - 1))
        return float(dot(C, x))

    # Fixed-order linear algebra throughout (puma_envs.numerics): LAPACK's and the BLAS's rounding
    # depends on the CPU, and these gains decide every action.
    Y = np.array([[forced(k, hj) for k in range(1, design.n_base + 1)] for hj in h])
    g = np.zeros(design.n_base)
    g[0] = 1.0  # only the step base function is non-zero at i = 0
    normal = matmul(Y.T, Y)
    sensitivity = float(dot(g, matvec(numerics.inv(normal), g)))
    if lambda_raw is None:
        lambda_raw = design.smoothing / sensitivity
    m_inv = numerics.inv(normal + lambda_raw * np.outer(g, g))
    w = matvec(Y, matvec(m_inv.T, g))  # g' M^-1 Y'
    alpha = math.exp(-3.0 / design.cltr_steps)
    k0 = float(dot(w, 1.0 - np.array([integer_power(alpha, int(hj)) for hj in h])))
    free = np.array([matvec(numerics.matrix_power(F, int(hj)).T, C) for hj in h])
    Vx = -total((w[:, None] * (free - C)).T)
    k_u = float(lambda_raw * dot(g, matvec(m_inv, g)))
    return PFCGains(
        design=design,
        F=F,
        G=G,
        C=C,
        Y=Y,
        alpha=alpha,
        w=w,
        k0=k0,
        Vx=Vx,
        k_u=k_u,
        lambda_raw=lambda_raw,
        error_map=_error_map(design.error_window, design.error_degree, h),
    )


def naive_lambda_raw(smoothing: float, gains: PFCGains) -> float:
    """The naive SI weight lambda * mean_j y_B1(h_j)^2 (for comparison only; it destabilizes)."""
    column = gains.Y[:, 0]
    return float(smoothing * float(dot(column, column)) / len(column))


def _error_map(window: int, degree: int, horizons: np.ndarray) -> np.ndarray:
    """Least-squares extrapolation e(n+h) - e(n) = sum_m e_m h^m from the last ``window`` errors.

    The fit is anchored at e(n) (the paper's eq. 16): with samples at times
    i = -(window-1) .. 0 (oldest first), e(n+i) - e(n) = sum_{m=1..degree} e_m i^m.
    """
    if degree == 0:
        return np.zeros((len(horizons), window))
    i = np.arange(-(window - 1), 1, dtype=float)
    basis = np.stack([integer_power(i, m) for m in range(1, degree + 1)], axis=1)  # (window, degree)
    fit = numerics.pinv(basis)  # (degree, window): coefficients from samples
    h = horizons.astype(float)
    powers = np.stack([integer_power(h, m) for m in range(1, degree + 1)], axis=1)  # (n_h, degree)
    return matmul(powers, fit)


def reference_step(
    gains: PFCGains, state: np.ndarray, y: float, yd: float, c: float, c_ahead: np.ndarray
) -> tuple[np.ndarray, float]:
    """One step of one joint's PFC, written out term by term (the definition).

    Args:
        gains: Offline gains.
        state: (y_M, y_M', v(n-1), e(n-W) .. e(n-1)) -- errors oldest first.
        y, yd: Measured output and its rate.
        c: Set point now.
        c_ahead: Set point at each coincidence point, c(n + h_j).

    Returns:
        (next state, u) with u = v - a0 y - a1 y' the outer-loop acceleration.
    """
    a0, a1 = gains.design.inner_loop
    ym, ydm, v_prev = state[0], state[1], state[2]
    errors = np.append(state[4:], y - ym)  # drop the oldest, append e(n)
    e = errors[-1]
    de = matvec(gains.error_map, errors - e)  # predicted error growth at each h_j
    dc = c_ahead - c
    model = np.array([ym, ydm])
    v = gains.k0 * (c - y) + float(dot(gains.w, dc - de)) + float(dot(gains.Vx, model)) + gains.k_u * v_prev
    x_next = matvec(gains.F, model) + gains.G * v
    return np.concatenate([x_next, [v], errors]), v - a0 * y - a1 * yd


class PFCLaw:
    """Six independent PFC loops, vectorized over joints.

    The law is linear and time-invariant in (state, measurement, set points), so
    it is assembled once into a matrix by applying :func:`reference_step` to
    unit vectors; each control step is then one small matrix product for all
    six joints. Call :meth:`reset` at the start of an episode, then
    :meth:`acceleration` once per control step.

    Args:
        gains: Offline gains from :func:`design_pfc`.
        preview_rows: Row of the observation's preview block holding c(n + h_j), per h_j.
        achievable: Optional anti-windup: maps (y, y', u) to the acceleration the
            actuators can really deliver (u after torque saturation). The
            internal model is then driven by what was applied, not by what was
            asked, so it does not run away from a saturated plant.
    """

    USES_APPLIED = True
    """The internal model must be driven with the acceleration really applied (:meth:`applied`)."""

    def __init__(
        self,
        gains: PFCGains,
        preview_rows: Sequence[int],
        achievable: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray] | None = None,
    ) -> None:
        self.gains = gains
        self._achievable = achievable
        self._a0, self._a1 = gains.design.inner_loop
        # How the next state depends on v: G for the model, 1 for v(n-1), 0 for errors.
        self._state_per_v = np.zeros(3 + gains.design.error_window)
        self._state_per_v[:2], self._state_per_v[2] = gains.G, 1.0
        rows = list(preview_rows)
        consecutive = rows == list(range(rows[0], rows[0] + len(rows)))
        # Consecutive rows are read as a view; others need a gather.
        self._rows: slice | list[int] = slice(rows[0], rows[-1] + 1) if consecutive else rows
        n_h = len(gains.design.coincidence)
        self._n_state = 3 + gains.design.error_window
        n_in = 3 + n_h
        columns = []
        for k in range(self._n_state + n_in):
            unit = np.zeros(self._n_state + n_in)
            unit[k] = 1.0
            s, r = unit[: self._n_state], unit[self._n_state :]
            nxt, u = reference_step(gains, s, r[0], r[1], r[2], r[3:])
            columns.append(np.append(nxt, u))
        self._matrix = np.array(columns).T  # (n_state + 1, n_state + n_in)
        self._buffer = np.zeros((self._n_state + n_in, N_JOINTS))
        self._driven = np.zeros(N_JOINTS)  # the u the model was last driven with
        self.reset_state()

    def reset_state(self, y: np.ndarray | None = None, yd: np.ndarray | None = None) -> None:
        """Model state from the measurement (so e(0) = 0), errors zeroed.

        v(n-1) starts at a0 y + a1 y', the v that holds the model where it is
        (u = 0), so smoothing does not kick an arm that starts away from zero.
        """
        self._buffer[:] = 0.0
        if y is not None and yd is not None:
            self._buffer[0], self._buffer[1] = y, yd
            self._buffer[2] = self._a0 * np.asarray(y) + self._a1 * np.asarray(yd)

    @property
    def model_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Internal-model output y_M and its rate, each shape (6,)."""
        return self._buffer[0].copy(), self._buffer[1].copy()

    def reset(self, parts: dict[str, np.ndarray]) -> None:
        """Start an episode from the decoded first observation."""
        self.reset_state(parts["q"], parts["qd"])

    def acceleration(self, parts: dict[str, np.ndarray]) -> np.ndarray:
        """Outer-loop acceleration u = v - a0 y - a1 y' (rad/s^2), shape (6,)."""
        buffer, n = self._buffer, self._n_state
        buffer[n] = parts["q"]
        buffer[n + 1] = parts["qd"]
        buffer[n + 2] = parts["q_ref"]
        buffer[n + 3 :] = parts["preview"][self._rows]
        out = matmul(self._matrix, buffer)  # fixed order: the BLAS's rounding depends on the CPU
        buffer[:n] = out[:n]
        u = out[n]
        self._driven = u
        if self._achievable is not None:
            achieved = self._achievable(parts["q"], parts["qd"], u)
            if achieved is not u:
                self.applied(achieved)
                u = achieved
        return u

    def applied(self, u: np.ndarray) -> None:
        """Re-drive the internal model with the acceleration really applied this period.

        The model state is linear in v = u + a0 y + a1 y', so the correction is
        the state's sensitivity to v times (u - the u it was driven with). A
        residual added on top of this law, or actuator saturation, then enters
        the model as a known input instead of showing up as model error.
        """
        if u is self._driven:
            return
        self._buffer[: self._n_state] += np.outer(self._state_per_v, u - self._driven)
        self._driven = u

"""The stages of a control period, written once for one arm and for N arms.

Each function takes an arm's arrays ((6,), (12,), (obs_dim,)) or a batch's
((N, 6), (N, 12), (N, obs_dim)) and gives the same bits for row i of a batch
as for that arm alone: the arithmetic is element by element or a fixed-order
sum over the last axis (:mod:`puma_envs.numerics`). The single env
(:class:`~puma_envs.env.PumaTrackingEnv`) runs them on one arm, the native
vector env (:class:`~puma_envs.vector.PumaTrackingVectorEnv`) on its batch.
On one arm a few primitives take Python floats (``math.sqrt``, ``min``, the
bounds check) where numpy's small-array overhead would cost more than the
arithmetic; the operations and their order are the same.
"""

from __future__ import annotations

import math
import operator
from typing import Any

import numpy as np

from puma_envs.config import DIVERGENCE_MARGIN, DIVERGENCE_SPEED, KERNEL_WIDTHS, Q_HIGH, Q_LOW, EnvConfig
from puma_envs.constants import N_JOINTS
from puma_envs.numerics import dot, exp, square_dot

PERIOD_KEYS = ("error", "true_error", "torque", "disturbance_torque", "clipped", "saturated", "time")
"""What one control period reports in ``info`` (and, per period, in ``info["trace"]``)."""


def with_offset(values: np.ndarray, offsets: np.ndarray, has: Any) -> np.ndarray:
    """values + offsets where the episode has that offset at all (``has``: a bool, or (N,) for a batch's rows).

    The other rows are left as they are rather than given + 0, so a -0.0 stays -0.0.
    """
    # One arm first (the hot path): its flag is a Python bool.
    if has is False:
        return values
    if has is True:
        return values + offsets
    count = int(np.count_nonzero(has))  # one reduction, where all() and any() would be two
    if count == has.size:
        return values + offsets
    if count:
        return np.where(has[:, None], values + offsets, values)
    return values


def within_bounds(config: EnvConfig, state: np.ndarray) -> Any:
    """Not diverged: angles within the limits' margin and speeds within the bound; NaN compares False.

    Args:
        state: True (q, qd), shape (12,) or (N, 12).

    Returns:
        A bool for one arm, shape (N,) for a batch.
    """
    if state.ndim == 1:
        # On 12 Python floats: the same comparisons at a fraction of numpy's cost.
        values = state.tolist()
        return all(map(operator.le, config.state_low, values)) and all(map(operator.le, values, config.state_high))
    low, high = config.state_bounds
    return ((low <= state) & (state <= high)).all(axis=1)


def healthy(config: EnvConfig, state: np.ndarray, error: np.ndarray) -> Any:
    """Not ended: :func:`within_bounds`, and the error's norm within ``terminate_error`` when that is set.

    Args:
        state: True (q, qd), shape (12,) or (N, 12).
        error: y - q_ref (rad), shape (6,) or (N, 6): the error the tracking cost charges.

    Returns:
        A bool for one arm, shape (N,) for a batch.
    """
    within = within_bounds(config, state)
    limit = config.terminate_error
    if limit is None:
        return within
    squared = dot(error, error)
    if type(squared) is float:
        return within and math.sqrt(squared) <= limit  # NaN compares False: ended
    return within & (np.sqrt(squared) <= limit)


def period_costs(
    config: EnvConfig, error: np.ndarray, velocity_error: np.ndarray | None, tau: np.ndarray, velocity_bound: Any
) -> tuple[Any, Any, Any]:
    """One period's weighted, time-integrated costs (tracking, velocity, effort), each w c dt >= 0, but for
    the ``kernel`` reward's tracking term: -w k(||y - q_ref||) dt in [-w dt, 0), a payment
    (:data:`~puma_envs.config.REWARDS`).

    Args:
        error: y - q_ref (rad), shape (6,) or (N, 6).
        velocity_error: qd - qd_ref (rad/s), or None when the velocity weight is 0 (its cost is then 0).
        tau: Applied actuator torque (N m).
        velocity_bound: The episode's velocity-cost bound, a float or shape (N,).

    Returns:
        Floats for one arm, shape (N,) arrays for a batch (the velocity cost 0.0 when skipped).
    """
    w, dt = config.reward_weights, config.control_dt
    squared = dot(error, error)
    # The primitives for one arm (Python floats) or a batch (arrays): the same operations, in the same order.
    # min(x, b) is np.minimum(x, b) for every x but NaN second; x comes first here, so NaN propagates in both.
    one_arm = type(squared) is float
    sqrt, cap = (math.sqrt, min) if one_arm else (np.sqrt, np.minimum)
    tracking = -kernel(squared) if config.reward == "kernel" else cap(sqrt(squared), config.tracking_bound)
    velocity: Any = 0.0
    if velocity_error is not None:
        velocity = w["velocity"] * cap(sqrt(dot(velocity_error, velocity_error)), velocity_bound) * dt
    # Only an unsaturated outer loop can exceed the effort bound; the cap keeps the bound true.
    effort = cap(square_dot(tau, config.effort_scale), config.effort_bound)
    return w["tracking"] * tracking * dt, velocity, w["effort"] * effort * dt


def kernel(squared: Any) -> Any:
    """The ``kernel`` reward's k(e) in (0, 1] from e^2 = ||y - q_ref||^2 (rad^2), widths :data:`KERNEL_WIDTHS`.

    A float for one arm (math.exp), shape (N,) for a batch (:func:`~puma_envs.numerics.exp`, math.exp per
    element), so a batch's row has the one arm's bits.
    """
    wide, narrow = KERNEL_WIDTHS
    e = math.exp if type(squared) is float else exp
    return 0.5 * (e(-squared / (wide * wide)) + e(-squared / (narrow * narrow)))


def total_reward(tracking: Any, velocity: Any, effort: Any, divergence: Any) -> Any:
    """The reward from its terms (floats, or (N,) arrays), added left to right as written.

    Not ``sum()``: from Python 3.12 it compensates float rounding, so the bits would depend on the Python.
    """
    return 0.0 + tracking + velocity + effort + divergence


def divergence_cost(config: EnvConfig, velocity_bound: Any, periods_left: Any) -> Any:
    """The charge of a diverging period: (periods left + 1) dt times the bound of any period's weighted cost.

    A diverged state has no meaningful error, so it pays this period and every
    period left at the bound (joint range + margin + output offset, or 0 for the
    ``kernel`` reward, whose tracking term never costs; speed bound; saturation)
    plus the divergence weight: dying early never pays.

    Args:
        velocity_bound: The episode's velocity-cost bound (float or (N,)).
        periods_left: Periods of the episode after this one, n_steps - k (int or (N,) floats).
    """
    w = config.reward_weights
    bound = (
        w["tracking"] * config.tracking_bound
        + w["velocity"] * velocity_bound
        + w["effort"] * config.effort_bound
        + w["divergence"]
    )
    return (periods_left + 1.0) * config.control_dt * bound


def safe_observation(low: np.ndarray, high: np.ndarray, obs: np.ndarray) -> np.ndarray:
    """A diverged episode's last observation made finite and in the box: NaN -> 0, the rest clipped."""
    return np.clip(np.nan_to_num(obs, nan=0.0), low, high)


def integrated_error(config: EnvConfig, integral: np.ndarray, q_measured: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    """The ``error_integral`` block one period on: integral + (measured q - q_ref) dt."""
    return integral + (q_measured - q_ref) * config.control_dt


def divergence_reason(state: np.ndarray, error: np.ndarray | None = None, limit: float | None = None) -> str:
    """Why an arm's episode ended (``info["termination_reason"]``): its true state (q, qd), shape (12,),
    or, within bounds, its error y - q_ref, shape (6,), beyond ``terminate_error`` (``limit``)."""
    q, qd = state[:N_JOINTS], state[N_JOINTS:]
    inside = np.isfinite(state).all() and not ((q < Q_LOW) | (q > Q_HIGH)).any()
    if inside and not (np.abs(qd) > DIVERGENCE_SPEED).any() and error is not None and limit is not None:
        return f"tracking error {math.sqrt(dot(error, error)):.4g} rad beyond terminate_error {limit:g} rad"
    if not np.isfinite(state).all():
        return "non-finite joint state"
    beyond = (q < Q_LOW) | (q > Q_HIGH)
    if beyond.any():
        joints = (np.flatnonzero(beyond) + 1).tolist()
        return f"joint(s) {joints} more than {DIVERGENCE_MARGIN:.3f} rad beyond their limits"
    joints = (np.flatnonzero(np.abs(qd) > DIVERGENCE_SPEED) + 1).tolist()
    return f"joint(s) {joints} faster than {DIVERGENCE_SPEED} rad/s"


def due_payloads(events: list[tuple[int, float, float]], step: int) -> tuple[list[tuple[float, float]], int]:
    """Take the payload events due at control period ``step`` off the front of ``events`` (sorted, in place).

    Returns:
        The (mass kg, offset m) of each, in order, and the step of the next event (-1: none left).
    """
    due = []
    while events and events[0][0] == step:
        _, mass, offset = events.pop(0)
        due.append((mass, offset))
    return due, events[0][0] if events else -1

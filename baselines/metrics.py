"""Tracking metrics of an episode, per joint and overall."""

from __future__ import annotations

from typing import Any

import numpy as np

from baselines.evaluate import EpisodeRecord

RECOVERY_BAND = 0.01
"""|error| (rad) a joint must stay within to count as recovered after a disturbance."""

JOINT_METRICS = ("rms_error", "max_error", "itae", "rms_torque", "peak_torque", "saturation", "recovery_time")
"""Per-joint metric names, in table order."""


def disturbance_onset(record: EpisodeRecord) -> float | None:
    """Start time (s) of the episode's first disturbance event, or None if it has none."""
    events = record.episode.get("disturbances", [])
    starts = [e["start"] for e in events if e.get("kind") not in ("sensor_noise", "torque_noise")]
    return min(starts) if starts else None


def recovery_time(time: np.ndarray, error: np.ndarray, onset: float, band: float = RECOVERY_BAND) -> np.ndarray:
    """Per joint: time after ``onset`` until |error| is inside ``band`` for good (s).

    Measured to the last step outside the band (one-sample resolution).

    NaN for a joint that never settles inside the band before the episode ends.

    Args:
        time: Step end times (s), shape (T,).
        error: Errors (rad), shape (T, 6).
        onset: Disturbance time (s).
        band: Recovery band (rad).
    """
    after = time >= onset - 1e-12
    out = np.full(error.shape[1], np.nan)
    if not after.any():
        return out  # the episode ended before the disturbance
    t, e = time[after], np.abs(error[after])
    for j in range(error.shape[1]):
        outside = np.flatnonzero(e[:, j] >= band)
        if len(outside) == 0:
            out[j] = 0.0
        elif outside[-1] + 1 < len(t):
            out[j] = t[outside[-1]] - onset  # the last step still outside, to one sample
    return out


def episode_metrics(record: EpisodeRecord) -> dict[str, Any]:
    """Metrics of one episode.

    Returns:
        Per-joint arrays (6,): ``rms_error``, ``max_error`` (rad), ``itae``
        (rad s^2, integral of t |e| dt), ``rms_torque``, ``peak_torque`` (N m),
        ``saturation`` (fraction of steps saturated), ``recovery_time`` (s after
        the first disturbance, NaN if none or never recovered); and scalars
        ``overall_rms_error``, ``overall_max_error``, ``diverged``,
        ``step_time_us`` (policy compute time per step, microseconds).
    """
    t, e, tau = record.time, record.error, record.torque
    dt = float(t[1] - t[0]) if len(t) > 1 else float(t[0])
    onset = disturbance_onset(record)
    finite = np.all(np.isfinite(e), axis=1)
    e_ok = e[finite]
    return {
        "rms_error": np.sqrt(np.mean(e_ok**2, axis=0)),
        "max_error": np.max(np.abs(e_ok), axis=0),
        "itae": np.sum(t[finite, None] * np.abs(e_ok), axis=0) * dt,
        "rms_torque": np.sqrt(np.mean(tau**2, axis=0)),
        "peak_torque": np.max(np.abs(tau), axis=0),
        "saturation": np.mean(record.saturated, axis=0),
        # A diverged episode never recovered, whatever its last samples say.
        "recovery_time": (
            recovery_time(t, e, onset) if onset is not None and not record.terminated else np.full(e.shape[1], np.nan)
        ),
        "overall_rms_error": float(np.sqrt(np.mean(e_ok**2))),
        "overall_max_error": float(np.max(np.abs(e_ok))),
        "diverged": bool(record.terminated),
        "step_time_us": record.step_time * 1e6,
    }

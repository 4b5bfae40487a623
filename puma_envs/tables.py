"""What ``reset`` lays out for an episode, once: :class:`EpisodeTables`, row k for control period k.

The episode's reference (with its preview), its disturbance and measurement
schedules and its payload events, as arrays the step reads by row. The
single env and the native vector env both read them; neither computes them
again.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from puma_envs.config import DIVERGENCE_SPEED, EnvConfig
from puma_envs.constants import N_JOINTS
from puma_envs.numerics import norm
from puma_envs.observation import reference_row
from puma_envs.scenario import Episode


@dataclass(frozen=True)
class EpisodeTables:
    """An episode's per-period tables (read-only arrays; row k belongs to control period k).

    Attributes:
        n_steps: Control periods in the episode.
        ref_rows: Everything the observation holds besides the measurement, (n_steps + 1, width):
            q_ref, qd_ref, qdd_ref (rad, rad/s, rad/s^2), the preview (rad) and the time (s).
        ref_q: Reference angles (rad), (n_steps + 1, 6).
        ref_qd: Reference speeds (rad/s), (n_steps + 1, 6).
        ref_preview: Previewed reference angles (rad), (n_steps + 1, 6 * n_preview).
        input_torque: Input disturbance added in period k (N m), (n_steps, 6) or longer.
        output_offset: Offset on the controlled output y after period k (rad).
        measurement_offset: Offset on the measured (q, qd) after period k, output offset and noise, (.., 12).
        has_input: Whether any input disturbance is non-zero (the step skips the add otherwise).
        has_output: Whether any output offset is non-zero.
        has_measurement_offset: Whether any measurement offset is non-zero.
        payload_events: (period, mass kg, offset m) of each pickup, sorted by period.
        velocity_bound: Largest velocity cost of a period that has not diverged (rad/s).
        period_rows: Everything a control period reads, one gather: row k holds ``ref_rows[k]``, the input
            torque of period k - 1 (zeros in row 0), ``output_offset[k]`` and ``measurement_offset[k]``,
            laid out by :func:`row_layout`; (n_steps + 1, width + 24).
    """

    n_steps: int
    ref_rows: np.ndarray
    ref_q: np.ndarray
    ref_qd: np.ndarray
    ref_preview: np.ndarray
    input_torque: np.ndarray
    output_offset: np.ndarray
    measurement_offset: np.ndarray
    has_input: bool
    has_output: bool
    has_measurement_offset: bool
    payload_events: tuple[tuple[int, float, float], ...]
    velocity_bound: float
    period_rows: np.ndarray


@dataclass(frozen=True)
class RowLayout:
    """Where each table sits in a row of ``EpisodeTables.period_rows``."""

    reference: slice
    input: slice
    output: slice
    measurement: slice

    @property
    def width(self) -> int:
        """Entries per row."""
        return self.measurement.stop


def row_layout(reference_width: int) -> RowLayout:
    """The layout of ``period_rows`` after a reference row of ``reference_width`` entries."""
    w = reference_width
    return RowLayout(
        slice(0, w),
        slice(w, w + N_JOINTS),
        slice(w + N_JOINTS, w + 2 * N_JOINTS),
        slice(w + 2 * N_JOINTS, w + 4 * N_JOINTS),
    )


def _period_rows(ref_rows: np.ndarray, input_torque: np.ndarray, output: np.ndarray, offset: np.ndarray) -> np.ndarray:
    length, layout = ref_rows.shape[0], row_layout(ref_rows.shape[1])
    rows = np.zeros((length, layout.width))
    rows[:, layout.reference] = ref_rows
    rows[1:, layout.input] = input_torque[: length - 1]
    rows[:, layout.output] = output[:length]
    rows[:, layout.measurement] = offset[:length]
    rows.flags.writeable = False
    return rows


def lay_out(episode: Episode, config: EnvConfig) -> EpisodeTables:
    """Sample the episode's reference once, with preview rows, and lay its schedule out by period."""
    n_steps = episode.schedule.n_steps
    preview_steps = config.preview_steps
    horizon = n_steps + (preview_steps[-1] if preview_steps else 0)
    t = np.arange(horizon + 1) * config.control_dt
    q, qd, qdd = episode.reference.sample(t)
    steps = np.arange(n_steps + 1)
    preview = [q[steps + k] for k in preview_steps]
    ref_preview = np.hstack(preview) if preview else np.zeros((len(steps), 0))
    schedule = episode.schedule
    # The measurement of (q, qd): output offset and noise on q, noise on qd.
    measurement = np.hstack([schedule.output_offset + schedule.position_noise, schedule.velocity_noise])
    ref_rows = reference_row(
        {
            "q_ref": q[steps],
            "qd_ref": qd[steps],
            "qdd_ref": qdd[steps],
            "preview": ref_preview,
            "time": t[steps, None],
        }
    )
    tables = EpisodeTables(
        n_steps=n_steps,
        ref_rows=ref_rows,
        ref_q=q[steps],
        ref_qd=qd[steps],
        ref_preview=ref_preview,
        input_torque=schedule.input_torque,
        output_offset=schedule.output_offset,
        measurement_offset=measurement,
        has_input=bool(np.any(schedule.input_torque)),
        has_output=bool(np.any(schedule.output_offset)),
        has_measurement_offset=bool(np.any(measurement)),
        payload_events=tuple(schedule.payload_events),
        velocity_bound=norm(DIVERGENCE_SPEED + np.max(np.abs(qd[steps]), axis=0)),
        period_rows=_period_rows(ref_rows, schedule.input_torque, schedule.output_offset, measurement),
    )
    for array in (tables.ref_rows, tables.ref_q, tables.ref_qd, tables.ref_preview, measurement):
        array.flags.writeable = False
    return tables


EMPTY_TABLES = EpisodeTables(
    n_steps=0,
    ref_rows=np.zeros((1, 0)),
    ref_q=np.zeros((1, N_JOINTS)),
    ref_qd=np.zeros((1, N_JOINTS)),
    ref_preview=np.zeros((1, 0)),
    input_torque=np.zeros((1, N_JOINTS)),
    output_offset=np.zeros((1, N_JOINTS)),
    measurement_offset=np.zeros((1, 2 * N_JOINTS)),
    has_input=False,
    has_output=False,
    has_measurement_offset=False,
    payload_events=(),
    velocity_bound=0.0,
    period_rows=np.zeros((1, 4 * N_JOINTS)),
)
"""The tables of an env that has not been reset."""

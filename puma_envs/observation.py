"""The observation's blocks, declared once: name, size, unit, bound, network scale and where each value comes from.

Everything else is derived from :data:`BLOCKS`: the layout (``EnvConfig.obs_slices``,
:func:`layout`), the box (:func:`bounds`), the reference rows the episode tables
hold (:func:`reference_row`), the assembly every period (:func:`assemble`), the
fixed network scales training uses (:func:`scales`) and the observation table in
``docs/environment.md`` (:func:`table`, checked by a test). A new block is one
entry here, with its value in :func:`assemble` or :func:`reference_row`.

Sizes count joints (6), preview rows (6 per entry of ``preview_steps``) or one.
Bounds are named (``reach``, ``speed``, ``action``) or numbers: the config
resolves the names from its divergence bounds and action box, so the box holds
any observation of a non-diverged episode.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from puma_envs.constants import N_JOINTS

OBS_ACCEL_BOUND = 1e6
"""Bound of the reference-acceleration entries of the observation space (rad/s^2)."""

OBS_TIME_BOUND = 1e6
"""Bound of the time entry of the observation space (s)."""

OBS_INTEGRAL_BOUND = 1e6
"""Bound of the ``error_integral`` entries of the observation space (rad s)."""

ROWS = ("joint", "preview", "one")
"""What a part's size counts: 6 joints, 6 per preview row, or a single entry."""

SOURCES = ("measurement", "reference", "derived", "memory")
"""Where a block's value comes from: the measured state, the episode's reference tables, arithmetic on
the measurement and the reference row, or the env's memory of past periods and actions."""


@dataclass(frozen=True)
class Part:
    """A run of entries inside a block, all in one unit.

    Attributes:
        content: What the entries are (the docs' table says this).
        unit: SI unit, or ``action units`` (N m or rad/s^2, by action mode).
        rows: One of :data:`ROWS`.
        bound: The box's bound, ``reach`` (rad), ``speed`` (rad/s), ``action`` (the action box), a number, or
            twice a named one (``2 reach``): an error is the difference of two bounded values.
        scale: One unit of network input (the size a tracking arm gives it; for ``action``, a fraction of the bound).
    """

    content: str
    unit: str
    rows: str
    bound: str | float
    scale: float

    def size(self, n_preview: int) -> int:
        """Entries of this part for ``n_preview`` preview rows."""
        return {"joint": N_JOINTS, "preview": N_JOINTS * n_preview, "one": 1}[self.rows]


@dataclass(frozen=True)
class Block:
    """A named block of the flat observation vector.

    Attributes:
        name: Its key in ``obs_slices``.
        source: One of :data:`SOURCES`.
        parts: Its entries, in order.
        opt_in: Present only when named in ``observation_extras``.
        nonnegative: Its lower bound is 0 rather than minus its bound.
    """

    name: str
    source: str
    parts: tuple[Part, ...]
    opt_in: bool = False
    nonnegative: bool = False

    def size(self, n_preview: int) -> int:
        """Entries of this block for ``n_preview`` preview rows."""
        return sum(part.size(n_preview) for part in self.parts)


BLOCKS: tuple[Block, ...] = (
    Block("q", "measurement", (Part("measured joint angles", "rad", "joint", "reach", 1.0),)),
    Block("qd", "measurement", (Part("measured joint speeds", "rad/s", "joint", "speed", 1.0),)),
    Block("q_ref", "reference", (Part("reference angles now", "rad", "joint", "reach", 1.0),)),
    Block("qd_ref", "reference", (Part("reference speeds now", "rad/s", "joint", "speed", 1.0),)),
    Block("qdd_ref", "reference", (Part("reference accelerations now", "rad/s^2", "joint", OBS_ACCEL_BOUND, 10.0),)),
    Block(
        "preview",
        "reference",
        (
            Part(
                "reference angles at t + k dt for k in `preview_steps` (default 10, 16, 32: the paper PFC's"
                " coincidence points), row-major by step",
                "rad",
                "preview",
                "reach",
                1.0,
            ),
        ),
    ),
    Block("time", "reference", (Part("time in episode", "s", "one", OBS_TIME_BOUND, 1.0),), nonnegative=True),
    Block(
        "tracking_error",
        "derived",
        (
            Part("measured q − q_ref", "rad", "joint", "2 reach", 1e-2),
            Part("qd − qd_ref", "rad/s", "joint", "2 speed", 0.1),
            Part("preview − q per preview row", "rad", "preview", "2 reach", 1e-2),
        ),
        opt_in=True,
    ),
    Block(
        "error_integral",
        "memory",
        (
            Part(
                "∫ (measured q − q_ref) dt since reset, updated every control period",
                "rad s",
                "joint",
                OBS_INTEGRAL_BOUND,
                1e-3,
            ),
        ),
        opt_in=True,
    ),
    Block(
        "previous_action",
        "memory",
        (
            Part(
                "the last action given to `step`, clipped to the action box (zeros after reset)",
                "action units",
                "joint",
                "action",
                0.01,
            ),
        ),
        opt_in=True,
    ),
)
"""Every block, in the order of the flat vector: the measurement, the reference row, then the opt-in extras."""

BLOCK_NAMES = tuple(block.name for block in BLOCKS)
"""Names of :data:`BLOCKS`, in order."""

OBSERVATION_EXTRAS = tuple(block.name for block in BLOCKS if block.opt_in)
"""Opt-in observation blocks, appended after ``time`` in this order (their contents: :data:`BLOCKS`)."""

REFERENCE_BLOCKS = tuple(block.name for block in BLOCKS if block.source == "reference")
"""The blocks of an episode table's reference row (``EpisodeTables.ref_rows``), in order."""

_BY_NAME = {block.name: block for block in BLOCKS}


def blocks_of(extras: Sequence[str]) -> tuple[Block, ...]:
    """The blocks of an observation with the opt-in ``extras`` (already in :data:`OBSERVATION_EXTRAS` order)."""
    return tuple(block for block in BLOCKS if not block.opt_in or block.name in extras)


def layout(n_preview: int, extras: Sequence[str] = ()) -> dict[str, slice]:
    """The observation's blocks by name, in order, as slices of the flat vector."""
    out, start = {}, 0
    for block in blocks_of(extras):
        size = block.size(n_preview)
        out[block.name] = slice(start, start + size)
        start += size
    return out


def _row_offset(name: str) -> int:
    """Where a reference block starts inside the reference row (fixed for the blocks before ``preview``)."""
    whole = layout(0)
    return whole[name].start - whole[REFERENCE_BLOCKS[0]].start


_Q_REF_AT, _QD_REF_AT, _PREVIEW_AT = (_row_offset(name) for name in ("q_ref", "qd_ref", "preview"))


def _per_entry(slices: Mapping[str, slice], value: Callable[[Part], np.ndarray | float]) -> np.ndarray:
    """One number per entry of the observation, part by part, from ``value(part)`` (a scalar or 6 per joint)."""
    n_preview = _n_preview(slices)
    chunks = []
    for name in slices:
        for part in _BY_NAME[name].parts:
            per = np.asarray(value(part), dtype=np.float64)
            size = part.size(n_preview)
            chunks.append(np.full(size, float(per)) if per.ndim == 0 else np.tile(per, size // N_JOINTS))
    return np.concatenate(chunks)


def _n_preview(slices: Mapping[str, slice]) -> int:
    where = slices["preview"]
    return (where.stop - where.start) // N_JOINTS


def bounds(slices: Mapping[str, slice], named: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The box's (low, high) for a layout, the named bounds (``reach``, ``speed``, ``action``: 6 each) resolved.

    Returns:
        ``(low, high)``, each of the observation's length; low is -high except on nonnegative blocks (0).
    """

    def bound(part: Part) -> np.ndarray | float:
        if isinstance(part.bound, str):
            factor, _, name = part.bound.rpartition(" ")
            return (float(factor) if factor else 1.0) * named[name]
        return part.bound

    upper = _per_entry(slices, bound)
    lower = -upper
    for name, where in slices.items():
        if _BY_NAME[name].nonnegative:
            lower[where] = 0.0
    return lower, upper


def scales(slices: Mapping[str, slice], action_bound: np.ndarray) -> np.ndarray:
    """One unit of network input per entry (SI units; ``action`` parts as a fraction of ``action_bound``)."""
    return _per_entry(slices, lambda part: part.scale * action_bound if part.bound == "action" else part.scale)


def reference_row(values: Mapping[str, np.ndarray]) -> np.ndarray:
    """An episode table's reference rows from each reference block's values, (periods, width)."""
    return np.hstack([values[name] for name in REFERENCE_BLOCKS])


def assemble(
    extras: Sequence[str],
    n_preview: int,
    measurement: np.ndarray,
    ref_row: np.ndarray,
    error_integral: np.ndarray,
    previous_action: np.ndarray,
) -> np.ndarray:
    """The observation: measurement, reference row, then the opt-in ``extras``, for one arm or a batch.

    Args:
        extras: The opt-in blocks, in :data:`OBSERVATION_EXTRAS` order.
        n_preview: Preview rows.
        measurement: Measured (q, qd), shape (12,) or (N, 12).
        ref_row: The period's reference row (``EpisodeTables.ref_rows``), (width,) or (N, width).
        error_integral: Integral of measured q - q_ref since reset (rad s), (6,) or (N, 6).
        previous_action: The last action, clipped to the box, (6,) or (N, 6).
    """
    if not extras:
        return np.concatenate((measurement, ref_row), measurement.ndim - 1)  # the last axis, positionally: cheaper
    parts = [measurement, ref_row]
    for name in extras:
        if name == "tracking_error":
            q = measurement[..., :N_JOINTS]
            preview = ref_row[..., _PREVIEW_AT : _PREVIEW_AT + N_JOINTS * n_preview]
            parts += [
                q - ref_row[..., _Q_REF_AT : _Q_REF_AT + N_JOINTS],
                measurement[..., N_JOINTS:] - ref_row[..., _QD_REF_AT : _QD_REF_AT + N_JOINTS],
                preview - np.tile(q, (1,) * (q.ndim - 1) + (n_preview,)),
            ]
        elif name == "error_integral":
            parts.append(error_integral)
        else:
            parts.append(previous_action)
    return np.concatenate(parts, axis=-1)


def table() -> str:
    """The observation table of ``docs/environment.md`` (Markdown), one row per part."""
    rows = ["| key | size | content | unit | from | network unit |", "|---|---|---|---|---|---|"]
    sizes = {"joint": "6", "preview": "6 x len(`preview_steps`)", "one": "1"}
    opt_in_started = False
    for block in BLOCKS:
        if block.opt_in and not opt_in_started:
            rows.append("| *opt-in* `observation_extras=(...)`, appended in this order | | | | | |")
            opt_in_started = True
        for index, part in enumerate(block.parts):
            key = f"`{block.name}`" if index == 0 else f"`{block.name}` (cont.)"
            unit = f"{part.scale:g} of the bound" if part.bound == "action" else f"{part.scale:g}"
            rows.append(f"| {key} | {sizes[part.rows]} | {part.content} | {part.unit} | {block.source} | {unit} |")
    return "\n".join(rows)

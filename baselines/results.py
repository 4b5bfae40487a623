"""One benchmark episode's result as a typed value, and the results file that holds them line by line.

:class:`EpisodeResult` is what :func:`baselines.jobs.run_job` returns, what a
:class:`ResultsFile` (``records.jsonl``) stores and what the comparison's tables
read. Its JSON form (:meth:`EpisodeResult.to_json`) is the file's line, key for
key, so records written before this type existed read back unchanged. The file
appends one line per finished job and skips finished keys on a rerun.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any


def canonical_json(data: Any) -> str:
    """``data`` as one line of JSON with sorted keys and no NaN: what keys hash and what the file holds."""
    return json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)


PerJoint = list[float | None]
"""A value per joint (six); None where the episode left nothing finite to measure (JSON has no NaN)."""


@dataclasses.dataclass(frozen=True)
class EpisodeResult:
    """The summary of one (policy, scenario, seed) episode.

    Attributes:
        key: The job's key (:attr:`baselines.jobs.Job.key`): what decides whether it reruns.
        job: The job's JSON (policy spec, env id and kwargs, scenario hash, code digest).
        policy: The policy's label in the tables.
        scenario: Scenario name.
        seed: Reset seed.
        episode_digest: Digest of the episode's drawn schedule (the same for every policy on the pair).
        termination_reason: Why it diverged ("" when it ran to the end).
        steps: Control periods run.
        payload_kg: Payload mass drawn for the episode (kg).
        inertia_scale: Mean link-inertia factor drawn for the episode.
        diverged: Whether the episode diverged.
        overall_rms_error: RMS tracking error over joints and time (rad).
        overall_max_error: Largest absolute tracking error (rad).
        rms_error: RMS error per joint (rad).
        max_error: Largest absolute error per joint (rad).
        itae: Time-weighted absolute error per joint (rad s^2).
        rms_torque: RMS torque per joint (N m).
        peak_torque: Peak absolute torque per joint (N m).
        saturation: Fraction of periods each joint's torque saturated.
        recovery_time: Settling time after each joint's largest disturbance (s), None if none.
        trace_time: Times of the decimated error trace (s), or None when not kept.
        trace_error: The decimated error trace, rows of six (rad; None for non-finite), or None.
    """

    key: str
    job: dict[str, Any]
    policy: str
    scenario: str
    seed: int
    episode_digest: str
    termination_reason: str
    steps: int
    payload_kg: float
    inertia_scale: float
    diverged: bool
    overall_rms_error: float
    overall_max_error: float
    rms_error: PerJoint
    max_error: PerJoint
    itae: PerJoint
    rms_torque: PerJoint
    peak_torque: PerJoint
    saturation: PerJoint
    recovery_time: PerJoint
    trace_time: list[float] | None = None
    trace_error: list[PerJoint] | None = None

    @property
    def pair(self) -> tuple[str, int]:
        """(scenario, seed): the episode every policy runs alike."""
        return self.scenario, self.seed

    @property
    def spec(self) -> dict[str, Any]:
        """The policy spec's JSON (name, label, digest and the source's own fields)."""
        return self.job["policy"]

    def to_json(self) -> dict[str, Any]:
        """The result as a records-file line (the traces only when kept)."""
        data = dataclasses.asdict(self)
        for name in _OPTIONAL:
            if data[name] is None:
                del data[name]
        return data

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> EpisodeResult:
        """The result a records-file line holds.

        Raises:
            ValueError: Naming the missing or unknown keys.
        """
        missing = sorted(_REQUIRED - data.keys())
        unknown = sorted(data.keys() - _FIELDS)
        if missing or unknown:
            raise ValueError(f"not an episode result: missing {missing}, unknown {unknown}; keys are {sorted(_FIELDS)}")
        return cls(**data)


_FIELDS = frozenset(field.name for field in dataclasses.fields(EpisodeResult))
_OPTIONAL = ("trace_time", "trace_error")
_REQUIRED = _FIELDS - set(_OPTIONAL)


def read_records(path: Path) -> tuple[dict[str, EpisodeResult], int]:
    """The whole records of a results file by job key, read only, and the length of the part they fill.

    Everything after the last newline is a write cut short (by a kill, or by a run
    still appending); it is left out.

    Raises:
        ValueError: Naming the file and line, if a whole line is not a result record.
    """
    data = path.read_bytes()
    good = data.rfind(b"\n") + 1
    records: dict[str, EpisodeResult] = {}
    for number, line in enumerate(data[:good].splitlines(), start=1):
        if line.strip():
            try:
                record = EpisodeResult.from_json(json.loads(line))
                records[record.key] = record
            except (json.JSONDecodeError, ValueError, TypeError, AttributeError) as exc:
                raise ValueError(f"{path}:{number}: not a result record ({exc}); move the file aside") from exc
    return records, good


class ResultsFile:
    """An append-only JSON-lines file of job results, keyed by :attr:`Job.key`.

    Each result is written as one complete line with a single ``write`` and
    flushed to disk. A line cut short by a kill is dropped (and truncated away)
    when the file is opened, so the file always holds whole records.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        self.records: dict[str, EpisodeResult] = {}
        if path.exists():
            self._load()

    def _load(self) -> None:
        self.records, good = read_records(self.path)
        if good < self.path.stat().st_size:
            with open(self.path, "r+b") as f:
                f.truncate(good)

    def __contains__(self, key: str) -> bool:
        return key in self.records

    def add(self, record: EpisodeResult) -> None:
        """Append one result as a whole line, flushed to disk."""
        line = (canonical_json(record.to_json()) + "\n").encode()
        with open(self.path, "ab") as f:
            f.write(line)
            f.flush()
            os.fsync(f.fileno())
        self.records[record.key] = record

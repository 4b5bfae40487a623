"""Evaluation jobs as data, executors that run them, and a results file that survives interruption.

A :class:`Job` is a frozen, picklable value -- which policy, which env, which
(scenario, seed) -- and its :meth:`Job.key` is a hash of exactly that. A worker
builds its own env and a fresh policy from the job (:func:`run_job`), so no
stateful policy ever serves two episodes and every executor computes the same
record. :class:`ResultsFile` appends one JSON line per finished job and skips
finished keys on a rerun.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator, Mapping
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import puma_envs
from baselines.evaluate import EpisodeRecord, run_episode
from baselines.learned import load_policy, read_manifest
from baselines.metrics import episode_metrics
from controllers.policy import POLICIES, make_policy

CLASSICAL = (*sorted(POLICIES), "pfc-robust")
"""Names a classical :class:`PolicySpec` accepts."""

EXECUTORS = ("serial", "process", "ray")
"""Executors :func:`run_jobs` knows."""

TRACE_DECIMATION = 5
"""Traces kept in a record hold every this many control periods."""


def _canonical(data: Any) -> str:
    return json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)


@dataclass(frozen=True)
class PolicySpec:
    """Which policy a job runs.

    Attributes:
        name: A classical controller (:data:`CLASSICAL`) or a model directory.
        label: Name in tables (default: the controller's or the directory's name).
        model_sha256: For a model, its zip's hash (part of the job key, so a
            retrained model is never mistaken for the old one); filled by :meth:`model`.
    """

    name: str
    label: str = ""
    model_sha256: str = ""

    @classmethod
    def classical(cls, name: str) -> PolicySpec:
        """A classical controller by name.

        Raises:
            ValueError: If the name is unknown (lists the controllers).
        """
        if name not in CLASSICAL:
            raise ValueError(f"unknown controller {name!r}; choose one of {list(CLASSICAL)}")
        return cls(name=name, label=name)

    @classmethod
    def model(cls, directory: str | Path) -> PolicySpec:
        """A trained model directory (its manifest is read, nothing unpickled)."""
        manifest = read_manifest(directory)
        path = Path(directory).resolve()
        return cls(name=str(path), label=path.name, model_sha256=manifest["sha256"])

    @property
    def is_model(self) -> bool:
        return bool(self.model_sha256)


@dataclass(frozen=True)
class Job:
    """One episode to evaluate.

    Attributes:
        policy: What acts.
        scenario: Scenario name.
        seed: Reset seed.
        env_id: Env id for a classical policy (a model brings its own).
        env_kwargs: Env keyword arguments for a classical policy, as sorted (key, value) pairs.
        keep_trace: Keep a decimated error trace in the record (for figures).
    """

    policy: PolicySpec
    scenario: str
    seed: int
    env_id: str = "PumaTrackingOuterLoop-v0"
    env_kwargs: tuple[tuple[str, Any], ...] = field(default_factory=tuple)
    keep_trace: bool = False

    def to_json(self) -> dict[str, Any]:
        # The scenario's content hash and the package version are part of the key: a
        # changed scenario or a new release never reuses an old result.
        return {
            "policy": {"name": self.policy.name, "label": self.policy.label, "sha256": self.policy.model_sha256},
            "scenario": self.scenario,
            "scenario_hash": puma_envs.SCENARIOS[self.scenario].hash,
            "version": puma_envs.__version__,
            "seed": self.seed,
            "env_id": self.env_id,
            "env_kwargs": dict(self.env_kwargs),
            "keep_trace": self.keep_trace,
        }

    @property
    def key(self) -> str:
        """SHA-256 (first 24 hex digits) of the job's description."""
        return hashlib.sha256(_canonical(self.to_json()).encode()).hexdigest()[:24]


def make_job(
    policy: PolicySpec,
    scenario: str,
    seed: int,
    env_id: str = "PumaTrackingOuterLoop-v0",
    env_kwargs: Mapping[str, Any] | None = None,
    keep_trace: bool = False,
) -> Job:
    """A :class:`Job` with its env kwargs frozen into sorted pairs."""
    return Job(policy, scenario, int(seed), env_id, tuple(sorted((env_kwargs or {}).items())), keep_trace)


def build_policy(job: Job) -> Any:
    """A fresh policy for one job (models are hash-checked by ``load_policy``)."""
    if job.policy.is_model:
        return load_policy(job.policy.name, name=job.policy.label)
    probe = gym.make(job.env_id, **dict(job.env_kwargs))
    try:
        return make_policy(job.policy.name, probe)
    finally:
        probe.close()


def _realized_mismatch(episode: Mapping[str, Any]) -> dict[str, float]:
    """Payload mass (kg) and mean link-inertia factor drawn for the episode (for robustness curves)."""
    out = {"payload_kg": 0.0, "inertia_scale": 1.0}
    for item in episode.get("mismatch", []):
        if item.get("kind") == "payload":
            out["payload_kg"] += float(item["mass"])
        elif item.get("kind") == "scale_inertia":
            out["inertia_scale"] *= float(np.mean(item["factor"]))
    return out


def summarize(job: Job, record: EpisodeRecord) -> dict[str, Any]:
    """The JSON-ready result of a job: metrics per joint and overall, the schedule's digest, optional trace."""
    metrics = episode_metrics(record)

    def clean(x: Any) -> Any:
        if isinstance(x, np.ndarray):
            return [None if not np.isfinite(v) else float(v) for v in x]
        return x

    result = {
        "key": job.key,
        "job": job.to_json(),
        "policy": job.policy.label or job.policy.name,
        "scenario": record.scenario,
        "seed": record.seed,
        "episode_digest": record.episode["digest"],
        "termination_reason": record.termination_reason,
        "steps": len(record.time),
        **_realized_mismatch(record.episode),
        **{k: clean(v) for k, v in metrics.items() if k != "step_time_us"},
    }
    if job.keep_trace:
        errors = record.error[TRACE_DECIMATION - 1 :: TRACE_DECIMATION]
        result["trace_time"] = record.time[TRACE_DECIMATION - 1 :: TRACE_DECIMATION].tolist()
        # A diverged episode may end in NaN, which JSON cannot hold: None marks it.
        result["trace_error"] = [[float(v) if np.isfinite(v) else None for v in row] for row in errors]
    return result


def run_job(job: Job) -> dict[str, Any]:
    """Build the env and a fresh policy, run the episode, summarize it (what every executor calls)."""
    policy = build_policy(job)
    record = run_episode(policy, job.scenario, job.seed, job.env_id, dict(job.env_kwargs), job.policy.label or None)
    return summarize(job, record)


class ResultsFile:
    """An append-only JSON-lines file of job results, keyed by :attr:`Job.key`.

    Each result is written as one complete line with a single ``write`` and
    flushed to disk. A line cut short by a kill is dropped (and truncated away)
    when the file is opened, so the file always holds whole records.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        self.records: dict[str, dict[str, Any]] = {}
        if path.exists():
            self._load()

    def _load(self) -> None:
        data = self.path.read_bytes()
        good = data.rfind(b"\n") + 1  # everything after the last newline is a cut-off write
        for number, line in enumerate(data[:good].splitlines(), start=1):
            if line.strip():
                try:
                    record = json.loads(line)
                    self.records[record["key"]] = record
                except (json.JSONDecodeError, KeyError, TypeError) as exc:
                    raise ValueError(f"{self.path}:{number}: not a result record ({exc}); move the file aside") from exc
        if good < len(data):
            with open(self.path, "r+b") as f:
                f.truncate(good)

    def __contains__(self, key: str) -> bool:
        return key in self.records

    def add(self, record: dict[str, Any]) -> None:
        line = (_canonical(record) + "\n").encode()
        with open(self.path, "ab") as f:
            f.write(line)
            f.flush()
            os.fsync(f.fileno())
        self.records[record["key"]] = record


def _iter_serial(jobs: list[Job]) -> Iterator[dict[str, Any]]:
    for job in jobs:
        yield run_job(job)


def _iter_process(jobs: list[Job], workers: int) -> Iterator[dict[str, Any]]:
    # spawn: a forked child would inherit torch's running threads (unsafe) and PyBullet clients.
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        futures = [pool.submit(run_job, job) for job in jobs]
        for future in as_completed(futures):
            yield future.result()


def _iter_ray(jobs: list[Job], workers: int) -> Iterator[dict[str, Any]]:
    """Jobs as Ray tasks: on the cluster named by RAY_ADDRESS if set (or already connected), else a local one."""
    import ray

    started = False
    if not ray.is_initialized():
        if os.environ.get("RAY_ADDRESS"):
            ray.init()
        else:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        started = True
    try:
        task = ray.remote(num_cpus=1)(run_job)
        pending = [task.remote(job) for job in jobs]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        if started:
            ray.shutdown()


def run_jobs(
    jobs: Iterable[Job],
    results: ResultsFile,
    executor: str = "serial",
    workers: int = 1,
    progress: bool = True,
    on_result: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, dict[str, Any]]:
    """Run every job not yet in ``results``, appending each record as it finishes.

    Args:
        jobs: The jobs (duplicates run once).
        results: Where finished records live.
        executor: One of :data:`EXECUTORS`.
        workers: Worker processes for ``process``; CPUs of the local cluster ``ray`` starts
            (ignored when RAY_ADDRESS names an existing cluster).
        progress: Show a progress bar (episodes done, rate, ETA).
        on_result: Called with each new record.

    Returns:
        The records of ``jobs`` by key (old and new).

    Raises:
        ValueError: If the executor or worker count is not allowed.
    """
    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {EXECUTORS}, got {executor!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    unique = {job.key: job for job in jobs}
    todo = [job for key, job in unique.items() if key not in results]
    if executor == "serial":
        stream = _iter_serial(todo)
    elif executor == "process":
        stream = _iter_process(todo, workers)
    else:
        stream = _iter_ray(todo, workers)
    bar = None
    if progress and todo:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), unit="episode", desc=f"{executor} x{workers}")
    for record in stream:
        results.add(record)
        if on_result is not None:
            on_result(record)
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    return {key: results.records[key] for key in unique}

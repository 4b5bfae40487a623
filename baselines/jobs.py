"""Evaluation jobs as data, and :func:`run_jobs`, which runs them into a results file.

A :class:`Job` is a frozen, picklable value -- which policy, which env, which
(scenario, seed) -- and its :meth:`Job.key` is a hash of exactly that. A worker
builds its own env and a fresh policy from the job (:func:`run_job`), so no
stateful policy ever serves two episodes and every executor
(:mod:`baselines.executors`) computes the same record. The records go to a
:class:`~baselines.results.ResultsFile`, which skips finished keys on a rerun.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import shutil
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import puma_envs
from baselines.code_digest import record_code_digest
from baselines.evaluate import EpisodeRecord, run_episode
from baselines.executors import execute
from baselines.metrics import episode_metrics
from baselines.results import EpisodeResult, ResultsFile, canonical_json
from baselines.sources import ClassicalSource, ModelSource, PolicySource, source_of
from controllers.registry import CONTROLLER_NAMES

CLASSICAL = CONTROLLER_NAMES
"""Names a classical :class:`PolicySpec` accepts (the controller registry's)."""

TRACE_DECIMATION = 5
"""Traces kept in a record hold every this many control periods."""


@dataclass(frozen=True)
class PolicySpec:
    """Which policy a job runs, and how reports group it.

    Attributes:
        source: Where the policy comes from (:mod:`baselines.sources`).
        label: Name in tables (default: the source's :attr:`~baselines.sources.PolicySource.default_label`).
        configuration: For a model, the name of its training configuration: the
            directory's name without a trailing ``-s<seed>``; models of one
            configuration are reported together over their seeds.
        configuration_key: For a model, a hash of its manifest's configuration without the seed.
        residual_on: For a residual model, its classical base law (reports compare it with that law).
        residual_budget: For a residual trained with an error budget (rad), that budget: on the nominal arm
            the residual moves the error by at most about this much, whatever the network does.
        budget: For a model, its policy period and training cost
            (:func:`~baselines.learning.learned.training_budget`), as sorted pairs.
    """

    source: PolicySource
    label: str = ""
    configuration: str = ""
    configuration_key: str = ""
    residual_on: str = ""
    residual_budget: float = 0.0
    budget: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self) -> None:
        if not self.label:
            object.__setattr__(self, "label", self.source.default_label)

    @property
    def name(self) -> str:
        """What the source names (a law, an absolute path, a factory spec)."""
        return self.source.name

    @property
    def model_sha256(self) -> str:
        """The source's content digest: part of the job key, so a retrained model is never taken for the old one."""
        return self.source.digest()

    @property
    def options(self) -> tuple[tuple[str, float], ...]:
        """The law's changed design fields (a classical source's; empty for every other kind)."""
        return self.source.design_options

    @classmethod
    def external(cls, spec: str, label: str = "") -> PolicySpec:
        """Any spec string :func:`baselines.sources.spec_kind` recognizes, keyed by its content digest.

        Raises:
            ValueError: If the spec names nothing accepted (the message lists what is).
        """
        source = source_of(spec)
        return cls(source, label or source.default_label, **source.spec_fields())

    @classmethod
    def classical(cls, name: str, options: Mapping[str, float] | None = None, label: str = "") -> PolicySpec:
        """A classical controller by name, optionally ``pfc`` with a changed design.

        Args:
            name: One of :data:`CLASSICAL`.
            options: For ``pfc`` only: fields of :class:`~controllers.pfc.PFCDesign`
                among its registry entry's ``design_options`` (:data:`controllers.registry.PFC_DESIGN_OPTIONS`;
                the rest keep the paper's design).
            label: Name in tables (default: ``name``).

        Raises:
            ValueError: If the name or an option is not allowed (the message lists what is).
        """
        return cls(ClassicalSource(name, tuple(sorted(dict(options or {}).items()))), label)

    @classmethod
    def model(cls, directory: str | Path) -> PolicySpec:
        """A trained model directory (its manifest is read, nothing unpickled)."""
        source = ModelSource.of(Path(directory).resolve())
        return cls(source, source.default_label, **source.spec_fields())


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
        files_at: Where a worker unpacked the policy's files, when not where the source names them
            (another machine); not part of the job's description or key.
    """

    policy: PolicySpec
    scenario: str
    seed: int
    env_id: str = puma_envs.DEFAULT_ENV_ID
    env_kwargs: tuple[tuple[str, Any], ...] = field(default_factory=tuple)
    keep_trace: bool = False
    files_at: str = field(default="", compare=False)

    def to_json(self) -> dict[str, Any]:
        # The scenario's content hash, the package version and the digest of the code that
        # computes records are part of the key: a changed scenario, release or controller
        # never reuses an old result.
        return {
            "policy": {
                # The directory's (or file's) name, never its path: the same model in another
                # checkout has the same job, and its content enters the key by its hash.
                "name": self.policy.source.recorded_name,
                "label": self.policy.label,
                "sha256": self.policy.model_sha256,
                # Only when set, so the keys of plain controllers' jobs stay what they were.
                **({"options": dict(self.policy.options)} if self.policy.options else {}),
                **({"configuration": self.policy.configuration} if self.policy.configuration else {}),
                **({"residual_on": self.policy.residual_on} if self.policy.residual_on else {}),
                **({"residual_budget": self.policy.residual_budget} if self.policy.residual_budget else {}),
                **({"kind": self.policy.source.recorded_kind} if self.policy.source.recorded_kind else {}),
                **({"budget": dict(self.policy.budget)} if self.policy.budget else {}),
            },
            "scenario": self.scenario,
            "scenario_hash": puma_envs.SCENARIOS[self.scenario].hash,
            "version": puma_envs.__version__,
            # The code that computes the record: a changed env, controller or evaluator is a new job.
            "code": record_code_digest(),
            "seed": self.seed,
            "env_id": self.env_id,
            "env_kwargs": dict(self.env_kwargs),
            "keep_trace": self.keep_trace,
        }

    @property
    def key(self) -> str:
        """SHA-256 (first 24 hex digits) of the job's description."""
        return hashlib.sha256(canonical_json(self.to_json()).encode()).hexdigest()[:24]

    def describe(self) -> str:
        """How errors name the job: its policy, scenario and seed."""
        return f"job {self.policy.label or self.policy.name} on {self.scenario} seed {self.seed}"

    def shipment(self) -> tuple[str, dict[str, bytes]] | None:
        """The policy's files for a worker on another machine (:class:`~baselines.executors.Shipped`).

        Raises:
            ValueError: If the policy is a Python object of this process.
        """
        if not self.policy.source.portable:
            raise ValueError(f"policy {self.policy.label!r} is a Python object of this process: run it serially")
        bundle = policy_bundle(self)
        return None if bundle is None else (self.policy.name, bundle)

    def arrived(self, bundle: dict[str, bytes]) -> Job:
        """The job with its policy's files unpacked from ``bundle`` on this machine (:func:`unpacked`)."""
        return unpacked(self, bundle)


def make_job(
    policy: PolicySpec,
    scenario: str,
    seed: int,
    env_id: str = puma_envs.DEFAULT_ENV_ID,
    env_kwargs: Mapping[str, Any] | None = None,
    keep_trace: bool = False,
) -> Job:
    """A :class:`Job` with its env kwargs frozen into sorted pairs."""
    return Job(policy, scenario, int(seed), env_id, tuple(sorted((env_kwargs or {}).items())), keep_trace)


def build_policy(job: Job) -> Any:
    """A fresh policy for one job, from its source (read from ``job.files_at`` when a worker unpacked it there)."""
    source = job.policy.source.located(Path(job.files_at)) if job.files_at else job.policy.source
    return source.build(job.env_id, dict(job.env_kwargs), job.scenario, job.policy.label)


def _realized_mismatch(episode: Mapping[str, Any]) -> dict[str, float]:
    """Payload mass (kg) and mean link-inertia factor drawn for the episode (for robustness curves)."""
    out = {"payload_kg": 0.0, "inertia_scale": 1.0}
    for item in episode.get("mismatch", []):
        if item.get("kind") == "payload":
            out["payload_kg"] += float(item["mass"])
        elif item.get("kind") == "scale_inertia":
            out["inertia_scale"] *= float(np.mean(item["factor"]))
    return out


def summarize(job: Job, record: EpisodeRecord) -> EpisodeResult:
    """The JSON-ready result of a job: metrics per joint and overall, the schedule's digest, optional trace."""
    metrics = episode_metrics(record)

    def clean(x: Any) -> Any:
        if isinstance(x, np.ndarray):
            return [None if not np.isfinite(v) else float(v) for v in x]
        return x

    trace: dict[str, Any] = {}
    if job.keep_trace:
        errors = record.error[TRACE_DECIMATION - 1 :: TRACE_DECIMATION]
        trace["trace_time"] = record.time[TRACE_DECIMATION - 1 :: TRACE_DECIMATION].tolist()
        # A diverged episode may end in NaN, which JSON cannot hold: None marks it.
        trace["trace_error"] = [[float(v) if np.isfinite(v) else None for v in row] for row in errors]
    mismatch = _realized_mismatch(record.episode)
    return EpisodeResult(
        key=job.key,
        job=job.to_json(),
        policy=job.policy.label or job.policy.name,
        scenario=record.scenario,
        seed=record.seed,
        episode_digest=record.episode["digest"],
        termination_reason=record.termination_reason,
        steps=len(record.time),
        payload_kg=mismatch["payload_kg"],
        inertia_scale=mismatch["inertia_scale"],
        **{k: clean(v) for k, v in metrics.items() if k != "step_time_us"},
        **trace,
    )


def run_job_record(job: Job) -> EpisodeRecord:
    """Build the env and a fresh policy and run the episode: its full record."""
    policy = build_policy(job)
    return run_episode(policy, job.scenario, job.seed, job.env_id, dict(job.env_kwargs), job.policy.label or None)


def run_job(job: Job) -> EpisodeResult:
    """Run the episode and summarize it (what every executor calls for :func:`run_jobs`)."""
    return summarize(job, run_job_record(job))


BUNDLE_CACHE = "puma-envs-bundles"
"""Directory (under the system's temporary directory) where a worker unpacks the model files it was sent."""


def policy_bundle(job: Job) -> dict[str, bytes] | None:
    """The files a worker on another machine needs to rebuild the job's policy, as bytes; None if none are needed.

    The source says which (:meth:`~baselines.sources.PolicySource.files`): a model
    directory's manifest and zip, an SB3 zip and its ``vecnormalize.pkl``, a zoo
    run's zip and saved config. Keys are paths relative to the policy's root; the
    key "" holds what the source names, relative to the root.
    """
    files = job.policy.source.files()
    if files is None:
        return None
    root, target, names = files
    bundle = {"": target.encode()}
    for name in names:
        path = root / name
        if path.is_file():
            bundle[name] = path.read_bytes()
    return bundle


def unpacked(job: Any, bundle: dict[str, bytes] | None) -> Any:
    """``job`` with its policy's files unpacked from ``bundle`` on this machine (unchanged without a bundle).

    The files go once per machine under a directory named by their hash; the
    job's key stays the original's, so its record is the same.
    """
    if bundle is None:
        return job
    import tempfile

    digest = hashlib.sha256(canonical_json({k: hashlib.sha256(v).hexdigest() for k, v in bundle.items()}).encode())
    root = Path(tempfile.gettempdir()) / BUNDLE_CACHE / digest.hexdigest()[:24]
    if not root.exists():
        staging = root.with_name(root.name + f".{os.getpid()}")
        for name, data in bundle.items():
            if name:
                (staging / name).parent.mkdir(parents=True, exist_ok=True)
                (staging / name).write_bytes(data)
        try:
            os.replace(staging, root)
        except OSError:  # another worker got there first: its copy is the same bytes
            shutil.rmtree(staging, ignore_errors=True)
    return dataclasses.replace(job, files_at=str((root / bundle[""].decode()).resolve()))


def run_jobs(
    jobs: Iterable[Job],
    results: ResultsFile,
    executor: str = "serial",
    workers: int = 1,
    progress: bool = True,
    on_result: Callable[[EpisodeResult], None] | None = None,
    work: Callable[[Job], EpisodeResult] = run_job,
) -> dict[str, EpisodeResult]:
    """Run every job not yet in ``results``, appending each record as it finishes.

    Args:
        jobs: The jobs (duplicates run once).
        results: Where finished records live.
        executor: One of :data:`baselines.executors.EXECUTORS`.
        workers: Worker processes for ``process``; CPUs of the local cluster ``ray`` starts
            (ignored when RAY_ADDRESS names an existing cluster).
        progress: Show a progress bar (episodes done, rate, ETA).
        on_result: Called with each new record.
        work: What computes a record (default :func:`run_job`; anything else must pickle
            for ``process`` and ``ray``).

    Returns:
        The records of ``jobs`` by key (old and new).

    Raises:
        ValueError: If the executor or worker count is not allowed.
    """
    unique = {job.key: job for job in jobs}
    todo = [job for key, job in unique.items() if key not in results]
    stream = execute(work, todo, executor, workers)
    bar = None
    if progress and todo:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), unit="episode", desc=f"{executor} x{workers}")
    for _, record in stream:
        results.add(record)
        if on_result is not None:
            on_result(record)
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    return {key: results.records[key] for key in unique}

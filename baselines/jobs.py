"""Evaluation jobs as data, executors that run them, and a results file that survives interruption.

A :class:`Job` is a frozen, picklable value -- which policy, which env, which
(scenario, seed) -- and its :meth:`Job.key` is a hash of exactly that. A worker
builds its own env and a fresh policy from the job (:func:`run_job`), so no
stateful policy ever serves two episodes and every executor computes the same
record. :class:`ResultsFile` appends one JSON line per finished job and skips
finished keys on a rerun.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import multiprocessing
import os
import re
import shutil
from collections.abc import Callable, Iterable, Iterator, Mapping
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import puma_envs
from baselines.code_digest import record_code_digest
from baselines.evaluate import EpisodeRecord, run_episode
from baselines.learning.learned import read_manifest, training_budget
from baselines.metrics import episode_metrics
from baselines.results import EpisodeResult
from baselines.sources import ClassicalSource, ModelSource, PolicySource, source_of
from controllers.registry import CONTROLLER_NAMES

CLASSICAL = CONTROLLER_NAMES
"""Names a classical :class:`PolicySpec` accepts (the controller registry's)."""

EXECUTORS = ("serial", "process", "ray")
"""Executors :func:`run_jobs` knows."""

TRACE_DECIMATION = 5
"""Traces kept in a record hold every this many control periods."""


def _canonical(data: Any) -> str:
    return json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)


def configuration_key(manifest: Mapping[str, Any]) -> str:
    """SHA-256 (16 hex digits) of what a model was trained with (algorithm, stack, config), its seed left out.

    The config has every ``puma-train`` option, those its manifest predates at their defaults, so seeds
    trained before and after an option was added still share the key.

    A student of ``puma-train imitate`` is described by its imitation settings; its network action scale
    is left out with the seed, since each seed measures it on its own episodes.
    """
    from baselines.learning.config import option_defaults

    # An option added after a seed was trained is at its default there: filled in, as a resumed run reads it.
    recorded = {**option_defaults(), **manifest.get("config", {})}
    config = {k: v for k, v in recorded.items() if k != "seed"}
    stack = manifest.get("stack")
    imitation = manifest.get("imitation")
    if imitation is not None:
        # A student's settings; its action scale and the rest are measured from its own seed's episodes.
        derived = ("seed", "samples", "env_steps", "wall_seconds", "history")
        config = {k: v for k, v in imitation.items() if k not in derived}
        stack = {k: v for k, v in (stack or {}).items() if k != "network_accel"}
    described = {"algorithm": manifest.get("algorithm"), "stack": stack, "config": config}
    return hashlib.sha256(_canonical(described).encode()).hexdigest()[:16]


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
        """A classical source's changed design fields (empty otherwise)."""
        return getattr(self.source, "options", ())

    @classmethod
    def external(cls, spec: str, label: str = "") -> PolicySpec:
        """Any spec string :func:`baselines.sources.spec_kind` recognizes, keyed by its content digest.

        Raises:
            ValueError: If the spec names nothing accepted (the message lists what is).
        """
        source = source_of(spec)
        if isinstance(source, ModelSource):
            return dataclasses.replace(cls.model(source.path), label=label or Path(source.path).name)
        return cls(source, label)

    @classmethod
    def classical(cls, name: str, options: Mapping[str, float] | None = None, label: str = "") -> PolicySpec:
        """A classical controller by name, optionally ``pfc`` with a changed design.

        Args:
            name: One of :data:`CLASSICAL`.
            options: For ``pfc`` only: fields of :class:`~controllers.pfc.PFCDesign`
                among :data:`baselines.sources.PFC_OPTIONS` (the rest keep the paper's design).
            label: Name in tables (default: ``name``).

        Raises:
            ValueError: If the name or an option is not allowed (the message lists what is).
        """
        return cls(ClassicalSource(name, tuple(sorted(dict(options or {}).items()))), label)

    @classmethod
    def model(cls, directory: str | Path) -> PolicySpec:
        """A trained model directory (its manifest is read, nothing unpickled)."""
        manifest = read_manifest(directory)
        path = Path(directory).resolve()
        return cls(
            ModelSource.of(path),
            label=path.name,
            configuration=re.sub(r"-s\d+$", "", path.name),
            configuration_key=configuration_key(manifest),
            residual_on=str(manifest.get("stack", {}).get("residual_on") or ""),
            residual_budget=float(manifest.get("config", {}).get("residual_budget") or 0.0),
            budget=tuple(sorted(training_budget(manifest).items())),
        )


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
    env_id: str = "PumaTrackingOuterLoop-v0"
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

    digest = hashlib.sha256(_canonical({k: hashlib.sha256(v).hexdigest() for k, v in bundle.items()}).encode())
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


def _run_unpacked(work: Callable[[Any], Any], job: Any, bundle: dict[str, bytes] | None) -> Any:
    """A Ray task: ``work`` on the job with its policy's files unpacked here."""
    return work(unpacked(job, bundle))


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
        line = (_canonical(record.to_json()) + "\n").encode()
        with open(self.path, "ab") as f:
            f.write(line)
            f.flush()
            os.fsync(f.fileno())
        self.records[record.key] = record


def _one_thread_per_worker() -> None:
    """Worker start: torch (imported later, for a learned policy) takes one thread, not one per core.

    N workers with N threads each would oversubscribe the cores (Ray does the
    same for its tasks).
    """
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("MKL_NUM_THREADS", "1")


class JobError(RuntimeError):
    """A job failed; the message names its policy, scenario and seed, and the cause."""


def job_failure(job: Any, exc: BaseException) -> JobError:
    """The error that reports ``exc`` as the failure of ``job`` (a :class:`Job`, or any work item's ``describe()``)."""
    if isinstance(job, Job):
        what = f"job {job.policy.label or job.policy.name} on {job.scenario} seed {job.seed}"
    else:
        what = job.describe()
    return JobError(f"{what} failed: {type(exc).__name__}: {exc}")


def _iter_serial(work: Callable[[Any], Any], jobs: list[Any]) -> Iterator[tuple[Any, Any]]:
    for job in jobs:
        try:
            result = work(job)
        except Exception as exc:
            raise job_failure(job, exc) from exc
        yield job, result


def _iter_process(work: Callable[[Any], Any], jobs: list[Any], workers: int) -> Iterator[tuple[Any, Any]]:
    # spawn: a forked child would inherit torch's running threads (unsafe) and PyBullet clients.
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_one_thread_per_worker) as pool:
        futures = {pool.submit(work, job): job for job in jobs}
        try:
            for future in as_completed(futures):
                try:
                    result = future.result()
                except Exception as exc:
                    raise job_failure(futures[future], exc) from exc
                yield futures[future], result
        except BaseException:
            # A failed job (or a stopped consumer) ends the run: queued jobs never start.
            pool.shutdown(wait=True, cancel_futures=True)
            raise


def _iter_ray(work: Callable[[Any], Any], jobs: list[Any], workers: int) -> Iterator[tuple[Any, Any]]:
    """Jobs as Ray tasks: on the cluster named by RAY_ADDRESS if set (or already connected), else a local one."""
    if not os.environ.get("RAY_ADDRESS"):
        # A local instance stays on loopback: without this, read when ray is first imported,
        # Ray 2.60 advertises the machine's interface address (measured).
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    import ray

    started = False
    if not ray.is_initialized():
        if os.environ.get("RAY_ADDRESS"):
            ray.init()
        else:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        started = True
    try:
        # A worker may run on a machine without the driver's files: each policy's files travel as
        # bytes through the object store, one copy per distinct policy.
        task = ray.remote(num_cpus=1)(_run_unpacked)
        refs: dict[str, Any] = {}
        pending = {}
        for job in jobs:
            if not isinstance(job, Job):  # another work item (a training run): it carries what it needs
                pending[task.remote(work, job, None)] = job
                continue
            if not job.policy.source.portable:
                raise ValueError(f"policy {job.policy.label!r} is a Python object of this process: run it serially")
            bundle = policy_bundle(job)
            if bundle is not None and job.policy.name not in refs:
                refs[job.policy.name] = ray.put(bundle)
            pending[task.remote(work, job, refs.get(job.policy.name))] = job
        try:
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                job = pending.pop(done[0])
                try:
                    result = ray.get(done[0])
                except Exception as exc:
                    raise job_failure(job, exc) from exc
                yield job, result
        except BaseException:
            for ref in pending:  # a failed job ends the run: the rest are cancelled
                ray.cancel(ref, force=True)
            raise
    finally:
        if started:
            ray.shutdown()


def execute(
    work: Callable[[Any], Any], jobs: list[Any], executor: str = "serial", workers: int = 1
) -> Iterator[tuple[Any, Any]]:
    """``(job, work(job))`` for every job, in completion order, on the chosen executor.

    ``work`` must be a module-level function (it is pickled to the workers). The jobs are
    :class:`Job` values, or other picklable work items with a ``describe()`` for error messages
    (``puma-train sweep``'s runs).

    Raises:
        ValueError: If the executor or worker count is not allowed.
    """
    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {EXECUTORS}, got {executor!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    if executor == "serial":
        return _iter_serial(work, jobs)
    if executor == "process":
        return _iter_process(work, jobs, workers)
    return _iter_ray(work, jobs, workers)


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
        executor: One of :data:`EXECUTORS`.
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

"""Executors: run picklable work items one by one, in local processes or as Ray tasks.

:func:`execute` yields ``(item, work(item))`` in completion order on any of
:data:`EXECUTORS`, with the same guarantees on each: a failed item ends the
run (queued items never start) with a :class:`JobError` that names it, and a
worker takes one torch thread. What an item is stays with its owner: it names
itself by ``describe()`` (any object without one is named by its ``repr``),
and an item whose worker needs files from this machine is :class:`Shipped`:
it says which files (:meth:`Shipped.shipment`) and how it reads them once they
are unpacked where the worker runs (:meth:`Shipped.arrived`). Benchmark jobs
(:class:`baselines.jobs.Job`), ``puma-train sweep``'s runs and the gain grid's
cells all run here.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, Protocol, runtime_checkable

EXECUTORS = ("serial", "process", "ray")
"""Executors :func:`execute` knows."""


@runtime_checkable
class Shipped(Protocol):
    """A work item whose worker on another machine needs files of this one (a model's zip and manifest)."""

    def shipment(self) -> tuple[str, dict[str, bytes]] | None:
        """(a name items sharing the files share, the files as bytes), or None when no files are needed.

        Raises:
            ValueError: If the item cannot leave this process at all.
        """
        ...

    def arrived(self, bundle: dict[str, bytes]) -> Any:
        """The item as a worker runs it, with ``bundle`` unpacked on the worker's machine."""
        ...


def describe(item: Any) -> str:
    """How errors name a work item: its ``describe()``, else its ``repr``."""
    method = getattr(item, "describe", None)
    return method() if callable(method) else repr(item)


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
    """The error that reports ``exc`` as the failure of work item ``job`` (named by :func:`describe`)."""
    return JobError(f"{describe(job)} failed: {type(exc).__name__}: {exc}")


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
        task = ray.remote(num_cpus=1)(_run_arrived)
        refs: dict[str, Any] = {}
        pending = {}
        for job in jobs:
            shipment = job.shipment() if isinstance(job, Shipped) else None
            if shipment is not None and shipment[0] not in refs:
                refs[shipment[0]] = ray.put(shipment[1])
            pending[task.remote(work, job, None if shipment is None else refs[shipment[0]])] = job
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


def _run_arrived(work: Callable[[Any], Any], job: Any, bundle: dict[str, bytes] | None) -> Any:
    """A Ray task: ``work`` on the item, with its files unpacked here when it shipped any."""
    return work(job if bundle is None else job.arrived(bundle))


def execute(
    work: Callable[[Any], Any], jobs: list[Any], executor: str = "serial", workers: int = 1
) -> Iterator[tuple[Any, Any]]:
    """``(job, work(job))`` for every job, in completion order, on the chosen executor.

    ``work`` must be a module-level function (it is pickled to the workers), and the jobs
    picklable work items (see the module doc).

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

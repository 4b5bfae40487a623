"""``puma-bench throughput``: episodes per second of the comparison's jobs at 1 and N worker processes.

Runs the classical controllers on an evaluation suite through the same job
executor as ``puma-bench compare``, into throw-away results files. The worker
counts are measured in interleaved rounds (1, N, 1, N, ...): this machine's
speed drifts by tens of percent from minute to minute, and a ratio of two runs
made back to back is what stays meaningful. Each round's ratio is reported, and
their median (JSON and a Markdown table).
"""

from __future__ import annotations

import json
import multiprocessing
import statistics
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import puma_envs
from baselines.bench.compare import ENV_ID
from baselines.jobs import Job, PolicySpec, make_job, run_job, run_jobs
from baselines.report import markdown_table
from baselines.results import ResultsFile
from controllers.registry import CONTROLLER_NAMES


def suite_jobs(suite: str) -> list[Job]:
    """Every classical controller on every episode of the suite."""
    return [
        make_job(PolicySpec.classical(name), scenario, seed, ENV_ID)
        for scenario, seed in puma_envs.evaluation_suite(suite)
        for name in CONTROLLER_NAMES
    ]


def wall_time(jobs: list[Job], workers: int, executor: str = "process") -> float:
    """Seconds to run the jobs from scratch (pool start-up included) into a throw-away results file."""
    with tempfile.TemporaryDirectory() as tmp:
        tic = time.perf_counter()
        run_jobs(jobs, ResultsFile(Path(tmp) / "r.jsonl"), executor, workers, progress=False)
        return time.perf_counter() - tic


def _run_serially(jobs: list[Job]) -> None:
    for job in jobs:
        run_job(job)


def copies_wall_time(jobs: list[Job], processes: int) -> float:
    """Seconds for ``processes`` independent spawned processes to run *all* the jobs each, at the same time.

    No pool, no results, no partition to balance: N copies of the same work side
    by side measure the machine's own parallel capacity for it, the reference
    the executor's ratio is to be read against (N x one copy's time / this).
    """
    context = multiprocessing.get_context("spawn")
    tic = time.perf_counter()
    children = [context.Process(target=_run_serially, args=(jobs,)) for _ in range(processes)]
    for child in children:
        child.start()
    for child in children:
        child.join()
        if child.exitcode != 0:
            raise RuntimeError(f"a split-run process exited with code {child.exitcode}")
    return time.perf_counter() - tic


def measure(suite: str, workers: Sequence[int], rounds: int = 3, executor: str = "process") -> list[dict[str, Any]]:
    """Wall times of the suite's classical jobs per worker count over interleaved rounds.

    Returns:
        One row per worker count: every round's wall time, the median, episodes/s
        at the median, and each round's ratio of throughput to the first count's
        (same round) with their median, min and max.
    """
    if len(set(workers)) != len(workers):
        raise ValueError(f"worker counts must be distinct, got {list(workers)}")
    jobs = suite_jobs(suite)
    walls: dict[str, list[float]] = {f"{n}": [] for n in workers}
    copies = f"{max(workers)} copies (machine)"
    walls[copies] = []
    for _ in range(rounds):
        for n in workers:
            walls[f"{n}"].append(wall_time(jobs, n, executor))
        walls[copies].append(copies_wall_time(jobs, max(workers)))
    base = walls[f"{workers[0]}"]
    rows = []
    for name, times in walls.items():
        # The copies row did max(workers) times the work: its throughput counts all of it.
        work = max(workers) if name == copies else 1
        ratios = [work * b / w for b, w in zip(base, times, strict=True)]
        median = statistics.median(times)
        rows.append(
            {
                "workers": name,
                "episodes": work * len(jobs),
                "wall_s": times,
                "median_wall_s": median,
                "episodes_per_s": work * len(jobs) / median,
                "ratio_to_first": statistics.median(ratios),
                "ratio_min": min(ratios),
                "ratio_max": max(ratios),
                "ratios": ratios,
            }
        )
    return rows


def run(out: Path, suite: str = "robustness", workers: Sequence[int] = (1, 2), rounds: int = 3) -> str:
    """Measure, write ``throughput.json`` and ``throughput.md``; return the Markdown table."""
    out.mkdir(parents=True, exist_ok=True)
    rows = measure(suite, workers, rounds)
    (out / "throughput.json").write_text(json.dumps({"suite": suite, "rounds": rounds, "rows": rows}, indent=2) + "\n")
    table = markdown_table(
        ["workers", "episodes", "median wall time (s)", "episodes/s", f"× {workers[0]} worker(s), median", "min–max"],
        [
            [
                r["workers"],
                r["episodes"],
                r["median_wall_s"],
                r["episodes_per_s"],
                r["ratio_to_first"],
                f"{r['ratio_min']:.2f}–{r['ratio_max']:.2f}",
            ]
            for r in rows
        ],
    )
    (out / "throughput.md").write_text(
        f"Suite `{suite}`, classical controllers, process executor (spawn), {rounds} interleaved rounds;"
        f" made by `puma-bench throughput --out {out} --rounds {rounds}`. The row `{max(workers)} copies (machine)`"
        f" is {max(workers)} independent processes each running all the jobs at the same time, without the pool:"
        f" what this machine itself gives for {max(workers)}x the work.\n\n{table}\n"
    )
    return table

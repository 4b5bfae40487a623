"""``puma-bench throughput``: episodes per second of the comparison's jobs at 1 and N worker processes.

Runs the classical controllers on an evaluation suite through the same job
executor as ``puma-bench compare``, into throw-away results files, and reports
each worker count's rate and its ratio to one worker (JSON and a Markdown table).
"""

from __future__ import annotations

import json
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import puma_envs
from baselines.compare import CLASSICAL_ORDER, ENV_ID
from baselines.jobs import PolicySpec, ResultsFile, make_job, run_jobs
from baselines.report import markdown_table


def measure(suite: str, workers: Sequence[int], executor: str = "process") -> list[dict[str, Any]]:
    """Wall time and episodes/s of the suite's classical jobs for each worker count (fresh results each time)."""
    jobs = [
        make_job(PolicySpec.classical(name), scenario, seed, ENV_ID)
        for scenario, seed in puma_envs.evaluation_suite(suite)
        for name in CLASSICAL_ORDER
    ]
    rows = []
    for n in workers:
        with tempfile.TemporaryDirectory() as tmp:
            tic = time.perf_counter()
            run_jobs(jobs, ResultsFile(Path(tmp) / "r.jsonl"), executor, n, progress=False)
            wall = time.perf_counter() - tic
        rows.append({"workers": n, "episodes": len(jobs), "wall_s": wall, "episodes_per_s": len(jobs) / wall})
    base = rows[0]["episodes_per_s"]
    for row in rows:
        row["ratio_to_first"] = row["episodes_per_s"] / base
    return rows


def run(out: Path, suite: str = "robustness", workers: Sequence[int] = (1, 2)) -> str:
    """Measure, write ``throughput.json`` and ``throughput.md``; return the Markdown."""
    out.mkdir(parents=True, exist_ok=True)
    rows = measure(suite, workers)
    (out / "throughput.json").write_text(json.dumps({"suite": suite, "rows": rows}, indent=2) + "\n")
    table = markdown_table(
        ["workers", "episodes", "wall time (s)", "episodes/s", f"× {workers[0]} worker(s)"],
        [[r["workers"], r["episodes"], r["wall_s"], r["episodes_per_s"], r["ratio_to_first"]] for r in rows],
    )
    (out / "throughput.md").write_text(
        f"Suite `{suite}`, classical controllers, process executor (spawn).\n\n{table}\n"
    )
    return table

"""Give a comparison's records the keys of today's code, after checking a sample still reproduces.

Usage: python scripts/rekey_records.py docs/compare/records.jsonl --check 60

Every record's key includes the digest of the code that evaluation runs
(``baselines.code_digest``), so any edit there, even to a docstring, makes
``puma-bench compare`` recompute every episode. When an edit cannot change a
result (a new algorithm's loader, say), this script re-keys the old records
instead: it rebuilds the comparison's jobs, matches each old record to its job
by everything but the code digest (policy, scenario, seed, env arguments,
trace), and first re-runs ``--check`` records drawn at random from all of them
(two thirds are learned), refusing to write anything if a single measured field
differs. The file is replaced whole, never rewritten in place. Jobs
with no old record (a new model) are left for ``puma-bench compare`` to run.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

from baselines.bench.compare import comparison_jobs, shipped_models
from baselines.jobs import Job, run_job


def _identity(job: dict[str, Any]) -> str:
    return json.dumps({k: v for k, v in job.items() if k != "code"}, sort_keys=True)


def rekey(path: Path, check: int, seed: int = 0) -> str:
    """Re-key ``path`` in place (see the module docstring); returns a summary line."""
    lines = [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]
    jobs: dict[str, Job] = {_identity(job.to_json()): job for job in comparison_jobs(shipped_models())}
    matched: list[tuple[dict[str, Any], Job]] = []
    for record in lines:
        job = jobs.get(_identity(record["job"]))
        if job is None:
            raise SystemExit(f"rekey: a record has no job today ({record['job']}); run puma-bench compare instead")
        matched.append((record, job))
    rng = np.random.default_rng(seed)
    for index in rng.choice(len(matched), size=min(check, len(matched)), replace=False):
        record, job = matched[int(index)]
        fresh = json.loads(json.dumps(run_job(job).to_json()))  # as a records line reads back
        for name, value in record.items():
            if name not in ("job", "key") and fresh.get(name) != value:
                raise SystemExit(f"rekey: {job.policy.label} on {job.scenario} seed {job.seed}: {name} differs")
    text = "".join(
        json.dumps({**record, "job": job.to_json(), "key": job.key}, sort_keys=True, separators=(",", ":")) + "\n"
        for record, job in matched
    )
    staging = path.with_name(path.name + ".rekey")
    staging.write_text(text, encoding="utf-8")
    os.replace(staging, path)
    missing = len(jobs) - len({job.key for _, job in matched})
    return f"rekey: {len(matched)} records re-keyed ({check} re-run and equal); {missing} jobs have no record yet"


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("records", type=Path, help="a comparison's records.jsonl")
    parser.add_argument("--check", type=int, default=60, help="records re-run and compared first")
    args = parser.parse_args()
    print(rekey(args.records, args.check))
    sys.exit(0)

"""``puma-bench evaluate``: any policy on the standard suites, beside the shipped rows in the same tables.

The policy is a spec (:mod:`baselines.learning.external`) or, from Python, a factory
callable. Its episodes are the same (scenario, seed) pairs ``puma-bench compare``
runs, and its records have the same format; they go into ``OUT/records.jsonl``
(resumable, like compare's), and ``OUT/compare.md`` holds the comparison tables
with the shipped records of ``docs/compare/records.jsonl`` (or another file)
beside them. ``OUT/summary.json`` holds, per suite, the numbers a leaderboard needs.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

import puma_envs
from baselines.bench.compare import ENV_ID, SUITES, suite_jobs
from baselines.bench.pages import report
from baselines.jobs import Job, PolicySpec, run_jobs
from baselines.lock import exclusive
from baselines.results import EpisodeResult, ResultsFile, read_records
from baselines.sources import CallableSource

DEFAULT_BASELINE = Path("docs/compare/records.jsonl")
"""The shipped comparison's records, shown beside an evaluated policy."""

SUMMARY = "summary.json"
SUMMARY_SEED = 0
"""Seed of the bootstrap behind the summary's confidence intervals (fixed: the same records give the same file)."""


def evaluation_jobs(
    policy: PolicySpec, suites: Sequence[str], env_id: str = ENV_ID, env_kwargs: Mapping[str, Any] | None = None
) -> list[Job]:
    """One job per (scenario, seed) pair of each suite, as ``puma-bench compare`` lists them.

    Raises:
        ValueError: If a suite is unknown (the message lists the suites).
    """
    return suite_jobs([policy], suites, env_id, env_kwargs)


def suite_summary(records: Sequence[EpisodeResult], suite: str) -> dict[str, Any]:
    """One suite's leaderboard numbers from a policy's records on it.

    Returns:
        ``episodes``, ``diverged``, ``median_rms_error`` and ``iqm_rms_error`` (rad, a diverged
        episode scoring pi rad) with its 95 % bootstrap ``iqm_ci`` over episodes,
        ``median_rms_error_truncated`` (rad, a diverged episode's RMS error over the periods before
        it diverged) and ``max_error`` (rad).
    """
    from baselines.stats import episode_score, iqm, stratified_bootstrap_ci

    pairs = puma_envs.evaluation_suite(suite)
    by = {r.pair: r for r in records}
    rows = [by[p] for p in pairs if p in by]
    if not rows:
        return {"episodes": 0}
    scores = np.array([[episode_score(r) for r in rows]])
    # One policy: the interval resamples its episodes (each episode a run of one task).
    low, high = stratified_bootstrap_ci(scores.T, np.random.default_rng(SUMMARY_SEED))
    return {
        "episodes": len(rows),
        "diverged": int(sum(bool(r.diverged) for r in rows)),
        "median_rms_error": float(np.median(scores)),
        "median_rms_error_truncated": float(np.median([r.overall_rms_error for r in rows])),
        "iqm_rms_error": float(iqm(scores)),
        "iqm_ci": [float(low), float(high)],
        "max_error": float(max(r.overall_max_error for r in rows)),
    }


def _baseline_records(path: Path | None, suites: Sequence[str], label: str) -> list[EpisodeResult]:
    """The shipped records on the same suites (none if the file is absent), without rows of this label."""
    if path is None or not path.exists():
        return []
    wanted = {p for s in suites for p in puma_envs.evaluation_suite(s)}
    # Read only: the file may belong to a compare that is still appending (a cut last line is skipped).
    records, _ = read_records(path)
    return [r for r in records.values() if r.pair in wanted and r.policy != label]


def evaluate_policy(
    policy: str | Callable[[Any], Any],
    out: str | Path,
    suites: Sequence[str] = SUITES,
    label: str = "",
    env_id: str = ENV_ID,
    env_kwargs: Mapping[str, Any] | None = None,
    baseline: Path | None = DEFAULT_BASELINE,
    executor: str = "serial",
    workers: int = 1,
    progress: bool = False,
) -> dict[str, Any]:
    """Evaluate one policy on the standard suites; write records, tables and a summary into ``out``.

    Args:
        policy: A spec string (:data:`baselines.learning.external.SPEC_HELP`), or a callable that
            takes the env and returns an object with SB3's ``predict`` (run in this process).
        out: Output directory; a rerun skips the episodes already recorded there.
        suites: Suites of :data:`puma_envs.EVALUATION_SUITES` (default: compare's).
        label: The policy's name in the tables (default: from the spec).
        env_id: The env a factory or a bare SB3 zip acts in (a model or zoo run brings its own).
        env_kwargs: Its keyword arguments.
        baseline: Records to show beside it (None: none).
        executor: ``serial``, ``process`` or ``ray`` (a callable runs serially).
        workers: Workers for ``process`` and ``ray``.
        progress: Show a progress bar.

    Returns:
        The summary: per suite, :func:`suite_summary`.

    Raises:
        ValueError: If the spec, a suite or the label is not allowed.
        baselines.executors.JobError: If the policy fails in an episode; the message names the policy, scenario,
            seed and cause (records already written stay).
    """
    out = Path(out)
    with exclusive(out):
        results = ResultsFile(out / "records.jsonl")
        # A Python object need not pickle: it runs in this process.
        spec = PolicySpec(CallableSource(policy), label) if callable(policy) else PolicySpec.external(policy, label)
        jobs = evaluation_jobs(spec, suites, env_id, env_kwargs)
        portable = spec.source.portable
        run_jobs(jobs, results, executor if portable else "serial", workers if portable else 1, progress)
        mine = [results.records[job.key] for job in jobs]
        report(_baseline_records(baseline, suites, spec.label) + mine, out)
        summary = {
            "policy": spec.label,
            "spec": spec.name,
            "kind": spec.source.kind,
            "content_sha256": spec.model_sha256,
            "suites": {suite: suite_summary(mine, suite) for suite in suites},
        }
        (out / SUMMARY).write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
        return summary

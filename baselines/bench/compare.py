"""``puma-bench compare``: classical and learned policies on the same (scenario, seed) pairs.

Three phases: list the jobs (:func:`comparison_jobs`), run them through an
executor into a resumable results file (:func:`baselines.jobs.run_jobs`), then
render the pages from the records (:mod:`baselines.bench.pages`, which reads them
through :class:`~baselines.bench.records.RecordSet` and judges them with
:mod:`baselines.bench.verdict`).

Writes, into the output directory: ``records.jsonl`` (one line per episode),
``compare.md`` (tables), ``compare.csv`` (one row per episode) and
``tracking_error.png``, ``robustness_curves.png`` (RMS error against payload and
link-inertia scale, from the fixed-grid sweep families) and ``learning_curves.png``
(validation error of the RL-from-scratch models against env steps and simulated time).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import puma_envs
from baselines.bench.pages import HELD_OUT, plot_learning_curves, report
from baselines.bench.records import law_label
from baselines.jobs import CLASSICAL, Job, PolicySpec, make_job, run_jobs
from baselines.learning.manifest import MANIFEST
from baselines.results import ResultsFile
from controllers.registry import CONTROLLER_NAMES, RATE_AWARE

SUITES = tuple(puma_envs.EVALUATION_SUITES)
"""The suites ``puma-bench compare`` runs by default: every registered one."""
ENV_ID = puma_envs.DEFAULT_ENV_ID
"""Classical controllers run in outer-loop mode at the env defaults (PUMA peak torques, 1 kHz)."""


def shipped_models(root: Path | None = None) -> list[Path]:
    """Model directories under ``root`` that hold a manifest, sorted by name.

    By default ``models/`` in the working directory (a checkout), else the models
    installed with the package (``puma_models``, the same directory in the wheel).
    """
    if root is None:
        root = Path("models")
        if not root.is_dir():
            import puma_models

            root = Path(puma_models.__file__).parent
    return sorted(p.parent for p in root.glob(f"*/{MANIFEST}"))


def suite_jobs(
    policies: Sequence[PolicySpec],
    suites: Sequence[str],
    env_id: str = ENV_ID,
    env_kwargs: Mapping[str, Any] | None = None,
) -> list[Job]:
    """Every policy on every (scenario, seed) pair of every suite, in that order; paper episodes keep their traces.

    Raises:
        ValueError: If a suite is unknown (the message lists the suites).
    """
    unknown = [s for s in suites if s not in puma_envs.EVALUATION_SUITES]
    if unknown:
        raise ValueError(f"unknown suites {unknown}; choose from {sorted(puma_envs.EVALUATION_SUITES)}")
    return [
        make_job(policy, scenario, seed, env_id, env_kwargs, keep_trace=suite == "paper")
        for suite in suites
        for scenario, seed in puma_envs.evaluation_suite(suite)
        for policy in policies
    ]


LAW_PERIODS_MS = (5, 10)
"""Policy periods (ms, at the 1 ms control period) at which the rate-aware laws also run, as ``law@10ms`` rows."""


def period_jobs(suites: Sequence[str]) -> list[Job]:
    """The rate-aware laws (:data:`~controllers.registry.RATE_AWARE`) at :data:`LAW_PERIODS_MS` on the held-out suites.

    The other laws act every control period only and refuse longer periods, so they have no such rows.
    """
    held_out = [s for s in suites if s in HELD_OUT]
    jobs = []
    for period in LAW_PERIODS_MS:
        specs = [PolicySpec.classical(name, label=law_label(name, period)) for name in RATE_AWARE]
        jobs += suite_jobs(specs, held_out, env_kwargs={"action_repeat": period})
    return jobs


def comparison_jobs(models: Sequence[Path], suites: Sequence[str] = SUITES) -> list[Job]:
    """The classical laws and the models on every pair of every suite (:func:`suite_jobs`), then the
    rate-aware laws at the learners' periods (:func:`period_jobs`).

    Raises:
        ValueError: If a suite is unknown, two policies share a label, or one configuration's seeds differ in more.
    """
    policies = [PolicySpec.classical(name) for name in CONTROLLER_NAMES if name in CLASSICAL]
    policies += [PolicySpec.model(m) for m in models]
    labels = [p.label for p in policies]
    doubles = sorted({label for label in labels if labels.count(label) > 1})
    if doubles:
        raise ValueError(f"policy labels {doubles} appear twice; model directories need distinct names")
    keys: dict[str, set[str]] = {}
    for p in policies:
        if p.configuration:
            keys.setdefault(p.configuration, set()).add(p.configuration_key)
    mixed = sorted(name for name, k in keys.items() if len(k) > 1)
    if mixed:
        raise ValueError(
            f"model directories named {mixed} plus -s<seed> were trained with different settings;"
            " only the seed may differ within a configuration (rename one)"
        )
    return suite_jobs(policies, suites) + period_jobs(suites)


def run(
    out: Path,
    models: Sequence[Path],
    executor: str = "serial",
    workers: int = 1,
    suites: Sequence[str] = SUITES,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> str:
    """List, run (resuming ``out/records.jsonl``) and report the comparison."""
    from baselines.lock import exclusive

    jobs = comparison_jobs(models, suites)
    with exclusive(out):
        results = ResultsFile(out / "records.jsonl")
        done = sum(job.key in results for job in jobs)
        log(f"compare: {len(jobs)} episodes, {done} already in {out / 'records.jsonl'}")
        records = run_jobs(jobs, results, executor, workers, progress)
        ordered = [records[job.key] for job in jobs]
        text = report(ordered, out)
        plot_learning_curves(models, out / "learning_curves.png")
        return text

"""``puma-bench compare``: classical and learned policies on the same (scenario, seed) pairs.

Three phases: list the jobs (:func:`comparison_jobs`), run them through an
executor into a resumable results file (:func:`baselines.jobs.run_jobs`), then
build every table and figure from the records with pure functions.

Writes, into the output directory: ``records.jsonl`` (one line per episode),
``compare.md`` (tables), ``compare.csv`` (one row per episode) and
``tracking_error.png``, ``robustness_curves.png`` (RMS error against payload and
link-inertia scale, from the fixed-grid sweep families).
"""

from __future__ import annotations

import csv
import dataclasses
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import puma_envs
from baselines.jobs import CLASSICAL, Job, PolicySpec, ResultsFile, make_job, run_jobs
from baselines.learning.learned import ALGORITHMS, MANIFEST
from baselines.report import markdown_table
from baselines.results import EpisodeResult
from baselines.stats import episode_score
from controllers.registry import CONTROLLER_NAMES, RATE_AWARE

SUITES = (
    "paper",
    "robustness",
    "generalization",
    "sweep-payload",
    "sweep-inertia",
    "robustness-realistic",
    "generalization-realistic",
)
HELD_OUT = ("robustness", "generalization", "robustness-realistic", "generalization-realistic")
"""The held-out suites that get a table of their own."""
REALISTIC_SUITES = ("robustness-realistic", "generalization-realistic")
"""Suites on the realistic arm: learned models trained on the paper arm run there as they are."""
MODEL_BASED = ("adaptive-ctc", "dob-ctc")
"""The laws that learn or estimate what the model misses, judged by :func:`classical_target_check`."""
CLASSICAL_TARGET = 0.1
"""The model-based laws' target: median RMS error on ``robustness`` and RMS error on
``paper-model-error`` at most this fraction of ``pfc-robust``'s."""
CLASSICAL_ORDER = CONTROLLER_NAMES
ENV_ID = "PumaTrackingOuterLoop-v0"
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


def law_label(name: str, period_ms: float) -> str:
    """A classical law's row at a policy period: its name at the 1 ms control period, ``name@10ms`` otherwise."""
    return name if period_ms == 1 else f"{name}@{period_ms:g}ms"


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
    policies = [PolicySpec.classical(name) for name in CLASSICAL_ORDER if name in CLASSICAL]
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


def _suite_of(record: EpisodeResult) -> str:
    return next(s for s, pairs in puma_envs.EVALUATION_SUITES.items() if record.pair in pairs)


def _policies(records: Sequence[EpisodeResult]) -> list[str]:
    seen = list(dict.fromkeys(r.policy for r in records))
    return [p for p in CLASSICAL_ORDER if p in seen] + [p for p in seen if p not in CLASSICAL_ORDER]


def _by_policy(records: Sequence[EpisodeResult], suite: str) -> dict[str, list[EpisodeResult]]:
    """Each policy's records on one suite (policies without any left out)."""
    rows = {p: [r for r in records if _suite_of(r) == suite and r.policy == p] for p in _policies(records)}
    return {p: rs for p, rs in rows.items() if rs}


def _median_rms(rows: Sequence[EpisodeResult]) -> float:
    """Median over episodes of the overall RMS error (rad)."""
    return float(np.median([r.overall_rms_error for r in rows]))


def _best(rows_by_policy: dict[str, list[EpisodeResult]], policies: Sequence[str]) -> str | None:
    """The policy with the lowest median RMS error among those that never diverged (else among all)."""
    candidates = [p for p in policies if p in rows_by_policy]
    stable = [p for p in candidates if not any(r.diverged for r in rows_by_policy[p])]
    pool = stable or candidates
    if not pool:
        return None
    return min(pool, key=lambda p: _median_rms(rows_by_policy[p]))


def suite_table(records: Sequence[EpisodeResult], suite: str) -> str:
    """Per policy on one suite: episodes, diverged, median/worst RMS and peak error, gap to the best classical.

    A diverged episode's RMS error covers only the periods before it diverged, so
    the best classical controller is chosen among those that never diverge.
    """
    rows_by_policy = _by_policy(records, suite)
    medians = {p: _median_rms(rs) for p, rs in rows_by_policy.items()}
    best_name = _best(rows_by_policy, CLASSICAL_ORDER)
    best = medians[best_name] if best_name is not None else float("nan")
    rows = []
    for policy, rs in rows_by_policy.items():
        rms = [r.overall_rms_error for r in rs]
        peak = [r.overall_max_error for r in rs]
        rows.append(
            [
                policy,
                len(rs),
                sum(r.diverged for r in rs),
                medians[policy],
                max(rms),
                float(np.median(peak)),
                max(peak),
                medians[policy] / best,
            ]
        )
    header = [
        "policy",
        "episodes",
        "diverged",
        "median RMS err (rad)",
        "worst RMS err (rad)",
        "median peak err (rad)",
        "worst peak err (rad)",
        f"median RMS ÷ {best_name or 'best classical'}'s",
    ]
    return markdown_table(header, rows)


def paper_table(records: Sequence[EpisodeResult]) -> str:
    """Per paper scenario and policy: RMS and peak error, peak torque, divergence."""
    rows = []
    for scenario, seed in puma_envs.evaluation_suite("paper"):
        for policy in _policies(records):
            match = [r for r in records if r.policy == policy and r.scenario == scenario and r.seed == seed]
            for r in match:
                rows.append(
                    [
                        scenario,
                        policy,
                        r.overall_rms_error,
                        r.overall_max_error,
                        max(v for v in r.peak_torque if v is not None),
                        "yes" if r.diverged else "no",
                    ]
                )
    return markdown_table(["scenario", "policy", "RMS err (rad)", "peak err (rad)", "peak τ (N m)", "diverged"], rows)


TARGET_RATIO = 0.70
"""The robustness target: the best learned configuration's median RMS error on ``robustness``
(over seeds x episodes) at most this fraction of the best classical law's, with the upper end
of its IQM confidence interval below that law's median and no diverged episode."""
NOMINAL_REFERENCE = "ctc-paper"
"""The nominal target: every seed of that configuration at or below this law's ``paper-tracking``
peak error and ``generalization`` median RMS error."""
NOMINAL_STRETCH = 10.0
"""The nominal stretch: within this factor of the configuration's own base law on both."""
MIN_SEEDS = 3
"""Training seeds a configuration needs before it can carry the verdict (fewer are listed, not judged)."""
PURE_REFERENCE = "ctc"
"""The pure-learner target: robustness median RMS error at or below this law's at the learner's own
policy period (``ctc@10ms`` for a 10 ms learner), no divergence on robustness and generalization, 3+ seeds."""
PURE_STRETCH = 0.5
"""The pure-learner stretch: robustness median at most this fraction of ``ctc``'s at its period (and the
generalization median within :data:`NOMINAL_STRETCH` of ``ctc``'s there)."""


def _paper_value(records: Sequence[EpisodeResult], policy: str, scenario: str, key: str) -> float:
    """One metric of a policy's (single-seed) paper episode, NaN if it was not run."""
    match = [r for r in records if r.policy == policy and r.scenario == scenario]
    return float(getattr(match[0], key)) if match else float("nan")


def _base_of(records: Sequence[EpisodeResult], labels: Sequence[str]) -> str:
    """The residual base law of a configuration's models ("" for a pure learner)."""
    bases = {r.spec.get("residual_on", "") for r in records if r.policy in labels}
    return bases.pop() if len(bases) == 1 else ""


def _tracking_peak(records: Sequence[EpisodeResult], policy: str) -> float:
    """A policy's ``paper-tracking`` peak error (rad), NaN if it was not run."""
    return _paper_value(records, policy, "paper-tracking", "overall_max_error")


def _median_or_nan(rows_by_policy: dict[str, list[EpisodeResult]], policy: str) -> float:
    """A policy's median RMS error on a suite (rad), NaN if it was not run there."""
    return _median_rms(rows_by_policy[policy]) if policy in rows_by_policy else float("nan")


def _label_budgets(records: Sequence[EpisodeResult], labels: Sequence[str]) -> list[dict[str, float]]:
    """Each model's budget (:func:`~baselines.learning.learned.training_budget`) as its records carry it."""
    first = {}
    for r in records:
        if r.policy in labels and r.policy not in first:
            first[r.policy] = dict(r.spec.get("budget", {}))
    return [first.get(label, {}) for label in labels]


def _config_summary(
    records: Sequence[EpisodeResult],
    labels: Sequence[str],
    robust: dict[str, list[EpisodeResult]],
    general: dict[str, list[EpisodeResult]],
) -> dict[str, Any]:
    """A configuration's numbers for the verdict, pooled over its seeds; ``robust``, ``general``: :func:`_by_policy`."""
    from baselines.stats import iqm, stratified_bootstrap_ci

    summary: dict[str, Any] = {"labels": list(labels), "base": _base_of(records, labels)}
    budgets = _label_budgets(records, labels)
    budget = budgets[0]
    summary["period_ms"] = float(budget.get("period_ms", 1.0))
    summary["method"] = str(budget.get("method", ""))
    summary["env_steps"] = max((b.get("env_steps", float("nan")) for b in budgets), default=float("nan"))
    summary["wall_seconds"] = max((b.get("wall_seconds", float("nan")) for b in budgets), default=float("nan"))
    summary["wall_estimated"] = any(b.get("wall_estimated") for b in budgets)
    if all(label in robust for label in labels):
        scores = score_matrix(records, labels, "robustness")
        summary["median"] = float(np.median([r.overall_rms_error for label in labels for r in robust[label]]))
        summary["iqm"] = iqm(scores)
        summary["ci"] = stratified_bootstrap_ci(scores, np.random.default_rng(REPORT_SEED))
        summary["diverged"] = sum(r.diverged for label in labels for r in robust[label])
    summary["diverged_generalization"] = sum(r.diverged for label in labels for r in general.get(label, []))
    summary["peak"] = max(_tracking_peak(records, label) for label in labels)
    summary["general"] = max(
        (_median_rms(general[label]) for label in labels if label in general), default=float("nan")
    )
    return summary


@dataclass(frozen=True)
class Verdict:
    """The learned side against the classical laws, computed from the records (:func:`learning_verdict`).

    Attributes:
        best_classical: The classical law with the lowest robustness median among those that never diverge.
        classical_median: Its robustness median RMS error (rad).
        nominal_peak: :data:`NOMINAL_REFERENCE`'s ``paper-tracking`` peak error (rad).
        nominal_general: Its ``generalization`` median RMS error (rad).
        pure_median: :data:`PURE_REFERENCE`'s robustness median (rad).
        summaries: Per training configuration, its numbers pooled over seeds (``_config_summary``).
        robust_best: The configuration judged for the robustness and nominal targets (3+ seeds, none
            diverged), or None when there is none.
        robust_met, nominal_met: Those targets, for ``robust_best``.
        stretch: For a residual ``robust_best``: (base law, its peak, its generalization median, met).
        pure_best: The best pure learner, or None.
        pure_met: Its target: 3+ seeds, none diverged, robustness median at or below ``ctc``'s at its period.
        at_period: Per policy period (ms) of a configuration, the best classical law run at that period
            and its robustness median (rad).
        ctc_at_period: Per policy period, ``ctc``'s robustness and generalization medians there (rad).
        pure_stretch: ``pure_best``'s stretch: at most :data:`PURE_STRETCH` x ``ctc``'s robustness median
            and :data:`NOMINAL_STRETCH` x its generalization median, at its period.
        scratch_best: The best pure learner trained from scratch (an RL algorithm, no demonstrations and
            no student to start from), or None.
        scratch_met: The pure learner's target, for ``scratch_best``.
        residual_best: The residual configuration with 3+ seeds and no diverged robustness episode that has
            the lowest robustness median, or None.
        residual_at_period: For ``residual_best``: the best classical law run at its policy period, that
            law's robustness median (rad) and whether the robustness target holds against it.
    """

    best_classical: str
    classical_median: float
    nominal_peak: float
    nominal_general: float
    pure_median: float
    summaries: dict[str, dict[str, Any]]
    robust_best: str | None = None
    robust_met: bool = False
    nominal_met: bool = False
    stretch: tuple[str, float, float, bool] | None = None
    pure_best: str | None = None
    pure_met: bool = False
    at_period: dict[float, tuple[str, float]] = dataclasses.field(default_factory=dict)
    ctc_at_period: dict[float, tuple[float, float]] = dataclasses.field(default_factory=dict)
    pure_stretch: bool = False
    scratch_best: str | None = None
    scratch_met: bool = False
    residual_best: str | None = None
    residual_at_period: tuple[str, float, bool] | None = None


def _robust_met(summary: Mapping[str, Any], law_median: float) -> bool:
    """The robustness target against a law's median: :data:`TARGET_RATIO` x it, the CI's upper end below it."""
    return bool(summary["median"] / law_median <= TARGET_RATIO and summary["ci"][1] < law_median)


def _pure_met(summary: Mapping[str, Any], ctc_robust: float) -> bool:
    """The pure learner's target: 3+ seeds, no diverged episode, robustness median at or below ``ctc``'s."""
    return bool(
        len(summary["labels"]) >= MIN_SEEDS
        and summary["diverged"] == 0
        and summary["diverged_generalization"] == 0
        and summary["median"] <= ctc_robust
    )


def from_scratch(summary: Mapping[str, Any]) -> bool:
    """Whether a configuration is a pure learner trained by RL alone (no demonstrations, no student start)."""
    return not summary["base"] and summary.get("method") in ALGORITHMS


def learning_verdict(records: Sequence[EpisodeResult]) -> Verdict | None:
    """The learned side against the best classical law, per training configuration (None: nothing to judge)."""
    robust = _by_policy(records, "robustness")
    best_c = _best(robust, CLASSICAL_ORDER)
    groups = configurations(records)
    if best_c is None or not groups:
        return None
    classical = _median_rms(robust[best_c])
    general = _by_policy(records, "generalization")
    summaries = {config: _config_summary(records, labels, robust, general) for config, labels in groups.items()}
    verdict = Verdict(
        best_c,
        classical,
        _tracking_peak(records, NOMINAL_REFERENCE),
        _median_or_nan(general, NOMINAL_REFERENCE),
        _median_or_nan(robust, PURE_REFERENCE),
        summaries,
    )
    periods = sorted({sm["period_ms"] for sm in summaries.values()} | {1.0})
    at_period, ctc_at = {}, {}
    for period in periods:
        names = list(CLASSICAL_ORDER) if period == 1 else [law_label(n, period) for n in RATE_AWARE]
        law = _best(robust, names)
        if law is not None:
            at_period[period] = (law, _median_rms(robust[law]))
        ctc = law_label(PURE_REFERENCE, period)
        ctc_at[period] = (_median_or_nan(robust, ctc), _median_or_nan(general, ctc))
    verdict = dataclasses.replace(verdict, at_period=at_period, ctc_at_period=ctc_at)
    judged = {c: sm for c, sm in summaries.items() if "median" in sm and len(sm["labels"]) >= MIN_SEEDS}
    stable = {c: sm for c, sm in judged.items() if sm["diverged"] == 0}
    if stable:
        best = min(stable, key=lambda c: stable[c]["median"])
        sm = stable[best]
        stretch = None
        if sm["base"]:
            base_peak, base_general = _tracking_peak(records, sm["base"]), _median_or_nan(general, sm["base"])
            ok = sm["peak"] <= NOMINAL_STRETCH * base_peak and sm["general"] <= NOMINAL_STRETCH * base_general
            stretch = (sm["base"], base_peak, base_general, ok)
        verdict = dataclasses.replace(
            verdict,
            robust_best=best,
            robust_met=_robust_met(sm, classical),
            nominal_met=sm["peak"] <= verdict.nominal_peak and sm["general"] <= verdict.nominal_general,
            stretch=stretch,
        )
    residuals = [c for c in stable if stable[c]["base"]]
    if residuals:
        best = min(residuals, key=lambda c: stable[c]["median"])
        law_at = at_period.get(stable[best]["period_ms"])
        if law_at is not None:
            law, law_median = law_at
            met = _robust_met(stable[best], law_median)
            verdict = dataclasses.replace(verdict, residual_best=best, residual_at_period=(law, law_median, met))
    pure = {c: s for c, s in summaries.items() if not s["base"] and "median" in s}
    if pure and PURE_REFERENCE in robust:

        def pure_key(c: str) -> tuple[bool, int, float]:
            few = len(pure[c]["labels"]) < MIN_SEEDS
            return (few, pure[c]["diverged"] + pure[c]["diverged_generalization"], pure[c]["median"] / _ctc_of(c))

        def _ctc_of(c: str) -> float:
            median = ctc_at[pure[c]["period_ms"]][0]
            return median if np.isfinite(median) else verdict.pure_median

        name = min(pure, key=pure_key)
        ps = pure[name]
        ctc_robust, ctc_general = ctc_at[ps["period_ms"]]
        met = _pure_met(ps, ctc_robust)
        far = met and ps["median"] <= PURE_STRETCH * ctc_robust and ps["general"] <= NOMINAL_STRETCH * ctc_general
        verdict = dataclasses.replace(verdict, pure_best=name, pure_met=met, pure_stretch=bool(far))
        scratch = [c for c in pure if from_scratch(pure[c])]
        if scratch:
            name = min(scratch, key=pure_key)
            met = _pure_met(pure[name], ctc_at[pure[name]["period_ms"]][0])
            verdict = dataclasses.replace(verdict, scratch_best=name, scratch_met=met)
    return verdict


def _budget_cell(summary: Mapping[str, Any]) -> str:
    """A configuration's training budget: the most any of its seeds took (env steps; wall time on this machine)."""
    steps, wall = summary.get("env_steps", float("nan")), summary.get("wall_seconds", float("nan"))
    if not np.isfinite(steps):
        return "–"
    if not np.isfinite(wall):
        return f"{steps / 1e3:.4g}k, –"
    return f"{steps / 1e3:.4g}k, {'≈' if summary.get('wall_estimated') else ''}{wall / 60:.3g} min"


def _met(ok: bool) -> str:
    return f"**{'met' if ok else 'not met'}**"


def render_verdict(verdict: Verdict | None) -> str:
    """The verdict as the comparison page shows it: the configurations' table, then each target."""
    if verdict is None:
        return "No learned configuration was evaluated on the robustness suite."
    v, classical = verdict, verdict.classical_median
    rows = []
    for config, sm in v.summaries.items():
        if "median" not in sm:
            continue
        low, high = sm["ci"]
        law, law_median = v.at_period.get(sm["period_ms"], ("", float("nan")))
        rows.append(
            [
                config,
                sm.get("method") or (f"residual on `{sm['base']}`" if sm["base"] else "–"),
                f"`{sm['base']}`" if sm["base"] else "none (pure)",
                len(sm["labels"]),
                f"{sm['period_ms']:g}",
                _budget_cell(sm),
                f"{sm['median']:.3g} ({sm['median'] / classical:.3g}x)",
                f"{sm['median'] / law_median:.3g}x `{law}`" if law else "–",
                f"{sm['iqm']:.3g} [{low:.3g}, {high:.3g}]",
                f"{sm['diverged']} / {sm['diverged_generalization']}",
                f"{sm['peak']:.3g}",
                f"{sm['general']:.3g}",
            ]
        )
    header = [
        "configuration",
        "training",
        "residual on",
        "seeds",
        "period (ms)",
        "budget per seed: env steps, wall time",
        f"robustness median RMS (rad) (x `{v.best_classical}`)",
        "x best law at its period",
        "robustness IQM [95 % CI]",
        "diverged (robustness / generalization)",
        "worst seed: paper-tracking peak (rad)",
        "worst seed: generalization median RMS (rad)",
    ]
    lines = [
        f"Best classical law on `robustness`: `{v.best_classical}`, median RMS error {classical:.3g} rad."
        f" References: `{NOMINAL_REFERENCE}` has a `paper-tracking` peak of {v.nominal_peak:.3g} rad and a"
        f" `generalization` median of {v.nominal_general:.3g} rad; `{PURE_REFERENCE}` a robustness median of"
        f" {v.pure_median:.3g} rad. Medians and intervals pool every seed's episodes; a diverged episode scores"
        " pi rad in the IQM.",
        "",
        markdown_table(header, rows),
        "",
    ]
    lines += _target_lines(v)
    return "\n".join(lines)


def _target_lines(v: Verdict) -> list[str]:
    """The verdict's target lines, each saying whether it is met."""
    classical = v.classical_median
    if v.robust_best is None:
        lines = [f"- No configuration with {MIN_SEEDS}+ seeds and no diverged robustness episode: **not met**."]
    else:
        best, sm = v.robust_best, v.summaries[v.robust_best]
        lines = [
            f"- Robustness target, best learned configuration with {MIN_SEEDS}+ seeds `{best}`"
            f" ({len(sm['labels'])} seeds, none diverged):"
            f" median {sm['median']:.3g} rad = {sm['median'] / classical:.3g}x `{v.best_classical}` (target ≤"
            f" {TARGET_RATIO}x), CI upper end {sm['ci'][1]:.3g} rad against {classical:.3g} (target below):"
            f" {_met(v.robust_met)}.",
            f"- Nominal target, every seed of `{best}`: worst `paper-tracking` peak {sm['peak']:.3g} rad (target ≤"
            f" {v.nominal_peak:.3g}), worst `generalization` median {sm['general']:.3g} rad (target ≤"
            f" {v.nominal_general:.3g}): {_met(v.nominal_met)}.",
        ]
        if v.stretch is not None:
            base, base_peak, base_general, ok = v.stretch
            lines.append(
                f"- Nominal stretch, within {NOMINAL_STRETCH:g}x its base law `{base}` ({base_peak:.3g} rad peak,"
                f" {base_general:.3g} rad generalization median): {sm['peak'] / base_peak:.3g}x and"
                f" {sm['general'] / base_general:.3g}x: {_met(ok)}."
            )
    if v.pure_best is not None:
        ps = v.summaries[v.pure_best]
        period = ps["period_ms"]
        ctc_robust, ctc_general = v.ctc_at_period.get(period, (v.pure_median, float("nan")))
        ctc = law_label(PURE_REFERENCE, period)
        lines.append(
            f"- Pure learner, best configuration `{v.pure_best}` ({len(ps['labels'])} seed(s), {period:g} ms, target"
            f" needs {MIN_SEEDS}+): {ps['diverged']} diverged robustness and {ps['diverged_generalization']}"
            f" diverged generalization episodes (target 0), robustness median {ps['median']:.3g} rad against"
            f" `{ctc}`'s {ctc_robust:.3g} (target at or below): {_met(v.pure_met)}."
        )
        lines.append(
            f"- Pure-learner stretch: robustness median ≤ {PURE_STRETCH:g}x `{ctc}`'s"
            f" ({ps['median'] / ctc_robust:.3g}x) and generalization median ≤ {NOMINAL_STRETCH:g}x its"
            f" {ctc_general:.3g} rad ({ps['general'] / ctc_general:.3g}x): {_met(v.pure_stretch)}."
        )
    if v.scratch_best is not None:
        ss = v.summaries[v.scratch_best]
        period = ss["period_ms"]
        ctc_robust = v.ctc_at_period.get(period, (v.pure_median, float("nan")))[0]
        lines.append(
            f"- Moonshot, the pure learner's target met by RL from scratch: best such configuration"
            f" `{v.scratch_best}` ({ss['method']}, {len(ss['labels'])} seed(s), {period:g} ms):"
            f" {ss['diverged']} / {ss['diverged_generalization']} diverged, robustness median"
            f" {ss['median']:.3g} rad against `{law_label(PURE_REFERENCE, period)}`'s {ctc_robust:.3g}:"
            f" {_met(v.scratch_met)}."
        )
    if v.residual_best is not None and v.residual_at_period is not None:
        rs, (law, law_median, ok) = v.summaries[v.residual_best], v.residual_at_period
        period = rs["period_ms"]
        lines.append(
            f"- Residual target at the residual's own period, `{v.residual_best}` ({len(rs['labels'])} seeds,"
            f" {period:g} ms; its base law `{rs['base']}` runs every control period inside it): median"
            f" {rs['median']:.3g} rad = {rs['median'] / law_median:.3g}x `{law}`, the best classical law"
            f" run at {period:g} ms (target ≤ {TARGET_RATIO}x, CI upper end {rs['ci'][1]:.3g} rad below"
            f" {law_median:.3g}): {_met(ok)}."
        )
    return lines


def classical_target_check(records: Sequence[EpisodeResult]) -> str:
    """Whether the best of :data:`MODEL_BASED` meets its target against ``pfc-robust`` and ``ctc``."""
    rows_by_policy = _by_policy(records, "robustness")
    best = _best(rows_by_policy, [p for p in MODEL_BASED if p in rows_by_policy])
    if best is None or "pfc-robust" not in rows_by_policy:
        return "The model-based laws and pfc-robust were not both evaluated on the robustness suite."

    def paper(policy: str, scenario: str, key: str) -> float:
        return _paper_value(records, policy, scenario, key)

    robust, reference = _median_rms(rows_by_policy[best]), _median_rms(rows_by_policy["pfc-robust"])
    diverged = sum(r.diverged for r in rows_by_policy[best])
    peak, ctc_peak = (
        paper(best, "paper-tracking", "overall_max_error"),
        paper("ctc", "paper-tracking", "overall_max_error"),
    )
    model_error = paper(best, "paper-model-error", "overall_rms_error")
    model_error_ref = paper("pfc-robust", "paper-model-error", "overall_rms_error")
    checks = [
        (
            f"robustness median RMS {robust:.3g} rad = {robust / reference:.3g}x pfc-robust's {reference:.3g}"
            f" (target ≤ {CLASSICAL_TARGET:g}x), {diverged} diverged (target 0)",
            robust <= CLASSICAL_TARGET * reference and diverged == 0,
        ),
        (f"paper-tracking peak {peak:.3g} rad against ctc's {ctc_peak:.3g} (target: at or below)", peak <= ctc_peak),
        (
            f"paper-model-error RMS {model_error:.3g} rad = {model_error / model_error_ref:.3g}x pfc-robust's"
            f" {model_error_ref:.3g} (target ≤ {CLASSICAL_TARGET:g}x)",
            model_error <= CLASSICAL_TARGET * model_error_ref,
        ),
    ]
    lines = [f"Best of {', '.join(f'`{p}`' for p in MODEL_BASED)} on the robustness suite: `{best}`.", ""]
    lines += [f"- {text}: **{'met' if ok else 'not met'}**." for text, ok in checks]
    return "\n".join(lines)


def winners_table(records: Sequence[EpisodeResult]) -> str:
    """Per held-out suite: the best classical and the best learned policy, and the joint that dominates each."""
    rows = []
    for suite in HELD_OUT:
        rows_by_policy = _by_policy(records, suite)
        if not rows_by_policy:
            continue
        cells: list[Any] = [suite]
        for pool in (CLASSICAL_ORDER, [p for p in rows_by_policy if p not in CLASSICAL_ORDER]):
            best = _best(rows_by_policy, [p for p in pool if p in rows_by_policy])
            if best is None:
                cells += ["–", "–", "–"]
                continue
            per_joint = np.array(
                [[np.nan if v is None else v for v in r.rms_error] for r in rows_by_policy[best]], dtype=float
            )
            cells += [
                f"`{best}`",
                _median_rms(rows_by_policy[best]),
                f"joint {int(np.nanargmax(np.nanmedian(per_joint, 0))) + 1}",
            ]
        rows.append(cells)
    header = ["suite", "best classical", "median RMS (rad)", "its worst joint", "best learned", "median RMS (rad)"]
    return markdown_table([*header, "its worst joint"], rows)


def joint_table(records: Sequence[EpisodeResult], suite: str) -> str:
    """Median over the suite's episodes of each joint's RMS error (rad), per policy."""
    rows = []
    for policy, rs in _by_policy(records, suite).items():
        per_joint = np.array([[np.nan if v is None else v for v in r.rms_error] for r in rs], dtype=float)
        rows.append([policy, *np.nanmedian(per_joint, axis=0).tolist()])
    return markdown_table(["policy", *[f"joint {j + 1}" for j in range(6)]], rows)


REPORT_SEED = 0
"""Seed of the report's bootstrap generator: a report is a pure function of its records."""

PROFILE_SUITES = ("robustness", "robustness-realistic")
"""Suites whose performance profiles go into ``performance_profile.png``."""


def configurations(records: Sequence[EpisodeResult]) -> dict[str, list[str]]:
    """Learned policy labels grouped by training configuration (the model directory without ``-s<seed>``)."""
    groups: dict[str, list[str]] = {}
    for r in records:
        config = r.spec.get("configuration")
        if config and r.policy not in groups.setdefault(config, []):
            groups[config].append(r.policy)
    return groups


def score_matrix(records: Sequence[EpisodeResult], policies: Sequence[str], suite: str) -> np.ndarray:
    """RMS errors (rad), shape (len(policies), episodes of the suite); a diverged episode scores pi rad."""
    pairs = puma_envs.evaluation_suite(suite)
    by = {(r.policy, r.scenario, r.seed): r for r in records}
    rows = []
    for p in policies:
        row = []
        for scenario, seed in pairs:
            row.append(episode_score(by[(p, scenario, seed)]))
        rows.append(row)
    return np.array(rows)


def seeds_table(records: Sequence[EpisodeResult], suite: str) -> str:
    """Per learned configuration on a suite: per-seed medians, IQM with its 95 % CI, P(better than best classical)."""
    from baselines.stats import CONFIDENCE, iqm, probability_of_improvement, stratified_bootstrap_ci

    rows_by_policy = _by_policy(records, suite)
    best = _best(rows_by_policy, CLASSICAL_ORDER)
    if best is None:
        return "No classical controller was evaluated on this suite."
    reference = score_matrix(records, [best], suite)
    rng = np.random.default_rng(REPORT_SEED)
    rows = []
    for config, labels in configurations(records).items():
        labels = [label for label in labels if label in rows_by_policy]
        if not labels:
            continue
        scores = score_matrix(records, labels, suite)
        low, high = stratified_bootstrap_ci(scores, rng)
        rows.append(
            [
                config,
                len(labels),
                ", ".join(f"{np.median(row):.3g}" for row in scores),
                f"{iqm(scores):.3g} [{low:.3g}, {high:.3g}]",
                f"{probability_of_improvement(scores, reference):.2f}",
            ]
        )
    header = [
        "configuration",
        "seeds",
        "median RMS per seed (rad)",
        f"IQM RMS (rad) [{100 * CONFIDENCE:.0f} % CI]",
        f"P(better than `{best}`)",
    ]
    return markdown_table(header, rows)


def _save_panels(plt: Any, fig: Any, axes: Any, ylabel: str, path: Path) -> None:
    """Label the first panel's y axis, put the legend in the last, and write the figure."""
    np.atleast_1d(axes)[0].set_ylabel(ylabel)
    np.atleast_1d(axes)[-1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_profiles(records: Sequence[EpisodeResult], path: Path) -> None:
    """Performance profiles: fraction of (seed, episode) runs with RMS error at or below tau, per policy."""
    from baselines.report import _pyplot
    from baselines.stats import performance_profile

    plt = _pyplot()
    taus = np.logspace(-5, 0, 200)
    fig, axes = plt.subplots(1, len(PROFILE_SUITES), figsize=(5.5 * len(PROFILE_SUITES), 4), sharey=True)
    groups = configurations(records)
    for ax, suite in zip(np.atleast_1d(axes), PROFILE_SUITES, strict=True):
        present = _by_policy(records, suite)
        curves = [(p, [p], "-") for p in CLASSICAL_ORDER if p in present]
        curves += [(c, [label for label in labels if label in present], "--") for c, labels in groups.items()]
        for name, labels, style in curves:  # classical solid, learned dashed
            if labels:
                profile = performance_profile(score_matrix(records, labels, suite), taus)
                ax.semilogx(taus, profile, style, label=name, lw=1.2)
        ax.set_title(suite)
        ax.set_xlabel("RMS tracking error tau (rad)")
        ax.grid(True, which="both", alpha=0.3)
    _save_panels(plt, fig, axes, "fraction of runs with error <= tau", path)


def write_csv(records: Sequence[EpisodeResult], path: Path) -> None:
    """One row per episode: policy, scenario, seed, digest, overall and per-joint errors."""
    fields = ["policy", "scenario", "seed", "episode_digest", "diverged", "overall_rms_error", "overall_max_error"]
    fields += ["payload_kg", "inertia_scale", "termination_reason"]
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow([*fields, *[f"rms_error_{j + 1}" for j in range(6)]])
        for r in sorted(records, key=lambda r: (r.scenario, r.seed, r.policy)):
            writer.writerow([getattr(r, k) for k in fields] + list(r.rms_error))


def plot_tracking(records: Sequence[EpisodeResult], path: Path) -> None:
    """Max-over-joints |error| against time on the three paper scenarios, one line per policy."""
    from baselines.report import _pyplot

    plt = _pyplot()
    scenarios = [s for s, _ in puma_envs.evaluation_suite("paper")]
    fig, axes = plt.subplots(1, len(scenarios), figsize=(5 * len(scenarios), 3.8), sharey=True)
    for ax, scenario in zip(np.atleast_1d(axes), scenarios, strict=True):
        for policy in _policies(records):
            for r in records:
                if r.policy == policy and r.scenario == scenario and r.trace_error is not None:
                    err = np.max(np.abs(np.asarray(r.trace_error, dtype=float)), axis=1)
                    ax.semilogy(r.trace_time, np.maximum(err, 1e-9), label=policy, lw=1)
        ax.set_title(scenario)
        ax.set_xlabel("time (s)")
        ax.grid(True, which="both", alpha=0.3)
    _save_panels(plt, fig, axes, "max joint |y - q_ref| (rad)", path)


def sweep_table(records: Sequence[EpisodeResult], family: str) -> str:
    """RMS error (rad) of every policy at each grid point of a sweep family ('-' where diverged)."""
    points = puma_envs.SWEEPS[family]
    header = ["policy", *[f"{v:g}" for v in points]]
    rows = []
    for policy in _policies(records):
        by_name = {r.scenario: r for r in records if r.policy == policy}
        if not any(s.name in by_name for s in points.values()):
            continue
        cells: list[Any] = [policy]
        for s in points.values():
            r = by_name.get(s.name)
            cells.append("–" if r is None else ("diverged" if r.diverged else r.overall_rms_error))
        rows.append(cells)
    return markdown_table(header, rows)


def plot_sweeps(records: Sequence[EpisodeResult], path: Path) -> None:
    """Robustness curves: RMS error against payload mass and against link-inertia scale, one line per policy."""
    from baselines.report import _pyplot

    plt = _pyplot()
    labels = {"sweep-payload": "payload at the tool (kg)", "sweep-inertia": "link mass and inertia scale"}
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, (family, xlabel) in zip(axes, labels.items(), strict=True):
        for policy in _policies(records):
            by_name = {r.scenario: r for r in records if r.policy == policy}
            xs: list[float] = []
            ys: list[float] = []
            crossed: list[float] = []
            for value, s in puma_envs.SWEEPS[family].items():
                r = by_name.get(s.name)
                if r is None:
                    continue
                (crossed if r.diverged else xs).append(value)
                if not r.diverged:
                    ys.append(r.overall_rms_error)
            if xs or crossed:
                (line,) = ax.semilogy(xs, ys, "o-", ms=4, lw=1, label=policy)
                for x in crossed:  # diverged points sit on the top edge
                    ax.plot(x, 1.0, "x", color=line.get_color(), ms=8)
        ax.set_xlabel(xlabel)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("RMS tracking error (rad); x = diverged")
    if axes[1].get_legend_handles_labels()[0]:
        axes[1].legend(fontsize=7)
    fig.suptitle("Paper motion, PUMA peak torques, model not told of the change")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def report(records: Sequence[EpisodeResult], out: Path) -> str:
    """Write compare.md, compare.csv and the figures from the records; return the Markdown."""
    parts = ["# Classical vs learned policies", ""]
    parts += [
        "Same (scenario, seed) pairs for every policy; PUMA peak torques; errors over every 1 ms control period.",
        "",
    ]
    parts += [
        "## Best per suite",
        "",
        "Best = lowest median RMS error among the policies that never diverge on the suite; worst joint = the"
        " joint with the largest median per-joint RMS error.",
        "",
        winners_table(records),
        "",
    ]
    parts += ["## Model-based classical target", "", classical_target_check(records), ""]
    parts += ["## Learning verdict", "", render_verdict(learning_verdict(records)), ""]
    if configurations(records):
        parts += [
            "## Learned configurations over training seeds",
            "",
            "Per configuration (the model directory without `-s<seed>`): the median over episodes for each seed,"
            " the interquartile mean over seeds x episodes with a 95 % stratified-bootstrap interval (runs"
            " resampled within each episode, rliable's definition; one seed gives no interval), and the"
            " probability that a seed's episode error is below the best classical law's. A diverged episode"
            " scores pi rad. Profiles: `performance_profile.png`.",
            "",
        ]
        for suite in HELD_OUT:
            if any(_suite_of(r) == suite for r in records):
                parts += [f"### {suite}", "", seeds_table(records, suite), ""]
    parts += ["## Paper scenarios", "", paper_table(records), ""]
    for suite in HELD_OUT:
        if any(_suite_of(r) == suite for r in records):
            parts += [f"## {suite} suite", ""]
            if suite in REALISTIC_SUITES:
                parts += [
                    "The controllers are given the realistic arm as their model. The learned models were trained"
                    " on the paper arm and run here unchanged; their stacks rebuild their action scales (and a"
                    " residual's classical base) from the model the env gives them, the realistic arm's.",
                    "",
                ]
            parts += [suite_table(records, suite), ""]
            if suite.startswith("robustness"):
                parts += [f"Median per-joint RMS error (rad) on {suite}:", "", joint_table(records, suite), ""]
    for family in puma_envs.SWEEPS:
        if any(_suite_of(r) == family for r in records):
            parts += [f"## {family}: RMS error (rad) per grid point", "", sweep_table(records, family), ""]
    text = "\n".join(parts)
    (out / "compare.md").write_text(text)
    write_csv(records, out / "compare.csv")
    plot_tracking(records, out / "tracking_error.png")
    plot_sweeps(records, out / "robustness_curves.png")
    if any(_suite_of(r) in PROFILE_SUITES for r in records):
        plot_profiles(records, out / "performance_profile.png")
    return text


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
        return report(ordered, out)

"""The verdict: typed per-configuration summaries and the targets, each with its reference, rule and result.

Every line of the verdict that compare.md and the README print is one
:class:`Target` of :func:`learning_verdict` (or :func:`classical_targets`),
computed from a :class:`~baselines.bench.records.RecordSet`. The rules:

- Only a configuration with :data:`~baselines.bench.records.MIN_SEEDS`+ seeds is
  judged; with none of a kind, the target is "not judged" and says which were listed.
- Every median and IQM scores a diverged episode pi rad.
- A residual's base law runs every control period inside it, so a residual is judged
  against that law at the control period, never against laws at its own period.
- A target a bound guarantees (a residual's error budget on the nominal arm) is
  "guaranteed by the budget", not "met".
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from baselines.bench.records import (
    CLASSICAL_KINDS,
    LEARNED_KINDS,
    MIN_SEEDS,
    PURE_KINDS,
    Configuration,
    RecordSet,
    law_label,
)
from baselines.learning.learned import LINEAR_ALGORITHMS
from baselines.stats import episode_and_seed_bootstrap_ci, iqm, stratified_bootstrap_ci
from controllers.registry import MODEL_BASED
from controllers.residual import BUDGET_SLACK

TARGET_RATIO = 0.70
"""The robustness target: median at most this fraction of the reference law's, with the upper end of the
seeds' 95 % interval below that law's median and no diverged episode."""
NOMINAL_REFERENCE = "ctc-paper"
"""The nominal target: every seed at or below this law's ``paper-tracking`` peak and ``generalization`` median."""
NOMINAL_STRETCH = 10.0
"""The nominal stretch: within this factor of the residual's own base law on both."""
PURE_REFERENCE = "ctc"
"""The pure learner's target: at or below this law's robustness median at the learner's own period, with
no diverged robustness or generalization episode."""
PURE_STRETCH = 0.5
"""The pure learner's stretch: at most this fraction of the best law at its period on robustness, and its
generalization median within :data:`NOMINAL_STRETCH` x ``ctc``'s there."""
CLASSICAL_TARGET = 0.1
"""The model-based laws' target: robustness median and ``paper-model-error`` RMS at most this x ``pfc-robust``'s."""
REPORT_SEED = 0
"""Seed of the report's bootstrap generators: a report is a pure function of its records."""
STATUSES = ("met", "not met", "guaranteed by the budget", "not judged")
"""What a target's result can be."""


@dataclass(frozen=True)
class Summary:
    """A configuration's numbers for the verdict, pooled over its seeds (rad; a diverged episode scores pi).

    Attributes:
        config: The configuration.
        median: Median score on ``robustness``.
        tracked_median: Median RMS error on ``robustness`` with diverged episodes truncated (labelled so).
        iqm: Interquartile mean of the scores on ``robustness``.
        ci_seeds: 95 % interval of the IQM resampling seeds within each episode (None below 3 seeds).
        ci_episodes: 95 % interval of the IQM resampling episodes and seeds (None below 3 seeds).
        median_ci: 95 % interval of the median resampling seeds within each episode (None below 3 seeds):
            the robustness rule's.
        diverged: Diverged ``robustness`` episodes; diverged_general: on ``generalization``.
        peak: The worst seed's ``paper-tracking`` peak error; general: its ``generalization`` median.
    """

    config: Configuration
    median: float
    tracked_median: float
    iqm: float
    ci_seeds: tuple[float, float] | None
    ci_episodes: tuple[float, float] | None
    median_ci: tuple[float, float] | None
    diverged: int
    diverged_general: int
    peak: float
    general: float


def _median(scores: np.ndarray) -> float:
    return float(np.median(scores))


def summarize(records: RecordSet, config: Configuration) -> Summary | None:
    """The :class:`Summary` of one configuration, or None if it has no ``robustness`` episodes."""
    rows = records.on("robustness")
    if not all(label in rows for label in config.labels):
        return None
    scores = records.scores(config.labels, "robustness")
    intervals: tuple[tuple[float, float] | None, ...] = (None, None, None)
    if config.seeds >= MIN_SEEDS:
        intervals = (
            stratified_bootstrap_ci(scores, np.random.default_rng(REPORT_SEED)),
            episode_and_seed_bootstrap_ci(scores, np.random.default_rng(REPORT_SEED)),
            stratified_bootstrap_ci(scores, np.random.default_rng(REPORT_SEED), statistic=_median),
        )
    return Summary(
        config=config,
        median=records.median(config, "robustness"),
        tracked_median=float(np.median([r.overall_rms_error for label in config.labels for r in rows[label]])),
        iqm=iqm(scores),
        ci_seeds=intervals[0],
        ci_episodes=intervals[1],
        median_ci=intervals[2],
        diverged=records.diverged(config, "robustness"),
        diverged_general=records.diverged(config, "generalization") if records.has("generalization") else 0,
        peak=records.worst_peak(config, "paper-tracking"),
        general=records.worst_seed(config, "generalization"),
    )


@dataclass(frozen=True)
class Target:
    """One line of the verdict.

    Attributes:
        name: What is claimed.
        subject: The configuration judged ("" when none could be).
        measured: What the records give it.
        reference: What it is held to, with the reference's value.
        rule: How the measured value must compare with the reference.
        status: One of :data:`STATUSES`.
    """

    name: str
    subject: str
    measured: str
    reference: str
    rule: str
    status: str

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"target status {self.status!r}; allowed: {list(STATUSES)}")


def _status(ok: bool) -> str:
    return "met" if ok else "not met"


@dataclass(frozen=True)
class References:
    """The classical values the targets are held to (rad)."""

    best_law: str
    best_law_median: float
    nominal_peak: float
    nominal_general: float
    at_period: dict[float, tuple[str, float]]
    ctc_at: dict[float, tuple[float, float]]


def references(records: RecordSet, periods: Sequence[float]) -> References | None:
    """The best law at the control period and at each period, ``ctc``'s and ``ctc-paper``'s values; None if
    no law ran on ``robustness``."""
    best = records.best("robustness", ("law",))
    if best is None:
        return None
    at_period, ctc_at = {}, {}
    for period in sorted({1.0, *periods}):
        names = set(records.laws_at(period))
        laws = [c for c in records.of_kinds(CLASSICAL_KINDS, "robustness") if c.name in names]
        stable = [c for c in laws if records.diverged(c, "robustness") == 0] or laws
        if stable:
            law = min(stable, key=lambda c: records.median(c, "robustness"))
            at_period[period] = (law.name, records.median(law, "robustness"))
        ctc = records.law(law_label(PURE_REFERENCE, period))
        ctc_at[period] = (records.median(ctc, "robustness"), records.median(ctc, "generalization"))
    nominal = records.law(NOMINAL_REFERENCE)
    return References(
        best_law=best.name,
        best_law_median=records.median(best, "robustness"),
        nominal_peak=records.worst_peak(nominal, "paper-tracking"),
        nominal_general=records.median(nominal, "generalization"),
        at_period=at_period,
        ctc_at=ctc_at,
    )


@dataclass(frozen=True)
class Verdict:
    """The learned side against the classical laws (:func:`learning_verdict`).

    Attributes:
        refs: The classical values the targets are held to.
        summaries: Per learned configuration with ``robustness`` episodes, its :class:`Summary`.
        targets: The verdict's lines, in order.
    """

    refs: References
    summaries: dict[str, Summary]
    targets: tuple[Target, ...]


def _seeds(s: Summary) -> str:
    return f"{s.config.seeds} seed{'s' if s.config.seeds != 1 else ''}, {s.config.period_ms:g} ms"


def _pick(
    summaries: Sequence[Summary], what: str, key: Callable[[Summary], tuple[float, ...]]
) -> tuple[Summary | None, str]:
    """The judged summary with the lowest ``key``, or (None, why none is: what was listed)."""
    judged = [s for s in summaries if s.config.judged]
    if judged:
        return min(judged, key=key), ""
    listed = ", ".join(
        f"`{s.config.name}` ({s.config.seeds} seed{'s' if s.config.seeds != 1 else ''})" for s in summaries
    )
    return None, f"no {what} configuration has {MIN_SEEDS}+ seeds" + (f"; listed: {listed}" if listed else "")


def _not_judged(name: str, why: str, reference: str, rule: str) -> Target:
    return Target(name, "", why, reference, rule, "not judged")


def _beats(s: Summary, law_median: float) -> bool:
    """The robustness rule against a law's median: :data:`TARGET_RATIO` x it, the upper end of the median's
    95 % interval below it, 0 diverged."""
    high = s.median_ci[1] if s.median_ci is not None else float("inf")
    return s.diverged == 0 and s.median <= TARGET_RATIO * law_median and high < law_median


def _robust_text(s: Summary, law: str, law_median: float) -> str:
    high = f"{s.median_ci[1]:.3g}" if s.median_ci is not None else "–"
    return (
        f"{_seeds(s)}, {s.diverged} diverged: median {s.median:.3g} rad = {s.median / law_median:.3g}x `{law}`,"
        f" its 95 % interval's upper end {high} rad"
    )


def _guaranteed(s: Summary, base_value: float, limit: float) -> bool:
    """Whether a residual's error budget alone keeps a nominal value at or below ``limit``."""
    budget = s.config.residual_budget
    return s.config.kind == "residual" and budget > 0 and base_value + BUDGET_SLACK * budget <= limit


def robustness_targets(records: RecordSet, refs: References, summaries: Sequence[Summary]) -> list[Target]:
    """The robustness target for the best learned configuration, and its nominal target and stretch."""
    rule = f"median ≤ {TARGET_RATIO}x, its interval's upper end below it, none diverged"
    reference = f"`{refs.best_law}`, the best law at the control period: {refs.best_law_median:.3g} rad"
    learned = [s for s in summaries if s.config.kind in LEARNED_KINDS]
    best, why = _pick(learned, "learned", lambda s: (s.diverged > 0, s.median))
    name = "Robustness: a learned configuration below the best classical law"
    if best is None:
        return [_not_judged(name, why, reference, rule)]
    measured = _robust_text(best, refs.best_law, refs.best_law_median)
    targets = [Target(name, best.config.name, measured, reference, rule, _status(_beats(best, refs.best_law_median)))]
    nominal_ref = f"`{NOMINAL_REFERENCE}`: {refs.nominal_peak:.3g} rad peak, {refs.nominal_general:.3g} rad median"
    measured = f"worst seed: `paper-tracking` peak {best.peak:.3g} rad, `generalization` median {best.general:.3g} rad"
    base = records.law(best.config.base) if best.config.base else None
    base_peak, base_general = records.worst_peak(base, "paper-tracking"), records.median(base, "generalization")
    met = best.peak <= refs.nominal_peak and best.general <= refs.nominal_general
    # A bound read off the design is a claim too: it is printed only where the measurement agrees with it.
    if (
        met
        and _guaranteed(best, base_peak, refs.nominal_peak)
        and _guaranteed(best, base_general, refs.nominal_general)
    ):
        status = "guaranteed by the budget"
        measured += f" (its {best.config.residual_budget:g} rad error budget on `{best.config.base}` bounds both)"
    else:
        status = _status(met)
    nominal = "Nominal: the same configuration on the exact arm"
    targets.append(Target(nominal, best.config.name, measured, nominal_ref, "both at or below, every seed", status))
    if base is not None:
        limits = (NOMINAL_STRETCH * base_peak, NOMINAL_STRETCH * base_general)
        ok = best.peak <= limits[0] and best.general <= limits[1]
        sure = ok and _guaranteed(best, base_peak, limits[0]) and _guaranteed(best, base_general, limits[1])
        targets.append(
            Target(
                f"Nominal stretch: within {NOMINAL_STRETCH:g}x its base law",
                best.config.name,
                f"{best.peak / base_peak:.3g}x and {best.general / base_general:.3g}x",
                f"`{best.config.base}`: {base_peak:.3g} rad peak, {base_general:.3g} rad median",
                f"both ≤ {NOMINAL_STRETCH:g}x",
                "guaranteed by the budget" if sure else _status(ok),
            )
        )
    return targets


def residual_target(records: RecordSet, summaries: Sequence[Summary]) -> list[Target]:
    """The best residual against the law that runs inside it, at the control period."""
    residuals = [s for s in summaries if s.config.kind == "residual"]
    if not residuals:
        return []
    name = "Residual: better than the law that runs inside it"
    rule = f"median ≤ {TARGET_RATIO}x, its interval's upper end below it, none diverged"
    best, why = _pick(residuals, "residual", lambda s: (s.diverged > 0, s.median))
    if best is None:
        return [_not_judged(name, why, "its base law at the control period", rule)]
    base = records.law(best.config.base)
    base_median = records.median(base, "robustness")
    if not np.isfinite(base_median):
        return [_not_judged(name, f"`{best.config.base}` was not run on `robustness`", "its base law", rule)]
    reference = (
        f"`{best.config.base}` alone, which acts every control period inside it while the network corrects it every"
        f" {best.config.period_ms:g} ms: {base_median:.3g} rad"
    )
    measured = _robust_text(best, best.config.base, base_median)
    return [Target(name, best.config.name, measured, reference, rule, _status(_beats(best, base_median)))]


def _ratio(value: float, reference: float) -> float:
    """value / reference, or +inf where the reference is missing (NaN) so that a pick never prefers it."""
    return value / reference if np.isfinite(reference) and reference > 0 else float("inf")


def _pure_ok(s: Summary, ctc_median: float) -> bool:
    return s.diverged == 0 and s.diverged_general == 0 and s.median <= ctc_median


def _pure_text(s: Summary) -> str:
    return f"{_seeds(s)}, {s.diverged} / {s.diverged_general} diverged: median {s.median:.3g} rad"


def pure_targets(refs: References, summaries: Sequence[Summary]) -> list[Target]:
    """The best pure learner against ``ctc`` at its own period, and its stretch against the best law there."""
    pure = [s for s in summaries if s.config.kind in PURE_KINDS]
    if not pure:
        return []
    name = f"Pure learner: at or below `{PURE_REFERENCE}` at its own period"
    rule = "median at or below, no diverged robustness or generalization episode"

    def ctc(s: Summary) -> tuple[float, float]:
        return refs.ctc_at.get(s.config.period_ms, (float("nan"), float("nan")))

    best, why = _pick(pure, "pure-learner", lambda s: (s.diverged + s.diverged_general, _ratio(s.median, ctc(s)[0])))
    if best is None:
        return [_not_judged(name, why, f"`{PURE_REFERENCE}` at the learner's period", rule)]
    ctc_median, period = ctc(best)[0], best.config.period_ms
    if not np.isfinite(ctc_median):
        why = f"`{law_label(PURE_REFERENCE, period)}` was not run on `robustness`"
        return [_not_judged(name, why, f"`{PURE_REFERENCE}` at the learner's period", rule)]
    reference = f"`{law_label(PURE_REFERENCE, period)}`: {ctc_median:.3g} rad"
    targets = [Target(name, best.config.name, _pure_text(best), reference, rule, _status(_pure_ok(best, ctc_median)))]
    return [*targets, _stretch_target("Pure-learner stretch", refs, best)]


def _stretch_target(name: str, refs: References, best: Summary) -> Target:
    """``best`` within :data:`PURE_STRETCH` x the best law at its period on robustness and :data:`NOMINAL_STRETCH`
    x ``ctc`` there on generalization, with the must's rule (no episode diverged, at or below ``ctc``)."""
    period = best.config.period_ms
    ctc_median, ctc_general = refs.ctc_at.get(period, (float("nan"), float("nan")))
    law, law_median = refs.at_period.get(period, ("", float("nan")))
    ok = (
        _pure_ok(best, ctc_median)
        and best.median <= PURE_STRETCH * law_median
        and best.general <= NOMINAL_STRETCH * ctc_general
    )
    return Target(
        name,
        best.config.name,
        f"{best.median / law_median:.3g}x `{law}` on robustness, {best.general / ctc_general:.3g}x"
        f" `{law_label(PURE_REFERENCE, period)}` on generalization",
        f"`{law}`, the best law at {period:g} ms: {law_median:.3g} rad; `{law_label(PURE_REFERENCE, period)}`'s"
        f" generalization median {ctc_general:.3g} rad",
        f"≤ {PURE_STRETCH:g}x and ≤ {NOMINAL_STRETCH:g}x",
        _status(ok),
    )


def scratch_targets(refs: References, summaries: Sequence[Summary]) -> list[Target]:
    """RL from scratch: the pure learner's target for any algorithm and for a deep network, and the moonshot."""
    scratch = [s for s in summaries if s.config.kind == "rl-from-scratch"]
    if not scratch:
        return []
    deep = [s for s in scratch if s.config.method not in LINEAR_ALGORITHMS]
    any_algorithm, picked = _scratch_target(
        refs, f"RL from scratch: at or below `{PURE_REFERENCE}` at its own period", scratch
    )
    targets = [any_algorithm]
    if picked is not None:
        targets.append(_stretch_target("RL-from-scratch stretch", refs, picked))
    deep_target, _ = _scratch_target(
        refs, f"RL from scratch with a deep network: at or below `{PURE_REFERENCE}` at its own period", deep
    )
    targets.append(deep_target)
    moon = f"Moonshot: RL from scratch below `{refs.best_law}`, at any period"
    moon_ref = f"`{refs.best_law}` at the control period: {refs.best_law_median:.3g} rad"
    moon_rule = "median below, none diverged"
    # The moonshot's own pick: the lowest median at any period, not the lowest ratio to ctc at its period.
    low, why = _pick(scratch, "RL-from-scratch", lambda s: (s.diverged + s.diverged_general, s.median))
    if low is None:
        return [*targets, _not_judged(moon, why, moon_ref, moon_rule)]
    under = low.median < refs.best_law_median and low.diverged == 0 and low.diverged_general == 0
    return [*targets, Target(moon, low.config.name, _pure_text(low), moon_ref, moon_rule, _status(under))]


def _scratch_target(refs: References, name: str, pool: Sequence[Summary]) -> tuple[Target, Summary | None]:
    """The best of ``pool`` (fewest diverged, then the lowest ratio to ``ctc`` at its period) against that law,
    and that best (None when nothing was judged)."""
    rule = "median at or below, no diverged robustness or generalization episode"
    reference = f"`{PURE_REFERENCE}` at the learner's period"

    def ctc(s: Summary) -> float:
        return refs.ctc_at.get(s.config.period_ms, (float("nan"),))[0]

    if not pool:
        return _not_judged(name, "no such RL-from-scratch configuration was run", reference, rule), None
    best, why = _pick(
        pool, "such RL-from-scratch", lambda s: (s.diverged + s.diverged_general, _ratio(s.median, ctc(s)))
    )
    if best is None:
        return _not_judged(name, why, reference, rule), None
    if not np.isfinite(ctc(best)):
        law = law_label(PURE_REFERENCE, best.config.period_ms)
        return _not_judged(name, f"`{law}` was not run on `robustness`", reference, rule), None
    reference = f"`{law_label(PURE_REFERENCE, best.config.period_ms)}`: {ctc(best):.3g} rad"
    status = _status(_pure_ok(best, ctc(best)))
    return Target(name, best.config.name, _pure_text(best), reference, rule, status), best


def learning_verdict(records: RecordSet) -> Verdict | None:
    """The learned configurations against the classical laws (None: no law or no learner on ``robustness``)."""
    summaries = {}
    for config in records.of_kinds(LEARNED_KINDS, "robustness"):
        summary = summarize(records, config)
        if summary is not None:
            summaries[config.name] = summary
    refs = references(records, [s.config.period_ms for s in summaries.values()])
    if refs is None or not summaries:
        return None
    listed = list(summaries.values())
    targets = robustness_targets(records, refs, listed) + residual_target(records, listed)
    targets += pure_targets(refs, listed) + scratch_targets(refs, listed)
    return Verdict(refs, summaries, tuple(targets))


def classical_targets(records: RecordSet) -> list[Target]:
    """The best of :data:`MODEL_BASED` against ``pfc-robust`` (robustness, model error) and ``ctc`` (tracking)."""
    candidates = [c for c in records.of_kinds(("law",), "robustness") if c.name in MODEL_BASED]
    reference, ctc = records.law("pfc-robust"), records.law("ctc")
    if not candidates or reference is None or ctc is None:
        return []
    law = min(candidates, key=lambda c: (records.diverged(c, "robustness") > 0, records.median(c, "robustness")))
    median, ref_median = records.median(law, "robustness"), records.median(reference, "robustness")
    diverged = records.diverged(law, "robustness")
    peak, ctc_peak = records.worst_peak(law, "paper-tracking"), records.worst_peak(ctc, "paper-tracking")
    error, ref_error = (records.median_of(c, "paper-model-error") for c in (law, reference))
    ratio = f"≤ {CLASSICAL_TARGET:g}x"
    return [
        Target(
            "Model-based law on robustness",
            law.name,
            f"median {median:.3g} rad = {median / ref_median:.3g}x, {diverged} diverged",
            f"`pfc-robust`: {ref_median:.3g} rad",
            f"{ratio}, none diverged",
            _status(median <= CLASSICAL_TARGET * ref_median and diverged == 0),
        ),
        Target(
            "Model-based law on the paper's tracking",
            law.name,
            f"`paper-tracking` peak {peak:.3g} rad",
            f"`ctc`: {ctc_peak:.3g} rad",
            "at or below",
            _status(peak <= ctc_peak),
        ),
        Target(
            "Model-based law under the paper's model error",
            law.name,
            f"`paper-model-error` score {error:.3g} rad = {error / ref_error:.3g}x",
            f"`pfc-robust`: {ref_error:.3g} rad",
            ratio,
            _status(error <= CLASSICAL_TARGET * ref_error),
        ),
    ]

"""The comparison's records, indexed once: by suite, by policy and by training configuration, each row typed.

Every table, the verdict and the figures read the records through a
:class:`RecordSet`. Each policy row has one of :data:`ROW_KINDS`; "best classical"
picks from :data:`CLASSICAL_KINDS` only and "best learned" from :data:`LEARNED_KINDS`
only, so a law at a longer period (``ctc@10ms``) is classical wherever it appears.
Every statistic scores a diverged episode :data:`~baselines.stats.DIVERGED_SCORE`
(pi rad); the RMS error of its truncated part is shown only where labelled so.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

import puma_envs
from baselines.learning.learned import ALGORITHMS
from baselines.results import EpisodeResult
from baselines.stats import DIVERGED_SCORE, episode_score
from controllers.registry import CONTROLLER_NAMES
from puma_envs.constants import CONTROL_DT

ROW_KINDS: dict[str, str] = {
    "law": "classical law at the control period",
    "law-at-period": "classical law at a longer policy period",
    "residual": "residual: a learned correction on a classical law that runs every control period inside it",
    "imitation": "pure learner, imitation",
    "rl-from-student": "pure learner, RL started from an imitation student",
    "rl-from-scratch": "pure learner, RL from scratch",
    "external": "a policy evaluated from outside (factory, SB3 zip, zoo run)",
}
"""Every kind of row a comparison table can hold, and what it means."""

CLASSICAL_KINDS = ("law", "law-at-period")
"""The kinds "best classical" picks from."""

PURE_KINDS = ("imitation", "rl-from-student", "rl-from-scratch")
"""Learned policies with no classical law inside them."""

LEARNED_KINDS = ("residual", *PURE_KINDS)
"""The kinds "best learned" picks from (a configuration of shipped models over its training seeds)."""

MIN_SEEDS = 3
"""Training seeds a learned configuration needs before it is named best, given an interval or judged;
with fewer it is listed and marked."""

FEW_SEEDS_NOTE = (
    f"A configuration with fewer than {MIN_SEEDS} training seeds (or a policy evaluated from outside, whose seeds"
    " the benchmark does not know) is listed and marked †, never named best nor judged; it gets no interval (–),"
    " as a bootstrap over one or two seeds cannot say how another seed would do."
)
"""The note under every table that lists learned configurations."""


def peak_score(record: EpisodeResult) -> float:
    """An episode's peak error for statistics (rad): its own, or pi rad when it diverged."""
    return DIVERGED_SCORE if record.diverged else float(record.overall_max_error)


def law_label(name: str, period_ms: float) -> str:
    """A classical law's row at a policy period: its name at the 1 ms control period, ``name@10ms`` otherwise."""
    return name if period_ms == 1 else f"{name}@{period_ms:g}ms"


def _training_of(budget: Mapping[str, Any]) -> str:
    """A learned model's kind of training from its budget (inferred from the method for older records)."""
    training = budget.get("training")
    if training in PURE_KINDS:
        return str(training)
    method = str(budget.get("method", ""))
    if "from a student" in method:
        return "rl-from-student"
    return "rl-from-scratch" if method in ALGORITHMS else "imitation"


def _period_ms(record: EpisodeResult) -> float:
    """The policy period (ms) a record's policy acted at."""
    budget = record.spec.get("budget")
    if budget and "period_ms" in budget:
        return float(budget["period_ms"])
    kwargs = record.job.get("env_kwargs", {})
    return float(kwargs.get("action_repeat", 1)) * float(kwargs.get("control_dt", CONTROL_DT)) * 1e3


def row_kind(record: EpisodeResult) -> str:
    """The :data:`ROW_KINDS` entry of a record's policy, from what its job says it is."""
    spec = record.spec
    if spec.get("configuration"):
        return "residual" if spec.get("residual_on") else _training_of(spec.get("budget", {}))
    if spec.get("kind") or spec.get("name") not in CONTROLLER_NAMES:
        return "external"
    return "law" if _period_ms(record) == CONTROL_DT * 1e3 else "law-at-period"


@dataclass(frozen=True)
class Configuration:
    """A row of the comparison as reports group it: one law, or one training setup over its seeds.

    Attributes:
        name: The law's label, or the model directory's name without ``-s<seed>``.
        kind: One of :data:`ROW_KINDS`.
        labels: The policy labels of its records, one per training seed (a law: its own label).
        period_ms: The period it acts at (ms).
        base: A residual's base law ("" otherwise).
        residual_budget: A residual's error budget (rad), 0 when it has none.
        method: How it was trained ("" for a law).
        budgets: Each seed's training budget, as its records carry it.
    """

    name: str
    kind: str
    labels: tuple[str, ...]
    period_ms: float
    base: str = ""
    residual_budget: float = 0.0
    method: str = ""
    budgets: tuple[Mapping[str, Any], ...] = field(default_factory=tuple)

    @property
    def seeds(self) -> int:
        """Training seeds (1 for a law or an external policy)."""
        return len(self.labels)

    @property
    def learned(self) -> bool:
        """Whether it is a learned configuration (:data:`LEARNED_KINDS`)."""
        return self.kind in LEARNED_KINDS

    @property
    def judged(self) -> bool:
        """Whether it may be named best, given an interval and judged: a law, or a learner with 3+ seeds."""
        return self.kind in CLASSICAL_KINDS or (self.learned and self.seeds >= MIN_SEEDS)

    @property
    def marked(self) -> str:
        """Its name, with † when it has too few seeds to judge."""
        return self.name if self.judged else f"{self.name} †"

    def most(self, key: str) -> float:
        """The most any seed's budget took of ``key`` (NaN when none records it)."""
        values = [float(b[key]) for b in self.budgets if key in b]
        return max(values) if values else float("nan")


def _configuration(name: str, records: Sequence[EpisodeResult]) -> Configuration:
    """The :class:`Configuration` of ``records`` (every record of its labels, in order)."""
    first = records[0]
    labels = tuple(dict.fromkeys(r.policy for r in records))
    budgets = {r.policy: dict(r.spec.get("budget", {})) for r in reversed(records)}
    spec = first.spec
    return Configuration(
        name=name,
        kind=row_kind(first),
        labels=labels,
        period_ms=_period_ms(first),
        base=str(spec.get("residual_on", "")),
        residual_budget=float(spec.get("residual_budget", 0.0)),
        method=str(spec.get("budget", {}).get("method", "")),
        budgets=tuple(budgets[label] for label in labels),
    )


class RecordSet:
    """Records indexed by suite, policy label and configuration (built once; read by every table)."""

    def __init__(self, records: Sequence[EpisodeResult]) -> None:
        self.records = tuple(records)
        suites = {pair: name for name, suite in puma_envs.EVALUATION_SUITES.items() for pair in suite.pairs}
        self._suite = {r.key: suites.get(r.pair, "") for r in self.records}
        seen = list(dict.fromkeys(r.policy for r in self.records))
        self.labels = [p for p in CONTROLLER_NAMES if p in seen] + [p for p in seen if p not in CONTROLLER_NAMES]
        self._by_suite: dict[str, dict[str, list[EpisodeResult]]] = {}
        self._by_pair: dict[tuple[str, str, int], EpisodeResult] = {}
        grouped: dict[str, list[EpisodeResult]] = {}
        for r in self.records:
            self._by_suite.setdefault(self._suite[r.key], {}).setdefault(r.policy, []).append(r)
            self._by_pair[(r.policy, r.scenario, r.seed)] = r
            grouped.setdefault(str(r.spec.get("configuration") or r.policy), []).append(r)
        order = {label: i for i, label in enumerate(self.labels)}
        names = sorted(grouped, key=lambda name: order[grouped[name][0].policy])
        self.configurations = {name: _configuration(name, grouped[name]) for name in names}
        self.of_label = {label: c for c in self.configurations.values() for label in c.labels}

    def suite_of(self, record: EpisodeResult) -> str:
        """The suite a record's (scenario, seed) pair belongs to ("" if none)."""
        return self._suite[record.key]

    def has(self, suite: str) -> bool:
        """Whether any record is of ``suite``."""
        return suite in self._by_suite

    def on(self, suite: str) -> dict[str, list[EpisodeResult]]:
        """Each policy label's records on one suite, laws first (labels without any left out)."""
        rows = self._by_suite.get(suite, {})
        return {label: rows[label] for label in self.labels if label in rows}

    def episode(self, label: str, scenario: str, seed: int = 0) -> EpisodeResult | None:
        """One policy's record of one (scenario, seed) pair, or None."""
        return self._by_pair.get((label, scenario, seed))

    def of_kinds(self, kinds: Sequence[str], suite: str | None = None) -> list[Configuration]:
        """The configurations of ``kinds`` (with records on ``suite``, when given), in table order."""
        present = self.on(suite) if suite is not None else None
        return [
            c
            for c in self.configurations.values()
            if c.kind in kinds and (present is None or all(label in present for label in c.labels))
        ]

    def scores(self, labels: Sequence[str], suite: str) -> np.ndarray:
        """Scores (rad; a diverged episode pi), shape (len(labels), pairs of the suite), in the suite's order."""
        pairs = puma_envs.evaluation_suite(suite)
        return np.array([[episode_score(self._by_pair[(p, s, seed)]) for s, seed in pairs] for p in labels])

    def median(self, config: Configuration | None, suite: str) -> float:
        """The median score over every seed's episodes on a suite (rad; a diverged episode pi), NaN if not run."""
        rows = self._pooled(config, suite)
        return float(np.median([episode_score(r) for r in rows])) if rows else float("nan")

    def median_of(self, config: Configuration | None, scenario: str) -> float:
        """The median score over every seed's seed-0 episode of one scenario (a paper scenario), NaN if not run."""
        if config is None:
            return float("nan")
        found = [self.episode(label, scenario) for label in config.labels]
        scores = [episode_score(r) for r in found if r is not None]
        return float(np.median(scores)) if len(scores) == len(found) else float("nan")

    def diverged(self, config: Configuration, suite: str) -> int:
        """Diverged episodes over every seed on a suite."""
        return sum(bool(r.diverged) for r in self._pooled(config, suite))

    def worst_seed(self, config: Configuration | None, suite: str) -> float:
        """The largest per-seed median score on a suite (rad), NaN if not run."""
        if config is None or not self._pooled(config, suite):
            return float("nan")
        rows = self.on(suite)
        return max(float(np.median([episode_score(r) for r in rows[label]])) for label in config.labels)

    def worst_peak(self, config: Configuration | None, scenario: str) -> float:
        """The largest peak error (rad) over its seeds' episodes of a (seed-0) scenario, NaN if not run; a
        diverged episode's peak counts as :data:`~baselines.stats.DIVERGED_SCORE` (its own covers only the
        periods before it diverged)."""
        if config is None:
            return float("nan")
        found = [self.episode(label, scenario) for label in config.labels]
        peaks = [peak_score(r) for r in found if r is not None]
        return max(peaks) if len(peaks) == len(found) else float("nan")

    def _pooled(self, config: Configuration | None, suite: str) -> list[EpisodeResult]:
        rows = self.on(suite)
        if config is None or not all(label in rows for label in config.labels):
            return []
        return [r for label in config.labels for r in rows[label]]

    def best(self, suite: str, kinds: Sequence[str]) -> Configuration | None:
        """The judged configuration of ``kinds`` with the lowest median on ``suite`` among those that never
        diverged there (else among all judged ones); None if there is none."""
        candidates = [c for c in self.of_kinds(kinds, suite) if c.judged]
        stable = [c for c in candidates if self.diverged(c, suite) == 0]
        pool = stable or candidates
        return min(pool, key=lambda c: self.median(c, suite)) if pool else None

    def law(self, name: str) -> Configuration | None:
        """A classical row by its label (``ctc``, ``ctc@10ms``), or None if it was not run."""
        config = self.configurations.get(name)
        return config if config is not None and config.kind in CLASSICAL_KINDS else None

    def laws_at(self, period_ms: float) -> list[str]:
        """The classical rows acting at a period (ms)."""
        return [c.name for c in self.of_kinds(CLASSICAL_KINDS) if c.period_ms == period_ms]

"""The comparison's pages: compare.md, compare.csv and the figures, rendered from a record set and its verdict.

Nothing here decides anything: which row is best and whether a target holds come
from :mod:`baselines.bench.records` and :mod:`baselines.bench.verdict`; this
module only lays them out. Every score scores a diverged episode pi rad; a column
holding the RMS error of a diverged episode's truncated part says so.
"""

from __future__ import annotations

import csv
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

import puma_envs
from baselines.bench.records import (
    CLASSICAL_KINDS,
    FEW_SEEDS_NOTE,
    LEARNED_KINDS,
    MIN_SEEDS,
    ROW_KINDS,
    Configuration,
    RecordSet,
    law_label,
    peak_score,
)
from baselines.bench.verdict import (
    NOMINAL_REFERENCE,
    PURE_REFERENCE,
    REPORT_SEED,
    Summary,
    Target,
    Verdict,
    classical_targets,
    learning_verdict,
)
from baselines.report import markdown_table
from baselines.results import EpisodeResult
from baselines.stats import DIVERGED_SCORE, episode_score

HELD_OUT = tuple(name for name, suite in puma_envs.EVALUATION_SUITES.items() if suite.held_out)
"""The held-out suites, each with a table of its own (the registry's ``held_out``)."""
REALISTIC_SUITES = tuple(s for s in HELD_OUT if puma_envs.EVALUATION_SUITES[s].realistic)
"""Held-out suites on the realistic arm: learned models trained on the paper arm run there as they are."""
PROFILE_SUITES = tuple(s for s in HELD_OUT if puma_envs.EVALUATION_SUITES[s].perturbed)
"""The perturbed held-out suites, whose performance profiles go into ``performance_profile.png``."""

SCORE_NOTE = (
    f"Every median, IQM, interval, profile and ranking scores a diverged episode {DIVERGED_SCORE:.3g} rad (pi);"
    " columns marked *truncated* hold the RMS error of the periods before it diverged instead."
)
"""The note under the tables on how a diverged episode counts."""


def _joint_scores(rows: Sequence[EpisodeResult]) -> np.ndarray:
    """Per-joint RMS errors (rad), shape (episodes, 6); a diverged episode scores pi on every joint."""
    return np.array(
        [
            [DIVERGED_SCORE] * len(r.rms_error) if r.diverged else [np.nan if v is None else v for v in r.rms_error]
            for r in rows
        ],
        dtype=float,
    )


def _worst_joint(rows: Sequence[EpisodeResult]) -> str:
    return f"joint {int(np.nanargmax(np.nanmedian(_joint_scores(rows), 0))) + 1}"


def _pooled(records: RecordSet, config: Configuration, suite: str) -> list[EpisodeResult]:
    rows = records.on(suite)
    return [r for label in config.labels for r in rows[label]]


def winners_table(records: RecordSet) -> str:
    """Per held-out suite: the best classical row and the best learned configuration, and each one's worst joint."""
    rows = []
    for suite in HELD_OUT:
        if not records.has(suite):
            continue
        cells: list[Any] = [suite]
        for kinds in (CLASSICAL_KINDS, LEARNED_KINDS):
            best = records.best(suite, kinds)
            if best is None:
                cells += ["–"] * (4 if kinds is LEARNED_KINDS else 3)
                continue
            cells += [f"`{best.name}`"] + ([best.seeds] if kinds is LEARNED_KINDS else [])
            cells += [records.median(best, suite), _worst_joint(_pooled(records, best, suite))]
        rows.append(cells)
    header = ["suite", "best classical", "median (rad)", "its worst joint", "best learned", "seeds", "median (rad)"]
    return markdown_table([*header, "its worst joint"], rows)


WINNERS_NOTE = (
    "Best = the lowest median among the rows of its type that never diverge on the suite. Classical = a law at any"
    " period (`ctc@10ms` included); learned = a residual or a pure learner with 3+ training seeds, its seeds'"
    " episodes pooled. Worst joint = the joint with the largest median per-joint RMS error."
)


def suite_table(records: RecordSet, suite: str) -> str:
    """Per policy on one suite: its kind, episodes, diverged, median and worst score, the truncated median,
    peak errors, and the ratio to the best classical row."""
    rows_by_label = records.on(suite)
    best = records.best(suite, CLASSICAL_KINDS)
    best_median = records.median(best, suite) if best is not None else float("nan")
    rows = []
    for label, rs in rows_by_label.items():
        config = records.of_label[label]
        scores = [episode_score(r) for r in rs]
        peak = [peak_score(r) for r in rs]
        rows.append(
            [
                label if config.judged else f"{label} †",
                config.kind,
                len(rs),
                sum(r.diverged for r in rs),
                float(np.median(scores)),
                max(scores),
                float(np.median([r.overall_rms_error for r in rs])),
                float(np.median(peak)),
                max(peak),
                float(np.median(scores)) / best_median,
            ]
        )
    header = ["policy", "kind", "episodes", "diverged", "median (rad)", "worst (rad)", "median, truncated (rad)"]
    header += ["median peak (rad)", "worst peak (rad)", f"median ÷ {best.name if best else 'best'}'s"]
    return markdown_table(header, rows)


def paper_table(records: RecordSet) -> str:
    """Per paper scenario and policy: RMS and peak error, peak torque, divergence (one episode each)."""
    rows = []
    for scenario, seed in puma_envs.evaluation_suite("paper"):
        for label in records.labels:
            r = records.episode(label, scenario, seed)
            if r is not None:
                torque = max(v for v in r.peak_torque if v is not None)
                diverged = "yes" if r.diverged else "no"
                rows.append([scenario, label, r.overall_rms_error, r.overall_max_error, torque, diverged])
    header = ["scenario", "policy", "RMS err (rad; truncated if diverged)", "peak err (rad)", "peak τ (N m)"]
    header.append("diverged")
    return markdown_table(header, rows)


def joint_table(records: RecordSet, suite: str) -> str:
    """Median over the suite's episodes of each joint's RMS error (rad; a diverged episode pi), per policy."""
    rows = [[label, *np.nanmedian(_joint_scores(rs), axis=0).tolist()] for label, rs in records.on(suite).items()]
    return markdown_table(["policy", *[f"joint {j + 1}" for j in range(6)]], rows)


def _interval(ci: tuple[float, float] | None) -> str:
    return "–" if ci is None else f"[{ci[0]:.3g}, {ci[1]:.3g}]"


def seeds_table(records: RecordSet, suite: str) -> str:
    """Per learned configuration on a suite: per-seed medians, IQM with both 95 % intervals, P(better than best)."""
    from baselines.stats import episode_and_seed_bootstrap_ci, iqm, probability_of_improvement, stratified_bootstrap_ci

    best = records.best(suite, CLASSICAL_KINDS)
    if best is None:
        return "No classical controller was evaluated on this suite."
    reference = records.scores(best.labels, suite)
    rows = []
    for config in records.of_kinds(LEARNED_KINDS, suite):
        scores = records.scores(config.labels, suite)
        few = config.seeds < MIN_SEEDS
        ci_seeds = None if few else stratified_bootstrap_ci(scores, np.random.default_rng(REPORT_SEED))
        ci_both = None if few else episode_and_seed_bootstrap_ci(scores, np.random.default_rng(REPORT_SEED))
        rows.append(
            [
                config.marked,
                config.seeds,
                ", ".join(f"{np.median(row):.3g}" for row in scores),
                f"{iqm(scores):.3g}",
                _interval(ci_seeds),
                _interval(ci_both),
                f"{probability_of_improvement(scores, reference):.2f}",
            ]
        )
    header = ["configuration", "seeds", "median per seed (rad)", "IQM (rad)", "95 % CI, seeds"]
    header += ["95 % CI, episodes and seeds", f"P(better than `{best.name}`)"]
    return markdown_table(header, rows)


def _budget_cell(config: Configuration) -> str:
    """A configuration's training budget: the most any of its seeds took (env steps; the simulated time they
    cover, steps x period; wall time on this machine)."""
    steps, wall = config.most("env_steps"), config.most("wall_seconds")
    if not np.isfinite(steps):
        return "–"
    simulated = f"{steps * config.period_ms / 3.6e6:.3g} h"
    if not np.isfinite(wall):
        return f"{steps / 1e3:.4g}k, {simulated}, –"
    estimated = any(b.get("wall_estimated") for b in config.budgets)
    return f"{steps / 1e3:.4g}k, {simulated}, {'≈' if estimated else ''}{wall / 60:.3g} min"


def _reference_cell(records: RecordSet, verdict: Verdict, s: Summary) -> str:
    """The ratio to the law the row's own target holds it to: a residual's base law at the control period,
    a pure learner's ``ctc`` at its period (the best law there is the stretch's, in the next column)."""
    law = s.config.base if s.config.kind == "residual" else law_label(PURE_REFERENCE, s.config.period_ms)
    median = records.median(records.law(law), "robustness")
    return f"{s.median / median:.3g}x `{law}`" if np.isfinite(median) else "–"


def _best_at_period_cell(verdict: Verdict, s: Summary) -> str:
    """The ratio to the best law acting at the row's period (the stretch's reference)."""
    law, median = verdict.refs.at_period.get(s.config.period_ms, ("", float("nan")))
    return f"{s.median / median:.3g}x `{law}`" if law else "–"


def verdict_table(records: RecordSet, verdict: Verdict) -> str:
    """Every learned configuration's summary on ``robustness`` and its nominal numbers."""
    best = verdict.refs.best_law
    rows = []
    for s in verdict.summaries.values():
        c = s.config
        rows.append(
            [
                c.marked,
                c.kind,
                c.method or "–",
                f"`{c.base}`" if c.base else "none (pure)",
                c.seeds,
                f"{c.period_ms:g}",
                _budget_cell(c),
                f"{s.median:.3g} ({s.median / verdict.refs.best_law_median:.3g}x)",
                f"{s.tracked_median:.3g}",
                _reference_cell(records, verdict, s),
                _best_at_period_cell(verdict, s),
                f"{s.iqm:.3g}",
                _interval(s.ci_seeds),
                _interval(s.ci_episodes),
                f"{s.diverged} / {s.diverged_general}",
                f"{s.peak:.3g}",
                f"{s.general:.3g}",
            ]
        )
    header = ["configuration", "kind", "training", "residual on", "seeds", "period (ms)"]
    header += ["budget per seed: env steps, simulated time, wall time", f"robustness median (rad) (x `{best}`)"]
    header += ["robustness median, truncated (rad)", "x its target's law (residual: its base; pure: ctc at its period)"]
    header += ["x the best law at its period", "robustness IQM (rad)"]
    header += ["95 % CI, seeds", "95 % CI, episodes and seeds", "diverged (robustness / generalization)"]
    header += ["worst seed: paper-tracking peak (rad)", "worst seed: generalization median (rad)"]
    return markdown_table(header, rows)


def render_targets(targets: Sequence[Target]) -> list[str]:
    """One line per target: what is claimed, of which configuration, measured against what, and the result."""
    lines = []
    for t in targets:
        subject = f" — `{t.subject}`" if t.subject else ""
        lines.append(f"- {t.name}{subject}: {t.measured}. Reference: {t.reference}. Rule: {t.rule}. **{t.status}**.")
    return lines


def render_verdict(records: RecordSet, verdict: Verdict | None) -> str:
    """The verdict as compare.md and the README show it: the configurations' table, its notes, the targets."""
    if verdict is None:
        return "No learned configuration was evaluated on the robustness suite."
    refs = verdict.refs
    ctc = refs.ctc_at.get(1.0, (float("nan"), float("nan")))[0]
    intro = (
        f"Best classical law on `robustness` at the control period: `{refs.best_law}`, median"
        f" {refs.best_law_median:.3g} rad. References: `{NOMINAL_REFERENCE}` has a `paper-tracking` peak of"
        f" {refs.nominal_peak:.3g} rad and a `generalization` median of {refs.nominal_general:.3g} rad;"
        f" `{PURE_REFERENCE}` a robustness median of {ctc:.3g} rad. Medians and intervals pool every seed's"
        " episodes. The reference law of a residual is its base law at the control period (it runs inside the"
        " residual); that of a pure learner is the best law at the learner's period."
    )
    kinds = ", ".join(f"`{k}`: {ROW_KINDS[k]}" for k in LEARNED_KINDS)
    notes = [f"Kinds: {kinds}. {SCORE_NOTE}", "", FEW_SEEDS_NOTE]
    return "\n".join([intro, "", verdict_table(records, verdict), "", *notes, "", *render_targets(verdict.targets)])


def write_csv(records: Sequence[EpisodeResult], path: Path) -> None:
    """One row per episode: policy, scenario, seed, digest, overall and per-joint errors."""
    fields = ["policy", "scenario", "seed", "episode_digest", "diverged", "overall_rms_error", "overall_max_error"]
    fields += ["payload_kg", "inertia_scale", "termination_reason"]
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow([*fields, *[f"rms_error_{j + 1}" for j in range(6)]])
        for r in sorted(records, key=lambda r: (r.scenario, r.seed, r.policy)):
            writer.writerow([getattr(r, k) for k in fields] + list(r.rms_error))


def sweep_table(records: RecordSet, family: str) -> str:
    """RMS error (rad) of every policy at each grid point of a sweep family ('diverged' where it diverged)."""
    points = puma_envs.SWEEPS[family]
    rows = []
    for label in records.labels:
        found = {s.name: records.episode(label, s.name) for s in points.values()}
        if not any(found.values()):
            continue
        cells: list[Any] = [label]
        for r in found.values():
            cells.append("–" if r is None else ("diverged" if r.diverged else r.overall_rms_error))
        rows.append(cells)
    return markdown_table(["policy", *[f"{v:g}" for v in points]], rows)


def _save_panels(plt: Any, fig: Any, axes: Any, ylabel: str, path: Path) -> None:
    """Label the first panel's y axis, put the legend in the last, and write the figure."""
    np.atleast_1d(axes)[0].set_ylabel(ylabel)
    np.atleast_1d(axes)[-1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _panel_figure(
    panels: Sequence[str],
    width: float,
    height: float,
    labels: tuple[str, str],
    path: Path,
    draw: Callable[[Any, str], None],
) -> None:
    """One panel per name, side by side with a shared y axis: ``draw(ax, name)`` fills each, titled by the name
    and gridded, with the x and y labels ``labels``; then the figure is written."""
    from baselines.report import _pyplot

    plt = _pyplot()
    fig, axes = plt.subplots(1, len(panels), figsize=(width * len(panels), height), sharey=True)
    for ax, panel in zip(np.atleast_1d(axes), panels, strict=True):
        draw(ax, panel)
        ax.set_title(panel)
        ax.set_xlabel(labels[0])
        ax.grid(True, which="both", alpha=0.3)
    _save_panels(plt, fig, axes, labels[1], path)


def plot_profiles(records: RecordSet, path: Path) -> None:
    """Performance profiles: fraction of (seed, episode) runs with a score at or below tau, per configuration."""
    from baselines.stats import performance_profile

    taus = np.logspace(-5, 0, 200)

    def draw(ax: Any, suite: str) -> None:
        for config in records.of_kinds((*CLASSICAL_KINDS, *LEARNED_KINDS), suite):  # classical solid, learned dashed
            profile = performance_profile(records.scores(config.labels, suite), taus)
            style = "-" if config.kind in CLASSICAL_KINDS else "--"
            ax.semilogx(taus, profile, style, label=config.marked, lw=1.2)

    labels = ("RMS tracking error tau (rad)", "fraction of runs with error <= tau")
    _panel_figure(PROFILE_SUITES, 5.5, 4, labels, path, draw)


def plot_tracking(records: RecordSet, path: Path) -> None:
    """Max-over-joints |error| against time on the three paper scenarios, one line per policy."""

    def draw(ax: Any, scenario: str) -> None:
        for label in records.labels:
            r = records.episode(label, scenario)
            if r is not None and r.trace_error is not None:
                err = np.max(np.abs(np.asarray(r.trace_error, dtype=float)), axis=1)
                ax.semilogy(r.trace_time, np.maximum(err, 1e-9), label=label, lw=1)

    scenarios = [s for s, _ in puma_envs.evaluation_suite("paper")]
    _panel_figure(scenarios, 5, 3.8, ("time (s)", "max joint |y - q_ref| (rad)"), path, draw)


def plot_sweeps(records: RecordSet, path: Path) -> None:
    """Robustness curves: RMS error against payload mass and against link-inertia scale, one line per policy."""
    from baselines.report import _pyplot

    plt = _pyplot()
    labels = {"sweep-payload": "payload at the tool (kg)", "sweep-inertia": "link mass and inertia scale"}
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, (family, xlabel) in zip(axes, labels.items(), strict=True):
        for label in records.labels:
            xs: list[float] = []
            ys: list[float] = []
            crossed: list[float] = []
            for value, s in puma_envs.SWEEPS[family].items():
                r = records.episode(label, s.name)
                if r is None:
                    continue
                (crossed if r.diverged else xs).append(value)
                if not r.diverged:
                    ys.append(r.overall_rms_error)
            if xs or crossed:
                (line,) = ax.semilogy(xs, ys, "o-", ms=4, lw=1, label=label)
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


def learning_curves(models: Sequence[Path]) -> dict[str, list[tuple[np.ndarray, np.ndarray, float]]]:
    """Per RL-from-scratch configuration, each seed's validation curve: (env steps, the validation episodes'
    mean RMS over time of the error norm in rad, the policy period in s), read from the manifests."""
    import re

    from baselines.learning.manifest import read_manifest, training_budget

    curves: dict[str, list[tuple[np.ndarray, np.ndarray, float]]] = {}
    for directory in models:
        manifest = read_manifest(directory)
        budget = training_budget(manifest)
        if budget.get("training") != "rl-from-scratch" or manifest.get("stack", {}).get("residual_on"):
            continue
        history = [h for h in manifest.get("history", []) if "mean_rms_error" in h]
        if not history:
            continue
        steps = np.array([float(h["timesteps"]) for h in history])
        error = np.array([float(h["mean_rms_error"]) for h in history])
        name = re.sub(r"-s\d+$", "", Path(directory).name)
        curves.setdefault(name, []).append((steps, error, budget["period_ms"] / 1e3))
    return curves


def plot_learning_curves(models: Sequence[Path], path: Path) -> bool:
    """Validation RMS error against env steps and against simulated time for every RL-from-scratch
    configuration: the median over its seeds at each validation and their range. False if there is none."""
    from baselines.report import _pyplot

    curves = learning_curves(models)
    if not curves:
        return False
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for name, seeds in curves.items():
        length = min(len(steps) for steps, _, _ in seeds)
        steps = seeds[0][0][:length]
        errors = np.array([error[:length] for _, error, _ in seeds])
        label = f"{name} ({len(seeds)} seed{'s' if len(seeds) != 1 else ''})"
        for ax, x in zip(axes, (steps, steps * seeds[0][2]), strict=True):
            (line,) = ax.semilogy(x, np.median(errors, axis=0), lw=1.2, label=label)
            ax.fill_between(x, errors.min(axis=0), errors.max(axis=0), color=line.get_color(), alpha=0.2)
    axes[0].set_xlabel("env steps (policy actions)")
    axes[1].set_xlabel("simulated time (s)")
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
    fig.suptitle("RL from scratch: validation RMS error (median over seeds, range shaded)")
    _save_panels(plt, fig, axes, "validation RMS of the error norm (rad)", path)
    return True


def _suite_sections(records: RecordSet) -> list[str]:
    parts: list[str] = []
    for suite in (s for s in HELD_OUT if records.has(s)):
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
            parts += [f"Median per-joint RMS error (rad; a diverged episode pi) on {suite}:", ""]
            parts += [joint_table(records, suite), ""]
    for family in (f for f in puma_envs.SWEEPS if records.has(f)):
        parts += [f"## {family}: RMS error (rad) per grid point", "", sweep_table(records, family), ""]
    return parts


def render(records: RecordSet) -> str:
    """compare.md: the winners, the classical targets, the verdict, the seeds' tables, every suite's table."""
    parts = ["# Classical vs learned policies", ""]
    parts += [
        "Same (scenario, seed) pairs for every policy; PUMA peak torques; errors over every 1 ms control period.",
        "",
        SCORE_NOTE,
        "",
    ]
    parts += ["## Best per suite", "", WINNERS_NOTE, "", winners_table(records), ""]
    classical = render_targets(classical_targets(records))
    parts += ["## Model-based classical target", "", *(classical or ["Not every law it needs was run."]), ""]
    parts += ["## Learning verdict", "", render_verdict(records, learning_verdict(records)), ""]
    if records.of_kinds(LEARNED_KINDS):
        parts += [
            "## Learned configurations over training seeds",
            "",
            "Per configuration (the model directory without `-s<seed>`): each seed's median, the interquartile mean"
            " over seeds x episodes, two 95 % bootstrap intervals of it (seeds resampled within each episode,"
            " rliable's; and episodes resampled too, since the held-out pairs are draws of a scenario"
            " distribution), and the probability that a seed's episode error is below the best classical row's."
            f" Profiles: `performance_profile.png`. {FEW_SEEDS_NOTE}",
            "",
        ]
        for suite in (s for s in HELD_OUT if records.has(s)):
            parts += [f"### {suite}", "", seeds_table(records, suite), ""]
    parts += ["## Paper scenarios", "", paper_table(records), ""]
    return "\n".join(parts + _suite_sections(records))


def report(records: Sequence[EpisodeResult], out: Path) -> str:
    """Write compare.md, compare.csv and the figures from the records; return the Markdown."""
    indexed = RecordSet(records)
    text = render(indexed)
    (out / "compare.md").write_text(text)
    write_csv(records, out / "compare.csv")
    plot_tracking(indexed, out / "tracking_error.png")
    plot_sweeps(indexed, out / "robustness_curves.png")
    if any(indexed.has(s) for s in PROFILE_SUITES):
        plot_profiles(indexed, out / "performance_profile.png")
    return text

"""The verdict and the tables judge typed rows by one seed rule, one divergence rule and honest references."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

import puma_envs
from baselines.bench.pages import render, render_verdict, seeds_table, suite_table, winners_table
from baselines.bench.records import RecordSet, row_kind
from baselines.bench.verdict import Target, learning_verdict
from baselines.results import EpisodeResult
from baselines.stats import iqm
from tests.conftest import episode_result

HELD = ("robustness", "generalization")
TRAINING = {"imitation": "DAgger from ctc", "rl-from-student": "sac from a student (DAgger from ctc)"}
TRAINING.update({"rl-from-scratch": "ppo", "residual": "sac"})
Row = tuple[str, dict[str, Any], float, dict[str, Any]]
"""(label, job policy spec, error scale (mrad), env kwargs) of one synthetic policy."""


def _law(label: str, scale: float, period_ms: int = 1) -> Row:
    name = label.split("@")[0]
    return label, {"name": name}, scale, {"action_repeat": period_ms} if period_ms != 1 else {}


def _learned(
    config: str,
    scale: float,
    seeds: int = 3,
    kind: str = "imitation",
    base: str = "",
    budget: float = 0.0,
    period_ms: float = 10.0,
    method: str | None = None,
) -> list[Row]:
    training = {"period_ms": period_ms, "env_steps": 1e5, "wall_seconds": 600.0, "method": method or TRAINING[kind]}
    training["training"] = "rl-from-scratch" if kind == "residual" else kind
    spec = {"configuration": config, "budget": training}
    spec.update({"residual_on": base} if base else {})
    spec.update({"residual_budget": budget} if budget else {})
    return [(f"{config}-s{s}", {"name": f"{config}-s{s}", **spec}, scale, {}) for s in range(seeds)]


def _records(
    rows: list[Row], diverged: frozenset[str] = frozenset(), paper_diverged: frozenset[str] = frozenset()
) -> list[EpisodeResult]:
    """Synthetic records on robustness, generalization and paper-tracking; ``diverged`` labels diverge on
    half the robustness pairs, ``paper_diverged`` ones on paper-tracking (their truncated errors stay small)."""
    rng = np.random.default_rng(5)
    out = []
    for label, spec, scale, kwargs in rows:
        pairs = [*puma_envs.evaluation_suite("robustness"), *puma_envs.evaluation_suite("generalization")]
        for k, (scenario, seed) in enumerate([*pairs, ("paper-tracking", 0)]):
            error = float(scale * rng.uniform(0.95, 1.05)) * 1e-3
            gone = label in diverged and scenario == "robustness" and k % 2 == 0
            gone = gone or (label in paper_diverged and scenario == "paper-tracking")
            job = {"policy": spec, "env_kwargs": kwargs}
            fields = {"job": job, "overall_max_error": 2 * error, "diverged": gone}
            out.append(episode_result(label, scenario, seed, spec, error, **fields))
    return out


CLASSICAL = [_law("dob-ctc", 1.0), _law("ctc", 50.0), _law("ctc-paper", 5.0), _law("ctc@10ms", 50.0, 10)]


def test_a_law_at_a_longer_period_is_classical_wherever_it_appears() -> None:
    """ctc@5ms, better than every learner, is the best classical row, never the best learned one."""
    rows = [*CLASSICAL, _law("ctc@5ms", 0.01, 5), *_learned("student", 2.0)]
    records = RecordSet(_records(rows))
    assert records.configurations["ctc@5ms"].kind == "law-at-period"
    assert row_kind(records.episode("ctc@5ms", "robustness", 1000)) == "law-at-period"  # type: ignore[arg-type]
    line = next(x for x in winners_table(records).splitlines() if x.startswith("| generalization |"))
    assert line.startswith("| generalization | `ctc@5ms` |") and "| `student` | 3 |" in line


def test_fewer_than_three_seeds_are_listed_never_best_and_get_no_interval() -> None:
    """A one-seed configuration ten times better is listed with †, has no interval, and is never named best."""
    rows = [*CLASSICAL, *_learned("one", 0.1, seeds=1), *_learned("three", 0.5)]
    records = RecordSet(_records(rows))
    assert "| `three` | 3 |" in winners_table(records) and "`one`" not in winners_table(records)
    verdict = learning_verdict(records)
    assert verdict is not None and verdict.targets[0].subject == "three"
    assert verdict.summaries["one"].ci_seeds is None and verdict.summaries["one"].ci_episodes is None
    table = render_verdict(records, verdict)
    row = next(x for x in table.splitlines() if x.startswith("| one † |"))
    assert "| – | – |" in row
    one = next(x for x in seeds_table(records, "robustness").splitlines() if x.startswith("| one † | 1 |"))
    assert "| – | – |" in one
    only_few = learning_verdict(RecordSet(_records([*CLASSICAL, *_learned("two", 0.1, seeds=2)])))
    assert only_few is not None and only_few.targets[0].status == "not judged"
    assert "`two` (2 seeds)" in only_few.targets[0].measured


def test_a_diverged_episode_scores_pi_in_every_median_and_iqm() -> None:
    """Diverging on half the pairs with a small truncated error: the medians and the IQM read pi, the truncated
    median is shown beside them labelled so."""
    rows = [*CLASSICAL, *_learned("flails", 0.1), *_learned("steady", 2.0)]
    records = RecordSet(_records(rows, diverged=frozenset({"flails-s0", "flails-s1", "flails-s2"})))
    verdict = learning_verdict(records)
    assert verdict is not None
    flails = verdict.summaries["flails"]
    scores = records.scores(flails.config.labels, "robustness")
    assert np.all(scores[:, ::2] == np.pi) and np.all(scores[:, 1::2] < 1e-3)
    assert flails.median == float(np.median(scores)) > 1.5 and flails.iqm == iqm(scores) > 1.0
    assert flails.tracked_median < 1e-3 and flails.diverged == 30
    table = suite_table(records, "robustness")
    row = next(x for x in table.splitlines() if x.startswith("| flails-s0 |"))
    assert "| 10 | 1.57 | 3.14 |" in row  # 10 of 20 diverged: the median is halfway to pi, the worst pi
    assert verdict.targets[0].subject == "steady"  # the one that never diverged


@pytest.mark.parametrize(("scale", "status"), [(0.5, "met"), (1.2, "not met")])
def test_a_residual_is_judged_against_the_law_that_runs_inside_it(scale: float, status: str) -> None:
    """A 10 ms residual on dob-ctc is held to dob-ctc at 1 ms, never to the laws acting every 10 ms."""
    rows = [*CLASSICAL, *_learned("res", scale, kind="residual", base="dob-ctc")]
    verdict = learning_verdict(RecordSet(_records(rows)))
    assert verdict is not None
    target = next(t for t in verdict.targets if t.name.startswith("Residual"))
    assert target.subject == "res" and target.status == status
    assert "`dob-ctc` alone, which acts every control period inside it" in target.reference
    assert not any("ctc@10ms" in t.reference for t in verdict.targets if t.subject == "res")
    assert "x `dob-ctc` |" in render_verdict(RecordSet(_records(rows)), verdict)


@pytest.mark.parametrize(("budget", "status"), [(1e-3, "guaranteed by the budget"), (0.0, "met")])
def test_a_target_the_error_budget_guarantees_is_printed_as_guaranteed(budget: float, status: str) -> None:
    """With an error budget the nominal target and stretch hold whatever the network does: not "met"."""
    rows = [_law("dob-ctc", 1.0), _law("ctc", 50.0), _law("ctc-paper", 5.0)]
    rows += _learned("res", 1.5, kind="residual", base="dob-ctc", budget=budget)
    verdict = learning_verdict(RecordSet(_records(rows)))
    assert verdict is not None
    nominal = [t for t in verdict.targets if t.name.startswith("Nominal")]
    assert [t.status for t in nominal] == [status, status]


@pytest.mark.parametrize(("scale", "met"), [(0.8, True), (1.5, False)])
def test_a_pure_learner_is_judged_against_ctc_at_its_own_period(scale: float, met: bool) -> None:
    """A 10 ms pure learner meets its target at or below ctc@10ms's median, never against ctc at 1 ms."""
    rows = [_law("dob-ctc", 1.0), _law("ctc", 25.0), _law("ctc-paper", 5.0), _law("ctc@10ms", 50.0, 10)]
    rows += _learned("p", 50.0 * scale)
    records = RecordSet(_records(rows))
    verdict = learning_verdict(records)
    assert verdict is not None
    target = next(t for t in verdict.targets if t.name.startswith("Pure learner"))
    assert target.subject == "p" and target.status == ("met" if met else "not met")
    assert "`ctc@10ms`" in target.reference
    table = render_verdict(records, verdict)
    assert "| p | imitation | DAgger from ctc |" in table
    assert "| 10 | 100k, 0.278 h, 10 min |" in table  # env steps, steps x 10 ms, wall time


@pytest.mark.parametrize(("scratch_scale", "met"), [(40.0, True), (60.0, False)])
def test_rl_from_scratch_targets_count_learners_trained_from_scratch_only(scratch_scale: float, met: bool) -> None:
    """Imitation and RL from a student are never the RL-from-scratch target's subject."""
    rows = [*CLASSICAL, *_learned("dagger", 20.0), *_learned("tuned", 30.0, kind="rl-from-student")]
    rows += _learned("scratch", scratch_scale, kind="rl-from-scratch")
    verdict = learning_verdict(RecordSet(_records(rows)))
    assert verdict is not None
    scratch = next(t for t in verdict.targets if t.name.startswith("RL from scratch"))
    assert scratch.subject == "scratch" and scratch.status == ("met" if met else "not met")
    moon = next(t for t in verdict.targets if t.name.startswith("Moonshot"))
    assert moon.subject == "scratch" and moon.status == "not met"  # 40x dob-ctc is not below it
    without = learning_verdict(RecordSet(_records([*CLASSICAL, *_learned("dagger", 20.0)])))
    assert without is not None and not any(t.name.startswith(("RL from scratch", "Moonshot")) for t in without.targets)


def test_every_verdict_line_is_a_target_and_a_status_outside_the_list_is_refused() -> None:
    """compare.md's verdict lines are the targets' renderings; a target of another status cannot be made."""
    records = RecordSet(_records([*CLASSICAL, *_learned("res", 0.5, kind="residual", base="dob-ctc")]))
    verdict = learning_verdict(records)
    assert verdict is not None
    lines = [x for x in render(records).split("## Learning verdict", 1)[1].splitlines() if x.startswith("- ")]
    assert len(lines) == len(verdict.targets)
    assert all(line.endswith(f"**{t.status}**.") for line, t in zip(lines, verdict.targets, strict=True))
    with pytest.raises(ValueError, match="allowed"):
        Target("x", "y", "z", "w", "v", "probably")


def test_learning_curves_pool_the_seeds_of_each_rl_from_scratch_configuration(tmp_path: Path) -> None:
    """Three seeds of a PPO run form one curve (median and range, steps and simulated seconds); a student and a
    residual are left out."""
    import json

    from baselines.bench.pages import learning_curves, plot_learning_curves

    def model(name: str, extra: dict[str, Any], errors: list[float]) -> Path:
        history = [{"timesteps": 1000 * (k + 1), "mean_rms_error": e, "mean_return": -e} for k, e in enumerate(errors)]
        manifest = {"algorithm": "ppo", "sha256": name, "stack": {"env_kwargs": {"action_repeat": 10}}}
        manifest.update({"history": history, "total_timesteps": 1000 * len(errors), **extra})
        (tmp_path / name).mkdir()
        (tmp_path / name / "manifest.json").write_text(json.dumps(manifest))
        return tmp_path / name

    models = [model(f"scratch-s{s}", {}, [1.0 + s, 0.5 + s, 0.2 + s]) for s in range(3)]
    models.append(
        model(
            "student-s0", {"imitation": {"method": "dagger", "expert": "ctc", "env_steps": 1, "wall_seconds": 1}}, [1.0]
        )
    )
    models.append(model("res-s0", {"stack": {"env_kwargs": {"action_repeat": 10}, "residual_on": "dob-ctc"}}, [1.0]))
    curves = learning_curves(models)
    assert list(curves) == ["scratch"] and len(curves["scratch"]) == 3
    steps, errors, period = curves["scratch"][1]
    assert steps.tolist() == [1000.0, 2000.0, 3000.0] and errors.tolist() == [2.0, 1.5, 1.2] and period == 0.01
    assert plot_learning_curves(models, tmp_path / "curves.png") and (tmp_path / "curves.png").stat().st_size > 0
    assert not plot_learning_curves(models[3:], tmp_path / "none.png") and not (tmp_path / "none.png").exists()


def _targets(rows: list[Row]) -> dict[str, Target]:
    """The verdict's targets by the part of their name before the colon."""
    verdict = learning_verdict(RecordSet(_records(rows)))
    assert verdict is not None
    return {t.name.split(":")[0]: t for t in verdict.targets}


def test_the_moonshot_takes_the_lowest_median_at_any_period_and_can_be_met() -> None:
    """The moonshot's subject is the from-scratch configuration with the lowest median, whatever its ratio to
    ctc at its own period; below dob-ctc's median with none diverged it is met."""
    rows = [_law("dob-ctc", 1.0), _law("ctc", 25.0), _law("ctc-paper", 5.0), _law("ctc@10ms", 50.0, 10)]
    rows += _learned("a10", 30.0, kind="rl-from-scratch")  # 0.6x ctc@10ms
    rows += _learned("b1", 20.0, kind="rl-from-scratch", period_ms=1.0)  # 0.8x ctc, the lower median
    targets = _targets(rows)
    assert targets["RL from scratch"].subject == "a10" and targets["Moonshot"].subject == "b1"
    assert targets["Moonshot"].status == "not met"
    rows += _learned("c1", 0.5, kind="rl-from-scratch", period_ms=1.0)
    moon = _targets(rows)["Moonshot"]
    assert (moon.subject, moon.status) == ("c1", "met")


def test_a_linear_policy_meets_the_any_algorithm_line_only() -> None:
    """An ARS (linear) configuration is judged on the any-algorithm line; the deep-network line takes only deep ones."""
    rows = [_law("dob-ctc", 1.0), _law("ctc", 25.0), _law("ctc-paper", 5.0), _law("ctc@10ms", 50.0, 10)]
    rows += _learned("linear", 20.0, kind="rl-from-scratch", method="ars")
    targets = _targets(rows)
    assert (targets["RL from scratch"].subject, targets["RL from scratch"].status) == ("linear", "met")
    deep = targets["RL from scratch with a deep network"]
    assert deep.status == "not judged" and deep.measured == "no such RL-from-scratch configuration was run"
    rows += _learned("mlp", 60.0, kind="rl-from-scratch", method="ppo")
    deep = _targets(rows)["RL from scratch with a deep network"]
    assert (deep.subject, deep.status) == ("mlp", "not met")


@pytest.mark.parametrize(("scale", "met"), [(10.0, True), (20.0, False)])
def test_the_rl_from_scratch_stretch_holds_the_pick_to_the_best_law_at_its_period(scale: float, met: bool) -> None:
    """The stretch judges the any-algorithm line's subject against half the best law at its period (ictc@10ms
    here, better than ctc@10ms), and ten times ctc@10ms's generalization median."""
    rows = [_law("dob-ctc", 1.0), _law("ctc", 25.0), _law("ctc-paper", 5.0), _law("ctc@10ms", 50.0, 10)]
    rows += [_law("ictc@10ms", 30.0, 10)]
    rows += _learned("linear", scale, kind="rl-from-scratch", method="ars")
    targets = _targets(rows)
    stretch = targets["RL-from-scratch stretch"]
    assert stretch.subject == targets["RL from scratch"].subject == "linear"
    assert "`ictc@10ms`, the best law at 10 ms" in stretch.reference
    assert stretch.status == ("met" if met else "not met")


def test_a_missing_reference_leaves_the_target_not_judged() -> None:
    """A 5 ms pure learner with no ctc@5ms row is not judged (not "not met" against NaN)."""
    rows = [_law("dob-ctc", 1.0), _law("ctc", 25.0), _law("ctc-paper", 5.0)]
    rows += _learned("p5", 10.0, period_ms=5.0)
    target = _targets(rows)["Pure learner"]
    assert target.status == "not judged" and "ctc@5ms" in target.measured and "nan" not in target.measured


def test_a_diverged_nominal_episode_fails_the_nominal_target_whatever_its_budget() -> None:
    """A residual that diverges on paper-tracking (its truncated peak small) does not meet the nominal target,
    and the budget's bound is not printed where the measurement disagrees with it."""
    rows = [_law("dob-ctc", 1.0), _law("ctc", 50.0), _law("ctc-paper", 5.0)]
    rows += _learned("res", 1.5, kind="residual", base="dob-ctc", budget=1e-3)
    records = RecordSet(_records(rows, paper_diverged=frozenset({"res-s1"})))
    verdict = learning_verdict(records)
    assert verdict is not None
    nominal = next(t for t in verdict.targets if t.name.startswith("Nominal:"))
    assert records.worst_peak(records.configurations["res"], "paper-tracking") == pytest.approx(np.pi)
    assert nominal.status == "not met"

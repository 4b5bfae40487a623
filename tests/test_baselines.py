"""The evaluator, metrics and report writers."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from baselines.evaluate import EpisodeRecord, evaluate
from baselines.metrics import episode_metrics, recovery_time
from baselines.report import CsvLog, markdown_table
from puma_envs.constants import N_JOINTS


class ZeroAcceleration:
    """The simplest SB3-style policy: u = 0 (not even a controller)."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.zeros(N_JOINTS), state


def _record(error: np.ndarray, dt: float = 1e-3, disturbances: list | None = None) -> EpisodeRecord:
    n = len(error)
    return EpisodeRecord(
        policy="p",
        scenario="s",
        seed=0,
        env_kwargs={},
        time=np.arange(1, n + 1) * dt,
        error=error,
        true_error=error,
        torque=np.ones((n, N_JOINTS)),
        saturated=np.zeros((n, N_JOINTS), dtype=bool),
        clipped=np.zeros((n, N_JOINTS), dtype=bool),
        reward=np.zeros(n),
        terminated=False,
        termination_reason="",
        episode={"disturbances": disturbances or []},
    )


def test_any_predict_policy_runs_through_the_evaluator() -> None:
    """A bare object with predict() is evaluated like a controller; records have one row per step."""
    records = evaluate(lambda env: ZeroAcceleration(), [("paper-tracking", 0), ("paper-tracking", 1)])
    assert [r.seed for r in records] == [0, 1]
    assert records[0].error.shape == (2000, N_JOINTS) and records[0].torque.shape == (2000, N_JOINTS)
    assert records[0].step_time > 0.0  # the evaluator times every predict call
    np.testing.assert_array_equal(records[0].error, records[1].error)  # the nominal scenario draws nothing


def test_sb3_models_run_through_the_same_evaluator() -> None:
    """An (untrained) SB3 PPO model, float32 actions and all, is evaluated like the controllers."""
    from stable_baselines3 import PPO

    records = evaluate(lambda env: PPO("MlpPolicy", env, seed=0, device="cpu"), [("paper-tracking", 0)])
    assert records[0].error.shape[1] == N_JOINTS and records[0].step_time > 0.0


def test_metrics_of_a_constant_error_match_their_closed_forms() -> None:
    """For a constant error e over T: RMS = max = e and ITAE = e T^2 / 2."""
    e = np.full((1000, N_JOINTS), 0.02)
    m = episode_metrics(_record(e))
    np.testing.assert_allclose(m["rms_error"], 0.02)
    np.testing.assert_allclose(m["max_error"], 0.02)
    np.testing.assert_allclose(m["itae"], 0.02 * 1.0**2 / 2, rtol=2e-3)
    np.testing.assert_allclose(m["rms_torque"], 1.0)
    assert np.all(np.isnan(m["recovery_time"]))  # no disturbance in the episode


def test_recovery_time_is_the_last_exit_from_the_band() -> None:
    """Recovery ends when |e| enters 0.01 rad for good; re-entering the band and leaving again does not count."""
    t = np.arange(1, 1001) * 1e-3
    e = np.zeros((1000, 2))
    e[300:350, 0] = 0.2  # joint 1: out for 50 ms
    e[300:320, 1] = 0.2
    e[400:410, 1] = 0.05  # joint 2 leaves the band again
    e[990:, 1] = 0.0
    rec = recovery_time(t, e, onset=0.3)
    assert rec[0] == pytest.approx(0.050, abs=1e-9)
    assert rec[1] == pytest.approx(0.110, abs=1e-9)
    never = recovery_time(t, np.full((1000, 1), 0.5), onset=0.3)
    assert np.isnan(never[0])


def test_csv_log_keeps_rows_as_episodes_finish(tmp_path: Path) -> None:
    """Each add_record appends six joint rows immediately (an interrupted run keeps what it finished)."""
    log = CsvLog(tmp_path / "out.csv")
    log.add_record("ideal", _record(np.full((100, N_JOINTS), 0.01)))
    with (tmp_path / "out.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == N_JOINTS and rows[0]["rms_error"] == "0.01"
    log.add_record("ideal", _record(np.full((100, N_JOINTS), 0.02)))
    with (tmp_path / "out.csv").open() as f:
        assert len(list(csv.DictReader(f))) == 2 * N_JOINTS


def test_markdown_table_formats_numbers_and_gaps() -> None:
    """Floats get three significant digits and NaN shows as a dash."""
    text = markdown_table(["a", "b"], [[1.23456, float("nan")], ["x", 2]])
    assert "| 1.23 | – |" in text and "| x | 2 |" in text


def test_paper_command_writes_tables_and_figures(tmp_path: Path) -> None:
    """puma-bench paper writes the CSV, the Markdown report and every figure it promises."""
    from baselines.cli import main

    assert main(["paper", "--out", str(tmp_path), "--robustness-seeds", "1"]) == 0
    for name in (
        "paper.csv",
        "paper.md",
        "fig5_6_tracking_error.png",
        "fig7_8_torque.png",
        "fig9_10_output_disturbance.png",
        "model_error.png",
        "torque_limited_disturbance.png",
        "pfc_smoothing.png",
        "robustness.png",
    ):
        assert (tmp_path / name).stat().st_size > 0, name
    report = (tmp_path / "paper.md").read_text()
    assert "## Summary, ideal" in report and "pfc-robust" in report
    # The tables hold the metrics of the episodes: rerun one independently and find its row.
    from baselines.bench.paper import ENV_ID, SETTINGS
    from baselines.evaluate import evaluate
    from baselines.metrics import episode_metrics
    from controllers.registry import make_policy

    record = evaluate(lambda env: make_policy("pfc", env), [("paper-tracking", 0)], ENV_ID, SETTINGS["ideal"])[0]
    m = episode_metrics(record)
    row = f"| paper-tracking | pfc | {m['overall_rms_error']:.3g} | {m['overall_max_error']:.3g} |"
    assert row in report.split("## Summary, peak-torques")[0]
    for name in ("fig5_6_tracking_error.png", "robustness.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert (tmp_path / name).stat().st_size > 10_000, name  # a drawn figure, not an empty canvas


def test_paper_report_is_a_pure_function_of_the_records(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The paper's phases: jobs are data with distinct names, and the report reruns nothing and repeats itself."""
    import baselines.evaluate
    import baselines.jobs
    from baselines.bench.paper import paper_jobs, run_paper_jobs, write_report
    from controllers.registry import CONTROLLER_NAMES

    jobs = paper_jobs(robustness_seeds=1)
    n = len(CONTROLLER_NAMES)
    assert len(jobs) == 2 * 3 * n + n + 6 * 2 + 3 * 2 * 2 + n + 2 * n
    # The compute-time runs in outer-loop mode are the main peak-torque runs: run once, used twice.
    assert (
        jobs[("compute", "outer_loop", "pfc")].key
        == jobs[("main", "peak-torques", "paper-output-disturbance", "pfc")].key
    )
    records = run_paper_jobs(jobs, progress=lambda line: None)

    def no_episodes(*args: object, **kwargs: object) -> None:
        raise AssertionError("the report ran an episode")

    monkeypatch.setattr(baselines.evaluate, "run_episode", no_episodes)
    monkeypatch.setattr(baselines.jobs, "run_episode", no_episodes)
    first = write_report(records, tmp_path / "a").read_text()
    second = write_report(records, tmp_path / "b").read_text()
    assert first == second
    assert (tmp_path / "a" / "paper.csv").read_bytes() == (tmp_path / "b" / "paper.csv").read_bytes()

"""puma-bench evaluate: a factory, a bare SB3 zip and a zoo run enter the comparison tables."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from baselines.bench.benchmark import evaluate_policy, evaluation_jobs
from baselines.cli import main as bench_main
from baselines.executors import JobError
from baselines.jobs import PolicySpec, make_job, run_job
from baselines.results import EpisodeResult, ResultsFile
from baselines.sources import spec_kind

ROOT = Path(__file__).resolve().parents[1]
METRICS = ("overall_rms_error", "overall_max_error", "diverged", "episode_digest", "steps")


def _paper_records(out: Path) -> list[EpisodeResult]:
    return list(ResultsFile(out / "records.jsonl").records.values())


def test_a_factory_gives_the_records_compare_gives_its_law(tmp_path: Path) -> None:
    """tests.external_policies:make_ctc on the paper suite reproduces compare's ctc records, key for key."""
    summary = evaluate_policy("tests.external_policies:make_ctc", tmp_path, ["paper"], label="my-ctc", baseline=None)
    mine = {r.pair: r for r in _paper_records(tmp_path)}
    for job in evaluation_jobs(PolicySpec.classical("ctc"), ["paper"]):
        theirs = run_job(job)
        ours = mine[(job.scenario, job.seed)]
        assert set(ours.to_json()) == set(theirs.to_json())
        assert all(getattr(ours, k) == getattr(theirs, k) for k in METRICS)
    assert summary["suites"]["paper"]["episodes"] == 3 and summary["kind"] == "factory"
    assert json.loads((tmp_path / "summary.json").read_text()) == summary


def test_evaluated_rows_sit_beside_the_shipped_ones(tmp_path: Path) -> None:
    """compare.md of an evaluation lists the baseline file's policies and the new one in the same tables."""
    baseline = tmp_path / "baseline.jsonl"
    shipped = ResultsFile(baseline)
    for job in evaluation_jobs(PolicySpec.classical("pfc"), ["paper"]):
        shipped.add(run_job(job))
    evaluate_policy("tests.external_policies:make_ctc", tmp_path / "out", ["paper"], label="mine", baseline=baseline)
    text = (tmp_path / "out" / "compare.md").read_text()
    table = text.split("## Paper scenarios", 1)[1]
    assert "| mine |" in table and "| pfc |" in table


@pytest.mark.parametrize(
    ("factory", "message"),
    [
        ("wrong_shape", r"action of shape \(5,\); the env takes shape \(6,\)"),
        ("nan_action", "non-finite action"),
        ("raises", "predict raised RuntimeError: the user's policy broke"),
    ],
)
def test_a_failing_policy_is_named_with_its_episode_and_earlier_records_stay(
    tmp_path: Path, factory: str, message: str
) -> None:
    """A bad action or an exception stops the run with the policy, scenario and seed named; finished records stay."""
    with pytest.raises(JobError, match=message) as info:
        evaluate_policy(f"tests.external_policies:{factory}", tmp_path, ["paper"], baseline=None)
    assert f"job {factory} on paper-output-disturbance seed 0 failed: PolicyError" in str(info.value)
    assert f"policy '{factory}' on paper-output-disturbance seed 0, step 0" in str(info.value)
    assert [r.scenario for r in _paper_records(tmp_path)] == ["paper-tracking"]


def test_a_bare_sb3_zip_is_evaluated_in_the_env_it_names(tmp_path: Path) -> None:
    """An SB3 zip with a [-1, 1] action box acts through RescaleAction in the named env; its VecNormalize is used."""
    from stable_baselines3 import SAC
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    def make() -> gym.Env:
        raw = gym.make("PumaTrackingOuterLoop-v0", action_repeat=10)
        return gym.wrappers.RescaleAction(raw, np.float32(-1.0), np.float32(1.0))

    venv = VecNormalize(DummyVecEnv([make]), norm_reward=False)
    model = SAC("MlpPolicy", venv, policy_kwargs={"net_arch": [8]}, learning_starts=10, seed=0, device="cpu")
    model.learn(40)
    model.save(tmp_path / "agent.zip")
    venv.save(str(tmp_path / "vecnormalize.pkl"))
    assert spec_kind(str(tmp_path / "agent.zip")) == "sb3-zip"
    out = tmp_path / "out"
    code = bench_main(
        [
            *("evaluate", "--policy", str(tmp_path / "agent.zip"), "--out", str(out), "--suites", "paper"),
            *("--env-kwargs", '{"action_repeat": 10}', "--baseline", "none", "--no-progress"),
        ]
    )
    assert code == 0
    records = _paper_records(out)
    assert len(records) == 3 and {r.policy for r in records} == {"agent"}
    assert all(r.spec["kind"] == "sb3-zip" for r in records)


def test_a_zoo_run_rebuilds_its_env_and_wrappers(tmp_path: Path) -> None:
    """A few hundred zoo steps on the residual file: the run folder evaluates with its residual and normalization."""
    pytest.importorskip("rl_zoo3")
    command = [sys.executable, "-m", "rl_zoo3.train", "--algo", "sac", "--env", "PumaTrackingOuterLoopTrain-v0"]
    command += ["--gym-packages", "puma_envs", "--conf-file", str(ROOT / "hyperparams" / "sac_residual.yml")]
    command += ["-n", "200", "--log-folder", str(tmp_path / "logs"), "--eval-freq", "-1", "--seed", "0"]
    command += ["-params", "learning_starts:50"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    result = subprocess.run(command, capture_output=True, text=True, timeout=600, env=env, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    run = tmp_path / "logs" / "sac" / "PumaTrackingOuterLoopTrain-v0_1"
    assert spec_kind(str(run)) == "zoo"
    from baselines.learning.external import load_zoo_run
    from controllers.residual import ResidualAction

    policy = load_zoo_run(run)
    built = policy.make_env("paper-tracking")
    assert isinstance(built, ResidualAction) and built.base_name == "dob-ctc"  # ScenarioMix, ResidualCost left out
    assert policy.normalizer is not None
    summary = evaluate_policy(str(run), tmp_path / "out", ["paper"], baseline=None)
    assert summary["kind"] == "zoo" and summary["suites"]["paper"]["diverged"] == 0


@pytest.mark.parametrize(
    "spec", ["no_colon_here", "tests.external_policies:", "/nonexistent/dir", "tests.external_policies:missing"]
)
def test_a_bad_policy_spec_is_a_usage_error(spec: str, capsys: pytest.CaptureFixture[str]) -> None:
    """A spec that is no factory, model, zip or zoo run exits with status 2 and says what is accepted."""
    with pytest.raises(SystemExit) as exc:
        bench_main(["evaluate", "--policy", spec, "--out", "/tmp/never-written", "--suites", "paper"])
    assert exc.value.code == 2
    expected = "has no callable 'missing'" if spec.endswith(":missing") else "a puma-train model directory"
    assert expected in capsys.readouterr().err
    assert not Path("/tmp/never-written").exists()


@pytest.mark.parametrize(
    ("lines", "expected"),
    [
        ("not json\n", "records.jsonl:1: not a result record"),
        ('{"key": "a"}\n', "records.jsonl:1: not a result record (not an episode result: missing ['diverged'"),
    ],
    ids=["not-json", "missing-fields"],
)
def test_a_corrupt_results_file_is_a_runtime_error_not_a_usage_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], lines: str, expected: str
) -> None:
    """A damaged records.jsonl exits with status 1 and names file, line and fault; the file is left as it was."""
    (tmp_path / "records.jsonl").write_text(lines)
    code = bench_main(["evaluate", "--policy", "tests.external_policies:make_ctc", "--out", str(tmp_path)])
    assert code == 1
    assert expected in capsys.readouterr().err
    assert (tmp_path / "records.jsonl").read_text() == lines


def test_a_factory_that_returns_no_policy_is_named(tmp_path: Path) -> None:
    """A factory whose result has no predict is refused with the spec named."""
    job = make_job(PolicySpec.external("tests.external_policies:not_a_policy"), "paper-tracking", 0)
    with pytest.raises(ValueError, match=r"not_a_policy.*has no predict"):
        run_job(job)


def test_a_second_run_into_a_busy_directory_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """While one run holds --out, compare, evaluate and puma-train refuse it (exit 1), naming the holder's pid."""
    from baselines.learning.train import main as train_main
    from baselines.lock import exclusive

    with exclusive(tmp_path):
        assert bench_main(["compare", "--out", str(tmp_path), "--suites", "paper", "--executor", "serial"]) == 1
        assert bench_main(["evaluate", "--policy", "tests.external_policies:make_ctc", "--out", str(tmp_path)]) == 1
        assert train_main(["--algo", "sac", "--timesteps", "10", "--out", str(tmp_path), "--no-progress"]) == 1
        err = capsys.readouterr().err
        assert err.count(f"is in use by another run (pid {os.getpid()})") == 3
    assert not (tmp_path / "records.jsonl").exists() and not (tmp_path / "config.json").exists()
    with exclusive(tmp_path):  # released: the next run takes it
        pass


def test_a_waiting_holder_enters_only_after_the_first_lets_go(tmp_path: Path) -> None:
    """exclusive(wait=True) blocks on a held directory instead of failing, and enters once it is released."""
    import threading

    from baselines.lock import exclusive

    order: list[str] = []
    held, release = threading.Event(), threading.Event()

    def first() -> None:
        with exclusive(tmp_path):
            held.set()
            release.wait()
            order.append("first out")

    def second() -> None:
        with exclusive(tmp_path, wait=True):
            order.append("second in")

    threads = [threading.Thread(target=first), threading.Thread(target=second)]
    threads[0].start()
    held.wait()
    threads[1].start()
    threads[1].join(timeout=0.5)  # it is blocked on the lock: without waiting it would have failed by now
    release.set()
    for thread in threads:
        thread.join()
    assert order == ["first out", "second in"]


def test_a_failed_job_stops_the_process_pool_before_the_queued_ones_run(tmp_path: Path) -> None:
    """With 1 worker and a first job that fails, the queued jobs are cancelled: no record is written."""
    from baselines.jobs import run_jobs

    failing = evaluation_jobs(PolicySpec.external("tests.external_policies:raises"), ["paper"])
    good = evaluation_jobs(PolicySpec.classical("ctc"), ["robustness"])
    order = [j for j in failing if j.scenario == "paper-output-disturbance"] + good
    results = ResultsFile(tmp_path / "records.jsonl")
    with pytest.raises(JobError, match="job raises on paper-output-disturbance seed 0 failed"):
        run_jobs(order, results, "process", 1, progress=False)
    # Each episode that ran wrote its record: cancelled, none of the 20 queued ones did.
    assert len(results.records) <= 1


def test_two_processes_cannot_write_into_one_directory(tmp_path: Path) -> None:
    """A second process's compare into a directory another process holds exits 1 naming the holder's pid."""
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from baselines.lock import exclusive\n"
            f"with exclusive({str(tmp_path)!r}):\n    print('held', flush=True); time.sleep(60)",
        ],
        stdout=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        second = subprocess.run(
            [sys.executable, "-m", "baselines.cli", "compare", "--out", str(tmp_path), "--suites", "paper"],
            capture_output=True,
            text=True,
            cwd=ROOT,
            timeout=120,
        )
        assert second.returncode == 1
        assert f"in use by another run (pid {holder.pid})" in second.stderr
        assert not (tmp_path / "records.jsonl").exists()
    finally:
        holder.kill()
        holder.wait()


def test_a_zoo_config_with_tuples_reads_as_data(tmp_path: Path) -> None:
    """rl-zoo3 saves eval'd tuples as !!python/tuple: they load as tuples; other Python tags are refused."""
    from baselines.learning.external import _yaml_config

    good = tmp_path / "config.yml"
    head = "!!python/object/apply:collections.OrderedDict\n"
    good.write_text(head + "- - - env_kwargs\n    - {preview_steps: !!python/tuple [10, 16]}\n")
    assert _yaml_config(good)["env_kwargs"]["preview_steps"] == (10, 16)
    bad = tmp_path / "bad.yml"
    bad.write_text("!!python/object/apply:os.system ['echo hacked']\n")
    with pytest.raises(ValueError, match="not a zoo config"):
        _yaml_config(bad)


def test_a_missing_baseline_file_is_said_not_hidden(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Without the baseline records (e.g. outside a checkout) evaluate still runs and says the rows are missing."""
    args = ["evaluate", "--policy", "tests.external_policies:make_ctc", "--out", str(tmp_path / "out")]
    args += ["--suites", "paper", "--baseline", str(tmp_path / "absent.jsonl"), "--no-progress"]
    assert bench_main(args) == 0
    assert "no baseline records at" in capsys.readouterr().err

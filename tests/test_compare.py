"""The comparison benchmark: jobs as data, identical records across executors, resumable results."""

from __future__ import annotations

import json
import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import puma_envs
from baselines.bench.compare import ENV_ID, comparison_jobs
from baselines.bench.pages import report
from baselines.jobs import PolicySpec, make_job, run_jobs
from baselines.results import ResultsFile
from baselines.sources import ModelSource
from tests.conftest import episode_result


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _jobs(names: tuple[str, ...] = ("ctc", "pfc-robust")) -> list:
    return [
        make_job(PolicySpec.classical(name), scenario, seed)
        for name in names
        for scenario, seed in (("robustness", 1000), ("paper-output-disturbance", 0))
    ]


def test_jobs_pickle_and_their_key_is_their_content() -> None:
    """A job survives pickling with the same key; changing any field changes the key."""
    job = _jobs()[0]
    assert pickle.loads(pickle.dumps(job)).key == job.key
    other = make_job(PolicySpec.classical("ctc"), "robustness", 1001)
    assert other.key != job.key
    with pytest.raises(ValueError, match="choose one of"):
        PolicySpec.classical("lqr")


@pytest.mark.timeout(300)
def test_serial_and_process_executors_give_identical_records(tmp_path: Path) -> None:
    """The same jobs give bit-identical records in one process and in two spawned workers (stateful laws too)."""
    names = ("ctc", "pfc-robust", "adaptive-ctc", "dob-ctc")
    serial = run_jobs(_jobs(names), ResultsFile(tmp_path / "a.jsonl"), "serial", progress=False)
    parallel = run_jobs(_jobs(names), ResultsFile(tmp_path / "b.jsonl"), "process", workers=2, progress=False)
    assert serial == parallel
    assert all(r.episode_digest for r in serial.values())


def test_rerun_skips_finished_jobs_and_a_cut_line_is_dropped(tmp_path: Path) -> None:
    """Finished keys are not rerun; a half-written last line (a kill mid-write) is discarded and redone."""
    path = tmp_path / "r.jsonl"
    jobs = _jobs()
    first = run_jobs(jobs[:2], ResultsFile(path), progress=False)
    with open(path, "ab") as f:
        f.write(b'{"key": "cut-off')
    calls = []
    results = ResultsFile(path)
    assert set(results.records) == set(first)
    final = run_jobs(jobs, results, progress=False, on_result=calls.append)
    assert len(calls) == 2  # only the two unfinished jobs ran
    assert [final[j.key] for j in jobs[:2]] == [first[j.key] for j in jobs[:2]]
    assert path.read_bytes().endswith(b"\n") and len(ResultsFile(path).records) == 4


def test_report_tables_come_from_the_records(tmp_path: Path) -> None:
    """compare.md lists every policy of the records, with median RMS errors computed from them."""
    jobs = [j for j in comparison_jobs([], ["paper"]) if j.policy.name in ("ctc", "ctc-paper")]
    records = run_jobs(jobs, ResultsFile(tmp_path / "r.jsonl"), progress=False)
    text = report([records[j.key] for j in jobs], tmp_path)
    for r in records.values():
        assert f"| {r.scenario} | {r.policy} | {r.overall_rms_error:.3g} |" in text
    assert (tmp_path / "tracking_error.png").exists() and (tmp_path / "compare.csv").exists()


@pytest.mark.xdist_group("ray")  # one Ray instance at a time when the suite runs on 2 workers
@pytest.mark.timeout(300)
def test_ray_executor_gives_the_same_records_as_serial(tmp_path: Path) -> None:
    """On a local Ray instance on loopback (started by the test) the records equal the serial ones."""
    ray = pytest.importorskip("ray")
    serial = run_jobs(_jobs(), ResultsFile(tmp_path / "a.jsonl"), "serial", progress=False)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    assert {node["NodeManagerAddress"] for node in ray.nodes()} == {"127.0.0.1"}
    try:
        on_ray = run_jobs(_jobs(), ResultsFile(tmp_path / "b.jsonl"), "ray", workers=2, progress=False)
    finally:
        ray.shutdown()
    assert on_ray == serial


@pytest.mark.timeout(600)
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL], ids=["SIGINT", "SIGKILL"])
def test_killed_compare_resumes_to_the_uninterrupted_tables(tmp_path: Path, sig: signal.Signals) -> None:
    """Kill puma-bench compare mid-run, rerun it: whole records only, finished ones kept, same final tables."""
    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, "PYTHONPATH": str(root)}

    def command(out: Path) -> list[str]:
        options = ["--suites", "paper", "sweep-inertia", "--executor", "serial", "--no-progress"]
        return [sys.executable, "-m", "baselines.cli", "compare", "--out", str(out), "--models", *options]

    reference = tmp_path / "reference"
    subprocess.run(command(reference), check=True, env=env, capture_output=True, timeout=300)
    out = tmp_path / "interrupted"
    # A shell starts background jobs with SIGINT ignored, and a Python started that way never
    # raises KeyboardInterrupt: the child gets the default disposition, as a foreground run has
    # (found by running the suite in the background: the "interrupted" run finished all 40 jobs).
    run = subprocess.Popen(
        command(out),
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        preexec_fn=_default_sigint,
    )
    records = out / "records.jsonl"
    deadline = time.monotonic() + 240
    while not (records.exists() and records.read_bytes().count(b"\n") >= 5):
        assert run.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    run.send_signal(sig)
    run.wait(timeout=60)
    kept = ResultsFile(records).records  # parses: no half-written line survives
    assert 5 <= len(kept) < 40
    subprocess.run(command(out), check=True, env=env, capture_output=True, timeout=300)
    assert (out / "compare.md").read_text() == (reference / "compare.md").read_text()
    assert (out / "compare.csv").read_text() == (reference / "compare.csv").read_text()


def test_throughput_reports_rates_and_ratios_from_its_own_timing(tmp_path: Path) -> None:
    """puma-bench throughput times the suite's jobs per worker count and writes the ratio to the first count."""
    from baselines.bench.throughput import run as run_throughput

    table = run_throughput(tmp_path, "paper", [1, 2], rounds=2)
    data = json.loads((tmp_path / "throughput.json").read_text())
    first, second, split = data["rows"]
    from controllers.registry import CONTROLLER_NAMES

    assert len(split["wall_s"]) == 2 and split["episodes"] == 2 * 3 * len(CONTROLLER_NAMES)
    assert split["ratios"] == pytest.approx([2 * a / b for a, b in zip(first["wall_s"], split["wall_s"], strict=True)])
    assert [r["workers"] for r in data["rows"]] == ["1", "2", "2 copies (machine)"]
    assert first["episodes"] == 3 * len(CONTROLLER_NAMES) and first["ratio_to_first"] == 1.0
    assert len(first["wall_s"]) == 2 and first["median_wall_s"] == pytest.approx(sum(first["wall_s"]) / 2)
    assert first["episodes_per_s"] == pytest.approx(3 * len(CONTROLLER_NAMES) / first["median_wall_s"])
    expected = [a / b for a, b in zip(first["wall_s"], second["wall_s"], strict=True)]
    assert second["ratios"] == pytest.approx(expected)
    assert second["ratio_to_first"] == pytest.approx(sum(expected) / 2)
    assert f"| 1 | {3 * len(CONTROLLER_NAMES)} |" in table


def _torch_threads(job: object) -> int:
    import torch

    return int(torch.get_num_threads())


@pytest.mark.timeout(300)
def test_process_workers_give_torch_one_thread_each() -> None:
    """Two process workers on two cores must not each start a thread per core for a learned policy."""
    from baselines.executors import execute

    results = [threads for _, threads in execute(_torch_threads, _jobs()[:2], "process", 2)]
    assert results == [1, 1]


def _manifest_dir(root: Path, name: str, seed: int, net: list[int]) -> Path:
    directory = root / name
    directory.mkdir()
    manifest = {"algorithm": "sac", "stack": {"env_id": ENV_ID}, "sha256": name, "config": {"seed": seed, "net": net}}
    (directory / "manifest.json").write_text(json.dumps(manifest))
    return directory


def test_seeds_of_one_configuration_are_grouped_and_a_mismatch_is_refused(tmp_path: Path) -> None:
    """x-s0 and x-s1 with equal settings form configuration x; a different setting under one name is an error."""
    from baselines.bench.records import RecordSet

    same = [_manifest_dir(tmp_path, f"x-s{s}", s, [64, 64]) for s in (0, 1)]
    jobs = comparison_jobs(same, ["paper"])
    labels = {j.policy.label: j.policy.configuration for j in jobs if isinstance(j.policy.source, ModelSource)}
    assert labels == {"x-s0": "x", "x-s1": "x"}
    records = [episode_result(j.policy.label, j.scenario, j.seed, j.to_json()["policy"], 0.0) for j in jobs]
    assert RecordSet(records).configurations["x"].labels == ("x-s0", "x-s1")
    other = _manifest_dir(tmp_path, "x-s2", 2, [256, 256])
    with pytest.raises(ValueError, match="only the seed may differ"):
        comparison_jobs([*same, other], ["paper"])


def test_a_seed_trained_before_an_option_existed_groups_with_one_that_records_its_default(tmp_path: Path) -> None:
    """A manifest without an option (written before it was added) has the same configuration key as one that
    records the option at its default; at another value it is a different configuration."""
    from baselines.learning.config import configuration_key
    from baselines.learning.manifest import Manifest

    base = {"algorithm": "ars", "stack": {"env_id": ENV_ID}, "sha256": "a", "config": {"seed": 0, "net": [64, 64]}}
    later = {**base, "config": {**base["config"], "seed": 1, "hyperparams": None, "reward": "cost"}}
    other = {**base, "config": {**base["config"], "seed": 2, "reward": "kernel"}}
    keys = [configuration_key(Manifest.from_json(m)) for m in (base, later, other)]
    assert keys[0] == keys[1] != keys[2]


def test_the_seed_table_is_computed_from_the_records() -> None:
    """The IQM and P(improvement) columns equal baselines.stats on the records' score matrices."""
    from baselines.bench.pages import seeds_table
    from baselines.bench.records import RecordSet
    from baselines.stats import episode_and_seed_bootstrap_ci, iqm, probability_of_improvement, stratified_bootstrap_ci

    pairs = puma_envs.evaluation_suite("robustness")
    rng = np.random.default_rng(5)
    records = []
    for policy, config, scale in (("ctc", "", 1.0), ("m-s0", "m", 0.5), ("m-s1", "m", 2.0), ("m-s2", "m", 1.0)):
        for scenario, seed in pairs:
            spec = {"name": policy, **({"configuration": config, "budget": {"method": "sac"}} if config else {})}
            records.append(episode_result(policy, scenario, seed, spec, float(scale * rng.uniform(0.5, 1.5))))
    indexed = RecordSet(records)
    text = seeds_table(indexed, "robustness")
    scores = indexed.scores(["m-s0", "m-s1", "m-s2"], "robustness")
    seeds = stratified_bootstrap_ci(scores, np.random.default_rng(0))
    both = episode_and_seed_bootstrap_ci(scores, np.random.default_rng(0))
    assert f"| {iqm(scores):.3g} | [{seeds[0]:.3g}, {seeds[1]:.3g}] | [{both[0]:.3g}, {both[1]:.3g}] |" in text
    assert f"| {probability_of_improvement(scores, indexed.scores(['ctc'], 'robustness')):.2f} |" in text


def test_a_changed_code_digest_invalidates_old_records(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A job whose record-code digest changed (tests/test_code_digest.py) is run again instead of reusing its record."""
    import baselines.jobs as jobs_module

    job = make_job(PolicySpec.classical("ctc"), "paper-tracking", 0)
    results = ResultsFile(tmp_path / "r.jsonl")
    run_jobs([job], results, progress=False)
    old_key = job.key
    monkeypatch.setattr(jobs_module, "record_code_digest", lambda: "another-tree")
    rerun = make_job(PolicySpec.classical("ctc"), "paper-tracking", 0)
    assert old_key in results and rerun.key != old_key and rerun.key not in results
    run_jobs([rerun], results, progress=False)
    assert len(results.records) == 2

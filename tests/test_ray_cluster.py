"""A real two-node Ray cluster on loopback: records equal the serial executor's, models travel as bytes."""

from __future__ import annotations

import os
import secrets
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "models" / "sac-residual-pfc-robust"


def _can_isolate() -> bool:
    """Root with unshare: a network namespace (loopback only) and a mount namespace for the worker node."""
    if shutil.which("unshare") is None or shutil.which("ip") is None or os.geteuid() != 0:
        return False
    probe = subprocess.run(["unshare", "-n", "-m", "true"], capture_output=True)
    return probe.returncode == 0


@pytest.mark.xdist_group("ray")  # one Ray instance at a time when the suite runs on 2 workers
@pytest.mark.skipif(not _can_isolate(), reason="needs root, unshare and ip (network and mount namespaces)")
def test_a_two_node_cluster_gives_the_serial_records_without_the_drivers_files(tmp_path: Path) -> None:
    """ray start --head + ray start --address on 127.0.0.1; the worker node cannot see the model directory."""
    pytest.importorskip("ray")
    ray_cli = Path(sys.executable).parent / "ray"
    models = tmp_path / "models"
    shutil.copytree(MODEL, models / MODEL.name)
    elsewhere = tmp_path / "worker-cwd"
    elsewhere.mkdir()
    driver = tmp_path / "driver.py"
    driver.write_text(
        textwrap.dedent(
            f"""
            import json, sys
            from pathlib import Path
            from baselines.jobs import PolicySpec, make_job, run_jobs
            from baselines.results import ResultsFile
            import puma_envs
            pairs = puma_envs.evaluation_suite("paper")
            policies = [PolicySpec.classical("ctc"), PolicySpec.model(Path({str(models / MODEL.name)!r}))]
            jobs = [make_job(p, s, seed) for p in policies for s, seed in pairs]
            serial = run_jobs(jobs, ResultsFile(Path({str(tmp_path / "serial.jsonl")!r})), "serial", progress=False)
            on_ray = run_jobs(jobs, ResultsFile(Path({str(tmp_path / "ray.jsonl")!r})), "ray", progress=False)
            assert on_ray == serial, "records differ"
            import ray
            print("nodes", len([n for n in ray.nodes() if n["Alive"]]) if ray.is_initialized() else "closed")
            print("OK", len(on_ray))
            """
        )
    )
    port = 6391
    script = tmp_path / "cluster.sh"
    script.write_text(
        textwrap.dedent(
            f"""
            set -e
            ip link set lo up
            # Ray 2.60 refuses a multi-node cluster on a machine it takes for a laptop unless told (measured).
            export RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=1
            # Ray's token authentication, with a token made for this cluster and shared by its nodes.
            export RAY_AUTH_MODE=token RAY_AUTH_TOKEN={secrets.token_hex(16)}
            trap '{ray_cli} stop --force >/dev/null 2>&1 || true' EXIT
            {ray_cli} start --head --node-ip-address=127.0.0.1 --port={port} --num-cpus=0 \\
                --include-dashboard=false --disable-usage-stats >/dev/null
            # The worker node: another working directory, and the model directory hidden from it.
            cd {elsewhere}
            unshare -m --propagation private sh -c \\
                "mount -t tmpfs tmpfs {models} && {ray_cli} start --address=127.0.0.1:{port} \\
                 --node-ip-address=127.0.0.1 --num-cpus=2 --disable-usage-stats >/dev/null"
            cd {ROOT}
            RAY_ADDRESS=127.0.0.1:{port} {sys.executable} {driver}
            """
        )
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    result = subprocess.run(
        ["unshare", "-n", "bash", str(script)], capture_output=True, text=True, timeout=600, env=env
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "OK 6" in result.stdout


def test_a_bundled_job_needs_none_of_the_drivers_files(tmp_path: Path) -> None:
    """An unpacked bundle rebuilds the model from bytes: the record equals run_job's without the directory."""
    from baselines.jobs import PolicySpec, make_job, policy_bundle, run_job, unpacked

    copy = tmp_path / "models" / MODEL.name
    shutil.copytree(MODEL, copy)
    job = make_job(PolicySpec.model(copy), "paper-tracking", 0)
    expected = run_job(job)
    bundle = policy_bundle(job)
    assert bundle is not None and set(bundle) == {"", "manifest.json", "model.zip"}
    shutil.rmtree(copy)
    assert run_job(unpacked(job, bundle)) == expected
    assert policy_bundle(make_job(PolicySpec.classical("ctc"), "paper-tracking", 0)) is None

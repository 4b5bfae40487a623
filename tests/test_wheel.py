"""The wheel carries what a user needs: installed into a fresh venv, it runs compare with a shipped model."""

from __future__ import annotations

import os
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.timeout(600)
def test_an_installed_wheel_runs_compare_with_a_shipped_model(tmp_path: Path) -> None:
    """pip wheel builds without setuptools warnings; from a fresh venv, compare --suites paper finds the models."""
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "-v", "-w", str(tmp_path / "dist")],
        capture_output=True,
        text=True,
        timeout=400,
    )
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    log = build.stdout + build.stderr
    assert "SetuptoolsDeprecationWarning" not in log and "is importable" not in log
    wheel = next((tmp_path / "dist").glob("puma_envs-*.whl"))
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=120)
    # The dependencies come from this interpreter's site-packages, with their own path hooks (pinocchio's
    # cmeel.pth), but not the checkout's editable finder: the package itself must come from the wheel.
    ours = Path(sysconfig.get_paths()["purelib"])
    hooks = [str(ours)]
    for pth in sorted(ours.glob("*.pth")):
        if not pth.name.startswith("__editable__"):
            hooks += pth.read_text().splitlines()
    probe = [venv / "bin" / "python", "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]
    purelib = Path(subprocess.check_output(probe, text=True).strip())
    (purelib / "deps.pth").write_text("\n".join(hooks) + "\n")
    subprocess.run(
        [venv / "bin" / "python", "-m", "pip", "install", "--no-deps", "-q", str(wheel)], check=True, timeout=300
    )
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    where = subprocess.run(
        [
            venv / "bin" / "python",
            "-c",
            "import puma_envs, puma_models; print(puma_envs.__file__, puma_models.__file__)",
        ],
        capture_output=True,
        text=True,
        cwd=elsewhere,
        env=env,
        timeout=120,
    )
    assert where.returncode == 0, where.stderr[-2000:]
    assert all(str(venv) in path for path in where.stdout.split())
    run = subprocess.run(
        [
            venv / "bin" / "puma-bench",
            "compare",
            "--suites",
            "paper",
            "--out",
            "out",
            "--executor",
            "serial",
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        cwd=elsewhere,
        env=env,
        timeout=500,
    )
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    table = (elsewhere / "out" / "compare.md").read_text()
    assert "| sac-residual-pfc-robust |" in table or "sac-residual-pfc-robust" in table

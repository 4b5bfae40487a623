"""The same bits on other CPUs' code paths: the bit-exact tests rerun under each of numerics.CPU_CONFIGURATIONS.

Each configuration is a set of environment variables that moves OpenBLAS, numpy's
SIMD dispatch or torch's MKL onto the code path of another kind of x86-64 CPU on
this machine. They must be set before the process starts, so each run is a
subprocess: the golden traces (env and classical laws), the vector env's
bit-for-bit tests, and the shipped models' exact replays.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from puma_envs.numerics import CPU_CONFIGURATIONS, cpu_flags

ROOT = Path(__file__).resolve().parents[1]
BIT_EXACT_TESTS = ("tests/test_golden.py", "tests/test_vector.py", "tests/test_shipped_models.py")
IN_MAKE_TEST = ("openblas-haswell", "numpy-no-avx512", "mkl-avx2")
"""The configurations ``make test`` reruns the bit-exact tests under (``all-three`` is for a manual run)."""


def _unexpressible(settings: dict[str, str]) -> str | None:
    """Why this CPU cannot run a configuration as another CPU would (None: it can)."""
    flags = cpu_flags()
    if not flags:
        return "the CPU's flags are unknown here (no /proc/cpuinfo)"
    if not {"avx2", "fma"} <= flags:
        return "this CPU lacks AVX2 or FMA, the floor of the promise"
    if "NPY_DISABLE_CPU_FEATURES" in settings and "avx512f" not in flags:
        return "this CPU has no AVX-512, so numpy already runs its AVX2 loops"
    if "MKL_CBWR" in settings:
        torch = pytest.importorskip("torch")
        if not torch.backends.mkl.is_available():
            return "torch here does not use MKL"
    return None


def _setup(env: dict[str, str]) -> dict[str, str]:
    code = "import json; from puma_envs.numerics import numeric_setup; print(json.dumps(numeric_setup()))"
    done = subprocess.run([sys.executable, "-c", code], env=env, cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    return dict(json.loads(done.stdout))


@pytest.mark.parametrize("name", IN_MAKE_TEST)
def test_bit_exact_tests_pass_on_another_cpus_code_path(name: str) -> None:
    """Golden traces, vector-env bits and shipped-model replays hold with the configuration's settings."""
    settings = CPU_CONFIGURATIONS[name]
    why = _unexpressible(settings)
    if why is not None:
        pytest.skip(f"{name}: {why}")
    env = {**os.environ, **settings}
    setup = _setup(env)
    # The settings took: another BLAS kernel, numpy without its AVX-512 loops.
    if "OPENBLAS_CORETYPE" in settings:
        assert setup["blas"].endswith(f"({settings['OPENBLAS_CORETYPE']})"), setup["blas"]
    if "NPY_DISABLE_CPU_FEATURES" in settings:
        assert "X86_V4" not in setup["numpy_simd"].split(), setup["numpy_simd"]
    command = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *BIT_EXACT_TESTS]
    done = subprocess.run(command, env=env, cwd=ROOT, capture_output=True, text=True, timeout=540)
    tail = "\n".join(done.stdout.splitlines()[-30:])
    assert done.returncode == 0, f"{name} ({settings}):\n{tail}\n{done.stderr[-2000:]}"


def test_every_configuration_sets_only_the_documented_variables() -> None:
    """The configurations use only OPENBLAS_CORETYPE, NPY_DISABLE_CPU_FEATURES and MKL_CBWR; all-three is the union."""
    allowed = {"OPENBLAS_CORETYPE", "NPY_DISABLE_CPU_FEATURES", "MKL_CBWR"}
    union: dict[str, str] = {}
    for name, settings in CPU_CONFIGURATIONS.items():
        assert set(settings) <= allowed, name
        if name != "all-three":
            union.update(settings)
    assert CPU_CONFIGURATIONS["all-three"] == union
    assert set(IN_MAKE_TEST) | {"all-three"} == set(CPU_CONFIGURATIONS)

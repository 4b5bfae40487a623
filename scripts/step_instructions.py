"""Instructions per env step of this checkout and another, by valgrind: a speed check the VM's noise cannot move.

Usage: python scripts/step_instructions.py /tmp/before [--short 500 --long 1500] [--rows single|vector|all]

For each row of ``puma-bench perf --against`` at one action per period (single env: torque and outer loop,
nominal and ``robustness``; native vector env: both modes at N = 16 on ``paper-tracking``), each checkout's
``puma_envs`` steps the arms held still (``step_probe``'s action) ``--short`` and ``--long`` times under
``valgrind --tool=callgrind``; the difference of the two totals over the difference of the lengths is the
cost of one step (of the whole batch, for a vector row), start-up and imports cancelled.
OpenBLAS runs one thread and the hash seed is fixed, and the count of OpenBLAS's thread server (its idle
spinning, which follows the clock, not the code) is left out. Needs valgrind; a row takes minutes.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

from baselines.bench.perf import AGAINST_STEP_CASES, AGAINST_VECTOR_CASES

ROWS = {
    "single": tuple(
        (label, env_id, scenario, 0) for label, env_id, scenario, repeat in AGAINST_STEP_CASES if repeat == 1
    ),
    "vector": tuple((label, env_id, "paper-tracking", arms) for label, env_id, arms in AGAINST_VECTOR_CASES),
}
"""The rows of ``puma-bench perf --against`` at one action per period: (label, env id, scenario, arms; 0: single)."""

_STEPS = """
import importlib.util, sys
sys.path.insert(0, sys.argv[1])  # the checkout measured; step_probe is this one's, on the envs' public API only
spec = importlib.util.spec_from_file_location("step_probe", sys.argv[5])
probe = importlib.util.module_from_spec(spec)
spec.loader.exec_module(probe)
import gymnasium as gym
import numpy as np
import puma_envs  # the ids
env_id, scenario, steps, arms = sys.argv[2], sys.argv[3], int(sys.argv[4]), int(sys.argv[6])
if arms:  # the native vector env; its episodes outlast the steps (as step_probe.vector_rate's loop)
    vector = gym.make_vec(env_id, num_envs=arms, vectorization_mode="vector_entry_point", scenario=scenario)
    obs, _ = vector.reset(seed=0)
    action = np.array([probe.holding_action(env, o) for env, o in zip(vector.envs, obs)])
    for _ in range(steps):
        vector.step(action)
    sys.exit()
env = gym.make(env_id, scenario=scenario)
obs, _ = env.reset(seed=0)
action = probe.holding_action(env, obs)
for _ in range(steps):
    _, _, terminated, truncated, _ = env.step(action)
    if terminated or truncated:
        obs, _ = env.reset()
        action = probe.holding_action(env, obs)
"""
_PROBE = Path(__file__).resolve().parents[1] / "baselines" / "bench" / "step_probe.py"


def _instructions(root: Path, env_id: str, scenario: str, arms: int, steps: int) -> int:
    """Callgrind's total for ``steps`` steps (``arms`` > 0: of the native vector env), less OpenBLAS's thread server."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "callgrind.out"
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "PYTHONHASHSEED": "0"}
        command = [sys.executable, "-c", _STEPS, str(root), env_id, scenario, str(steps), str(_PROBE), str(arms)]
        subprocess.run(
            ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", *command],
            env=env,
            check=True,
            capture_output=True,
        )
        report = subprocess.run(
            ["callgrind_annotate", "--inclusive=no", "--threshold=100", "--auto=no", str(out)],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
    total = spinning = 0
    for line in report.splitlines():
        match = re.match(r"\s*([\d,]+)\s+\(\s*[\d.]+%\)\s+(.*)", line)
        if match is None:
            continue
        count = int(match.group(1).replace(",", ""))
        if "PROGRAM TOTALS" in match.group(2):
            total = count
        elif "blas_thread_server" in match.group(2):
            spinning += count
    return total - spinning


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("other", type=Path, help="the other checkout (e.g. from git worktree add)")
    parser.add_argument("--short", type=int, default=500)
    parser.add_argument("--long", type=int, default=1500)
    parser.add_argument("--rows", choices=(*ROWS, "all"), default="all", help="which rows (default: all)")
    args = parser.parse_args()
    if not args.long > args.short > 0:
        parser.error(f"--long must exceed --short and both be positive, got {args.short} and {args.long}")
    here = Path(__file__).resolve().parents[1]
    print("| row | this (instructions per step) | other | this / other |")
    print("|---|---|---|---|")
    rows = [row for kind, kind_rows in ROWS.items() if args.rows in (kind, "all") for row in kind_rows]
    for label, env_id, scenario, arms in rows:
        per_step = [
            (
                _instructions(root, env_id, scenario, arms, args.long)
                - _instructions(root, env_id, scenario, arms, args.short)
            )
            / (args.long - args.short)
            for root in (here, args.other.resolve())
        ]
        print(f"| {label} | {per_step[0]:.0f} | {per_step[1]:.0f} | {per_step[0] / per_step[1]:.3f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``puma-bench perf``: what a step, a reset and a controller cost, against PyBullet's own limit.

Every rate is measured ``repeats`` times, interleaved with the bare PyBullet loop
(so a ratio compares two runs made seconds apart on the same machine state), and
reported as the median with min and max. Writes ``perf.json`` (every sample) and
``perf.md`` (the tables the README shows).

The loops hold the arm still at the episode's start pose: the gravity torque of
the start pose in torque mode (and in the bare loop), u = 0 in outer-loop mode.
A held arm is the fair case for the bare loop too: a falling one would pay for
PyBullet's joint-limit constraints, which the env's plant does not have.
"""

from __future__ import annotations

import json
import os
import statistics
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import puma_envs
from baselines.evaluate import EpisodeRecord
from baselines.jobs import PolicySpec, make_job, run_job_record
from baselines.report import markdown_table
from controllers.registry import CONTROLLER_NAMES
from puma_envs.bullet import connect, pybullet
from puma_envs.constants import GRAVITY, N_JOINTS
from puma_envs.env import PumaTrackingEnv

CONTROLLERS = CONTROLLER_NAMES
PAPER_SCENARIOS = ("paper-tracking", "paper-output-disturbance", "paper-model-error")
STEP_CASES: tuple[tuple[str, str, str, int], ...] = (
    ("torque, nominal", "PumaTracking-v0", "paper-tracking", 1),
    ("outer loop, nominal", "PumaTrackingOuterLoop-v0", "paper-tracking", 1),
    ("torque, robustness", "PumaTracking-v0", "robustness", 1),
    ("outer loop, robustness", "PumaTrackingOuterLoop-v0", "robustness", 1),
    ("torque, nominal, action_repeat=10", "PumaTracking-v0", "paper-tracking", 10),
    ("outer loop, nominal, action_repeat=10", "PumaTrackingOuterLoop-v0", "paper-tracking", 10),
)
"""(label, env id, scenario, action_repeat) of each ``gym.make`` step-rate row."""

BARE = "bare PyBullet loop, arm held"
BARE_FALLING = "bare PyBullet loop, zero torque (arm on its stops)"

RESET_SCENARIOS = ("paper-tracking", "robustness", "train")
"""Reset-time rows: the nominal scenario first (the ratios' base), then the randomized ones."""


def _start_pose() -> np.ndarray:
    env = gym.make("PumaTracking-v0")
    obs, _ = env.reset(seed=0)
    env.close()
    return np.asarray(obs[:N_JOINTS])


def bare_loop_rate(steps: int, q0: np.ndarray, hold: bool = True) -> float:
    """Steps/s of getJointStates + setJointMotorControlArray(TORQUE) + stepSimulation on the shipped URDF.

    ``hold``: apply the links' gravity torque at q0, so the arm stays put (the
    same motion as the env loops). Otherwise zero torque: the arm falls onto its
    URDF joint limits and PyBullet also solves their constraints (the reference
    of the old ``make speed``).
    """
    client = connect()
    body = client.loadURDF(puma_envs.PUMA560_URDF, useFixedBase=True, flags=pybullet.URDF_USE_INERTIA_FROM_FILE)
    joints = list(range(N_JOINTS))
    client.setJointMotorControlArray(body, joints, pybullet.VELOCITY_CONTROL, forces=[0.0] * N_JOINTS)
    client.setGravity(0.0, 0.0, -GRAVITY)
    client.setTimeStep(1e-3)
    for j in joints:
        client.resetJointState(body, j, float(q0[j]), 0.0)
    # The rigid links' gravity torque: what holds this body still (it has no rotor inertia).
    zeros = [0.0] * N_JOINTS
    torque = list(client.calculateInverseDynamics(body, q0.tolist(), zeros, zeros)) if hold else zeros
    get, set_, step = client.getJointStates, client.setJointMotorControlArray, client.stepSimulation
    tic = time.perf_counter()
    for _ in range(steps):
        get(body, joints)
        set_(body, joints, pybullet.TORQUE_CONTROL, forces=torque)
        step()
    elapsed = time.perf_counter() - tic
    client.disconnect()
    return steps / elapsed


def _puma(env: gym.Env) -> PumaTrackingEnv:
    unwrapped = env.unwrapped
    if not isinstance(unwrapped, PumaTrackingEnv):
        raise TypeError(f"expected a PumaTrackingEnv, got {type(unwrapped).__name__}")
    return unwrapped


def _holding_action(env: gym.Env, obs: np.ndarray) -> np.ndarray:
    unwrapped = _puma(env)
    if unwrapped.action_mode == "outer_loop":
        return np.zeros(N_JOINTS)
    return np.asarray(unwrapped.nominal_model.gravity_torque(obs[:N_JOINTS]))


def env_step_rate(env: gym.Env, steps: int) -> float:
    """Policy steps/s of ``env.step`` holding the arm; resets (not timed) when an episode ends."""
    obs, _ = env.reset(seed=0)
    action = _holding_action(env, obs)
    elapsed, done = 0.0, 0
    while done < steps:
        chunk = 0
        tic = time.perf_counter()
        while done + chunk < steps:
            _, _, terminated, truncated, _ = env.step(action)
            chunk += 1
            if terminated or truncated:
                break
        elapsed += time.perf_counter() - tic
        done += chunk
        if done < steps:
            obs, _ = env.reset()
            action = _holding_action(env, obs)
    return steps / elapsed


def reacher_rate(steps: int) -> float | None:
    """Steps/s of Gymnasium's MuJoCo ``Reacher-v5`` with zero actions, or None without MuJoCo."""
    try:
        env = gym.make("Reacher-v5")
    except (ImportError, gym.error.DependencyNotInstalled):
        return None
    env.reset(seed=0)
    action = np.asarray(env.action_space.sample()) * 0.0
    elapsed, done = 0.0, 0
    while done < steps:
        tic = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        elapsed += time.perf_counter() - tic
        done += 1
        if terminated or truncated:
            env.reset()
    env.close()
    return steps / elapsed


def reset_times(scenario: str, n: int, seed: int = 0) -> list[float]:
    """Wall time (s) of each of ``n`` seeded resets on one env."""
    env = gym.make("PumaTracking-v0", scenario=scenario)
    env.reset(seed=seed)
    times = []
    for i in range(n):
        tic = time.perf_counter()
        env.reset(seed=seed + 1 + i)
        times.append(time.perf_counter() - tic)
    env.close()
    return times


def _classical_episode(name: str, scenario: str, env_id: str) -> EpisodeRecord:
    """One seed-0 episode of a classical controller, run as a comparison job (a fresh env and policy)."""
    return run_job_record(make_job(PolicySpec.classical(name), scenario, 0, env_id))


def controller_cost(name: str, scenario: str = "paper-output-disturbance") -> dict[str, float]:
    """``predict`` time per control step of a classical controller inside a running torque-mode episode (µs).

    The evaluator times every ``predict`` call of the episode (``EpisodeRecord.step_time``).
    """
    record = _classical_episode(name, scenario, "PumaTracking-v0")
    return {
        "steps": float(len(record.reward)),
        "median_us": record.step_time_median * 1e6,
        "mean_us": record.step_time * 1e6,
    }


def paper_wall_time(name: str, scenario: str) -> float:
    """Wall time (s) of one paper episode of a controller, env construction included."""
    tic = time.perf_counter()
    _classical_episode(name, scenario, "PumaTrackingOuterLoop-v0")
    return time.perf_counter() - tic


def _rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def rss_after_cycles(checkpoints: Sequence[int] = (10, 1000), scenario: str = "train") -> dict[int, int]:
    """Resident memory (bytes) after each number of make/reset/close cycles; Linux only (reads /proc)."""
    out: dict[int, int] = {}
    for cycle in range(1, max(checkpoints) + 1):
        env = gym.make("PumaTracking-v0", scenario=scenario)
        env.reset(seed=cycle)
        env.close()
        if cycle in checkpoints:
            out[cycle] = _rss_bytes()
    return out


def _summary(samples: Sequence[float]) -> dict[str, float]:
    return {"median": statistics.median(samples), "min": min(samples), "max": max(samples)}


def measure(
    repeats: int = 5, steps: int = 5000, resets: int = 30, rss_cycles: int = 1000, log: Callable[[str], None] = print
) -> dict[str, Any]:
    """Run every measurement; returns the JSON-ready results (samples and summaries)."""
    q0 = _start_pose()
    envs = {
        label: gym.make(env_id, scenario=scenario, action_repeat=repeat)
        for label, env_id, scenario, repeat in STEP_CASES
    }
    rates: dict[str, list[float]] = {BARE: [], BARE_FALLING: [], **{label: [] for label in envs}, "Reacher-v5": []}
    ratios: dict[str, list[float]] = {label: [] for label in rates if label != BARE}
    for r in range(repeats):
        log(f"perf: step rates, repetition {r + 1}/{repeats}")
        bare = bare_loop_rate(steps, q0)
        rates[BARE].append(bare)
        falling = bare_loop_rate(steps, q0, hold=False)
        rates[BARE_FALLING].append(falling)
        ratios[BARE_FALLING].append(falling / bare)
        for label, env in envs.items():
            repeat = _puma(env).action_repeat
            rate = env_step_rate(env, max(1, steps // repeat))
            rates[label].append(rate)
            ratios[label].append(rate * repeat / bare)
        reacher = reacher_rate(steps)
        if reacher is not None:
            rates["Reacher-v5"].append(reacher)
            ratios["Reacher-v5"].append(reacher / bare)
    for env in envs.values():
        env.close()
    log("perf: resets")
    reset = {s: reset_times(s, resets) for s in RESET_SCENARIOS}
    nominal = statistics.median(reset[RESET_SCENARIOS[0]])
    log("perf: controllers")
    costs = {name: controller_cost(name) for name in CONTROLLERS}
    log("perf: paper episodes")
    walls = {f"{name} / {s}": paper_wall_time(name, s) for name in ("ctc-paper", "pfc") for s in PAPER_SCENARIOS}
    log(f"perf: {rss_cycles} make/reset/close cycles")
    rss = rss_after_cycles((10, rss_cycles))
    return {
        "repeats": repeats,
        "steps": steps,
        "step_rates": {
            label: {
                **_summary(samples),
                "samples": samples,
                "ratio_to_bare": _summary(ratios[label]) if label in ratios else None,
            }
            for label, samples in rates.items()
            if samples
        },
        "reacher_v5": "measured" if rates["Reacher-v5"] else "MuJoCo not installed",
        "reset_ms": {
            s: {**_summary([t * 1e3 for t in ts]), "ratio_to_nominal": statistics.median(ts) / nominal}
            for s, ts in reset.items()
        },
        "controller_us": costs,
        "paper_episode_s": walls,
        "rss_mb": {str(k): v / 2**20 for k, v in rss.items()},
    }


def report(results: dict[str, Any]) -> str:
    """The Markdown tables of :func:`measure`'s results."""
    rates = results["step_rates"]
    rows = []
    for label, row in rates.items():
        ratio = row["ratio_to_bare"]
        rows.append(
            [
                label,
                row["median"],
                f"{row['min']:.0f}–{row['max']:.0f}",
                "1" if ratio is None else f"{ratio['median']:.2f} ({ratio['min']:.2f}–{ratio['max']:.2f})",
            ]
        )
    header = ["loop", "steps/s (median)", "min–max", "× bare loop, arm held (control periods)"]
    step_table = markdown_table(header, rows)
    reset_rows = [
        [s, r["median"], f"{r['min']:.2f}–{r['max']:.2f}", r["ratio_to_nominal"]]
        for s, r in results["reset_ms"].items()
    ]
    reset_table = markdown_table(["scenario", "reset ms (median)", "min–max", "× nominal"], reset_rows)
    cost_rows = [[n, c["median_us"], c["mean_us"], int(c["steps"])] for n, c in results["controller_us"].items()]
    cost_table = markdown_table(["controller", "median µs", "mean µs", "steps"], cost_rows)
    wall_rows = [[k, v] for k, v in results["paper_episode_s"].items()]
    wall_table = markdown_table(["controller / scenario", "wall time (s)"], wall_rows)
    rss = results["rss_mb"]
    counts = sorted(rss, key=int)
    first, last = counts[0], counts[-1]
    return "\n".join(
        [
            f"Step rates ({results['repeats']} interleaved repetitions of {results['steps']} control periods;"
            f" Reacher-v5: {results['reacher_v5']}). Steps at `action_repeat=10` are policy steps; the ratio"
            " counts control periods.",
            "",
            step_table,
            "",
            "Reset time, one env, seeded resets:",
            "",
            reset_table,
            "",
            "Controller `predict` time per control step, live in a torque-mode `paper-output-disturbance` episode:",
            "",
            cost_table,
            "",
            "One paper episode (outer loop), env construction included:",
            "",
            wall_table,
            "",
            f"Resident memory after {first} make/reset/close cycles: {rss[first]:.1f} MB;"
            f" after {last}: {rss[last]:.1f} MB.",
        ]
    )


def run(out: Path, repeats: int = 5, steps: int = 5000, resets: int = 30, rss_cycles: int = 1000) -> str:
    """Measure, write ``perf.json`` and ``perf.md`` into ``out``; return the Markdown."""
    out.mkdir(parents=True, exist_ok=True)
    results = measure(repeats, steps, resets, rss_cycles)
    (out / "perf.json").write_text(json.dumps(results, indent=2) + "\n")
    text = report(results)
    (out / "perf.md").write_text(f"# puma-bench perf\n\nMade by `puma-bench perf --out {out}`.\n\n{text}\n")
    return text

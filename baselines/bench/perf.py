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
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import puma_envs
from baselines.bench.step_probe import env_step_rate, vector_rate
from baselines.evaluate import EpisodeRecord
from baselines.jobs import PolicySpec, make_job, run_job_record
from baselines.report import markdown_table
from controllers.registry import CONTROLLER_NAMES, PAPER_LAWS
from puma_envs.bullet import connect, pybullet
from puma_envs.constants import GRAVITY, N_JOINTS
from puma_envs.env import PumaTrackingEnv
from puma_envs.vector import PumaTrackingVectorEnv

CONTROLLERS = CONTROLLER_NAMES
PAPER_SCENARIOS = ("paper-tracking", "paper-output-disturbance", "paper-model-error")
REPEATS = 5
"""Interleaved repetitions of every step-rate loop (``--repeats``), and passes of each checkout with ``--against``."""

STEPS = 5000
"""Control periods per step-rate loop (``--steps``)."""

RESETS = 30
"""Resets timed per scenario (``--resets``)."""

TORQUE, OUTER = puma_envs.ENV_ID_OF_MODE["torque"], puma_envs.ENV_ID_OF_MODE["outer_loop"]
"""The default env id of each action mode, the step-rate rows' subjects."""

RSS_CYCLES = 1000
"""make/reset/close cycles of the memory check (``--rss-cycles``)."""

STEP_CASES: tuple[tuple[str, str, str, int], ...] = (
    ("torque, nominal", TORQUE, "paper-tracking", 1),
    ("outer loop, nominal", OUTER, "paper-tracking", 1),
    ("torque, robustness", TORQUE, "robustness", 1),
    ("outer loop, robustness", OUTER, "robustness", 1),
    ("torque, nominal, action_repeat=10", TORQUE, "paper-tracking", 10),
    ("outer loop, nominal, action_repeat=10", OUTER, "paper-tracking", 10),
)
"""(label, env id, scenario, action_repeat) of each ``gym.make`` step-rate row."""

BARE = "bare PyBullet loop, arm held"
BARE_FALLING = "bare PyBullet loop, zero torque (arm on its stops)"

RESET_SCENARIOS = ("paper-tracking", "robustness", "train")
"""Reset-time rows: the nominal scenario first (the ratios' base), then the randomized ones."""


def _start_pose() -> np.ndarray:
    env = gym.make(TORQUE)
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


VECTOR_SIZES = (1, 4, 8, 16, 64)
"""Arms per native vector env in the vector rows."""

VECTOR_CASES = (
    ("torque", TORQUE, "torque, nominal"),
    ("outer loop", OUTER, "outer loop, nominal"),
)
"""(label, env id, the single-env row it is compared with)."""

PPO_ENVS = 16
"""Envs of the PPO throughput rows."""


class _RolloutClock:
    """An SB3 callback summing the wall time of rollout collection (the rest of ``learn`` is the update)."""

    def __init__(self) -> None:
        from stable_baselines3.common.callbacks import BaseCallback

        clock = self

        class Callback(BaseCallback):
            def _on_rollout_start(self) -> None:
                clock.started = time.perf_counter()

            def _on_rollout_end(self) -> None:
                clock.collecting += time.perf_counter() - clock.started

            def _on_step(self) -> bool:
                return True

        self.started, self.collecting = 0.0, 0.0
        self.callback = Callback()


def ppo_rates(vec_env: str, n_envs: int = PPO_ENVS, rollouts: int = 1) -> dict[str, float]:
    """Env-steps/s of ``puma-train``'s PPO (outer loop, its hyperparameters), overall and in rollout collection alone.

    The env is built by ``make_training_env`` with ``--vec-env vec_env`` and
    ``--n-envs n_envs``; ``learn`` runs ``rollouts`` rollouts and their updates.
    The actor starts at zero with std e^-20 and the arms follow
    ``paper-tracking`` (exact model): u = 0 holds every arm, so episodes run
    their whole 2 s and the rates are the stepping cost. A fresh random PPO
    policy on ``train`` diverges within a few steps, and resets (the same in
    both paths) would be most of what is timed.
    """
    import tempfile

    from baselines.learning.algorithms import hyperparameters, zero_initial_actor
    from baselines.learning.config import TrainConfig
    from baselines.learning.learned import algorithm_class
    from baselines.learning.training_env import make_training_env

    # puma-train's PPO as shipped (outer loop, 256x256, action_repeat 10); the step counts do not matter here.
    config = TrainConfig(algo="ppo", timesteps=1, learning_starts=0, n_envs=n_envs, vec_env=vec_env)
    with tempfile.TemporaryDirectory() as tmp:
        venv = make_training_env(config, Path(tmp), scenario="paper-tracking")
        params = hyperparameters(config)
        model = algorithm_class("ppo")("MlpPolicy", venv, **params)
        zero_initial_actor(model, log_std=-20.0)
        steps = rollouts * params["n_steps"] * n_envs
        clock = _RolloutClock()
        tic = time.perf_counter()
        model.learn(steps, callback=clock.callback)
        elapsed = time.perf_counter() - tic
        venv.close()
    return {"learn": steps / elapsed, "rollout": steps / clock.collecting}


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
    env = gym.make(TORQUE, scenario=scenario)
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
    record = _classical_episode(name, scenario, TORQUE)
    return {
        "steps": float(len(record.reward)),
        "median_us": record.step_time_median * 1e6,
        "mean_us": record.step_time * 1e6,
    }


def paper_wall_time(name: str, scenario: str) -> float:
    """Wall time (s) of one paper episode of a controller, env construction included."""
    tic = time.perf_counter()
    _classical_episode(name, scenario, OUTER)
    return time.perf_counter() - tic


def _rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def rss_after_cycles(checkpoints: Sequence[int] = (10, 1000), scenario: str = "train") -> dict[int, int]:
    """Resident memory (bytes) after each number of make/reset/close cycles; Linux only (reads /proc)."""
    out: dict[int, int] = {}
    for cycle in range(1, max(checkpoints) + 1):
        env = gym.make(TORQUE, scenario=scenario)
        env.reset(seed=cycle)
        env.close()
        if cycle in checkpoints:
            out[cycle] = _rss_bytes()
    return out


_VECTOR_MEMORY = """
import gc, json, sys
from baselines.bench.perf import VECTOR_CASES, _rss_bytes
from puma_envs.vector import PumaTrackingVectorEnv
sizes = json.loads(sys.argv[1])
modes = {"torque": "torque", "outer loop": "outer_loop"}
gc.collect()
before = _rss_bytes()
vectors = [PumaTrackingVectorEnv(n, action_mode=modes[label], scenario="paper-tracking")
           for label, _, _ in VECTOR_CASES for n in sizes]
for vector in vectors:
    vector.reset(seed=0)
print(json.dumps((_rss_bytes() - before) / sum(v.num_envs for v in vectors) / 2**20))
"""


def vector_memory_per_arm(vector_sizes: Sequence[int]) -> float:
    """Resident memory (MB) per arm that the native vector envs of :data:`VECTOR_CASES` hold, once reset.

    Measured in a fresh interpreter: in a process that has already built and
    freed envs, the allocator hands the new arms pages that are resident
    already, and the difference can read 0.
    """
    done = subprocess.run(
        [sys.executable, "-c", _VECTOR_MEMORY, json.dumps(list(vector_sizes))],
        capture_output=True,
        text=True,
        check=False,
    )
    if done.returncode != 0:
        raise RuntimeError(f"the vector env memory probe failed:\n{done.stderr[-2000:]}")
    return float(json.loads(done.stdout.strip().splitlines()[-1]))


def _summary(samples: Sequence[float]) -> dict[str, float]:
    return {"median": statistics.median(samples), "min": min(samples), "max": max(samples)}


def _ratio_cell(ratio: dict[str, float] | None) -> str:
    return "–" if ratio is None else f"{ratio['median']:.2f} ({ratio['min']:.2f}–{ratio['max']:.2f})"


def step_rates(repeats: int, steps: int, vector_sizes: Sequence[int], log: Callable[[str], None]) -> dict[str, Any]:
    """The single-env, bare-loop, Reacher and native vector env rates, interleaved over ``repeats`` repetitions.

    Returns:
        ``step_rates`` (per row: summary, samples, ratio to the bare loop), ``vector`` (per row: rate and
        its ratios to the single env, the bare loop and Reacher-v5 of the same repetition), ``reacher_v5``
        and ``vector_rss_mb_per_arm``.
    """
    q0 = _start_pose()
    envs = {
        label: gym.make(env_id, scenario=scenario, action_repeat=repeat)
        for label, env_id, scenario, repeat in STEP_CASES
    }
    rates: dict[str, list[float]] = {BARE: [], BARE_FALLING: [], **{label: [] for label in envs}, "Reacher-v5": []}
    ratios: dict[str, list[float]] = {label: [] for label in rates if label != BARE}
    per_arm = vector_memory_per_arm(vector_sizes)
    vectors = {
        (label, n): PumaTrackingVectorEnv(n, action_mode=_puma(envs[single]).action_mode, scenario="paper-tracking")
        for label, _, single in VECTOR_CASES
        for n in vector_sizes
    }
    for vector in vectors.values():
        vector.reset(seed=0)
    singles = {label: single for label, _, single in VECTOR_CASES}
    vector_rates: dict[str, dict[str, list[float]]] = {
        f"{label}, N={n}": {"rate": [], "single": [], "bare": [], "reacher": []} for label, n in vectors
    }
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
        for (label, n), vector in vectors.items():
            rate = vector_rate(vector, steps)
            row = vector_rates[f"{label}, N={n}"]
            row["rate"].append(rate)
            row["single"].append(rate / rates[singles[label]][-1])
            row["bare"].append(rate / bare)
            if reacher is not None:
                row["reacher"].append(rate / reacher)
    for env in envs.values():
        env.close()
    for vector in vectors.values():
        vector.close()
    return {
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
        "vector": {
            label: {key: _summary(values) for key, values in row.items() if values}
            for label, row in vector_rates.items()
        },
        "vector_rss_mb_per_arm": per_arm,
    }


def measure(
    repeats: int = REPEATS,
    steps: int = STEPS,
    resets: int = RESETS,
    rss_cycles: int = RSS_CYCLES,
    log: Callable[[str], None] = print,
    vector_sizes: Sequence[int] = VECTOR_SIZES,
    ppo_envs: int = PPO_ENVS,
    against: Path | None = None,
) -> dict[str, Any]:
    """Run every measurement; returns the JSON-ready results (samples and summaries).

    Args:
        against: Another checkout whose step rates are measured beside this one's (:func:`against_rates`).
    """
    # First, while the process holds no more than one env at a time: memory is a high-water mark.
    log(f"perf: {rss_cycles} make/reset/close cycles")
    rss = rss_after_cycles((10, rss_cycles))
    rates = step_rates(repeats, steps, vector_sizes, log)
    log(f"perf: PPO at {ppo_envs} envs, native and DummyVecEnv")
    ppo: dict[str, dict[str, list[float]]] = {v: {"learn": [], "rollout": []} for v in ("native", "dummy")}
    for _ in range(max(1, repeats // 2)):
        for vec_env, samples in ppo.items():
            measured = ppo_rates(vec_env, ppo_envs)
            for key in samples:
                samples[key].append(measured[key])
    log("perf: resets")
    reset = {s: reset_times(s, resets) for s in RESET_SCENARIOS}
    nominal = statistics.median(reset[RESET_SCENARIOS[0]])
    log("perf: controllers")
    costs = {name: controller_cost(name) for name in CONTROLLERS}
    log("perf: paper episodes")
    walls = {f"{name} / {s}": paper_wall_time(name, s) for name in PAPER_LAWS for s in PAPER_SCENARIOS}
    results = {
        "repeats": repeats,
        "steps": steps,
        **rates,
        "ppo_envs": ppo_envs,
        "ppo": {
            vec_env: {key: {**_summary(values), "samples": values} for key, values in row.items()}
            for vec_env, row in ppo.items()
        },
        "reset_ms": {
            s: {**_summary([t * 1e3 for t in ts]), "ratio_to_nominal": statistics.median(ts) / nominal}
            for s, ts in reset.items()
        },
        "controller_us": costs,
        "paper_episode_s": walls,
        "rss_mb": {str(k): v / 2**20 for k, v in rss.items()},
    }
    if against is not None:
        log(f"perf: step rates against {against}")
        results["against"] = against_rates(Path.cwd(), against, repeats, steps)
    return results


AGAINST_STEP_CASES = (
    *STEP_CASES[:4],
    ("torque, robustness, action_repeat=10", TORQUE, "robustness", 10),
    ("outer loop, robustness, action_repeat=10", OUTER, "robustness", 10),
)
"""Single-env rows timed in both checkouts by ``--against``: each action mode, nominal and randomized, 1 and 10."""

AGAINST_VECTOR_CASES = tuple((f"{label}, N=16", env_id, 16) for label, env_id, _ in VECTOR_CASES)
"""Native vector env rows timed in both checkouts (16 arms, as PPO trains)."""

AGAINST_TOLERANCE = 0.05
"""The loss of step rate accepted against the other checkout (5 %)."""


def _probe(root: Path, steps: int) -> dict[str, Any]:
    """One pass of :mod:`baselines.bench.step_probe` on the ``puma_envs`` of ``root``, in a fresh process."""
    cases = json.dumps({"step": AGAINST_STEP_CASES, "vector": AGAINST_VECTOR_CASES})
    command = [sys.executable, str(Path(__file__).with_name("step_probe.py")), "--cases", cases, "--steps", str(steps)]
    done = subprocess.run(command, cwd=root, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"the step probe failed in {root}: {done.stderr.strip().splitlines()[-1:]}")
    return json.loads(done.stdout)


def checkout(path: Path) -> Path:
    """``path`` as the root of a checkout of this project, resolved.

    Raises:
        ValueError: If it holds no ``puma_envs`` package.
    """
    if not (path / "puma_envs" / "__init__.py").is_file():
        raise ValueError(f"--against must be a checkout of this project (a directory holding puma_envs/), got {path}")
    return path.resolve()


def against_rates(this: Path, other: Path, repeats: int, steps: int) -> dict[str, Any]:
    """This checkout's step rates and another's, each pass in a fresh process, the order alternating.

    Both checkouts run the same loops (this one's :mod:`~baselines.bench.step_probe`), so a
    ratio compares code, not measurement. Each repetition pairs one pass of each; a pass
    keeps the fastest of three loops per row. The guard's figure is ``best_ratio``, the
    fastest pass of this checkout over the other's fastest: on a shared machine noise only
    slows a loop down, so the best passes are the steadiest comparison.

    Args:
        this: This checkout's root (its ``puma_envs`` is measured).
        other: The other checkout's root, e.g. ``git worktree add /tmp/before REV``.

    Returns:
        Per row: both rates' summaries and the paired ratio this / other; the roots measured; the tolerance.

    Raises:
        ValueError: If ``other`` holds no ``puma_envs`` package.
    """
    other = checkout(other)
    samples: dict[str, dict[str, list[float]]] = {}
    roots: dict[str, str] = {}
    for r in range(repeats):
        order = (("this", this), ("other", other)) if r % 2 == 0 else (("other", other), ("this", this))
        passes = {}
        for name, root in order:
            passes[name] = _probe(root, steps)
            roots[name] = passes[name]["puma_envs"]
        for label, rate in passes["this"]["rates"].items():
            row = samples.setdefault(label, {"this": [], "other": [], "ratio": []})
            row["this"].append(rate)
            row["other"].append(passes["other"]["rates"][label])
            row["ratio"].append(rate / passes["other"]["rates"][label])
    rows: dict[str, dict[str, Any]] = {}
    for label, row in samples.items():
        rows[label] = {key: _summary(values) for key, values in row.items()}
        # The guard's figure: the fastest pass of each checkout (noise only slows a loop down).
        rows[label]["best_ratio"] = max(row["this"]) / max(row["other"])
    return {"roots": roots, "tolerance": AGAINST_TOLERANCE, "rows": rows}


def _step_table(results: dict[str, Any]) -> str:
    rows = [
        [
            label,
            row["median"],
            f"{row['min']:.0f}–{row['max']:.0f}",
            "1" if row["ratio_to_bare"] is None else _ratio_cell(row["ratio_to_bare"]),
        ]
        for label, row in results["step_rates"].items()
    ]
    header = ["loop", "steps/s (median)", "min–max", "× bare loop, arm held (control periods)"]
    return markdown_table(header, rows)


def _vector_table(results: dict[str, Any]) -> str:
    rows = [
        [label, row["rate"]["median"], f"{row['rate']['min']:.0f}–{row['rate']['max']:.0f}"]
        + [_ratio_cell(row.get(key)) for key in ("single", "bare", "reacher")]
        for label, row in results["vector"].items()
    ]
    header = ["native vector env", "arm-periods/s (median)", "min–max", "× single env", "× bare loop", "× Reacher-v5"]
    return markdown_table(header, rows)


def _ppo_table(results: dict[str, Any]) -> str:
    ppo = results["ppo"]
    native_vs_dummy = {
        key: statistics.median(
            a / b for a, b in zip(ppo["native"][key]["samples"], ppo["dummy"][key]["samples"], strict=True)
        )
        for key in ("learn", "rollout")
    }
    rows = []
    for vec_env, row in ppo.items():
        cells = [vec_env]
        for key, ratio in native_vs_dummy.items():
            cells += [row[key]["median"], f"{ratio:.2f}" if vec_env == "native" else "1"]
        rows.append(cells)
    header = ["PPO env", "env-steps/s, learn()", "× DummyVecEnv", "env-steps/s, rollouts only", "× DummyVecEnv"]
    return markdown_table(header, rows)


def against_table(against: dict[str, Any]) -> str:
    """The rows of :func:`against_rates`, each with whether its best-pass ratio is within the tolerance."""
    floor = 1.0 - against["tolerance"]
    rows = [
        [
            label,
            row["this"]["max"],
            row["other"]["max"],
            f"{row['best_ratio']:.3f}",
            _ratio_cell(row["ratio"]),
            "yes" if row["best_ratio"] >= floor else "**no**",
        ]
        for label, row in against["rows"].items()
    ]
    header = ["loop", "this (best)", "other (best)", "× other (best)", "× other (paired passes)", f"≥ {floor:.2f}×"]
    return markdown_table(header, rows)


def report(results: dict[str, Any]) -> str:
    """The Markdown tables of :func:`measure`'s results."""
    reset_rows = [
        [s, r["median"], f"{r['min']:.2f}–{r['max']:.2f}", r["ratio_to_nominal"]]
        for s, r in results["reset_ms"].items()
    ]
    cost_rows = [[n, c["median_us"], c["mean_us"], int(c["steps"])] for n, c in results["controller_us"].items()]
    wall_rows = [[k, v] for k, v in results["paper_episode_s"].items()]
    rss = results["rss_mb"]
    counts = sorted(rss, key=int)
    first, last = counts[0], counts[-1]
    sections = [
        f"Step rates ({results['repeats']} interleaved repetitions of {results['steps']} control periods;"
        f" Reacher-v5: {results['reacher_v5']}). Steps at `action_repeat=10` are policy steps; the ratio"
        " counts control periods.",
        _step_table(results),
        "The native vector env (`gym.make_vec(id, num_envs=N)`), the same repetitions: arm-periods per second"
        " (N arms times steps), each ratio against the row measured in the same repetition.",
        _vector_table(results),
        f"`puma-train`'s PPO (outer loop, 256×256, `action_repeat=10`) on {results['ppo_envs']} envs,"
        " one rollout of 512 steps per env and its update, through `NativeVecEnv` or SB3's `DummyVecEnv`"
        " of single envs:",
        _ppo_table(results),
        "Reset time, one env, seeded resets:",
        markdown_table(["scenario", "reset ms (median)", "min–max", "× nominal"], reset_rows),
        "Controller `predict` time per control step, live in a torque-mode `paper-output-disturbance` episode:",
        markdown_table(["controller", "median µs", "mean µs", "steps"], cost_rows),
        "One paper episode (outer loop), env construction included:",
        markdown_table(["controller / scenario", "wall time (s)"], wall_rows),
        f"Resident memory after {first} make/reset/close cycles: {rss[first]:.1f} MB;"
        f" after {last}: {rss[last]:.1f} MB. The native vector envs above:"
        f" {results['vector_rss_mb_per_arm']:.1f} MB per arm.",
    ]
    if "against" in results:
        sections += _against_sections(results)
    return "\n\n".join(sections)


def run_against(out: Path, against: Path, repeats: int = REPEATS, steps: int = STEPS) -> str:
    """Only the paired step rates against another checkout: write ``against.json`` and ``against.md``.

    The speed check of a change to the step, without the rest of the benchmark (whose tables the README
    shows): :func:`against_rates` on this checkout (the working directory) and ``against``.
    """
    out.mkdir(parents=True, exist_ok=True)
    results = {"repeats": repeats, "steps": steps, "against": against_rates(Path.cwd(), against, repeats, steps)}
    text = "\n\n".join(_against_sections(results))
    settings = (("repeats", repeats, REPEATS), ("steps", steps, STEPS))
    _write(
        out / "against", "puma-bench perf --against-only", results, text, f"--out {out} --against {against}", settings
    )
    return text


def _write(
    stem: Path, title: str, results: dict[str, Any], text: str, options: str, settings: Sequence[tuple[str, Any, Any]]
) -> None:
    """``stem.json`` and ``stem.md``, whose heading is ``title`` and whose first line the command that made it:
    ``title``, ``options``, then each (option, value, default) of ``settings`` not at its default."""
    stem.with_suffix(".json").write_text(json.dumps(results, indent=2) + "\n")
    command = f"{title} {options}" + "".join(f" --{k} {v}" for k, v, default in settings if v != default)
    stem.with_suffix(".md").write_text(f"# {title}\n\nMade by `{command}`.\n\n{text}\n")


def _against_sections(results: dict[str, Any]) -> list[str]:
    against = results["against"]
    return [
        f"Against another checkout (`--against`): the same loops on `{against['roots']['this']}` and"
        f" `{against['roots']['other']}`, each pass in a fresh process, the order alternating"
        f" ({results['repeats']} passes each, the fastest of three loops of {results['steps']} control"
        " periods per row and pass). The check column compares the fastest passes.",
        against_table(against),
    ]


def run(
    out: Path,
    repeats: int = REPEATS,
    steps: int = STEPS,
    resets: int = RESETS,
    rss_cycles: int = RSS_CYCLES,
    vector_sizes: Sequence[int] = VECTOR_SIZES,
    ppo_envs: int = PPO_ENVS,
    against: Path | None = None,
) -> str:
    """Measure, write ``perf.json`` and ``perf.md`` into ``out``; return the Markdown."""
    out.mkdir(parents=True, exist_ok=True)
    results = measure(repeats, steps, resets, rss_cycles, vector_sizes=vector_sizes, ppo_envs=ppo_envs, against=against)
    text = report(results)
    settings = (
        ("repeats", repeats, REPEATS),
        ("steps", steps, STEPS),
        ("resets", resets, RESETS),
        ("rss-cycles", rss_cycles, RSS_CYCLES),
        ("against", against, None),
    )
    _write(out / "perf", "puma-bench perf", results, text, f"--out {out}", settings)
    return text

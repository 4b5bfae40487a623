"""The step-rate loops of ``puma-bench perf``, on the envs' public API only.

They import gymnasium, numpy and ``puma_envs`` and nothing of ``baselines``, so the
same loops can time another checkout of the package: run as a script from that
checkout's root, this file measures the ``puma_envs`` found there and prints JSON
(``puma-bench perf --against``).

The loops hold the arm still at the episode's start pose: the nominal model's
gravity torque in torque mode, u = 0 in outer-loop mode.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

N_JOINTS = 6  # the PUMA's joints; a literal, so this file needs nothing but the envs' public API


def holding_action(env: gym.Env, obs: np.ndarray) -> np.ndarray:
    """The action that holds the arm at the observed pose: gravity torque (torque mode) or u = 0 (outer loop)."""
    unwrapped: Any = env.unwrapped
    if unwrapped.action_mode == "outer_loop":
        return np.zeros(N_JOINTS)
    return np.asarray(unwrapped.nominal_model.gravity_torque(obs[:N_JOINTS]))


def env_step_rate(env: gym.Env, steps: int) -> float:
    """Policy steps/s of ``env.step`` holding the arm; resets (not timed) when an episode ends."""
    obs, _ = env.reset(seed=0)
    action = holding_action(env, obs)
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
            action = holding_action(env, obs)
    return steps / elapsed


def vector_rate(vector: Any, periods: int) -> float:
    """Arm-periods/s of the native vector env, every arm held (from a seeded reset; nothing resets while timed).

    ``periods`` arm-periods in all, at least 200 steps, and never past the episode's end.
    """
    obs, info = vector.reset(seed=0)
    action = np.array([holding_action(env, o) for env, o in zip(vector.envs, obs, strict=True)])
    schedule = info["schedule"]
    n_steps = round(float(schedule["duration"][0]) / float(schedule["control_dt"][0]))
    steps = min(max(200, periods // vector.num_envs), n_steps - 1)
    tic = time.perf_counter()
    for _ in range(steps):
        vector.step(action)
    return steps * vector.num_envs / (time.perf_counter() - tic)


def probe(
    step_cases: Sequence[Sequence[Any]], vector_cases: Sequence[Sequence[Any]], steps: int, loops: int = 3
) -> dict[str, Any]:
    """Every loop, ``loops`` times each; the fastest of each is kept (noise only ever slows a loop down).

    Args:
        step_cases: (label, env id, scenario, action_repeat) of single-env rows.
        vector_cases: (label, env id, arms) of native vector env rows (``paper-tracking``).
        steps: Control periods per loop.
        loops: Loops per row.

    Returns:
        ``rates`` by label (policy steps/s; arm-periods/s for vector rows) and the ``puma_envs`` measured.
    """
    import puma_envs

    rates: dict[str, float] = {}
    for label, env_id, scenario, repeat in step_cases:
        env = gym.make(env_id, scenario=scenario, action_repeat=repeat)
        rates[label] = max(env_step_rate(env, max(1, steps // repeat)) for _ in range(loops))
        env.close()
    for label, env_id, arms in vector_cases:
        vector = gym.make_vec(env_id, num_envs=arms, vectorization_mode="vector_entry_point", scenario="paper-tracking")
        rates[label] = max(vector_rate(vector, steps) for _ in range(loops))
        vector.close()
    return {"rates": rates, "puma_envs": os.path.dirname(os.path.abspath(puma_envs.__file__))}


def main(argv: Sequence[str] | None = None) -> None:
    """Measure the ``puma_envs`` of the working directory; print :func:`probe`'s JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", required=True, help='JSON: {"step": [...], "vector": [...]}')
    parser.add_argument("--steps", type=int, required=True)
    args = parser.parse_args(argv)
    cases = json.loads(args.cases)
    print(json.dumps(probe(cases["step"], cases["vector"], args.steps)))


if __name__ == "__main__":
    # Run as a script, sys.path[0] is this file's directory: the checkout measured is the working directory.
    sys.path.insert(0, os.getcwd())
    main()

"""Print the env's step rate next to a bare PyBullet loop on the same URDF.

The bare loop is the floor any env on this plant pays: get joint states, set
torques, step. A later issue holds ``gym.make("PumaTracking-v0")`` to 0.45x of
it in torque mode and 0.35x in outer-loop mode; this script shows the ratios.

Run:  .venv/bin/python scripts/bench_speed.py [--steps N] [--repeats R]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
import pybullet
from pybullet_utils import bullet_client

import puma_envs
from puma_envs.constants import N_JOINTS


def bare_rate(steps: int) -> float:
    """Steps/s of the bare loop: getJointStates + setJointMotorControlArray + stepSimulation."""
    client = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
    body = client.loadURDF(puma_envs.PUMA560_URDF, useFixedBase=True, flags=pybullet.URDF_USE_INERTIA_FROM_FILE)
    joints = list(range(N_JOINTS))
    client.setJointMotorControlArray(body, joints, pybullet.VELOCITY_CONTROL, forces=[0.0] * N_JOINTS)
    client.setGravity(0.0, 0.0, -9.81)
    client.setTimeStep(1e-3)
    torque = [0.0] * N_JOINTS
    start = time.perf_counter()
    for _ in range(steps):
        client.getJointStates(body, joints)
        client.setJointMotorControlArray(body, joints, pybullet.TORQUE_CONTROL, forces=torque)
        client.stepSimulation()
    elapsed = time.perf_counter() - start
    client.disconnect()
    return steps / elapsed


def env_rate(env_id: str, steps: int) -> float:
    """Steps/s of ``gym.make(env_id)`` holding a gravity-compensating action."""
    env = gym.make(env_id)
    env.reset(seed=0)
    unwrapped = env.unwrapped
    q0 = np.zeros(N_JOINTS)
    action = np.zeros(N_JOINTS) if unwrapped.action_mode == "outer_loop" else unwrapped.nominal_model.gravity_torque(q0)
    start = time.perf_counter()
    done = 0
    while done < steps:
        _, _, terminated, truncated, _ = env.step(action)
        done += 1
        if terminated or truncated:
            env.reset()
    elapsed = time.perf_counter() - start
    env.close()
    return steps / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--repeats", type=int, default=3, help="best of R runs, interleaved")
    args = parser.parse_args()
    best: dict[str, float] = {}
    for _ in range(args.repeats):
        for name, fn in (
            ("bare PyBullet loop", lambda: bare_rate(args.steps)),
            ("PumaTracking-v0 (torque)", lambda: env_rate("PumaTracking-v0", args.steps)),
            ("PumaTrackingOuterLoop-v0", lambda: env_rate("PumaTrackingOuterLoop-v0", args.steps)),
        ):
            best[name] = max(best.get(name, 0.0), fn())
    bare = best["bare PyBullet loop"]
    print(f"{'loop':28s} {'steps/s':>10s} {'x bare':>7s}")
    for name, rate in best.items():
        print(f"{name:28s} {rate:10.0f} {rate / bare:7.2f}")


if __name__ == "__main__":
    main()

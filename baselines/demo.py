"""A demo episode: the paper's tracking test under a PD + feedforward outer loop.

This is what ``make bench`` runs until the benchmark lands. It drives
``PumaTrackingOuterLoop-v0`` through one ``paper-tracking`` episode with
u = qdd_ref + Kv (qd_ref - qd) + Kp (q_ref - q) (critically damped at
``--omega`` rad/s), decoding the observation through ``obs_slices`` like any
policy must, and prints the tracking error and torque per joint.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import puma_envs  # noqa: F401  (registers the environments)


def run_episode(omega: float, seed: int) -> dict[str, np.ndarray | float]:
    """Run one paper-tracking episode and collect errors and torques.

    Args:
        omega: Natural frequency of the critically damped error dynamics (rad/s).
        seed: Reset seed.

    Returns:
        Per-joint RMS and max |error| (rad), RMS and peak |torque| (N m), and
        the wall-clock step rate (steps/s).
    """
    env = gym.make("PumaTrackingOuterLoop-v0", scenario="paper-tracking")
    layout = env.unwrapped.obs_slices
    kp, kv = omega**2, 2.0 * omega
    obs, _ = env.reset(seed=seed)
    errors, torques = [], []
    start = time.perf_counter()
    done = False
    while not done:
        q, qd = obs[layout["q"]], obs[layout["qd"]]
        u = obs[layout["qdd_ref"]] + kv * (obs[layout["qd_ref"]] - qd) + kp * (obs[layout["q_ref"]] - q)
        obs, _, terminated, truncated, info = env.step(u)
        errors.append(info["error"])
        torques.append(info["torque"])
        done = terminated or truncated
    elapsed = time.perf_counter() - start
    env.close()
    e, tau = np.array(errors), np.array(torques)
    return {
        "rms_error": np.sqrt(np.mean(e**2, axis=0)),
        "max_error": np.max(np.abs(e), axis=0),
        "rms_torque": np.sqrt(np.mean(tau**2, axis=0)),
        "peak_torque": np.max(np.abs(tau), axis=0),
        "steps_per_s": len(e) / elapsed,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--omega", type=float, default=50.0, help="error-dynamics natural frequency (rad/s)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    result = run_episode(args.omega, args.seed)
    print(f"paper-tracking, PD + feedforward outer loop (omega = {args.omega} rad/s), seed {args.seed}")
    print(f"{'joint':>5s} {'RMS err (rad)':>14s} {'max err (rad)':>14s} {'RMS tau (N m)':>14s} {'peak tau (N m)':>15s}")
    for j in range(6):
        print(
            f"{j + 1:5d} {result['rms_error'][j]:14.3e} {result['max_error'][j]:14.3e}"
            f" {result['rms_torque'][j]:14.3f} {result['peak_torque'][j]:15.3f}"
        )
    print(f"{result['steps_per_s']:.0f} env steps/s (including the control law)")


if __name__ == "__main__":
    main()

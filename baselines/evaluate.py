"""One evaluator for every policy: anything with SB3's ``predict`` runs the same episodes.

An episode is fixed by (scenario, seed) and the env's keyword arguments; the
policy is the only thing that changes between rows of a results table.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from controllers.policy import Policy
from puma_envs import DEFAULT_ENV_ID  # importing the package registers the environments


@dataclass
class EpisodeRecord:
    """Everything one episode produced, per control step.

    Attributes:
        policy: Policy label.
        scenario: Scenario name.
        seed: Reset seed.
        env_kwargs: The keyword arguments the env was made with.
        time: Time at the end of each step (s), shape (T,).
        error: Controlled output minus reference, y - q_ref (rad), shape (T, 6).
        true_error: q - q_ref (rad), shape (T, 6).
        torque: Actuator torque after saturation (N m), shape (T, 6).
        saturated: Torque saturation flags, shape (T, 6).
        clipped: Action clipping flags, shape (T, 6).
        reward: Reward per policy step, shape (T / action_repeat,).
        terminated: Whether the episode diverged.
        termination_reason: Why, if it did.
        episode: The realized schedule (``info["schedule"]`` at reset).
        step_time: Mean time of the policy's ``predict`` call per policy step (s).
        step_time_median: Median time of that call (s): robust to the odd slow step.
    """

    policy: str
    scenario: str
    seed: int
    env_kwargs: dict[str, Any]
    time: np.ndarray
    error: np.ndarray
    true_error: np.ndarray
    torque: np.ndarray
    saturated: np.ndarray
    clipped: np.ndarray
    reward: np.ndarray
    terminated: bool
    termination_reason: str
    episode: dict[str, Any] = field(repr=False)
    step_time: float = float("nan")
    step_time_median: float = float("nan")


class PolicyError(RuntimeError):
    """A policy raised, or returned an action the env cannot take; the message names the policy and the episode."""


def _checked(action: Any, shape: tuple[int, ...], who: str) -> np.ndarray:
    """The action as an array, if it has the env's shape and is finite."""
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise PolicyError(f"{who}: returned {type(action).__name__}, not an array of numbers ({exc})") from exc
    if a.shape != shape:
        raise PolicyError(f"{who}: returned an action of shape {a.shape}; the env takes shape {shape}")
    if not np.all(np.isfinite(a)):
        raise PolicyError(f"{who}: returned a non-finite action {a.tolist()}")
    return a


def _episode_env(
    policy: Policy, scenario: str, env_id: str, env_kwargs: Mapping[str, Any] | None
) -> tuple[gym.Env, dict[str, Any]]:
    """The episode's env and the kwargs it was made with: a learned policy brings its own (training-time
    kwargs, a residual's inner loop); anything else gets ``gym.make(env_id, scenario, **env_kwargs)``."""
    make_env = getattr(policy, "make_env", None)
    if make_env is not None:
        return make_env(scenario), dict(getattr(policy, "env_kwargs", {}))
    kwargs = dict(env_kwargs or {})
    return gym.make(env_id, scenario=scenario, **kwargs), kwargs


def _record_periods(step_info: Mapping[str, Any], rows: dict[str, list[np.ndarray]], times: list[float]) -> None:
    """Append a step's control periods to the episode's rows: the step's info, or every period of its trace
    when the policy acts every k periods (``info["trace"]``)."""
    trace = step_info.get("trace")
    if trace is None:
        for key, values in rows.items():
            values.append(np.asarray(step_info[key]))
        times.append(step_info["time"])
    else:
        for key, values in rows.items():
            values.extend(np.asarray(trace[key]))
        times.extend(np.asarray(trace["time"]).tolist())


def run_episode(
    policy: Policy,
    scenario: str,
    seed: int,
    env_id: str = DEFAULT_ENV_ID,
    env_kwargs: Mapping[str, Any] | None = None,
    label: str | None = None,
) -> EpisodeRecord:
    """Run one episode of ``policy`` on (scenario, seed).

    Args:
        policy: Anything with ``predict(obs, state, episode_start, deterministic)``.
        scenario: Scenario name or path.
        seed: Reset seed.
        env_id: Registered env id (its action mode must match the policy's).
        env_kwargs: Extra keyword arguments for ``gym.make``.
        label: Policy label (default: ``policy.name`` or its class name).

    Returns:
        The episode's record.

    Raises:
        PolicyError: If ``predict`` raises or returns an action of the wrong shape or a
            non-finite one (the message names the policy, the episode and the step).
    """
    env, kwargs = _episode_env(policy, scenario, env_id, env_kwargs)
    name = str(label or getattr(policy, "name", type(policy).__name__))
    shape = tuple(env.action_space.shape or ())
    try:
        obs, info = env.reset(seed=seed)
        summary = info["schedule"]
        rows: dict[str, list[np.ndarray]] = {k: [] for k in ("error", "true_error", "torque", "saturated", "clipped")}
        times: list[float] = []
        rewards: list[float] = []
        state, start = None, np.ones(1, dtype=bool)
        reason, predict_times = "", []
        while True:
            # Every policy is timed the same way: the predict call, nothing else.
            tic = time.perf_counter()
            try:
                action, state = policy.predict(obs, state=state, episode_start=start, deterministic=True)
            except Exception as exc:
                who = f"policy {name!r} on {scenario} seed {seed}, step {len(rewards)}"
                raise PolicyError(f"{who}: predict raised {type(exc).__name__}: {exc}") from exc
            predict_times.append(time.perf_counter() - tic)
            # Checked on a copy: the env gets the policy's own array (its dtype decides the rounding).
            _checked(action, shape, f"policy {name!r} on {scenario} seed {seed}, step {len(rewards)}")
            start = np.zeros(1, dtype=bool)
            obs, reward, terminated, truncated, step_info = env.step(action)
            _record_periods(step_info, rows, times)
            rewards.append(float(reward))
            if terminated or truncated:
                reason = step_info.get("termination_reason", "")
                break
    finally:
        env.close()
    step_time = sum(predict_times) / len(rewards)
    return EpisodeRecord(
        policy=name,
        scenario=summary["scenario"],
        seed=seed,
        env_kwargs=kwargs,
        time=np.asarray(times),
        reward=np.asarray(rewards),
        terminated=bool(terminated),
        termination_reason=reason,
        episode=summary,
        step_time=step_time,
        step_time_median=float(np.median(predict_times)),
        **{k: np.array(v) for k, v in rows.items()},
    )


def evaluate(
    make_policy: Callable[[gym.Env], Policy],
    pairs: list[tuple[str, int]],
    env_id: str = DEFAULT_ENV_ID,
    env_kwargs: Mapping[str, Any] | None = None,
    label: str | None = None,
    on_episode: Callable[[EpisodeRecord], None] | None = None,
) -> list[EpisodeRecord]:
    """Run a policy on each (scenario, seed) pair; results are reported as they complete.

    Args:
        make_policy: Builds the policy for an env (called once, on a probe env,
            so policies can read the observation layout).
        pairs: (scenario, seed) pairs, e.g. ``puma_envs.evaluation_suite("robustness")``.
        env_id: Registered env id.
        env_kwargs: Extra keyword arguments for ``gym.make``.
        label: Policy label.
        on_episode: Called with each record as soon as it exists (progress, incremental output).

    Returns:
        The records in the order of ``pairs``.
    """
    probe = gym.make(env_id, **dict(env_kwargs or {}))
    policy = make_policy(probe)
    probe.close()
    records = []
    for scenario, seed in pairs:
        record = run_episode(policy, scenario, seed, env_id, env_kwargs, label)
        records.append(record)
        if on_episode is not None:
            on_episode(record)
    return records

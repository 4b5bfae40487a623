"""The env ``puma-train`` trains in: single envs behind SB3's DummyVecEnv, or the native vector env."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import gymnasium as gym

from baselines.learning.config import (
    NOMINAL_SCENARIO,
    TRAIN_SCENARIO,
    TRAINING_EPISODES_ONLY,
    TrainConfig,
    option_defaults,
)
from controllers.residual import ResidualCost
from puma_envs.difficulty import Difficulty
from puma_envs.mix import ScenarioMix

RESUME_SEED_STRIDE = 100_000
"""Env seed offset per resume (see :func:`make_training_env`)."""


MONITOR_KEYWORDS = ("return_tracking", "return_effort", "return_divergence")
"""Info keys the training monitor logs per episode."""


NATIVE_MONITOR = "monitor_vec"
"""The native vector env's monitor file (every env's episodes; ``monitor_0`` holds env 0's of a DummyVecEnv)."""


def make_training_env(
    config: TrainConfig, out: Path, resumes: int = 0, scenario: str | None = None, difficulty: float | None = None
) -> Any:
    """The vectorized training env (:attr:`TrainConfig.envs` of them), not yet normalized.

    Native (:attr:`TrainConfig.native`): the arms of one
    :class:`~puma_envs.vector.PumaTrackingVectorEnv` behind
    :class:`~baselines.learning.vec_env.NativeVecEnv`; otherwise SB3's
    ``DummyVecEnv`` of single envs. Both give the same observations, rewards
    and dones. A resumed run seeds its envs with ``seed + RESUME_SEED_STRIDE *
    resumes``, so it draws new episodes instead of replaying the first ones
    (never a validation seed). ``scenario`` replaces the training scenario
    (benchmarks do; training never does). Under a curriculum
    (``config.curriculum_start``) the episodes are drawn at ``difficulty``
    (default: the start), and ``venv.env_method("set_difficulty", d)`` moves it,
    on either kind of env.
    """
    from stable_baselines3.common.monitor import Monitor, ResultsWriter
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

    stack = config.stack()
    if scenario is not None:
        stack = dataclasses.replace(stack, env_kwargs={**stack.env_kwargs, "scenario": scenario})
    # Training's episodes only: the stack (what validation, the manifest and evaluation build) keeps the env's rules.
    defaults = option_defaults()
    changed = {k: getattr(config, k) for k in TRAINING_EPISODES_ONLY if getattr(config, k) != defaults[k]}
    if changed:
        stack = dataclasses.replace(stack, env_kwargs={**stack.env_kwargs, **changed})
    n_envs = config.envs
    seed = config.seed + RESUME_SEED_STRIDE * resumes
    start = None if config.curriculum_start is None else (config.curriculum_start if difficulty is None else difficulty)
    if config.native:
        from baselines.learning.vec_env import NativeVecEnv

        vector: Any = gym.make_vec(
            stack.env_id, num_envs=n_envs, vectorization_mode="vector_entry_point", **stack.env_kwargs
        ).unwrapped
        action_map = stack.action_map(vector.envs[0])
        native = NativeVecEnv(vector, action_map, info_keys=MONITOR_KEYWORDS, center=stack.center(vector.envs[0]))
        native.seed(seed)
        if start is not None:
            native.set_difficulty(start)
        monitored = VecMonitor(native, info_keywords=MONITOR_KEYWORDS)
        # VecMonitor would truncate its file; a resumed run appends, as Monitor does below.
        monitored.results_writer = ResultsWriter(
            str(out / NATIVE_MONITOR),
            header={"t_start": monitored.t_start, "env_id": stack.env_id},
            extra_keys=MONITOR_KEYWORDS,
            override_existing=False,
        )
        return monitored

    def build(index: int) -> Any:
        def thunk() -> Any:
            env: Any = stack.raw_env()
            if start is not None:
                env = Difficulty(env, start)
            if config.nominal_fraction > 0:
                env = ScenarioMix(env, (TRAIN_SCENARIO, NOMINAL_SCENARIO), config.nominal_fraction)
            env = stack.network_env(env)
            if config.residual_cost > 0:
                env = ResidualCost(env, config.residual_cost)
            monitor = str(out / f"monitor_{index}") if index == 0 else None
            return Monitor(env, monitor, info_keywords=MONITOR_KEYWORDS, override_existing=False)

        return thunk

    venv = DummyVecEnv([build(i) for i in range(n_envs)])
    venv.seed(seed)
    return venv

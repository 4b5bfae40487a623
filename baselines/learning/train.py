"""``puma-train``: train an SB3 agent on the ``train`` scenario, resumably, and write a model directory.

    puma-train --algo sac --action-mode outer_loop --residual-on pfc-robust \\
               --timesteps 300000 --seed 0 --out models/sac-residual-pfc-robust

The output directory ends up holding what ``load_policy`` and the benchmark need:
``model.zip`` (the checkpoint with the best validation return), ``manifest.json``
(stack, normalization, command, seed, versions, sha256, validation returns) and
``training_curve.png``; plus ``tb/`` (TensorBoard), ``monitor.csv`` and
``checkpoint/`` (model, replay buffer, normalization statistics, progress).
Rerunning the same command after an interruption resumes from ``checkpoint/``
and stops at the requested total.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import os
import platform
import shlex
import shutil
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import puma_envs
from baselines.evaluate import run_episode
from baselines.learning.action_scale import physical_action_scale
from baselines.learning.exported import evaluation_setup, fixed_order, numerics_of
from baselines.learning.learned import (
    ALGORITHMS,
    MANIFEST,
    MODEL_ZIP,
    LearnedPolicy,
    ObservationNormalizer,
    algorithm_class,
    content_sha256,
    sha256_of,
)
from baselines.learning.stack import RESIDUAL_CHOICES, PolicyStack
from controllers.registry import STIFF_BASES, residual_budget_acceleration
from controllers.residual import ResidualCost, residual_fractions
from puma_envs.constants import N_JOINTS
from puma_envs.env import ACTION_MODES, MAX_ACTION_REPEAT, OBSERVATION_EXTRAS
from puma_envs.mix import ScenarioMix
from puma_envs.vector import MAX_NUM_ENVS

TRAIN_SCENARIO = "train"
NOMINAL_SCENARIO = "train-nominal"
VALIDATION_SEEDS = tuple(range(900, 920))
"""Seeds of the ``train`` scenario held out for validation during training: disjoint
from the training seeds (below 900) and from the evaluation suites (1000 and up)."""

MAX_TRAIN_SEED = 899

RESUME_SEED_STRIDE = 100_000
"""Env seed offset per resume (see :func:`make_training_env`)."""

TRAIN_REWARD_WEIGHTS = {"tracking": 100.0, "velocity": 0.0, "effort": 0.1, "divergence": 100.0}
"""The env's default weights x 100: with a 10 ms policy period a 0.05 rad error
then costs ~0.05 per step, a scale SAC's entropy tuning and the critics handle
well (the default weights give ~5e-4). Ratios between the terms are the default's."""

TORQUE_ACCEL_SCALE = 4000.0
"""Torque-mode networks: one unit of action is ~this acceleration per joint (rad/s^2;
see :class:`~baselines.learning.stack.PolicyStack`). 4000 lets joint 5 hold a 3 kg payload
(2.9 N m) and keeps an exploring joint 6 near 0.16 N m."""

ENV_IDS = {
    mode: next(env_id for env_id, kwargs in puma_envs.ENV_IDS.items() if kwargs == {"action_mode": mode})
    for mode in ACTION_MODES
}
"""The base env id of each action mode (the scenario is passed as a keyword)."""
CHECKPOINT = "checkpoint"
BEST = "best"
BEST_JSON = "best.json"


@dataclass(frozen=True)
class TrainConfig:
    """One training run; equal configs resume each other.

    Attributes: as the ``puma-train`` options of the same names.
    """

    algo: str
    action_mode: str
    residual_on: str | None
    residual_fraction: float | tuple[float, ...]
    timesteps: int
    seed: int
    action_repeat: int
    net: tuple[int, ...]
    eval_every: int
    validation_episodes: int
    checkpoint_every: int
    buffer_size: int
    learning_starts: int
    nominal_fraction: float = 0.0
    residual_init: str = "default"
    residual_cost: float = 0.0
    ent_coef: str | float = "auto"
    residual_budget: float | None = None
    warmup: str = "uniform"
    actor_delay: int = 0
    target_std: float | None = None
    action_scale: str = "box"
    n_envs: int | None = None
    vec_env: str = "auto"

    @property
    def envs(self) -> int:
        """Training envs stepped side by side: ``n_envs``, or the algorithm's default (:func:`n_training_envs`)."""
        return self.n_envs if self.n_envs is not None else n_training_envs(self.algo)

    @property
    def native(self) -> bool:
        """Whether training steps the native vector env (``vec_env``; ``auto``: if it can, from NATIVE_MIN_ENVS on)."""
        if self.vec_env == "dummy":
            return False
        return self.vec_env == "native" or (native_vector_reason(self) is None and self.envs >= NATIVE_MIN_ENVS)

    def stack(self) -> PolicyStack:
        kwargs: dict[str, Any] = {
            "scenario": TRAIN_SCENARIO,
            "action_repeat": self.action_repeat,
            "observation_extras": OBSERVATION_EXTRAS,
            "reward_weights": dict(TRAIN_REWARD_WEIGHTS),
        }
        torque_scale = TORQUE_ACCEL_SCALE if self.action_mode == "torque" and self.residual_on is None else None
        accel = None
        if self.residual_on is not None and self.residual_budget is not None:
            accel = tuple(residual_budget_acceleration(self.residual_on, self.residual_budget).tolist())
        network = None
        if self.action_scale == "physics":
            network = tuple(_physical_scale().tolist())
        return PolicyStack(
            ENV_IDS[self.action_mode], kwargs, self.residual_on, self.residual_fraction, torque_scale, accel, network
        )

    def to_json(self) -> dict[str, Any]:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}

    @classmethod
    def from_json(cls, raw: dict[str, Any]) -> TrainConfig:
        """Back from :meth:`to_json` (lists become tuples again)."""
        values: dict[str, Any] = {k: (tuple(v) if isinstance(v, list) else v) for k, v in raw.items()}
        return cls(**values)

    def command(self, out: Path) -> str:
        """The ``puma-train`` command of this config, every option explicit."""
        args = ["puma-train", "--algo", self.algo, "--action-mode", self.action_mode]
        if self.residual_on is not None:
            args += ["--residual-on", self.residual_on]
            if self.residual_budget is not None:
                args += ["--residual-budget", repr(self.residual_budget)]
            else:
                fraction = self.residual_fraction
                text = ",".join(map(repr, fraction)) if isinstance(fraction, tuple) else repr(fraction)
                args += ["--residual-fraction", text]
        args += ["--timesteps", str(self.timesteps), "--seed", str(self.seed), "--out", str(out)]
        args += ["--action-repeat", str(self.action_repeat), "--net", ",".join(map(str, self.net))]
        args += ["--eval-every", str(self.eval_every), "--validation-episodes", str(self.validation_episodes)]
        args += ["--checkpoint-every", str(self.checkpoint_every), "--buffer-size", str(self.buffer_size)]
        args += ["--learning-starts", str(self.learning_starts), "--nominal-fraction", repr(self.nominal_fraction)]
        if self.residual_init != "default":
            args += ["--residual-init", self.residual_init]
        if self.residual_cost:
            args += ["--residual-cost", repr(self.residual_cost)]
        if self.ent_coef != "auto":
            args += ["--ent-coef", self.ent_coef if isinstance(self.ent_coef, str) else repr(self.ent_coef)]
        if self.target_std is not None:
            args += ["--target-std", repr(self.target_std)]
        if self.warmup != "uniform":
            args += ["--warmup", self.warmup]
        if self.actor_delay:
            args += ["--actor-delay", str(self.actor_delay)]
        if self.action_scale != "box":
            args += ["--action-scale", self.action_scale]
        if self.n_envs is not None:
            args += ["--n-envs", str(self.n_envs)]
        if self.vec_env != "auto":
            args += ["--vec-env", self.vec_env]
        return shlex.join(args)

    def validation_pairs(self) -> list[tuple[str, int]]:
        """Validation episodes: ``train`` seeds, plus nominal ones in proportion when training mixes them in."""
        pairs = [(TRAIN_SCENARIO, s) for s in VALIDATION_SEEDS[: self.validation_episodes]]
        if self.nominal_fraction > 0:
            n = max(1, round(self.validation_episodes * self.nominal_fraction))
            pairs += [(NOMINAL_SCENARIO, s) for s in VALIDATION_SEEDS[:n]]
        return pairs


def parse_args(argv: Sequence[str] | None) -> tuple[TrainConfig, Path, bool]:
    parser = argparse.ArgumentParser(
        prog="puma-train", description="Train an SB3 agent on the puma-envs train scenario"
    )
    parser.add_argument("--algo", choices=ALGORITHMS, required=True)
    parser.add_argument("--action-mode", choices=sorted(ENV_IDS), default="outer_loop")
    parser.add_argument("--residual-on", choices=RESIDUAL_CHOICES, default=None, help="learn a residual on this law")
    parser.add_argument(
        "--residual-fraction",
        default=None,
        help="residual bound as a fraction of peak torque: one number, or 6 comma-separated (one per joint);"
        " default 0.25",
    )
    parser.add_argument("--timesteps", type=int, required=True, help="total policy steps (env.step calls)")
    parser.add_argument("--seed", type=int, default=0, help=f"training seed, 0-{MAX_TRAIN_SEED}")
    parser.add_argument("--out", type=Path, required=True, help="output directory (rerun to resume)")
    parser.add_argument("--action-repeat", type=int, default=10, help="control periods per action (1 ms each)")
    parser.add_argument("--net", default="256,256", help="hidden layer sizes, comma-separated")
    parser.add_argument("--eval-every", type=int, default=20_000, help="policy steps between validations")
    parser.add_argument("--validation-episodes", type=int, default=5, help=f"1-{len(VALIDATION_SEEDS)}")
    parser.add_argument("--checkpoint-every", type=int, default=25_000, help="policy steps between checkpoints")
    parser.add_argument("--buffer-size", type=int, default=300_000, help="replay buffer (SAC, TD3)")
    parser.add_argument("--learning-starts", type=int, default=5_000, help="random steps first (SAC, TD3)")
    parser.add_argument(
        "--nominal-fraction",
        type=float,
        default=0.0,
        help=f"share of training episodes drawn from {NOMINAL_SCENARIO} instead of {TRAIN_SCENARIO}, [0, 1)",
    )
    parser.add_argument(
        "--residual-init",
        choices=RESIDUAL_INITS,
        default="default",
        help="zero: the actor's mean starts at exactly 0 with a small spread, so a residual starts off"
        " (a pure learner starts with no outer-loop acceleration: the nominal linearizer alone)",
    )
    parser.add_argument(
        "--residual-cost",
        type=float,
        default=0.0,
        help="reward cost w * mean(a^2) per second on the network's residual action a in [-1, 1]^6",
    )
    parser.add_argument(
        "--residual-budget",
        type=float,
        default=None,
        help="residual bound as an error budget (rad): budget * K_P of the base law per joint (rad/s^2), so no"
        f" residual moves the nominal arm more than the budget; bases {list(STIFF_BASES)}",
    )
    parser.add_argument(
        "--ent-coef",
        default="auto",
        help="SAC/TQC/CrossQ entropy coefficient: 'auto' (tuned from 1), 'auto_X' (tuned from X) or a fixed number",
    )
    parser.add_argument(
        "--target-std",
        type=float,
        default=None,
        help="SAC/TQC/CrossQ: tune the entropy to that of a Gaussian with this std per action (in [-1, 1] units)",
    )
    parser.add_argument(
        "--warmup",
        choices=WARMUPS,
        default="uniform",
        help="the first --learning-starts steps: uniform random actions (SB3) or the initial policy's own",
    )
    parser.add_argument(
        "--actor-delay",
        type=int,
        default=0,
        help="SAC/TQC/CrossQ: critic-only updates (actor and entropy frozen) until this many steps",
    )
    parser.add_argument(
        "--action-scale",
        choices=ACTION_SCALES,
        default="box",
        help="outer-loop pure learners: a network action of 1 is the whole action box, or 'physics':"
        " 1.5x the largest acceleration ctc commands per joint on train episodes (baselines.learning.action_scale)",
    )
    parser.add_argument(
        "--n-envs",
        type=int,
        default=None,
        help=f"training envs stepped side by side, 1-{MAX_NUM_ENVS}; default 4 for PPO, 1 otherwise",
    )
    parser.add_argument(
        "--vec-env",
        choices=VEC_ENVS,
        default="auto",
        help="how the envs are stepped: 'native' (puma_envs' vector env, one batch), 'dummy' (SB3's DummyVecEnv"
        " of single envs, needed by residual stacks and --nominal-fraction) or 'auto' (native whenever it can"
        f" and there are at least {NATIVE_MIN_ENVS} envs)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    if args.n_envs is not None and not 1 <= args.n_envs <= MAX_NUM_ENVS:
        parser.error(f"--n-envs must be in [1, {MAX_NUM_ENVS}], got {args.n_envs}")
    if args.timesteps < 1:
        parser.error("--timesteps must be >= 1")
    if args.residual_fraction is not None and args.residual_on is None:
        parser.error("--residual-fraction needs --residual-on")
    if args.residual_init != "default" and args.residual_on is None and args.action_scale == "box":
        parser.error("--residual-init needs --residual-on or --action-scale physics")
    if args.residual_cost != 0.0 and args.residual_on is None:
        parser.error("--residual-cost needs --residual-on")
    if not (np.isfinite(args.residual_cost) and args.residual_cost >= 0.0):
        parser.error(f"--residual-cost must be a finite number >= 0, got {args.residual_cost}")
    entropy_options = args.ent_coef != "auto" or args.target_std is not None or args.actor_delay != 0
    if entropy_options and args.algo not in ENTROPY_ALGORITHMS:
        parser.error(f"--ent-coef, --target-std and --actor-delay apply to {list(ENTROPY_ALGORITHMS)}, not {args.algo}")
    try:
        ent_coef = parse_ent_coef(args.ent_coef)
    except ValueError as exc:
        parser.error(f"--ent-coef: {exc}")
    if args.target_std is not None and not (np.isfinite(args.target_std) and 0.0 < args.target_std <= 1.0):
        parser.error(f"--target-std must be in (0, 1], got {args.target_std}")
    if args.target_std is not None and not isinstance(ent_coef, str):
        parser.error("--target-std needs a tuned entropy coefficient (--ent-coef auto or auto_X)")
    if args.actor_delay < 0:
        parser.error("--actor-delay must be >= 0")
    if args.warmup == "policy" and args.algo not in OFF_POLICY:
        parser.error(f"--warmup applies to {list(OFF_POLICY)}, not {args.algo}")
    if args.action_scale != "box" and (args.residual_on is not None or args.action_mode != "outer_loop"):
        parser.error("--action-scale physics applies to outer_loop pure learners (no --residual-on)")
    if args.residual_budget is not None:
        if args.residual_on is None:
            parser.error("--residual-budget needs --residual-on")
        if args.residual_fraction is not None:
            parser.error("give --residual-budget or --residual-fraction, not both")
        if args.action_mode != "outer_loop":
            parser.error("--residual-budget bounds an outer-loop residual (--action-mode outer_loop)")
        try:
            residual_budget_acceleration(args.residual_on, args.residual_budget)
        except ValueError as exc:
            parser.error(f"--residual-budget: {exc}")
    try:
        parts = [float(x) for x in (args.residual_fraction or "0.25").split(",")]
        fraction: float | tuple[float, ...] = parts[0] if len(parts) == 1 else tuple(parts)
        residual_fractions(fraction)
    except ValueError as exc:
        parser.error(f"--residual-fraction: {exc}")
    if not 0.0 <= args.nominal_fraction < 1.0:
        parser.error("--nominal-fraction must be in [0, 1)")
    if not 1 <= args.validation_episodes <= len(VALIDATION_SEEDS):
        parser.error(f"--validation-episodes must be in [1, {len(VALIDATION_SEEDS)}]")
    for name in ("action_repeat", "eval_every", "checkpoint_every", "buffer_size"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1")
    if args.action_repeat > MAX_ACTION_REPEAT:
        parser.error(f"--action-repeat must be in [1, {MAX_ACTION_REPEAT}]")
    if args.learning_starts < 0:
        parser.error("--learning-starts must be >= 0")
    try:
        net = tuple(int(x) for x in args.net.split(","))
    except ValueError:
        parser.error(f"--net must be comma-separated positive integers, got {args.net!r}")
    if not net or any(n < 1 for n in net):
        parser.error(f"--net must be comma-separated positive integers, got {args.net!r}")
    config = TrainConfig(
        algo=args.algo,
        action_mode=args.action_mode,
        residual_on=args.residual_on,
        residual_fraction=fraction,
        timesteps=args.timesteps,
        seed=args.seed,
        action_repeat=args.action_repeat,
        net=net,
        eval_every=args.eval_every,
        validation_episodes=args.validation_episodes,
        checkpoint_every=args.checkpoint_every,
        buffer_size=args.buffer_size,
        learning_starts=args.learning_starts,
        nominal_fraction=float(args.nominal_fraction),
        residual_init=args.residual_init,
        residual_cost=float(args.residual_cost),
        ent_coef=ent_coef,
        residual_budget=args.residual_budget,
        warmup=args.warmup,
        actor_delay=args.actor_delay,
        target_std=args.target_std,
        action_scale=args.action_scale,
        n_envs=args.n_envs,
        vec_env=args.vec_env,
    )
    # Env i of a vector is seeded seed + i: every one must stay below the validation seeds.
    max_seed = MAX_TRAIN_SEED - (config.envs - 1)
    if not 0 <= config.seed <= max_seed:
        parser.error(
            f"--seed must be in [0, {max_seed}] for {args.algo} (seeds from 900 are validation and evaluation)"
        )
    if config.vec_env == "native" and (reason := native_vector_reason(config)) is not None:
        parser.error(f"--vec-env native: {reason}; use --vec-env dummy or auto")
    return config, args.out, not args.no_progress


def parse_ent_coef(text: str) -> str | float:
    """An entropy coefficient option: 'auto', 'auto_X' with X > 0, or a number > 0.

    Raises:
        ValueError: For anything else (the message says what is allowed).
    """
    message = f"must be 'auto', 'auto_X' (tuned, starting at X > 0) or a number > 0; got {text!r}"
    if text == "auto":
        return text
    try:
        value = float(text[len("auto_") :] if text.startswith("auto_") else text)
    except ValueError:
        raise ValueError(message) from None
    if not (np.isfinite(value) and value > 0.0):
        raise ValueError(message)
    return f"auto_{value!r}" if text.startswith("auto_") else value


def n_training_envs(algo: str) -> int:
    """Envs stepped side by side in training: four for PPO (on-policy batches), one otherwise."""
    return 4 if algo == "ppo" else 1


VEC_ENVS = ("auto", "native", "dummy")
"""How ``puma-train`` steps its envs (``--vec-env``)."""

NATIVE_MIN_ENVS = 16
"""``--vec-env auto`` uses the native vector env from this many envs on, where PPO
through it measured faster than through DummyVecEnv (``puma-bench perf``,
docs/performance.md); with fewer arms the batch saves about what it costs."""

MONITOR_KEYWORDS = ("return_tracking", "return_effort", "return_divergence")
"""Info keys the training monitor logs per episode."""

NATIVE_MONITOR = "monitor_vec"
"""The native vector env's monitor file (every env's episodes; ``monitor_0`` holds env 0's of a DummyVecEnv)."""


def native_vector_reason(config: TrainConfig) -> str | None:
    """Why this config cannot train on the native vector env, or None if it can.

    The native env runs the bare arms: an inner loop per arm (a residual's
    law) and per-env wrappers that change episodes or rewards are single-env.
    """
    if config.residual_on is not None:
        return "a residual stack runs its classical law inside each single env"
    if config.nominal_fraction > 0:
        return "--nominal-fraction mixes scenarios per single env (ScenarioMix)"
    return None


def make_training_env(config: TrainConfig, out: Path, resumes: int = 0, scenario: str | None = None) -> Any:
    """The vectorized training env (:attr:`TrainConfig.envs` of them), not yet normalized.

    Native (:attr:`TrainConfig.native`): the arms of one
    :class:`~puma_envs.vector.PumaTrackingVectorEnv` behind
    :class:`~baselines.learning.vec_env.NativeVecEnv`; otherwise SB3's
    ``DummyVecEnv`` of single envs. Both give the same observations, rewards
    and dones. A resumed run seeds its envs with ``seed + RESUME_SEED_STRIDE *
    resumes``, so it draws new episodes instead of replaying the first ones
    (never a validation seed). ``scenario`` replaces the training scenario
    (benchmarks do; training never does).
    """
    from stable_baselines3.common.monitor import Monitor, ResultsWriter
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

    stack = config.stack()
    if scenario is not None:
        stack = dataclasses.replace(stack, env_kwargs={**stack.env_kwargs, "scenario": scenario})
    n_envs = config.envs
    seed = config.seed + RESUME_SEED_STRIDE * resumes
    if config.native:
        from baselines.learning.vec_env import NativeVecEnv

        vector: Any = gym.make_vec(
            stack.env_id, num_envs=n_envs, vectorization_mode="vector_entry_point", **stack.env_kwargs
        ).unwrapped
        action_map = stack.action_map(vector.envs[0])
        native = NativeVecEnv(vector, action_map, info_keys=MONITOR_KEYWORDS)
        native.seed(seed)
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


ENTROPY_ALGORITHMS = ("sac", "tqc", "crossq")
"""Algorithms with an entropy coefficient (``--ent-coef``)."""

OFF_POLICY = (*ENTROPY_ALGORITHMS, "td3")
"""Algorithms with a replay buffer and ``learning_starts``."""

ACTION_SCALES = ("box", "physics")
"""How a pure outer-loop learner's action is scaled (``puma-train --action-scale``)."""


@functools.cache
def _physical_scale() -> np.ndarray:
    """:func:`~baselines.learning.action_scale.physical_action_scale` with its defaults, measured once per process."""
    return physical_action_scale()


WARMUPS = ("uniform", "policy")
"""What acts during ``learning_starts`` (``puma-train --warmup``)."""


def gaussian_entropy(std: float, dims: int = N_JOINTS) -> float:
    """Differential entropy (nats) of an isotropic Gaussian with this std in ``dims`` dimensions."""
    return float(dims * (0.5 * np.log(2.0 * np.pi * np.e) + np.log(std)))


def training_class(config: TrainConfig) -> Any:
    """The algorithm class to train (and resume) with: SB3's, plus the warm-up options.

    ``--warmup policy`` makes the first ``learning_starts`` steps act with the
    initial policy (with ``--residual-init zero``: the base law plus small
    noise) instead of uniform random actions at full authority. ``--actor-delay``
    holds the actor and the entropy coefficient still (learning rate 0) while the
    critic learns from those base-law transitions. A saved model loads with the
    plain class: the options only change how it trains.
    """
    base = algorithm_class(config.algo)
    if config.warmup == "uniform" and config.actor_delay == 0:
        return base

    class WarmStarted(base):  # type: ignore[misc, valid-type]
        def _sample_action(self, learning_starts: int, *args: Any, **kwargs: Any) -> Any:
            if config.warmup == "policy":
                learning_starts = 0  # SB3 then samples from the current (initial) policy
            return super()._sample_action(learning_starts, *args, **kwargs)

        def _update_learning_rate(self, optimizers: Any) -> None:
            super()._update_learning_rate(optimizers)
            if self.num_timesteps < config.actor_delay:
                frozen = [self.actor.optimizer]
                if getattr(self, "ent_coef_optimizer", None) is not None:
                    frozen.append(self.ent_coef_optimizer)
                for optimizer in frozen:
                    for group in optimizer.param_groups:
                        group["lr"] = 0.0
            elif getattr(self, "ent_coef_optimizer", None) is not None:
                for group in self.ent_coef_optimizer.param_groups:
                    group["lr"] = self.lr_schedule(1)

    WarmStarted.__name__ = WarmStarted.__qualname__ = f"WarmStarted{base.__name__}"
    return WarmStarted


RESIDUAL_INITS = ("default", "zero")
"""Initial actors ``puma-train --residual-init`` offers."""

ZERO_INIT_LOG_STD = -3.0
"""Initial log-std of a zero-initialized actor (std 0.05 in the [-1, 1] action box): exploration
small enough that the first residuals do not move the light wrist (Silver et al. 2018)."""


def zero_initial_actor(model: Any, log_std: float = ZERO_INIT_LOG_STD) -> None:
    """Make a new model's actor output exactly 0 in the mean with std exp(log_std).

    The last layer of the mean is zeroed (weights and bias), so the first
    policy is the classical law alone; the log-std layer (SAC, TQC, CrossQ) or
    parameter (PPO) starts at ``log_std`` everywhere. TD3's deterministic actor
    gets its last linear layer zeroed and its target copied.

    Raises:
        ValueError: If the model's actor has none of the known layouts.
    """
    import torch

    with torch.no_grad():
        actor = getattr(model, "actor", None)
        if actor is not None and hasattr(actor, "log_std") and isinstance(actor.log_std, torch.nn.Linear):
            actor.mu.weight.zero_()
            actor.mu.bias.zero_()
            actor.log_std.weight.zero_()
            actor.log_std.bias.fill_(log_std)
            return
        if actor is not None and isinstance(getattr(actor, "mu", None), torch.nn.Sequential):  # TD3
            last = [m for m in actor.mu if isinstance(m, torch.nn.Linear)][-1]
            last.weight.zero_()
            last.bias.zero_()
            model.actor_target.load_state_dict(actor.state_dict())
            return
        policy = model.policy
        if hasattr(policy, "action_net") and hasattr(policy, "log_std"):  # PPO
            policy.action_net.weight.zero_()
            policy.action_net.bias.zero_()
            policy.log_std.fill_(log_std)
            return
    raise ValueError(f"cannot zero-initialize the actor of {type(model).__name__}")


def hyperparameters(config: TrainConfig) -> dict[str, Any]:
    """The algorithm's keyword arguments (SB3 defaults where not named)."""
    policy_kwargs: dict[str, Any] = {"net_arch": list(config.net)}
    common = {"gamma": 0.98, "seed": config.seed, "device": "cpu", "verbose": 0, "policy_kwargs": policy_kwargs}
    if config.algo in ENTROPY_ALGORITHMS:
        # TQC and CrossQ keep SAC's entropy tuning; TQC its default 2 x 25 quantiles, 2 dropped per net.
        extra = {} if config.target_std is None else {"target_entropy": gaussian_entropy(config.target_std)}
        return {
            **common,
            "buffer_size": config.buffer_size,
            "learning_starts": config.learning_starts,
            "ent_coef": config.ent_coef,
            **extra,
        }
    if config.algo == "td3":
        return {**common, "buffer_size": config.buffer_size, "learning_starts": config.learning_starts}
    # A smaller initial spread (std 0.37 instead of 1): wide Gaussians spin the wrist up within one step.
    policy_kwargs["log_std_init"] = -1.0
    return {**common, "n_steps": 512, "batch_size": 256, "gae_lambda": 0.95, "ent_coef": 0.0}


def _versions() -> dict[str, Any]:
    out: dict[str, Any] = {"python": platform.python_version()}
    for dist in ("puma-envs", "numpy", "torch", "stable-baselines3", "sb3-contrib", "gymnasium", "pybullet", "pin"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "not installed"
    out["git_commit"] = _git_commit()
    out["numerics"] = evaluation_setup()
    return out


def _git_commit() -> str:
    """The checkout's HEAD commit, marked ``+dirty`` when tracked files differ from it; "unknown" outside git."""
    here = Path(__file__).resolve().parent
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=10)
        if commit.returncode != 0:
            return "unknown"
        status = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=here,
            capture_output=True,
            text=True,
            timeout=10,
        )
        return commit.stdout.strip() + ("+dirty" if status.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _write_json(path: Path, data: Any) -> None:
    """Write JSON atomically: a reader sees the old file or the new one, never half of one."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)


VALIDATION_PREFIX_STEPS = 50
"""Policy steps whose summed reward :func:`validate` also records: a replay check for models
whose every validation episode diverges (their whole returns amplify any change)."""


def validate(policy: LearnedPolicy, pairs: list[tuple[str, int]]) -> dict[str, Any]:
    """Returns and RMS errors of a policy on the validation pairs (the loader's path, so reproducible).

    ``rms_error`` is the RMS over time of the error norm, sqrt(mean_t ||e(t)||^2) (rad),
    sqrt(6) times the per-joint RMS the comparison tables report; ``diverged`` says which
    episodes terminated, and ``prefix_returns`` sums each episode's first
    :data:`VALIDATION_PREFIX_STEPS` rewards.
    """
    returns, rms, diverged, prefix = [], [], [], []
    for scenario, seed in pairs:
        record = run_episode(policy, scenario, seed)
        returns.append(float(np.sum(record.reward)))
        prefix.append(float(np.sum(record.reward[:VALIDATION_PREFIX_STEPS])))
        rms.append(float(np.sqrt(np.mean(np.sum(record.error**2, axis=1)))))
        diverged.append(bool(record.terminated))
    return {
        "pairs": [list(p) for p in pairs],
        "returns": returns,
        "rms_error": rms,
        # A diverged (chaotic) episode amplifies any last-bit change; tests pin a pair that did not diverge.
        "diverged": diverged,
        "prefix_steps": VALIDATION_PREFIX_STEPS,
        "prefix_returns": prefix,
        "numerics": numerics_of(policy.model),
    }


class Trainer:
    """Runs one config into one output directory, resuming what is there."""

    def __init__(self, config: TrainConfig, out: Path, progress: bool, command: str = "") -> None:
        self.config = config
        self.command = command
        self.out = out
        self.progress = progress
        self.stack = config.stack()
        self.state: dict[str, Any] = {"num_timesteps": 0, "history": [], "best": None, "resumes": 0}

    # -- checkpoints -------------------------------------------------------------------
    def _check_config(self) -> None:
        path = self.out / "config.json"
        mine = self.config.to_json()
        if path.exists():
            # Options added after a run started keep their defaults for it.
            defaults = {
                f.name: f.default for f in dataclasses.fields(TrainConfig) if f.default is not dataclasses.MISSING
            }
            theirs = {**defaults, **json.loads(path.read_text())}
            # --timesteps may grow: a finished run can be extended.
            diff = sorted(k for k in set(mine) | set(theirs) if k != "timesteps" and mine.get(k) != theirs.get(k))
            if diff:
                raise SystemExit(
                    f"puma-train: {self.out} holds a run with other settings ({', '.join(diff)});"
                    " use another --out or the same options"
                )
            _write_json(path, mine)
        else:
            self.out.mkdir(parents=True, exist_ok=True)
            _write_json(path, mine)

    def _swap_in(self, name: str, write: Any) -> None:
        """Fill ``out/<name>`` through ``write(tmp_dir)`` and swap it in whole (a reader sees old or new)."""
        final, tmp, old = (self.out / (name + suffix) for suffix in ("", ".tmp", ".old"))
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        write(tmp)
        shutil.rmtree(old, ignore_errors=True)
        if final.exists():
            os.replace(final, old)
        os.replace(tmp, final)
        shutil.rmtree(old, ignore_errors=True)

    def _save_checkpoint(self, model: Any, venv: Any) -> None:
        """Model, replay buffer, normalization and progress, swapped in as one directory."""
        self.state["num_timesteps"] = int(model.num_timesteps)

        def write(tmp: Path) -> None:
            model.save(tmp / MODEL_ZIP)
            if hasattr(model, "replay_buffer") and model.replay_buffer is not None:
                model.save_replay_buffer(tmp / "replay_buffer.pkl")
            venv.save(str(tmp / "vecnormalize.pkl"))
            _write_json(tmp / "state.json", self.state)

        self._swap_in(CHECKPOINT, write)

    def _load_or_create(self) -> tuple[Any, Any]:
        from stable_baselines3.common.vec_env import VecNormalize

        cls = training_class(self.config)
        checkpoint = self.out / CHECKPOINT
        old = self.out / (CHECKPOINT + ".old")
        if not (checkpoint / "state.json").exists() and (old / "state.json").exists():
            checkpoint = old  # killed between the two renames of a checkpoint swap
        if (checkpoint / "state.json").exists():
            self.state = json.loads((checkpoint / "state.json").read_text())
            self.state["resumes"] = self.state.get("resumes", 0) + 1
            if (self.out / BEST / BEST_JSON).exists():  # what best/model.zip really is
                self.state["best"] = json.loads((self.out / BEST / BEST_JSON).read_text())
            venv = make_training_env(self.config, self.out, self.state["resumes"])
            venv = VecNormalize.load(str(checkpoint / "vecnormalize.pkl"), venv)
            venv.training = True
            # load() re-seeds the env and the generators with the model's seed: give it the resumed one.
            seed = self.config.seed + RESUME_SEED_STRIDE * self.state["resumes"]
            model = cls.load(checkpoint / MODEL_ZIP, env=venv, device="cpu", seed=seed)
            if (checkpoint / "replay_buffer.pkl").exists():
                model.load_replay_buffer(checkpoint / "replay_buffer.pkl")
            print(f"puma-train: resuming {self.out} at {model.num_timesteps} of {self.config.timesteps} steps")
            if model.num_timesteps >= self.config.timesteps:
                print(f"puma-train: already at {model.num_timesteps} >= --timesteps; finishing there")
            return model, venv
        venv = make_training_env(self.config, self.out)
        venv = VecNormalize(venv, norm_obs=True, norm_reward=False, clip_obs=10.0, gamma=0.98)
        params = hyperparameters(self.config)
        model = cls("MlpPolicy", venv, tensorboard_log=str(self.out / "tb"), **params)
        if self.config.residual_init == "zero":
            zero_initial_actor(model)
        return model, venv

    # -- validation --------------------------------------------------------------------
    def _validate(self, model: Any, venv: Any) -> None:
        normalizer = ObservationNormalizer.from_vec_normalize(venv)
        # Validated as it will be evaluated: by the fixed-order pass, not by torch (baselines.learning.exported).
        policy = LearnedPolicy(fixed_order(model), self.stack, normalizer, name="validation")
        result = validate(policy, self.config.validation_pairs())
        mean_return = float(np.mean(result["returns"]))
        entry = {
            "timesteps": int(model.num_timesteps),
            "mean_return": mean_return,
            "mean_rms_error": float(np.mean(result["rms_error"])),
            "wall_time": time.time(),
        }
        self.state["history"].append(entry)
        if hasattr(model, "_logger"):  # set up by learn(); absent when a finished run is only finalized
            model.logger.record("validation/mean_return", mean_return)
            model.logger.record("validation/mean_rms_error_norm_rad", entry["mean_rms_error"])
        best = self.state.get("best")
        if best is None or mean_return > best["mean_return"]:
            self.state["best"] = {**entry, "validation": result, "normalization": normalizer.to_json()}

            def write(tmp: Path) -> None:
                # The zip and the statistics it needs travel together, whatever is killed when.
                model.save(tmp / MODEL_ZIP)
                _write_json(tmp / BEST_JSON, self.state["best"])

            self._swap_in(BEST, write)

    def run(self) -> Path:
        """Train (or resume) to the requested total, then write the model directory.

        Raises:
            baselines.lock.DirectoryBusyError: If another run is writing into the same directory.
        """
        from baselines.lock import exclusive

        with exclusive(self.out):
            return self._run()

    def _run(self) -> Path:
        import torch
        from stable_baselines3.common.callbacks import BaseCallback

        torch.set_num_threads(1)  # two runs share this machine's two cores
        self._check_config()
        model, venv = self._load_or_create()
        # Every invocation and where it started: a resumed model's history is part of its provenance.
        self.state.setdefault("invocations", []).append(
            {
                "command": self.command,
                "at_timesteps": int(model.num_timesteps),
                "time": time.time(),
                "git_commit": _git_commit(),
            }
        )
        trainer = self
        config = self.config

        class Hooks(BaseCallback):
            def __init__(self) -> None:
                super().__init__()
                self._next_eval = trainer._next(config.eval_every)
                self._next_checkpoint = trainer._next(config.checkpoint_every)

            def _on_step(self) -> bool:
                n = self.model.num_timesteps
                if n >= self._next_eval:
                    trainer._validate(self.model, venv)
                    self._next_eval = trainer._next(config.eval_every, n)
                if n >= self._next_checkpoint:
                    trainer._save_checkpoint(self.model, venv)
                    self._next_checkpoint = trainer._next(config.checkpoint_every, n)
                return True

        remaining = config.timesteps - model.num_timesteps
        if remaining > 0:
            model.learn(
                total_timesteps=remaining,
                callback=Hooks(),
                reset_num_timesteps=False,
                progress_bar=self.progress,
                tb_log_name="run",
            )
        if not self.state["history"] or self.state["history"][-1]["timesteps"] < model.num_timesteps:
            self._validate(model, venv)
        self._save_checkpoint(model, venv)
        venv.close()
        return self._finish()

    def _next(self, every: int, now: int | None = None) -> int:
        now = self.state["num_timesteps"] if now is None else now
        return (now // every + 1) * every

    def _finish(self) -> Path:
        """Copy the best model out and write its manifest and training curve."""
        best_json = self.out / BEST / BEST_JSON
        best = json.loads(best_json.read_text()) if best_json.exists() else self.state["best"]
        shutil.copyfile(self.out / BEST / MODEL_ZIP, self.out / MODEL_ZIP)
        manifest = {
            "format": 1,
            "algorithm": self.config.algo,
            "stack": self.stack.to_json(),
            "normalization": best["normalization"],
            "sha256": sha256_of(self.out / MODEL_ZIP),
            "content_sha256": "",  # set below, once the manifest it hashes is complete
            "config": self.config.to_json(),
            "hyperparameters": {k: v for k, v in hyperparameters(self.config).items() if k != "device"},
            # The configuration as one command; the literal invocations (with resumes) follow.
            "command": self.config.command(self.out),
            "invocations": self.state["invocations"],
            "resumes": self.state.get("resumes", 0),
            "seed": self.config.seed,
            "versions": _versions(),
            "selected_at_timesteps": best["timesteps"],
            "total_timesteps": self.state["num_timesteps"],
            "validation": best["validation"],
            "history": self.state["history"],
        }
        manifest["content_sha256"] = content_sha256(manifest)
        _write_json(self.out / MANIFEST, manifest)
        plot_training_curve(self.out)
        return self.out


def plot_training_curve(directory: Path) -> None:
    """``training_curve.png``: episode returns (monitor) and validation return/RMS error against steps."""
    import textwrap

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter

    manifest = json.loads((directory / MANIFEST).read_text())
    history = manifest["history"]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.4))
    # A native run monitors every env; a DummyVecEnv run env 0, while the others step alongside it.
    every = directory / f"{NATIVE_MONITOR}.monitor.csv"
    monitor = every if every.exists() else directory / "monitor_0.monitor.csv"
    if monitor.exists() and monitor.read_text().count("\n") > 2:  # two header lines, then episodes
        rows = np.genfromtxt(monitor, delimiter=",", skip_header=2, usecols=(0, 1), ndmin=2)
        if rows.size:
            n_envs = 1 if every.exists() else TrainConfig.from_json(manifest["config"]).envs
            steps = np.cumsum(rows[:, 1]) * n_envs
            label = "training episodes (all envs)" if every.exists() else "training episodes (env 0)"
            ax1.plot(steps, rows[:, 0], ".", ms=2, alpha=0.4, label=label)
    ax1.plot([h["timesteps"] for h in history], [h["mean_return"] for h in history], "o-", label="validation (mean)")
    ax1.axvline(manifest["selected_at_timesteps"], color="k", ls=":", label="shipped checkpoint")
    ax1.set_ylabel("return (training reward weights)")
    ax1.set_yscale("symlog", linthresh=1.0)
    ax1.legend(fontsize=8)
    ax2.semilogy([h["timesteps"] for h in history], [h["mean_rms_error"] for h in history], "o-")
    ax2.set_ylabel("validation: RMS over time of ||y - q_ref|| (rad)")
    thousands = FuncFormatter(lambda x, _: f"{x / 1000:g}k")
    for ax in (ax1, ax2):
        ax.set_xlabel("policy steps")
        ax.xaxis.set_major_formatter(thousands)
        ax.grid(True, which="both", alpha=0.3)
    fig.suptitle("\n".join(textwrap.wrap(manifest["command"], 150)), fontsize=7)
    fig.tight_layout()
    fig.savefig(directory / "training_curve.png", dpi=110)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    config, out, progress = parse_args(args)
    from baselines.lock import DirectoryBusyError

    try:
        path = Trainer(config, out, progress, shlex.join(["puma-train", *args])).run()
    except DirectoryBusyError as exc:
        print(f"puma-train: error: {exc}", file=sys.stderr)
        return 1
    manifest = json.loads((path / MANIFEST).read_text())
    print(
        f"puma-train: {path} done: {manifest['total_timesteps']} steps, shipped checkpoint at"
        f" {manifest['selected_at_timesteps']} (validation mean return"
        f" {np.mean(manifest['validation']['returns']):.4g})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

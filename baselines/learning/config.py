"""``puma-train``'s configuration: :class:`TrainConfig`, each option declared once, checked once.

Every field carries its command-line option in its metadata (:func:`option`):
the help text, the choices, how a string from the command line becomes the
value and how the value is written back. ``puma-train``'s parser
(:func:`add_arguments`), the recorded command (:meth:`TrainConfig.command`)
and the cross-option rules (:meth:`TrainConfig.__post_init__`) all read them,
so a config built in code is checked exactly as the command line is, and
raises the same message.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import hashlib
import json
import shlex
from collections.abc import Callable, Mapping, Sequence
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

import puma_envs
from baselines.learning.action_scale import physical_action_scale
from baselines.learning.learned import ALGORITHMS
from baselines.learning.manifest import Manifest, read_manifest
from baselines.learning.stack import ACTION_CENTERS, RESIDUAL_CHOICES, PolicyStack
from baselines.results import canonical_json
from controllers.registry import STIFF_BASES, residual_budget_acceleration
from controllers.residual import residual_fractions
from puma_envs.config import ACTION_MODES, MAX_ACTION_REPEAT, OBSERVATION_EXTRAS, REWARDS
from puma_envs.constants import N_JOINTS
from puma_envs.observation import BLOCK_NAMES
from puma_envs.vector import MAX_NUM_ENVS

TRAIN_SCENARIO = "train"
NOMINAL_SCENARIO = "train-nominal"
VALIDATION_SEEDS = tuple(range(900, 920))
"""Seeds of the ``train`` scenario held out for validation during training: disjoint
from the training seeds (below 900) and from the evaluation suites (1000 and up)."""

MAX_TRAIN_SEED = 899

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

ENTROPY_ALGORITHMS = ("sac", "tqc", "crossq")
"""Algorithms with an entropy coefficient (``--ent-coef``)."""

OFF_POLICY = (*ENTROPY_ALGORITHMS, "td3")
"""Algorithms with a replay buffer and ``learning_starts``."""

ACTION_SCALES = ("box", "physics", "feedback")
"""How a pure outer-loop learner's action is scaled (``puma-train --action-scale``)."""

WARMUPS = ("uniform", "policy")
"""What acts during ``learning_starts`` (``puma-train --warmup``)."""

RESIDUAL_INITS = ("default", "zero")
"""Initial actors ``puma-train --residual-init`` offers."""

OBS_NORMS = ("running", "fixed")
"""How a network's observation is normalized (``puma-train --obs-norm``): VecNormalize's running
statistics, or the fixed physical scales of :mod:`baselines.learning.observation_scale`."""

"""Observation blocks ``--obs-blocks`` may name (puma-train's envs carry every extra)."""

VEC_ENVS = ("auto", "native", "dummy")
"""How ``puma-train`` steps its envs (``--vec-env``)."""

NATIVE_MIN_ENVS = 16
"""``--vec-env auto`` uses the native vector env from this many envs on, where PPO
through it measured faster than through DummyVecEnv (``puma-bench perf``,
docs/performance.md); with fewer arms the batch saves about what it costs."""

DEFAULT_RESIDUAL_FRACTION = 0.25
"""A residual's default bound, as a fraction of each joint's peak torque."""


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


def _parse_net(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(x) for x in text.split(","))
    except ValueError:
        raise ValueError(f"--net must be comma-separated positive integers, got {text!r}") from None


def _parse_fraction(text: str) -> float | tuple[float, ...]:
    try:
        parts = [float(x) for x in text.split(",")]
    except ValueError:
        raise ValueError(f"--residual-fraction: one number or 6 comma-separated ones, got {text!r}") from None
    return parts[0] if len(parts) == 1 else tuple(parts)


def _parse_blocks(text: str) -> tuple[str, ...]:
    blocks = tuple(x for x in text.split(",") if x)
    unknown = [b for b in blocks if b not in BLOCK_NAMES]
    if unknown or not blocks or len(set(blocks)) != len(blocks):
        raise ValueError(f"--obs-blocks: distinct comma-separated names from {list(BLOCK_NAMES)}, got {text!r}")
    return blocks


TUNABLE: dict[str, dict[str, type]] = {
    "ppo": {
        "learning_rate": float,
        "n_steps": int,
        "batch_size": int,
        "n_epochs": int,
        "gamma": float,
        "gae_lambda": float,
        "clip_range": float,
        "ent_coef": float,
        "vf_coef": float,
        "max_grad_norm": float,
        "log_std_init": float,
    },
    **{
        algo: {
            "learning_rate": float,
            "batch_size": int,
            "gamma": float,
            "tau": float,
            "train_freq": int,
            "gradient_steps": int,
        }
        for algo in ("sac", "td3", "tqc", "crossq")
    },
    "ars": {},
}
"""The algorithm hyperparameters ``--hyperparams`` may set, per algorithm, with their type (the rest are options
of their own, or fixed in :func:`~baselines.learning.algorithms.hyperparameters`)."""

UNIT_INTERVAL = ("gamma", "gae_lambda", "tau")
"""Hyperparameters in (0, 1]; the others are > 0 (``log_std_init`` any finite number)."""


def _parse_hyperparams(text: str) -> str:
    """A JSON object of hyperparameters, returned canonical (sorted keys); names and values checked per algorithm
    in the rules, where the algorithm is known."""
    try:
        values = json.loads(text)
    except json.JSONDecodeError:
        raise ValueError(
            f"--hyperparams must be a JSON object such as '{{\"learning_rate\": 3e-4}}', got {text!r}"
        ) from None
    if not isinstance(values, dict):
        raise ValueError(f"--hyperparams must be a JSON object such as '{{\"learning_rate\": 3e-4}}', got {text!r}")
    return json.dumps(values, sort_keys=True)


def _join(values: Any) -> str:
    return ",".join(map(repr if isinstance(values[0], float) else str, values))


def _write(value: Any) -> str:
    if isinstance(value, tuple):
        return _join(value)
    return repr(value) if isinstance(value, float) else str(value)


def option(
    default: Any = MISSING,
    *,
    help: str,
    choices: Sequence[str] | None = None,
    kind: Callable[[str], Any] = str,
) -> Any:
    """A :class:`TrainConfig` field and its ``puma-train`` option (``--field-name``).

    Args:
        default: The field's default (none: the option is required).
        help: The option's help text.
        choices: The values allowed, if a fixed list.
        kind: How the command line's string becomes the value (int, float, a parser); it raises
            ``ValueError`` with the message the user sees.
    """
    return field(default=default, metadata={"help": help, "choices": choices, "kind": kind})


def n_training_envs(algo: str) -> int:
    """Envs stepped side by side in training: four for PPO (on-policy batches), one otherwise."""
    return 4 if algo == "ppo" else 1


@functools.cache
def _physical_scale(about_feedforward: bool = False) -> np.ndarray:
    """:func:`~baselines.learning.action_scale.physical_action_scale` with its defaults, measured once per process."""
    return physical_action_scale(about_feedforward=about_feedforward)


SDE_ALGORITHMS = ("ppo", "sac")
"""Algorithms ``--sde on`` applies to (generalized state-dependent exploration)."""

INIT_FROM_ALGORITHMS = ("sac",)
"""Algorithms whose actor ``--init-from`` can start from a student (imitation's students are SAC actors)."""


@dataclass(frozen=True)
class TrainConfig:
    """One training run; equal configs resume each other.

    Each field is the ``puma-train`` option of the same name (``--field-name``);
    its help text is in the field's metadata. Construction checks every option
    and every rule between options, and raises a ``ValueError`` whose message is
    the one ``puma-train`` prints.
    """

    algo: str = option(help="the SB3 algorithm", choices=ALGORITHMS)
    timesteps: int = option(help="total policy steps (env.step calls)", kind=int)
    action_mode: str = option("outer_loop", help="the env's action", choices=sorted(ENV_IDS))
    residual_on: str | None = option(None, help="learn a residual on this law", choices=RESIDUAL_CHOICES)
    residual_fraction: float | tuple[float, ...] = option(
        DEFAULT_RESIDUAL_FRACTION,
        help="residual bound as a fraction of peak torque: one number, or 6 comma-separated (one per joint)",
        kind=_parse_fraction,
    )
    seed: int = option(0, help=f"training seed, 0-{MAX_TRAIN_SEED}", kind=int)
    action_repeat: int = option(10, help="control periods per action (1 ms each)", kind=int)
    net: tuple[int, ...] = option((256, 256), help="hidden layer sizes, comma-separated", kind=_parse_net)
    eval_every: int = option(20_000, help="policy steps between validations", kind=int)
    validation_episodes: int = option(5, help=f"1-{len(VALIDATION_SEEDS)}", kind=int)
    checkpoint_every: int = option(25_000, help="policy steps between checkpoints", kind=int)
    buffer_size: int = option(300_000, help="replay buffer (SAC, TD3)", kind=int)
    learning_starts: int = option(5_000, help="random steps first (SAC, TD3)", kind=int)
    nominal_fraction: float = option(
        0.0,
        help=f"share of training episodes drawn from {NOMINAL_SCENARIO} instead of {TRAIN_SCENARIO}, [0, 1)",
        kind=float,
    )
    residual_init: str = option(
        "default",
        help="zero: the actor's mean starts at exactly 0 with a small spread, so a residual starts off"
        " (a pure learner starts with no outer-loop acceleration: the nominal linearizer alone)",
        choices=RESIDUAL_INITS,
    )
    residual_cost: float = option(
        0.0, help="reward cost w * mean(a^2) per second on the network's residual action a in [-1, 1]^6", kind=float
    )
    ent_coef: str | float = option(
        "auto",
        help="SAC/TQC/CrossQ entropy coefficient: 'auto' (tuned from 1), 'auto_X' (tuned from X) or a fixed number",
        kind=parse_ent_coef,
    )
    residual_budget: float | None = option(
        None,
        help="residual bound as an error budget (rad): budget * K_P of the base law per joint (rad/s^2), so no"
        f" residual moves the nominal arm more than the budget; bases {list(STIFF_BASES)}",
        kind=float,
    )
    warmup: str = option(
        "uniform",
        help="the first --learning-starts steps: uniform random actions (SB3) or the initial policy's own",
        choices=WARMUPS,
    )
    actor_delay: int = option(
        0, help="SAC/TQC/CrossQ: critic-only updates (actor and entropy frozen) until this many steps", kind=int
    )
    target_std: float | None = option(
        None,
        help="SAC/TQC/CrossQ: tune the entropy to that of a Gaussian with this std per action (in [-1, 1] units)",
        kind=float,
    )
    action_scale: str = option(
        "box",
        help="outer-loop pure learners: a network action of 1 is the whole action box, or 'physics':"
        " 1.5x the largest acceleration ctc commands per joint on train episodes (baselines.learning.action_scale)",
        choices=ACTION_SCALES,
    )
    action_center: str = option(
        "none",
        help="outer-loop pure learners: 'feedforward' centres the network action on the reference acceleration,"
        " u = qdd_ref + scale a (use with --action-scale feedback: the feedback ctc adds, with headroom)",
        choices=ACTION_CENTERS,
    )
    sde: str = option(
        "off", help=f"generalized state-dependent exploration (gSDE) for {list(SDE_ALGORITHMS)}", choices=("off", "on")
    )
    init_from: str | None = option(
        None,
        help="a student model directory (puma-train imitate): its stack, normalization and actor start the run;"
        f" {list(INIT_FROM_ALGORITHMS)} only",
    )
    n_envs: int | None = option(
        None, help=f"training envs stepped side by side, 1-{MAX_NUM_ENVS}; default 4 for PPO, 1 otherwise", kind=int
    )
    vec_env: str = option(
        "auto",
        help="how the envs are stepped: 'native' (puma_envs' vector env, one batch), 'dummy' (SB3's DummyVecEnv"
        " of single envs, needed by residual stacks and --nominal-fraction) or 'auto' (native whenever it can"
        f" and there are at least {NATIVE_MIN_ENVS} envs)",
        choices=VEC_ENVS,
    )

    obs_norm: str = option(
        "running",
        help="the network's observation: VecNormalize's running statistics, or 'fixed' physical scales per block"
        " (baselines.learning.observation_scale)",
        choices=OBS_NORMS,
    )
    obs_blocks: tuple[str, ...] | None = option(
        None,
        help="with --obs-norm fixed: the observation blocks the network sees, comma-separated (default: all);"
        " the others reach it as 0",
        kind=_parse_blocks,
    )

    ars_noise: float = option(
        0.05, help="ARS: the std of the parameter noise (sb3-contrib's delta_std), in network-input units", kind=float
    )
    ars_step: float = option(0.02, help="ARS: the step size (sb3-contrib's learning_rate)", kind=float)
    terminate_error: float | None = option(
        None,
        help="end a training episode, charged as a divergence, when ||y - q_ref|| exceeds this (rad);"
        " validation and evaluation keep the env's default",
        kind=float,
    )

    reward: str = option(
        "cost",
        help="what a training episode's tracking term pays: cost (-||y - q_ref|| dt) or kernel (a bounded"
        " +k(||y - q_ref||) dt, k in (0, 1]; puma_envs.config.REWARDS); validation and evaluation measure RMS error",
        choices=REWARDS,
    )

    hyperparams: str | None = option(
        None,
        help="algorithm hyperparameters over puma-train's, as a JSON object (names per algorithm:"
        ' baselines.learning.config.TUNABLE), e.g. \'{"learning_rate": 3e-4, "n_steps": 1024}\'',
        kind=_parse_hyperparams,
    )
    curriculum_start: float | None = option(
        None,
        help="a curriculum over the training scenario's difficulty d (puma_envs.difficulty): start at this d in"
        " [0, 1), raise it by --curriculum-step whenever a validation's success rate reaches --curriculum-bar;"
        " validation runs at the d reached, the shipped checkpoint is chosen at the highest d;"
        " default: d = 1 throughout",
        kind=float,
    )
    curriculum_step: float = option(0.25, help="the curriculum's raise of d, (0, 1]", kind=float)
    curriculum_bar: float = option(
        0.8, help="the curriculum's bar: the share of validation episodes that must succeed, (0, 1]", kind=float
    )
    curriculum_rms: float = option(
        0.1,
        help="a validation episode succeeds when it does not diverge and the RMS over time of its error norm"
        " is below this (rad)",
        kind=float,
    )

    def __post_init__(self) -> None:
        # Strings, as a command line gives them, become values; then every option and rule is checked.
        for spec in fields(self):
            value = getattr(self, spec.name)
            if isinstance(value, str) and spec.metadata["kind"] is not str:
                object.__setattr__(self, spec.name, _convert(spec, value))
            elif isinstance(value, list):
                object.__setattr__(self, spec.name, tuple(value))
            elif isinstance(value, Mapping):  # a sweep file's inline table
                object.__setattr__(self, spec.name, _convert(spec, json.dumps(dict(value))))
        for spec in fields(self):
            choices = spec.metadata["choices"]
            value = getattr(self, spec.name)
            if choices is not None and value is not None and value not in choices:
                raise ValueError(f"--{_flag(spec.name)} must be one of {list(choices)}, got {value!r}")
        for rule in _RULES:
            rule(self)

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
        """The env, residual and action mapping this config trains in."""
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
        if self.init_from is not None:
            student = PolicyStack.from_json(read_manifest(self.init_from)["stack"])
            env_kwargs = {**student.env_kwargs, "reward_weights": dict(TRAIN_REWARD_WEIGHTS)}
            return dataclasses.replace(student, env_kwargs=env_kwargs)
        network = None
        if self.action_scale != "box":
            network = tuple(_physical_scale(self.action_scale == "feedback").tolist())
        return PolicyStack(
            ENV_IDS[self.action_mode],
            kwargs,
            self.residual_on,
            self.residual_fraction,
            torque_scale,
            accel,
            network,
            self.action_center,
        )

    def to_json(self) -> dict[str, Any]:
        return {spec.name: _json(getattr(self, spec.name)) for spec in fields(self)}

    @classmethod
    def from_json(cls, raw: dict[str, Any]) -> TrainConfig:
        """Back from :meth:`to_json` (lists become tuples again)."""
        values: dict[str, Any] = {k: (tuple(v) if isinstance(v, list) else v) for k, v in raw.items()}
        return cls(**values)

    def command(self, out: Path) -> str:
        """The ``puma-train`` command of this config: every option that has a value, explicit."""
        args = ["puma-train"]
        for spec in fields(self):
            value = getattr(self, spec.name)
            if value is not None:
                args += [f"--{_flag(spec.name)}", _write(value)]
        return shlex.join([*args, "--out", str(out)])

    def validation_pairs(self) -> list[tuple[str, int]]:
        """Validation episodes: ``train`` seeds, plus nominal ones in proportion when training mixes them in."""
        pairs = [(TRAIN_SCENARIO, s) for s in VALIDATION_SEEDS[: self.validation_episodes]]
        if self.nominal_fraction > 0:
            n = max(1, round(self.validation_episodes * self.nominal_fraction))
            pairs += [(NOMINAL_SCENARIO, s) for s in VALIDATION_SEEDS[:n]]
        return pairs


def option_defaults() -> dict[str, Any]:
    """Every :class:`TrainConfig` option that has a default, with it."""
    return {f.name: f.default for f in fields(TrainConfig) if f.default is not MISSING}


TRAINING_EPISODES_ONLY = ("terminate_error", "reward")
"""Options that shape the training episodes alone: validation, the manifest's stack and evaluation keep
the env's defaults, so every model is judged by the same rules."""


def settings_differ(config: TrainConfig, recorded: Mapping[str, Any]) -> list[str]:
    """The options, ``--timesteps`` aside (it may grow), in which a recorded config differs from ``config``.

    A config recorded before an option existed has that option at its default, as a resumed run reads it.
    """
    mine = config.to_json()
    theirs = {**option_defaults(), **recorded}
    return sorted(k for k in set(mine) | set(theirs) if k != "timesteps" and mine.get(k) != theirs.get(k))


def _flag(name: str) -> str:
    return name.replace("_", "-")


def _json(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value


def _convert(spec: dataclasses.Field[Any], text: str) -> Any:
    try:
        return spec.metadata["kind"](text)
    except ValueError as exc:
        message = str(exc)
        flag = f"--{_flag(spec.name)}"
        raise ValueError(message if message.startswith(flag) else f"{flag}: {message}") from None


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


# -- the rules between options, each raising the message puma-train prints ---------------------------


def largest_output_step(scenario: str) -> float:
    """The largest ||output offset|| (rad) a registered scenario's output steps can add up to at once."""
    from puma_envs.disturbance import OutputStep
    from puma_envs.scenario import SCENARIOS
    from puma_envs.spec import Uniform

    total = np.zeros(N_JOINTS)
    for event in SCENARIOS[scenario].disturbances:
        if isinstance(event, OutputStep):
            total += [max(abs(a.low), abs(a.high)) if isinstance(a, Uniform) else abs(a) for a in event.amplitude]
    return float(np.linalg.norm(total))


def _whole(name: str, value: Any, low: int, high: int | None = None) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low or (high and value > high):
        allowed = f"in [{low}, {high}]" if high is not None else f">= {low}"
        raise ValueError(f"--{_flag(name)} must be {allowed}, got {value!r}")


def _counts(c: TrainConfig) -> None:
    _whole("timesteps", c.timesteps, 1)
    _whole("action_repeat", c.action_repeat, 1, MAX_ACTION_REPEAT)
    for name in ("eval_every", "checkpoint_every", "buffer_size"):
        _whole(name, getattr(c, name), 1)
    _whole("learning_starts", c.learning_starts, 0)
    _whole("actor_delay", c.actor_delay, 0)
    _whole("validation_episodes", c.validation_episodes, 1, len(VALIDATION_SEEDS))
    if c.n_envs is not None:
        _whole("n_envs", c.n_envs, 1, MAX_NUM_ENVS)
    if not c.net or any(isinstance(n, bool) or not isinstance(n, int) or n < 1 for n in c.net):
        raise ValueError(f"--net must be comma-separated positive integers, got {_write(c.net)!r}")
    # Env i of a vector is seeded seed + i: every one must stay below the validation seeds.
    max_seed = MAX_TRAIN_SEED - (c.envs - 1)
    if isinstance(c.seed, bool) or not isinstance(c.seed, int) or not 0 <= c.seed <= max_seed:
        raise ValueError(
            f"--seed must be in [0, {max_seed}] for {c.algo} (seeds from 900 are validation and evaluation)"
        )


def _residual(c: TrainConfig) -> None:
    given_fraction = c.residual_fraction != DEFAULT_RESIDUAL_FRACTION
    if given_fraction and c.residual_on is None:
        raise ValueError("--residual-fraction needs --residual-on")
    if c.residual_init != "default" and c.residual_on is None and c.action_scale == "box":
        raise ValueError("--residual-init needs --residual-on or --action-scale physics")
    if not (np.isfinite(c.residual_cost) and c.residual_cost >= 0.0):
        raise ValueError(f"--residual-cost must be a finite number >= 0, got {c.residual_cost}")
    if c.residual_cost != 0.0 and c.residual_on is None:
        raise ValueError("--residual-cost needs --residual-on")
    if c.residual_budget is not None:
        if c.residual_on is None:
            raise ValueError("--residual-budget needs --residual-on")
        if given_fraction:
            raise ValueError("give --residual-budget or --residual-fraction, not both")
        if c.action_mode != "outer_loop":
            raise ValueError("--residual-budget bounds an outer-loop residual (--action-mode outer_loop)")
        try:
            residual_budget_acceleration(c.residual_on, c.residual_budget)
        except ValueError as exc:
            raise ValueError(f"--residual-budget: {exc}") from None
    try:
        residual_fractions(c.residual_fraction)
    except ValueError as exc:
        raise ValueError(f"--residual-fraction: {exc}") from None
    if c.action_scale != "box" and (c.residual_on is not None or c.action_mode != "outer_loop"):
        raise ValueError(f"--action-scale {c.action_scale} applies to outer_loop pure learners (no --residual-on)")
    if (c.action_center == "feedforward") != (c.action_scale == "feedback"):
        raise ValueError("--action-center feedforward and --action-scale feedback go together")


def _learning(c: TrainConfig) -> None:
    entropy_options = c.ent_coef != "auto" or c.target_std is not None or c.actor_delay != 0
    if entropy_options and c.algo not in ENTROPY_ALGORITHMS:
        entropy = list(ENTROPY_ALGORITHMS)
        raise ValueError(f"--ent-coef, --target-std and --actor-delay apply to {entropy}, not {c.algo}")
    if not isinstance(c.ent_coef, str) and not (np.isfinite(c.ent_coef) and c.ent_coef > 0.0):
        raise ValueError(f"--ent-coef: must be 'auto', 'auto_X' or a number > 0; got {c.ent_coef!r}")
    if c.target_std is not None and not (np.isfinite(c.target_std) and 0.0 < c.target_std <= 1.0):
        raise ValueError(f"--target-std must be in (0, 1], got {c.target_std}")
    if c.target_std is not None and not isinstance(c.ent_coef, str):
        raise ValueError("--target-std needs a tuned entropy coefficient (--ent-coef auto or auto_X)")
    if c.warmup == "policy" and c.algo not in OFF_POLICY:
        raise ValueError(f"--warmup applies to {list(OFF_POLICY)}, not {c.algo}")
    if not 0.0 <= c.nominal_fraction < 1.0:
        raise ValueError("--nominal-fraction must be in [0, 1)")
    if c.sde == "on" and c.algo not in SDE_ALGORITHMS:
        raise ValueError(f"--sde on applies to {list(SDE_ALGORITHMS)}, not {c.algo}")
    if c.init_from is not None:
        if c.algo not in INIT_FROM_ALGORITHMS:
            raise ValueError(f"--init-from applies to {list(INIT_FROM_ALGORITHMS)}, not {c.algo}")
        try:
            manifest = read_manifest(c.init_from)
        except ValueError as exc:
            raise ValueError(f"--init-from: {exc}") from None
        if manifest.algorithm != c.algo or not manifest.is_student:
            raise ValueError(
                f"--init-from must be a student of puma-train imitate (a {c.algo} actor), got {c.init_from}"
            )
        repeat = manifest["stack"]["env_kwargs"].get("action_repeat", 1)
        if repeat != c.action_repeat:
            raise ValueError(
                f"--action-repeat must be the student's ({repeat}) with --init-from, got {c.action_repeat}"
            )
        if c.residual_on is not None or c.action_scale != "box" or c.action_center != "none":
            raise ValueError(
                "--init-from takes the student's stack: give no --residual-on, --action-scale or --action-center"
            )
    for name in ("ars_noise", "ars_step"):
        value = getattr(c, name)
        if not (np.isfinite(value) and value > 0.0):
            raise ValueError(f"--{_flag(name)} must be a finite number > 0, got {value}")
        if c.algo != "ars" and value != next(f.default for f in fields(c) if f.name == name):
            raise ValueError(f"--{_flag(name)} applies to ars, not {c.algo}")
    if c.terminate_error is not None:
        # The threshold reads ||y - q_ref||, which an output step moves at once: below the largest step
        # it would end episodes for the disturbance, not for what the policy did.
        floor = max(largest_output_step(TRAIN_SCENARIO), largest_output_step(NOMINAL_SCENARIO))
        if not (np.isfinite(c.terminate_error) and c.terminate_error > floor):
            raise ValueError(
                f"--terminate-error must be a finite number of rad above {floor:.3g}, the largest output step"
                f" of {TRAIN_SCENARIO} (||y - q_ref|| jumps by up to that), got {c.terminate_error}"
            )
    if c.obs_blocks is not None:
        _parse_blocks(",".join(c.obs_blocks))
        if c.obs_norm != "fixed":
            raise ValueError("--obs-blocks needs --obs-norm fixed")
    if c.obs_norm == "fixed" and c.init_from is not None:
        raise ValueError("--init-from keeps the student's normalization; give no --obs-norm fixed")
    if c.algo == "ars":
        if c.n_envs not in (None, 1):
            raise ValueError("ars evaluates its candidates one episode at a time: --n-envs 1")
        if c.obs_norm != "fixed":
            # Running statistics move while the candidates play: w + d and w - d would see different inputs.
            raise ValueError("ars pairs its candidates on one episode and needs fixed inputs: --obs-norm fixed")
        if c.residual_init != "default":
            raise ValueError("ars starts at zero weights already (the feedforward or the base law): no --residual-init")
    _curriculum(c)
    _hyperparams(c)
    if c.vec_env == "native" and (reason := native_vector_reason(c)) is not None:
        raise ValueError(f"--vec-env native: {reason}; use --vec-env dummy or auto")


def _hyperparams(c: TrainConfig) -> None:
    if c.hyperparams is None:
        return
    allowed = TUNABLE[c.algo]
    for name, value in json.loads(c.hyperparams).items():
        if name not in allowed:
            raise ValueError(f"--hyperparams: {c.algo} takes {sorted(allowed)}, not {name!r}")
        kind = allowed[name]
        number = isinstance(value, (int, float)) and not isinstance(value, bool) and np.isfinite(value)
        if not number or (kind is int and not isinstance(value, int)):
            raise ValueError(
                f"--hyperparams: {name} must be {'an integer' if kind is int else 'a number'}, got {value!r}"
            )
        if name == "log_std_init":
            continue
        high = 1.0 if name in UNIT_INTERVAL else np.inf
        if not 0.0 < value <= high:
            raise ValueError(f"--hyperparams: {name} must be in (0, {high:g}], got {value!r}")


def _curriculum(c: TrainConfig) -> None:
    if c.curriculum_start is None:
        defaults = option_defaults()
        given = [f"--{_flag(n)}" for n in CURRICULUM_SETTINGS if getattr(c, n) != defaults[n]]
        if given:
            raise ValueError(f"{', '.join(given)} shape a curriculum: give --curriculum-start too")
        return
    ranges = {
        "curriculum_start": (0.0, 1.0, "[0, 1)"),
        "curriculum_step": (0.0, 1.0, "(0, 1]"),
        "curriculum_bar": (0.0, 1.0, "(0, 1]"),
    }
    for name, (low, high, text) in ranges.items():
        value = getattr(c, name)
        inside = low <= value < high if name == "curriculum_start" else low < value <= high
        if not (np.isfinite(value) and inside):
            raise ValueError(f"--{_flag(name)} must be in {text}, got {value}")
    if not (np.isfinite(c.curriculum_rms) and c.curriculum_rms > 0.0):
        raise ValueError(f"--curriculum-rms must be a finite number of rad > 0, got {c.curriculum_rms}")


CURRICULUM_SETTINGS = ("curriculum_step", "curriculum_bar", "curriculum_rms")
"""The options that shape a curriculum once ``--curriculum-start`` turns it on."""


_RULES = (_counts, _residual, _learning)
"""The checks :meth:`TrainConfig.__post_init__` runs, in order."""


# -- the command line ---------------------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add one option per :class:`TrainConfig` field, as its metadata declares it."""
    for spec in fields(TrainConfig):
        meta = spec.metadata
        kwargs: dict[str, Any] = {"help": meta["help"], "dest": spec.name}
        if meta["choices"] is not None:
            kwargs["choices"] = list(meta["choices"])
        if spec.default is MISSING:
            kwargs["required"] = True
        else:
            kwargs["default"] = None  # "not given": the field's own default applies
        if meta["kind"] is int:
            kwargs["type"] = int
        parser.add_argument(f"--{_flag(spec.name)}", **kwargs)


def from_arguments(args: argparse.Namespace) -> TrainConfig:
    """The config of parsed ``puma-train`` options (a ``ValueError`` names the offending option)."""
    given = {spec.name: getattr(args, spec.name) for spec in fields(TrainConfig)}
    return TrainConfig(**{name: value for name, value in given.items() if value is not None})


def configuration_key(manifest: Manifest) -> str:
    """SHA-256 (16 hex digits) of what a model was trained with (algorithm, stack, config), its seed left out.

    The config has every ``puma-train`` option, those its manifest predates at their defaults, so seeds
    trained before and after an option was added still share the key.

    A student of ``puma-train imitate`` is described by its imitation settings; its network action scale
    is left out with the seed, since each seed measures it on its own episodes.
    """
    stack: Any = manifest.get("stack")
    if manifest.is_student:
        # A student's settings; its action scale and the rest are measured from its own seed's episodes.
        derived = ("seed", "samples", "env_steps", "wall_seconds", "history")
        config = {k: v for k, v in manifest.imitation.items() if k not in derived}
        stack = {k: v for k, v in (stack or {}).items() if k != "network_accel"}
    else:
        # An option added after a seed was trained is at its default there: filled in, as a resumed run reads it.
        recorded = {**option_defaults(), **manifest.config}
        config = {k: v for k, v in recorded.items() if k != "seed"}
    described = {"algorithm": manifest.get("algorithm"), "stack": stack, "config": config}
    return hashlib.sha256(canonical_json(described).encode()).hexdigest()[:16]

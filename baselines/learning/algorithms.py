"""What ``puma-train`` changes in the SB3 algorithms: hyperparameters, a warm-started SAC, actor surgery."""

from __future__ import annotations

import io
import json
from typing import Any

import numpy as np

from baselines.learning.config import (
    ENTROPY_ALGORITHMS,
    TrainConfig,
)
from baselines.learning.learned import algorithm_class
from baselines.learning.manifest import read_manifest
from puma_envs.constants import N_JOINTS


def gaussian_entropy(std: float, dims: int = N_JOINTS) -> float:
    """Differential entropy (nats) of an isotropic Gaussian with this std in ``dims`` dimensions."""
    return float(dims * (0.5 * np.log(2.0 * np.pi * np.e) + np.log(std)))


ARS_HYPERPARAMETERS: dict[str, Any] = {"n_delta": 16, "n_top": 8, "n_eval_episodes": 1, "zero_policy": True}
"""ARS (Mania et al. 2018, V1-t: no state filter, the top directions): 16 directions, the best 8
kept; the noise and the step are ``--ars-noise`` and ``--ars-step`` (sb3-contrib's defaults, 0.05
and 0.02, unless given). A zero start is the feedforward alone (with ``--action-center feedforward``)."""

PAIR_SEED_LOW = 1_000_000
"""Episode seeds the paired ARS candidates draw (up to 2**31): above every validation and
evaluation seed (900-919, 1000 and up), so no training episode is one that judges a model."""


def policy_name(config: TrainConfig) -> str:
    """The SB3 policy class name of a config: a linear policy for ARS, an MLP otherwise."""
    return "LinearPolicy" if config.algo == "ars" else "MlpPolicy"


def _paired_ars(base: Any) -> Any:
    """sb3-contrib's ARS with common random numbers: candidates w + d and w - d play the same episode.

    The difference of the two returns then measures d's effect, not the luck of two draws of the
    payload and the model error. Each iteration's episode seeds come from (the model's seed,
    iteration): reproducible for a run, and new after a resume, which is seeded anew as every
    puma-train resume is.
    """
    import copy
    from functools import partial

    import torch
    from stable_baselines3.common.evaluation import evaluate_policy

    class PairedARS(base):  # type: ignore[misc, valid-type]
        def evaluate_candidates(self, candidate_weights: Any, callback: Any, async_eval: Any) -> Any:
            if async_eval is not None:
                raise ValueError("puma-train's ARS evaluates its candidates in one process (no async_eval)")
            rng = np.random.default_rng([int(self.seed or 0), int(self._n_updates)])
            seeds = [int(rng.integers(PAIR_SEED_LOW, 2**31)) for _ in range(self.n_delta)]
            returns = torch.zeros(self.pop_size, device=self.device)
            candidate = copy.deepcopy(self.policy)
            self.ep_info_buffer: Any = []
            callback.on_rollout_start()
            for index in range(self.pop_size):
                candidate.load_from_vector(candidate_weights[index].cpu())
                self.env.seed(seeds[index % self.n_delta])  # w + d_k and w - d_k: one episode
                rewards, lengths = evaluate_policy(  # lists: return_episode_rewards
                    candidate,
                    self.env,
                    n_eval_episodes=self.n_eval_episodes,
                    return_episode_rewards=True,
                    callback=partial(self._trigger_callback, callback=callback, n_envs=self.env.num_envs),
                    warn=False,
                )
                returns[index] = sum(rewards) + self.alive_bonus_offset * sum(lengths)  # type: ignore[arg-type]
                self._mimic_monitor_wrapper(rewards, lengths)
            callback.on_rollout_end()
            return returns

        def _setup_learn(self, *args: Any, **kwargs: Any) -> Any:
            # SB3's load() zeroes ``weights`` in _setup_model and then loads the policy's parameters:
            # resume from the parameters, not from zero.
            self.weights = torch.nn.utils.parameters_to_vector(self.policy.parameters()).detach()
            return super()._setup_learn(*args, **kwargs)

    PairedARS.__name__ = PairedARS.__qualname__ = f"Paired{base.__name__}"
    return PairedARS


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
    if config.algo == "ars":
        return _paired_ars(base)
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


ZERO_INIT_LOG_STD = -3.0
"""Initial log-std of a zero-initialized actor (std 0.05 in the [-1, 1] action box): exploration
small enough that the first residuals do not move the light wrist (Silver et al. 2018)."""


def actor_from_student(model: Any, directory: str, log_std: float = ZERO_INIT_LOG_STD) -> None:
    """Start a new SAC model's actor as the student of ``directory`` (its mean layers), with std exp(log_std).

    The student was fitted in its mean alone; a small spread keeps the first episodes near what it does.
    """
    import torch

    from baselines.learning.learned import verified_model_bytes

    student = algorithm_class("sac").load(io.BytesIO(verified_model_bytes(directory)), device="cpu")
    with torch.no_grad():
        model.actor.latent_pi.load_state_dict(student.actor.latent_pi.state_dict())
        model.actor.mu.load_state_dict(student.actor.mu.state_dict())
        model.actor.log_std.weight.zero_()
        model.actor.log_std.bias.fill_(log_std)


def initial_log_std(config: TrainConfig) -> float:
    """The log-std a zero-initialized actor starts at: ``--hyperparams``' ``log_std_init``, else
    :data:`ZERO_INIT_LOG_STD`."""
    given = json.loads(config.hyperparams or "{}")
    return float(given.get("log_std_init", ZERO_INIT_LOG_STD))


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
    """The algorithm's keyword arguments (SB3 defaults where not named), ``--hyperparams`` over puma-train's own."""
    own = _own_hyperparameters(config)
    if config.hyperparams is None:
        return own
    given = json.loads(config.hyperparams)
    if "log_std_init" in given:
        own["policy_kwargs"] = {**own["policy_kwargs"], "log_std_init": given.pop("log_std_init")}
    return {**own, **given}


def _own_hyperparameters(config: TrainConfig) -> dict[str, Any]:
    if config.algo == "ars":
        # A linear map with a bias, u = W obs + b, clipped to the action box (not squashed).
        linear = {"with_bias": True, "squash_output": False}
        return {
            **ARS_HYPERPARAMETERS,
            "delta_std": config.ars_noise,
            "learning_rate": config.ars_step,
            "seed": config.seed,
            "device": "cpu",
            "verbose": 0,
            "policy_kwargs": linear,
        }
    policy_kwargs: dict[str, Any] = {"net_arch": list(config.net)}
    if config.init_from is not None:
        import torch

        # The student's actor: its layers and tanh activations.
        policy_kwargs = {
            "net_arch": read_manifest(config.init_from).imitation["net"],
            "activation_fn": torch.nn.Tanh,
        }
    common = {"gamma": 0.98, "seed": config.seed, "device": "cpu", "verbose": 0, "policy_kwargs": policy_kwargs}
    if config.sde == "on":
        common["use_sde"] = True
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

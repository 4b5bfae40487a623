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
import json
import os
import platform
import shlex
import shutil
import subprocess
import sys
import time
from collections.abc import Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from baselines.evaluate import run_episode
from baselines.learning.config import (
    ENTROPY_ALGORITHMS,
    NOMINAL_SCENARIO,
    TRAIN_SCENARIO,
    TrainConfig,
    add_arguments,
    from_arguments,
)
from baselines.learning.exported import evaluation_setup, fixed_order, numerics_of
from baselines.learning.learned import (
    MANIFEST,
    MODEL_ZIP,
    LearnedPolicy,
    ObservationNormalizer,
    algorithm_class,
    content_sha256,
    sha256_of,
)
from controllers.residual import ResidualCost
from puma_envs.constants import N_JOINTS
from puma_envs.mix import ScenarioMix

RESUME_SEED_STRIDE = 100_000
"""Env seed offset per resume (see :func:`make_training_env`)."""

CHECKPOINT = "checkpoint"
BEST = "best"
BEST_JSON = "best.json"


def parse_args(argv: Sequence[str] | None) -> tuple[TrainConfig, Path, bool]:
    """``puma-train``'s options: a checked :class:`~baselines.learning.config.TrainConfig`, the output, progress."""
    parser = argparse.ArgumentParser(
        prog="puma-train", description="Train an SB3 agent on the puma-envs train scenario"
    )
    parser.add_argument("--out", type=Path, required=True, help="output directory (rerun to resume)")
    add_arguments(parser)
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    try:
        config = from_arguments(args)
    except ValueError as exc:
        parser.error(str(exc))
    return config, args.out, not args.no_progress


MONITOR_KEYWORDS = ("return_tracking", "return_effort", "return_divergence")
"""Info keys the training monitor logs per episode."""

NATIVE_MONITOR = "monitor_vec"
"""The native vector env's monitor file (every env's episodes; ``monitor_0`` holds env 0's of a DummyVecEnv)."""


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

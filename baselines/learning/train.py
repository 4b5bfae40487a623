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
import json
import shlex
import shutil
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from baselines.learning.algorithms import (
    actor_from_student,
    hyperparameters,
    initial_log_std,
    policy_name,
    training_class,
    zero_initial_actor,
)
from baselines.learning.artifacts import git_commit, plot_training_curve, save_model, swap_in, versions, write_json
from baselines.learning.config import (
    TrainConfig,
    add_arguments,
    from_arguments,
    settings_differ,
)
from baselines.learning.exported import fixed_order
from baselines.learning.learned import LearnedPolicy, ObservationNormalizer, sha256_of
from baselines.learning.manifest import MANIFEST, MODEL_ZIP, RL_TRAINER, read_manifest, sealed, training_budget
from baselines.learning.observation_scale import fixed_normalize
from baselines.learning.training_env import RESUME_SEED_STRIDE, make_training_env
from baselines.learning.validation import succeeded, validate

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


class Trainer:
    """Runs one config into one output directory, resuming what is there."""

    def __init__(
        self,
        config: TrainConfig,
        out: Path,
        progress: bool,
        command: str = "",
        on_validation: Callable[[dict[str, Any], dict[str, Any]], None] | None = None,
    ) -> None:
        """``on_validation(entry, result)`` hears each validation (its history entry and :func:`validate`'s
        result) once it is recorded; what it raises stops the run there (a tuner's pruning)."""
        self.on_validation = on_validation
        self.config = config
        self.command = command
        self.out = out
        self.progress = progress
        self.stack = config.stack()
        self.state: dict[str, Any] = {"num_timesteps": 0, "history": [], "best": None, "resumes": 0}
        if config.curriculum_start is not None:
            self.state["difficulty"] = config.curriculum_start

    # -- checkpoints -------------------------------------------------------------------
    def _check_config(self) -> None:
        path = self.out / "config.json"
        mine = self.config.to_json()
        if path.exists():
            diff = settings_differ(self.config, json.loads(path.read_text()))
            if diff:
                raise SystemExit(
                    f"puma-train: {self.out} holds a run with other settings ({', '.join(diff)});"
                    " use another --out or the same options"
                )
            write_json(path, mine)
        else:
            self.out.mkdir(parents=True, exist_ok=True)
            write_json(path, mine)

    def _save_checkpoint(self, model: Any, venv: Any) -> None:
        """Model, replay buffer, normalization and progress, swapped in as one directory."""
        self.state["num_timesteps"] = int(model.num_timesteps)

        def write(tmp: Path) -> None:
            save_model(model, tmp / MODEL_ZIP)
            if hasattr(model, "replay_buffer") and model.replay_buffer is not None:
                model.save_replay_buffer(tmp / "replay_buffer.pkl")
            venv.save(str(tmp / "vecnormalize.pkl"))
            write_json(tmp / "state.json", self.state)

        swap_in(self.out, CHECKPOINT, write)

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
            venv = make_training_env(self.config, self.out, self.state["resumes"], difficulty=self.difficulty)
            venv = VecNormalize.load(str(checkpoint / "vecnormalize.pkl"), venv)
            # A student's normalization and fixed scales stay frozen.
            venv.training = self.config.init_from is None and self.config.obs_norm == "running"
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
        if self.config.obs_norm == "fixed":
            venv = fixed_normalize(venv, self.stack, self.config.obs_blocks)
        else:
            venv = VecNormalize(venv, norm_obs=True, norm_reward=False, clip_obs=10.0, gamma=0.98)
        params = hyperparameters(self.config)
        if self.config.init_from is not None:
            # The student's normalization, frozen: its actor was fitted on exactly these inputs.
            student = ObservationNormalizer.from_json(read_manifest(self.config.init_from)["normalization"])
            rms: Any = venv.obs_rms
            rms.mean, rms.var = student.mean.copy(), student.var.copy()
            venv.clip_obs, venv.epsilon, venv.training = student.clip, student.epsilon, False
        model = cls(policy_name(self.config), venv, tensorboard_log=str(self.out / "tb"), **params)
        if self.config.residual_init == "zero":
            zero_initial_actor(model, initial_log_std(self.config))
        if self.config.init_from is not None:
            actor_from_student(model, self.config.init_from)
        return model, venv

    # -- validation --------------------------------------------------------------------
    @property
    def difficulty(self) -> float | None:
        """The curriculum's difficulty now (None: no curriculum, full difficulty)."""
        return self.state.get("difficulty")

    def _validate(self, model: Any, venv: Any) -> None:
        normalizer = ObservationNormalizer.from_vec_normalize(venv)
        # Validated as it will be evaluated: by the fixed-order pass, not by torch (baselines.learning.exported).
        policy = LearnedPolicy(fixed_order(model), self.stack, normalizer, name="validation")
        d = self.difficulty
        result = validate(policy, self.config.validation_pairs(), d)
        mean_return = float(np.mean(result["returns"]))
        entry = {
            "timesteps": int(model.num_timesteps),
            "mean_return": mean_return,
            "mean_rms_error": float(np.mean(result["rms_error"])),
            "wall_time": time.time(),
        }
        entry["diverged"] = int(sum(result["diverged"]))
        if d is not None:
            entry["difficulty"] = d
            entry["success"] = succeeded(result, self.config.curriculum_rms)
        self.state["history"].append(entry)
        if hasattr(model, "_logger"):  # set up by learn(); absent when a finished run is only finalized
            model.logger.record("validation/mean_return", mean_return)
            model.logger.record("validation/mean_rms_error_norm_rad", entry["mean_rms_error"])
            if d is not None:
                model.logger.record("curriculum/difficulty", d)
        best = self.state.get("best")
        # Returns at different difficulties do not compare: the highest difficulty reached ranks first.
        if best is None or (1.0 if d is None else d, mean_return) > (best.get("difficulty", 1.0), best["mean_return"]):
            self.state["best"] = {**entry, "validation": result, "normalization": normalizer.to_json()}

            def write(tmp: Path) -> None:
                # The zip and the statistics it needs travel together, whatever is killed when.
                save_model(model, tmp / MODEL_ZIP)
                write_json(tmp / BEST_JSON, self.state["best"])

            swap_in(self.out, BEST, write)
        if d is not None and d < 1.0 and entry["success"] >= self.config.curriculum_bar:
            # Raised after the validation that earned it; the training episodes follow from their next reset.
            self.state["difficulty"] = min(1.0, d + self.config.curriculum_step)
            venv.env_method("set_difficulty", self.state["difficulty"])
        if self.on_validation is not None:
            self.on_validation(entry, result)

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
        from stable_baselines3.common.callbacks import CallbackList

        from baselines.learning.callbacks import CheckpointCallback, ValidationCallback

        torch.set_num_threads(1)  # two runs share this machine's two cores
        self._check_config()
        model, venv = self._load_or_create()
        # Every invocation and where it started: a resumed model's history is part of its provenance.
        self.state.setdefault("invocations", []).append(
            {
                "command": self.command,
                "at_timesteps": int(model.num_timesteps),
                "time": time.time(),
                "git_commit": git_commit(),
            }
        )
        config = self.config
        # Validation before the checkpoint on a step that is due for both, so the checkpoint holds the history.
        hooks = CallbackList(
            [
                ValidationCallback(config.eval_every, self._next(config.eval_every), lambda m: self._validate(m, venv)),
                CheckpointCallback(
                    config.checkpoint_every,
                    self._next(config.checkpoint_every),
                    lambda m: self._save_checkpoint(m, venv),
                    at_rollout_start=config.algo == "ars",  # between iterations, never inside one
                ),
            ]
        )
        remaining = config.timesteps - model.num_timesteps
        if remaining > 0:
            model.learn(
                total_timesteps=remaining,
                callback=hooks,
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
        fields = {
            "algorithm": self.config.algo,
            "stack": self.stack.to_json(),
            "normalization": best["normalization"],
            "sha256": sha256_of(self.out / MODEL_ZIP),
            "config": self.config.to_json(),
            "hyperparameters": {k: v for k, v in hyperparameters(self.config).items() if k != "device"},
            # The configuration as one command; the literal invocations (with resumes) follow.
            "command": self.config.command(self.out),
            "invocations": self.state["invocations"],
            "resumes": self.state.get("resumes", 0),
            "seed": self.config.seed,
            "versions": versions(),
            "selected_at_timesteps": best["timesteps"],
            "total_timesteps": self.state["num_timesteps"],
            "validation": best["validation"],
            "history": self.state["history"],
        }
        if self.difficulty is not None:
            # Where the curriculum got to; each history entry has the difficulty it was validated at.
            fields["difficulty"] = self.difficulty
        if self.config.init_from is not None:
            # Imitation + RL: the student's cost is part of this model's (training_budget adds it).
            fields["student_budget"] = training_budget(read_manifest(self.config.init_from))
        manifest = sealed(RL_TRAINER, fields)
        write_json(self.out / MANIFEST, manifest.data)
        plot_training_curve(self.out)
        return self.out


def main(argv: Sequence[str] | None = None) -> int:
    """Train one configuration (``puma-train [options]``; the subcommands are :mod:`baselines.learning.cli`'s)."""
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

"""Imitation: a pure network policy trained by behaviour cloning or DAgger from a classical law or a model.

The student is the actor of an SB3 SAC model (an MLP, tanh-squashed), so it is saved
as an ordinary model directory: ``load_policy``, ``compare`` and ``evaluate`` read it
as they read any model, and ``puma-train --init-from`` can fine-tune it with RL.

The loop is DAgger (Ross, Gordon and Bagnell, 2011) written out here rather than
taken from ``imitation``: the expert is a classical law that must see the states the
student visits *and the accelerations the student applied* (a disturbance observer's
or an adaptive law's estimates follow what was applied), and the student is an SB3
actor with this package's stack, normalization and manifest. Round 0 is the expert's
own episodes (behaviour cloning stops there); each later round the student acts, the
expert labels every observation it meets, the data are aggregated and the student is
refitted on all of them.

A run is resumable: after every round it rewrites ``checkpoint.pt`` in its output
directory with the student after each round, the optimizer and the batch RNG, a few MB
whatever the data's size. Run again with the same config, it replays the recorded rounds'
episodes (the data are a function of those students and the seeds), checks them against
their recorded digests and goes on, so a resumed run ends with the model an uninterrupted
one writes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from baselines.learning.artifacts import save_model, versions, write_json
from baselines.learning.config import MAX_TRAIN_SEED, TRAIN_SCENARIO, VALIDATION_SEEDS
from baselines.learning.learned import LearnedPolicy, ObservationNormalizer, load_policy, sha256_of
from baselines.learning.manifest import IMITATION_TRAINER, MANIFEST, MODEL_ZIP, sealed
from baselines.learning.stack import PolicyStack
from controllers.registry import CONTROLLER_NAMES, make_policy
from puma_envs import DEFAULT_ENV_ID
from puma_envs.config import OBSERVATION_EXTRAS

IMITATION_METHODS = ("bc", "dagger")
"""``bc``: fit the expert's own episodes; ``dagger``: then rounds in which the student acts and the expert labels."""

ACTION_MARGIN = 2.0
"""The network's action scale per joint: this times the largest |expert action - centre| of round 0."""

NORMALIZER_CLIP = 10.0
"""Clip bound of the normalized observation (VecNormalize's default)."""

CHECKPOINT = "checkpoint.pt"
"""An unfinished run's state in its output directory; rewritten after every round, removed when the model is."""


@dataclass(frozen=True)
class ImitationConfig:
    """What ``puma-train imitate`` trains; checked when built.

    Attributes:
        expert: A registered classical law (:data:`~controllers.registry.CONTROLLER_NAMES`) or a model directory.
        method: One of :data:`IMITATION_METHODS`.
        seed: Seed of the student's initialization, its episodes and its batches (0-899).
        action_repeat: Control periods per action (the policy period is this many ms).
        observation_extras: Extra observation blocks the student sees (``tracking_error`` gives it the errors).
        action_center: ``feedforward`` (u = qdd_ref + scale a) or ``none`` (the action box's middle).
        net: Hidden layer sizes of the student.
        rounds: DAgger rounds after round 0 (ignored by ``bc``).
        episodes: Episodes per round (``train`` scenario, seeds drawn below 900).
        epochs: Passes over the aggregated data after each round.
        batch_size: Minibatch size.
        learning_rate: Adam's step size.
        validation_episodes: Validation episodes at the end (``train`` seeds 900 and up, never trained on).
        dataset: A Minari dataset directory (``puma-bench record``) used as round 0 instead of the
            expert's own episodes; its observations must be the student's.
    """

    expert: str
    method: str = "dagger"
    seed: int = 0
    action_repeat: int = 10
    observation_extras: tuple[str, ...] = ("tracking_error",)
    action_center: str = "feedforward"
    net: tuple[int, ...] = (256, 256)
    rounds: int = 8
    episodes: int = 16
    epochs: int = 20
    batch_size: int = 256
    learning_rate: float = 1e-3
    validation_episodes: int = 5
    dataset: str | None = None
    scenario: str = field(default=TRAIN_SCENARIO, init=False)

    def __post_init__(self) -> None:
        if self.method not in IMITATION_METHODS:
            raise ValueError(f"method must be one of {IMITATION_METHODS}, got {self.method!r}")
        if self.expert not in CONTROLLER_NAMES and not (Path(self.expert) / MANIFEST).is_file():
            raise ValueError(
                f"expert must be a classical law {list(CONTROLLER_NAMES)} or a model directory, got {self.expert!r}"
            )
        for name, low, high in (
            ("seed", 0, MAX_TRAIN_SEED),
            ("action_repeat", 1, 100),
            ("rounds", 0, 100),
            ("episodes", 1, 10_000),
            ("epochs", 1, 10_000),
            ("batch_size", 1, 1 << 20),
            ("validation_episodes", 1, len(VALIDATION_SEEDS)),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                raise ValueError(f"{name} must be an integer in [{low}, {high}], got {value!r}")
        if not (isinstance(self.learning_rate, float) and 0.0 < self.learning_rate < 1.0):
            raise ValueError(f"learning_rate must be a float in (0, 1), got {self.learning_rate!r}")
        if not self.net or any(isinstance(n, bool) or not isinstance(n, int) or n < 1 for n in self.net):
            raise ValueError(f"net must be positive layer sizes, got {self.net!r}")
        unknown = [name for name in self.observation_extras if name not in OBSERVATION_EXTRAS]
        if unknown:
            raise ValueError(f"observation_extras must be from {list(OBSERVATION_EXTRAS)}, got {unknown}")
        if self.dataset is not None:
            self._check_dataset(Path(self.dataset))
        # The stack checks the action centre and the observation extras.
        self.stack(np.ones(6))

    def _check_dataset(self, directory: Path) -> None:
        """A recorded dataset must hold the student's observations: its env, action repeat and extras."""
        from baselines.datasets import DATASET_FILE

        try:
            summary = json.loads((directory / DATASET_FILE).read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(
                f"dataset must be a directory written by puma-bench record ({DATASET_FILE}: {exc})"
            ) from exc
        kwargs = summary.get("env_kwargs", {})
        theirs = (summary.get("env_id"), kwargs.get("action_repeat", 1), tuple(kwargs.get("observation_extras", ())))
        mine = (DEFAULT_ENV_ID, self.action_repeat, tuple(self.observation_extras))
        if theirs != mine:
            raise ValueError(
                f"dataset {directory} was recorded with (env id, action_repeat, observation_extras) = {theirs};"
                f" the student needs {mine} (record with --env-kwargs to match)"
            )

    def stack(self, network_accel: np.ndarray) -> PolicyStack:
        """The student's stack for a network action scale (rad/s^2 per joint)."""
        return PolicyStack(
            env_id=DEFAULT_ENV_ID,
            env_kwargs={
                "scenario": TRAIN_SCENARIO,
                "action_repeat": self.action_repeat,
                "observation_extras": tuple(self.observation_extras),
            },
            network_accel=tuple(float(x) for x in network_accel),
            action_center=self.action_center,
        )

    def to_json(self) -> dict[str, Any]:
        data = dataclasses.asdict(self)
        data["observation_extras"] = list(self.observation_extras)
        data["net"] = list(self.net)
        return data


@dataclass
class Demonstrations:
    """Aggregated (observation, expert action) pairs; raw env units, one row per policy step."""

    observations: list[np.ndarray] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)

    def add(self, obs: np.ndarray, action: np.ndarray) -> None:
        self.observations.append(np.asarray(obs, dtype=np.float64))
        self.actions.append(np.asarray(action, dtype=np.float64))

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.observations), np.array(self.actions)

    def digest(self, start: int = 0, stop: int | None = None) -> str:
        """SHA-256 of rows ``start:stop`` (observations, then actions, float64 bytes)."""
        h = hashlib.sha256()
        for rows in (self.observations[start:stop], self.actions[start:stop]):
            for row in rows:
                h.update(np.ascontiguousarray(row, dtype=np.float64).tobytes())
        return h.hexdigest()

    def __len__(self) -> int:
        return len(self.actions)


class Expert:
    """The teacher: a classical law built for each episode's env, or a loaded model; labels raw observations.

    A classical law is told the acceleration the student applied (``ControllerPolicy.applied``), so a
    stateful law (an observer, adaptive estimates) follows the episode the student drives.
    """

    def __init__(self, spec: str) -> None:
        self.spec = spec
        self._model: LearnedPolicy | None = None if spec in CONTROLLER_NAMES else load_policy(spec)
        self._law: Any = None

    def start(self, env: gym.Env) -> None:
        """A new episode in ``env``."""
        if self._model is None:
            self._law = make_policy(self.spec, env)

    def label(self, obs: np.ndarray, first: bool) -> np.ndarray:
        """The expert's raw action at this observation (rad/s^2)."""
        policy: Any = self._law if self._model is None else self._model
        action, _ = policy.predict(obs, episode_start=np.array([first]), deterministic=True)
        return np.asarray(action, dtype=np.float64)

    def applied(self, u: np.ndarray) -> None:
        """Tell a stateful law which acceleration the actuators were asked for instead of its own."""
        if self._law is not None and self._law.uses_applied:
            self._law.applied(u)


def episode_seeds(seed: int, round_index: int, count: int) -> list[int]:
    """``train`` reset seeds of one round: drawn below 900 (never a validation or evaluation seed)."""
    rng = np.random.default_rng([seed, round_index])
    return rng.integers(0, MAX_TRAIN_SEED + 1, size=count).tolist()


def run_round(
    env: gym.Env,
    expert: Expert,
    act: Callable[[np.ndarray], np.ndarray] | None,
    seeds: Sequence[int],
    data: Demonstrations,
) -> dict[str, float]:
    """Episodes in which ``act`` drives (None: the expert) and the expert labels every observation.

    Returns:
        Episodes, steps and how many episodes diverged.
    """
    steps = diverged = 0
    space: Any = env.action_space
    bound = np.asarray(space.high, dtype=np.float64)
    for seed in seeds:
        obs, _ = env.reset(seed=int(seed))
        expert.start(env)
        first = True
        while True:
            label = expert.label(obs, first)
            data.add(obs, label)
            action = label if act is None else np.clip(act(obs), -bound, bound)
            if act is not None:
                expert.applied(action)
            obs, _, terminated, truncated, _ = env.step(action)
            first, steps = False, steps + 1
            if terminated or truncated:
                diverged += int(terminated)
                break
    return {"episodes": len(seeds), "steps": steps, "diverged": diverged}


class Student:
    """The SAC actor being fitted: network action a = tanh(mu(normalized obs)), raw action = centre + scale a."""

    def __init__(
        self, config: ImitationConfig, env: gym.Env, network_accel: np.ndarray, normalizer: ObservationNormalizer
    ) -> None:
        import torch
        from stable_baselines3 import SAC

        center = config.stack(np.ones(6)).center(env)
        self.network_accel = np.asarray(network_accel, dtype=np.float64)
        self.stack = config.stack(self.network_accel)
        self.normalizer = normalizer
        network_env = self.stack.network_env(env)
        torch.manual_seed(config.seed)
        self.model = SAC(
            "MlpPolicy",
            network_env,
            policy_kwargs={"net_arch": list(config.net), "activation_fn": torch.nn.Tanh},
            seed=config.seed,
            device="cpu",
            buffer_size=1,
            learning_starts=0,
        )
        self._offset, self._scale = self.stack.action_map(env)
        self._center = center
        self._optimizer = torch.optim.Adam(self._actor_parameters(), lr=config.learning_rate)
        self._rng = np.random.default_rng([config.seed, 1])
        self._policy: LearnedPolicy | None = None
        self.config = config

    @classmethod
    def for_demonstrations(
        cls, config: ImitationConfig, env: gym.Env, observations: np.ndarray, targets: np.ndarray
    ) -> Student:
        """A student whose action scale and normalization are set by round 0's data (and then frozen)."""
        center = config.stack(np.ones(6)).center(env)
        residual = targets - (observations[:, center] if center is not None else 0.0)
        network_accel = np.maximum(ACTION_MARGIN * np.max(np.abs(residual), axis=0), 1e-3)
        mean, var = observations.mean(axis=0), observations.var(axis=0)
        return cls(config, env, network_accel, ObservationNormalizer(mean, var, NORMALIZER_CLIP, 1e-8))

    def actor_state(self) -> dict[str, Any]:
        """The actor's weights (a copy: later fits do not change it)."""
        return {k: v.detach().clone() for k, v in self.model.policy.actor.state_dict().items()}

    def load_actor(self, state: dict[str, Any]) -> None:
        """Set the actor's weights in place (the student's policy follows)."""
        self.model.policy.actor.load_state_dict(state)

    def training_state(self) -> dict[str, Any]:
        """What a fit carries from one round to the next: Adam's state and the batch RNG's (JSON text)."""
        return {"optimizer": self._optimizer.state_dict(), "rng": json.dumps(self._rng.bit_generator.state)}

    def restore_training(self, optimizer: dict[str, Any], rng: dict[str, Any]) -> None:
        """Continue from a :meth:`training_state` (its RNG state decoded)."""
        self._optimizer.load_state_dict(optimizer)
        self._rng.bit_generator.state = rng

    def _actor_parameters(self) -> list[Any]:
        actor = self.model.policy.actor
        return [*actor.latent_pi.parameters(), *actor.mu.parameters()]

    def network_targets(self, observations: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """The expert's actions as network actions in [-1, 1] (clipped where the scale is exceeded)."""
        center = observations[:, self._center] if self._center is not None else 0.0
        return np.clip((actions - self._offset - center) / self._scale, -1.0, 1.0)

    def fit(self, observations: np.ndarray, actions: np.ndarray) -> float:
        """``epochs`` passes of MSE on tanh(mu(obs)) against the network targets; returns the last epoch's loss."""
        import torch

        actor = self.model.policy.actor
        x = torch.as_tensor(self.normalizer(observations), dtype=torch.float32)
        y = torch.as_tensor(self.network_targets(observations, actions), dtype=torch.float32)
        n, loss_sum = len(x), 0.0
        for _ in range(self.config.epochs):
            order = torch.as_tensor(self._rng.permutation(n))
            loss_sum = 0.0
            for start in range(0, n, self.config.batch_size):
                batch = order[start : start + self.config.batch_size]
                prediction = torch.tanh(actor.mu(actor.latent_pi(x[batch])))
                loss = torch.mean((prediction - y[batch]) ** 2)
                self._optimizer.zero_grad()
                loss.backward()
                self._optimizer.step()
                loss_sum += loss.item() * len(batch)
        return loss_sum / n

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The student's raw action (rad/s^2) at a raw observation."""
        return self.policy().predict(obs)[0]

    def policy(self) -> LearnedPolicy:
        """The student as a loaded model would be (the same normalization and action map)."""
        if self._policy is None:
            self._policy = LearnedPolicy(self.model, self.stack, self.normalizer, "student")
        return self._policy


def train_student(config: ImitationConfig, out: Path, log: Callable[[str], None] = print) -> Path:
    """Train by ``config.method`` and write a model directory into ``out`` (model.zip, manifest.json).

    Resumes from ``out``'s :data:`CHECKPOINT` when there is one (it must have been written for ``config``).

    Returns:
        ``out``.

    Raises:
        ValueError: ``out`` already holds a model, or its checkpoint is another config's or does not replay.
    """
    if (out / MANIFEST).exists():
        raise ValueError(f"{out} already holds a model; choose another out directory")
    saved = read_checkpoint(out / CHECKPOINT, config) if (out / CHECKPOINT).exists() else None
    started = time.monotonic()
    env = config.stack(np.ones(6)).make_env()
    expert = Expert(config.expert)
    data = Demonstrations()
    history: list[dict[str, Any]] = [_first_round(config, env, expert, data)]
    if saved is None:
        student = Student.for_demonstrations(config, env, *data.arrays())
        history[0]["loss"] = student.fit(*data.arrays())
        actors, digests, wall_before = [student.actor_state()], [data.digest()], 0.0
        log(f"imitate: round 0, {len(data)} samples, loss {history[0]['loss']:.3g}")
    else:
        student, actors, digests, wall_before = _resume(config, env, expert, data, history, saved)
        log(f"imitate: resumed {out} after round {len(actors) - 1}, {len(data)} samples")
    out.mkdir(parents=True, exist_ok=True)
    write_checkpoint(
        out / CHECKPOINT, config, student, history, actors, digests, wall_before + time.monotonic() - started
    )
    rounds = config.rounds if config.method == "dagger" else 0
    for r in range(len(actors), rounds + 1):
        before = len(data)
        stats = run_round(env, expert, student.act, episode_seeds(config.seed, r, config.episodes), data)
        loss = student.fit(*data.arrays())
        history.append({"round": r, **stats, "loss": loss})
        actors.append(student.actor_state())
        digests.append(data.digest(before))
        elapsed = wall_before + time.monotonic() - started
        write_checkpoint(out / CHECKPOINT, config, student, history, actors, digests, elapsed)
        diverged = f"{stats['diverged']}/{stats['episodes']} diverged"
        log(f"imitate: round {r}, {diverged}, {len(data)} samples, loss {loss:.3g}")
    env.close()
    elapsed = wall_before + time.monotonic() - started
    manifest = _write_student(config, out, student, history, len(data), elapsed)
    (out / CHECKPOINT).unlink()
    steps, rms = manifest["total_timesteps"], manifest["validation"]["rms_error"]
    log(f"imitate: {out} done in {elapsed:.0f} s: {steps} env steps, validation RMS {rms}")
    return out


def _first_round(config: ImitationConfig, env: gym.Env, expert: Expert, data: Demonstrations) -> dict[str, Any]:
    """Round 0 into ``data``: the recorded dataset, or the expert's own episodes; returns its history entry."""
    if config.dataset is not None:
        from baselines.datasets import read_demonstrations

        for obs, action in zip(*read_demonstrations(Path(config.dataset)), strict=True):
            data.add(obs, action)
        return {"round": 0, "source": "dataset", "steps": len(data)}
    return {"round": 0, **run_round(env, expert, None, episode_seeds(config.seed, 0, config.episodes), data)}


def _resume(
    config: ImitationConfig,
    env: gym.Env,
    expert: Expert,
    data: Demonstrations,
    history: list[dict[str, Any]],
    saved: dict[str, Any],
) -> tuple[Student, list[dict[str, Any]], list[str], float]:
    """Rebuild a checkpointed run: the student as it was, and ``data`` by replaying each round's driver.

    ``data`` holds round 0 on entry; ``history`` is replaced by the recorded one.

    Raises:
        ValueError: A replayed round's data differ from the recorded digest.
    """
    normalizer = ObservationNormalizer.from_json(saved["normalization"])
    student = Student(config, env, np.asarray(saved["network_accel"]), normalizer)
    actors, digests = saved["actors"], saved["digests"]
    starts = [0]
    for r in range(1, len(actors)):
        student.load_actor(actors[r - 1])
        starts.append(len(data))
        run_round(env, expert, student.act, episode_seeds(config.seed, r, config.episodes), data)
    stops = [*starts[1:], len(data)]
    bad = [r for r, (a, b, d) in enumerate(zip(starts, stops, digests, strict=True)) if data.digest(a, b) != d]
    if bad:
        raise ValueError(
            f"the checkpoint's rounds {bad} replay to other data than were recorded (another machine's"
            f" numerics or another code version); delete {CHECKPOINT} to start the run again"
        )
    student.load_actor(actors[-1])
    student.restore_training(saved["optimizer"], saved["rng"])
    history[:] = saved["history"]
    return student, list(actors), list(digests), float(saved["wall_seconds"])


def write_checkpoint(
    path: Path,
    config: ImitationConfig,
    student: Student,
    history: Sequence[dict[str, Any]],
    actors: Sequence[dict[str, Any]],
    digests: Sequence[str],
    wall_seconds: float,
) -> None:
    """Save an unfinished run after a round (replaced atomically, so a kill leaves the previous one).

    Args:
        actors: The student's weights after each round so far (round r's data were collected by ``actors[r - 1]``).
        digests: Each round's data digest (:meth:`Demonstrations.digest`), checked when they are replayed.
        wall_seconds: Training time so far, over every invocation (s).
    """
    import torch

    state = {
        "format": 1,
        "config": json.dumps(config.to_json(), sort_keys=True),
        "history": json.dumps(list(history)),
        "digests": list(digests),
        "wall_seconds": float(wall_seconds),
        "network_accel": json.dumps(student.network_accel.tolist()),
        "normalization": json.dumps(student.normalizer.to_json()),
        "actors": list(actors),
        **student.training_state(),
    }
    partial = path.with_name(path.name + ".partial")
    torch.save(state, partial)
    os.replace(partial, path)


def read_checkpoint(path: Path, config: ImitationConfig) -> dict[str, Any]:
    """A checkpoint written by :func:`write_checkpoint` for ``config``, its JSON fields decoded.

    Raises:
        ValueError: It cannot be read, or it was written for another config (the differing fields are named).
    """
    import torch

    try:
        state = torch.load(path, weights_only=True)
        theirs = json.loads(state["config"])
    except (OSError, RuntimeError, KeyError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path} is not an imitation checkpoint ({exc}); delete it to start again") from exc
    mine = json.loads(json.dumps(config.to_json(), sort_keys=True))
    differ = sorted(k for k in mine.keys() | theirs.keys() if mine.get(k) != theirs.get(k))
    if differ:
        raise ValueError(
            f"{path} was written for another config (differs in {differ}: "
            f"{ {k: theirs.get(k) for k in differ} }); resume with those settings or choose another out directory"
        )
    return {
        **state,
        "history": json.loads(state["history"]),
        "network_accel": json.loads(state["network_accel"]),
        "normalization": json.loads(state["normalization"]),
        "rng": json.loads(state["rng"]),
    }


def _write_student(
    config: ImitationConfig,
    out: Path,
    student: Student,
    history: Sequence[dict[str, Any]],
    samples: int,
    elapsed: float,
) -> dict[str, Any]:
    """model.zip and manifest.json for the trained student, its validation and its training curve.

    Returns:
        The manifest as written.
    """
    from baselines.learning.validation import validate

    save_model(student.model, out / MODEL_ZIP)
    env_steps = sum(int(h.get("steps", 0)) for h in history)
    fields = {
        "algorithm": "sac",
        "stack": student.stack.to_json(),
        "normalization": student.normalizer.to_json(),
        "sha256": sha256_of(out / MODEL_ZIP),
        "imitation": {
            **config.to_json(),
            "samples": samples,
            "env_steps": env_steps,
            "wall_seconds": elapsed,
            "history": list(history),
        },
        "hyperparameters": {k: config.to_json()[k] for k in ("net", "epochs", "batch_size", "learning_rate")},
        "history": list(history),
        "command": imitation_command(config, out),
        "seed": config.seed,
        "versions": versions(),
        "total_timesteps": env_steps,
        "selected_at_timesteps": env_steps,  # the student after its last round
    }
    manifest = sealed(IMITATION_TRAINER, fields).data
    write_json(out / MANIFEST, manifest)
    # Validated as it loads (the fixed-order network), so the recorded returns replay bit for bit.
    pairs = [(TRAIN_SCENARIO, s) for s in VALIDATION_SEEDS[: config.validation_episodes]]
    manifest["validation"] = validate(load_policy(out), pairs)
    write_json(out / MANIFEST, manifest)
    plot_rounds(out, history)
    return manifest


def plot_rounds(directory: Path, history: Sequence[dict[str, Any]]) -> None:
    """``training_curve.png``: the fit's loss and the student's diverged episodes, round by round."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rounds = [h["round"] for h in history]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.2))
    ax1.semilogy(rounds, [h["loss"] for h in history], "o-")
    ax1.set(xlabel="round (0: the expert's episodes)", ylabel="fit loss (MSE, network units)")
    ax2.bar(rounds, [h.get("diverged", 0) for h in history], color="tab:red")
    ax2.set(xlabel="round", ylabel="diverged episodes (student acting)")
    fig.suptitle(f"{directory.name}: {sum(int(h.get('steps', 0)) for h in history):,} env steps")
    fig.tight_layout()
    fig.savefig(directory / "training_curve.png", dpi=110)
    plt.close(fig)


def imitation_command(config: ImitationConfig, out: Path) -> str:
    """The one ``puma-train imitate`` command that trains this config again."""
    defaults = ImitationConfig(config.expert)
    parts = ["puma-train", "imitate", "--out", str(out), "--expert", config.expert]
    for f in dataclasses.fields(ImitationConfig):
        if not f.init or f.name == "expert":
            continue
        value = getattr(config, f.name)
        if value != getattr(defaults, f.name):
            text = ",".join(map(str, value)) if isinstance(value, tuple) else str(value)
            parts += [f"--{f.name.replace('_', '-')}", text]
    return " ".join(parts)


def _tuple_of(kind: Callable[[str], Any]) -> Callable[[str], tuple[Any, ...]]:
    def parse(text: str) -> tuple[Any, ...]:
        return tuple(kind(part) for part in text.split(",") if part)

    return parse


def main(argv: Sequence[str]) -> int:
    """``puma-train imitate``: the command line of :func:`train_student`."""
    import argparse

    parser = argparse.ArgumentParser(
        prog="puma-train imitate", description="Train a pure network policy by behaviour cloning or DAgger"
    )
    parser.add_argument(
        "--out",
        type=Path,
        required=True,
        help=f"the model directory to write (a run left there is resumed from {CHECKPOINT})",
    )
    defaults = ImitationConfig("ctc")
    parsers: dict[str, Callable[[str], Any]] = {"observation_extras": _tuple_of(str), "net": _tuple_of(int)}
    for f in dataclasses.fields(ImitationConfig):
        if not f.init:
            continue
        default = getattr(defaults, f.name) if f.name != "expert" else None
        kind = parsers.get(f.name) or (type(default) if default is not None and f.name != "dataset" else str)
        parser.add_argument(f"--{f.name.replace('_', '-')}", type=kind, default=default, required=f.name == "expert")
    args = parser.parse_args(list(argv))
    values = {f.name: getattr(args, f.name) for f in dataclasses.fields(ImitationConfig) if f.init}
    try:
        config = ImitationConfig(**values)
    except ValueError as exc:
        parser.error(str(exc))
    try:
        train_student(config, args.out)
    except ValueError as exc:
        parser.error(str(exc))
    print(json.dumps(json.loads((args.out / MANIFEST).read_text())["validation"]["rms_error"]))
    return 0

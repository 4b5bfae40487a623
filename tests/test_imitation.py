"""Imitation students and expert datasets: ordinary model directories, Minari round trips, refusals."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import gymnasium
import numpy as np
import pytest

import puma_envs
from baselines.bench.record import record
from baselines.datasets import load, read_demonstrations
from baselines.evaluate import run_episode
from baselines.jobs import PolicySpec, make_job, run_job
from baselines.learning.imitation import (
    CHECKPOINT,
    Demonstrations,
    Expert,
    ImitationConfig,
    run_round,
    train_student,
)
from baselines.learning.learned import load_policy
from baselines.learning.validation import validate

STUDENT_KWARGS = {"action_repeat": 10, "observation_extras": ["tracking_error"]}
"""The env a default student acts in (what a dataset must be recorded with to train one)."""


def _tiny(**overrides: object) -> ImitationConfig:
    values = {"expert": "ctc", "rounds": 1, "episodes": 2, "epochs": 2, "validation_episodes": 1, **overrides}
    return ImitationConfig(**values)  # type: ignore[arg-type]


def test_a_dagger_student_is_an_ordinary_model_directory(tmp_path: Path) -> None:
    """A student loads with load_policy, replays its recorded validation bit for bit, and runs as a comparison job."""
    out = train_student(_tiny(), tmp_path / "student", log=lambda _: None)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["algorithm"] == "sac" and manifest["stack"]["action_center"] == "feedforward"
    assert manifest["imitation"]["env_steps"] == manifest["total_timesteps"] > 0
    assert (manifest["format"], manifest["trainer"]) == (2, "puma-train imitate")
    assert [h["round"] for h in manifest["imitation"]["history"]] == [0, 1]
    policy = load_policy(out)
    again = validate(policy, [tuple(p) for p in manifest["validation"]["pairs"]])
    assert again["returns"] == manifest["validation"]["returns"]
    result = run_job(make_job(PolicySpec.model(out), "paper-tracking", 0))
    assert result.steps == 2000 and result.spec["sha256"] == manifest["content_sha256"]


class _KilledError(Exception):
    """Stands for the process being killed after a round's checkpoint was written."""


def _kill_after(round_index: int) -> Callable[[str], None]:
    def log(line: str) -> None:
        if line.startswith(f"imitate: round {round_index},"):
            raise _KilledError(line)

    return log


def test_a_killed_run_resumes_to_the_model_an_uninterrupted_run_writes(tmp_path: Path) -> None:
    """Killed after round 1 of 2 and run again, DAgger ends with the same model.zip bytes and history."""
    config = _tiny(rounds=2, episodes=1, net=(16, 16))
    whole = train_student(config, tmp_path / "whole", log=lambda _: None)
    with pytest.raises(_KilledError):
        train_student(config, tmp_path / "resumed", log=_kill_after(1))
    assert (tmp_path / "resumed" / CHECKPOINT).is_file() and not (tmp_path / "resumed" / "manifest.json").exists()
    lines: list[str] = []
    resumed = train_student(config, tmp_path / "resumed", log=lines.append)
    assert lines[0].startswith(f"imitate: resumed {tmp_path / 'resumed'} after round 1")
    assert not (resumed / CHECKPOINT).exists()
    assert (resumed / "model.zip").read_bytes() == (whole / "model.zip").read_bytes()
    mine, theirs = (json.loads((d / "manifest.json").read_text()) for d in (resumed, whole))
    assert mine["imitation"]["history"] == theirs["imitation"]["history"]
    assert mine["validation"]["returns"] == theirs["validation"]["returns"]
    assert mine["sha256"] == theirs["sha256"] and mine["content_sha256"] == theirs["content_sha256"]


def test_a_model_zip_has_the_same_bytes_whenever_it_is_written(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The same seeded training run a day later saves the same model.zip bytes: no member carries the wall clock
    (zip member times, learn's start time, the Monitor's episode times)."""
    import time
    import zipfile

    from stable_baselines3 import SAC
    from stable_baselines3.common.monitor import Monitor

    from baselines.learning.artifacts import ZIP_EPOCH, save_model

    def train(name: str) -> bytes:
        env = Monitor(gymnasium.make("Pendulum-v1", max_episode_steps=20))
        model = SAC("MlpPolicy", env, policy_kwargs={"net_arch": [8]}, learning_starts=10, seed=0, device="cpu")
        model.learn(60)  # three Monitor episodes, each stamped with its wall time
        assert model.start_time > 0 and len(model.ep_info_buffer) == 3
        save_model(model, tmp_path / name)
        return (tmp_path / name).read_bytes()

    now = train("now.zip")
    offset = 86400.0
    real_time, real_ns = time.time, time.time_ns
    monkeypatch.setattr(time, "time", lambda: real_time() + offset)
    monkeypatch.setattr(time, "time_ns", lambda: real_ns() + int(offset * 1e9))
    assert train("tomorrow.zip") == now
    with zipfile.ZipFile(tmp_path / "now.zip") as archive:
        assert {info.date_time for info in archive.infolist()} == {ZIP_EPOCH}
        assert archive.namelist()[0] == "data"  # SB3's own member order is kept
    assert SAC.load(tmp_path / "now.zip", device="cpu").num_timesteps == 60  # it loads, and resumes from 60


def test_a_checkpoint_of_another_config_or_that_replays_differently_is_refused(tmp_path: Path) -> None:
    """Other settings name the differing fields; a tampered round digest is refused; neither writes anything."""
    import torch

    config = _tiny(rounds=2, episodes=1, net=(16, 16))
    with pytest.raises(_KilledError):
        train_student(config, tmp_path / "run", log=_kill_after(1))
    checkpoint = tmp_path / "run" / CHECKPOINT
    before = checkpoint.read_bytes()
    with pytest.raises(ValueError, match=r"another config \(differs in \['epochs'\]"):
        train_student(_tiny(rounds=2, episodes=1, net=(16, 16), epochs=3), tmp_path / "run", log=lambda _: None)
    state = torch.load(checkpoint, weights_only=True)
    state["digests"][1] = "0" * 64
    torch.save(state, checkpoint)
    with pytest.raises(ValueError, match=r"rounds \[1\] replay to other data"):
        train_student(config, tmp_path / "run", log=lambda _: None)
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == [CHECKPOINT]
    checkpoint.write_bytes(before)
    assert (train_student(config, tmp_path / "run", log=lambda _: None) / "manifest.json").is_file()


def test_the_expert_labels_the_states_the_student_visits() -> None:
    """In a student-driven round every sample is an observation the student met, labelled by the expert there."""
    config = _tiny()
    env = config.stack(np.ones(6)).make_env()
    data = Demonstrations()
    zeros = np.zeros(6)
    stats = run_round(env, Expert("ctc"), lambda obs: zeros, [3], data)
    observations, labels = data.arrays()
    fresh = Demonstrations()
    run_round(env, Expert("ctc"), lambda obs: zeros, [3], fresh)
    env.close()
    assert stats["steps"] == len(data) == len(fresh)
    np.testing.assert_array_equal(observations, fresh.arrays()[0])
    # Holding u = 0 is not what ctc commands: the labels are the expert's, not the actions taken.
    assert np.abs(labels).max() > 0.0
    relabelled = Expert("ctc")
    probe = config.stack(np.ones(6)).make_env()
    relabelled.start(probe)
    probe.close()
    expected = np.array([relabelled.label(o, i == 0) for i, o in enumerate(observations)])
    np.testing.assert_array_equal(labels, expected)


def test_a_recorded_dataset_loads_with_minari_and_equals_the_evaluator(tmp_path: Path) -> None:
    """puma-bench record's episodes, read back by minari.load_dataset, are the evaluator's for the same pairs."""
    import minari

    pairs = puma_envs.evaluation_suite("robustness")[:2]
    summary = record("ctc", "robustness", [s for _, s in pairs], tmp_path / "data")
    dataset = load(tmp_path / "data")
    assert isinstance(dataset, minari.MinariDataset) and dataset.total_episodes == 2
    puma = json.loads(dataset.storage.metadata["puma"])
    assert puma["scenario"] == "robustness" and puma["seeds"] == [s for _, s in pairs]
    assert puma["policy"]["name"] == "ctc" and summary["dataset_id"] == dataset.spec.dataset_id
    for episode, (scenario, seed) in zip(dataset.iterate_episodes(), pairs, strict=True):
        expected = run_episode(
            PolicySpec.classical("ctc").source.build("PumaTrackingOuterLoop-v0", {}, scenario, ""), scenario, seed
        )
        np.testing.assert_array_equal(np.asarray(episode.rewards), expected.reward)
        assert bool(episode.terminations[-1]) == expected.terminated
        assert len(episode.actions) == len(expected.reward)


def test_a_student_trains_from_a_recorded_dataset(tmp_path: Path) -> None:
    """Behaviour cloning from a Minari dataset recorded at the student's observations gives a loadable student."""
    record("ctc", "train", [1, 2], tmp_path / "data", env_kwargs=STUDENT_KWARGS)
    observations, actions = read_demonstrations(tmp_path / "data")
    assert observations.shape == (800, 79) and actions.shape == (800, 6)
    config = _tiny(method="bc", dataset=str(tmp_path / "data"))
    out = train_student(config, tmp_path / "student", log=lambda _: None)
    history = json.loads((out / "manifest.json").read_text())["imitation"]["history"]
    assert history == [{"round": 0, "source": "dataset", "steps": 800, "loss": history[0]["loss"]}]
    assert load_policy(out).predict(observations[0])[0].shape == (6,)


def test_a_dataset_with_other_observations_is_refused(tmp_path: Path) -> None:
    """A dataset recorded at 1 ms without the student's extras is refused, naming what it holds and needs."""
    record("ctc", "train", [1], tmp_path / "data")
    with pytest.raises(ValueError, match=r"recorded with .* the student needs"):
        _tiny(method="bc", dataset=str(tmp_path / "data"))


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"expert": "nope"}, "expert must be a classical law"),
        ({"method": "gail"}, "method must be one of"),
        ({"rounds": -1}, "rounds must be an integer"),
        ({"observation_extras": ("velocity",)}, "observation"),
        ({"action_center": "middle"}, "action_center must be one of"),
    ],
)
def test_bad_imitation_settings_are_refused(overrides: dict[str, object], message: str) -> None:
    """Each bad setting raises a ValueError that names what is allowed."""
    with pytest.raises(ValueError, match=message):
        _tiny(**overrides)


def test_a_models_budget_is_read_from_its_manifest() -> None:
    """Imitation's own clock; a run's invocations up to its last validation; a student's cost added to its RL run."""
    from baselines.learning.manifest import Manifest, training_budget

    def manifest(**fields: object) -> Manifest:
        return Manifest.from_json({"algorithm": "sac", "sha256": "0" * 64, **fields})

    stack = {"env_kwargs": {"action_repeat": 10}}
    settings = {"method": "dagger", "expert": "ctc", "env_steps": 500, "wall_seconds": 60}
    student = manifest(stack=stack, imitation=settings)
    assert training_budget(student) == {
        "period_ms": 10.0,
        "method": "DAgger from ctc",
        "training": "imitation",
        "env_steps": 500.0,
        "wall_seconds": 60.0,
    }
    history = [{"timesteps": 100, "wall_time": 1010.0}, {"timesteps": 200, "wall_time": 1020.0}]
    run = {"stack": stack, "total_timesteps": 200, "history": history}
    resumed = {**run, "invocations": [{"time": 1000.0}, {"time": 1015.0}]}
    assert training_budget(manifest(**resumed))["wall_seconds"] == 10.0 + 5.0  # 1000 -> 1010, then 1015 -> 1020
    older = training_budget(manifest(**run))  # no invocations: the validations' span, scaled to all the steps
    assert older["wall_seconds"] == 20.0 and older["wall_estimated"] == 1.0
    assert older["training"] == "rl-from-scratch"
    tuned = manifest(**resumed, config={"init_from": "s"}, student_budget=training_budget(student))
    assert training_budget(tuned) == {
        "period_ms": 10.0,
        "method": "sac from a student (DAgger from ctc)",
        "training": "rl-from-student",
        "env_steps": 700.0,
        "wall_seconds": 75.0,
    }

"""Imitation students and expert datasets: ordinary model directories, Minari round trips, refusals."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import puma_envs
from baselines.bench.record import load, read_demonstrations, record
from baselines.evaluate import run_episode
from baselines.jobs import PolicySpec, make_job, run_job
from baselines.learning.imitation import Demonstrations, Expert, ImitationConfig, run_round, train_student
from baselines.learning.learned import load_policy
from baselines.learning.train import validate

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
    assert [h["round"] for h in manifest["imitation"]["history"]] == [0, 1]
    policy = load_policy(out)
    again = validate(policy, [tuple(p) for p in manifest["validation"]["pairs"]])
    assert again["returns"] == manifest["validation"]["returns"]
    result = run_job(make_job(PolicySpec.model(out), "paper-tracking", 0))
    assert result.steps == 2000 and result.spec["sha256"] == manifest["content_sha256"]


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

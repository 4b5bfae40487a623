"""puma-train's curriculum over the training scenario's difficulty: raised on success, on either vector env."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest

from baselines.learning.config import TrainConfig
from baselines.learning.train import main as train_main
from baselines.learning.training_env import make_training_env
from puma_envs.constants import N_JOINTS
from puma_envs.model import PAPER_ARM


def _arms(venv: object, native: bool) -> list[object]:
    """The single envs behind a training env (the native batch's arms, or DummyVecEnv's)."""
    inner = venv.unwrapped  # type: ignore[attr-defined]
    return list(inner.vector.envs) if native else [e.unwrapped for e in inner.envs]


@pytest.mark.parametrize("vec_env", ["dummy", "native"])
def test_training_episodes_follow_the_difficulty_set_on_either_vector_env(tmp_path: Path, vec_env: str) -> None:
    """Both envs start at --curriculum-start and draw from the next reset on at a d given by set_difficulty;
    the native batch gives DummyVecEnv's observations bit for bit at that d."""
    config = TrainConfig(
        algo="ppo",
        timesteps=10,
        action_scale="feedback",
        action_center="feedforward",
        n_envs=2,
        vec_env=vec_env,
        curriculum_start=0.0,
    )
    venv = make_training_env(config, tmp_path)
    first = venv.reset()
    arms = _arms(venv, vec_env == "native")
    assert all(arm.episode.scenario == "train@d=0" and arm.episode.plant == PAPER_ARM for arm in arms)
    venv.env_method("set_difficulty", 0.5)
    assert all(arm.episode.scenario == "train@d=0" for arm in arms), "the running episodes keep their draw"
    venv.reset()
    assert all(arm.episode.scenario == "train@d=0.5" and arm.episode.plant != PAPER_ARM for arm in arms)
    other = make_training_env(
        TrainConfig(**{**config.to_json(), "vec_env": "native" if vec_env == "dummy" else "dummy"}), tmp_path / "other"
    )
    # The same calls in the same order, so both envs' generators are in step.
    np.testing.assert_array_equal(other.reset(), first)
    other.env_method("set_difficulty", 0.5)
    other.reset()
    obs = [venv.reset(), other.reset()]
    np.testing.assert_array_equal(obs[0], obs[1])
    for _ in range(5):
        obs = [v.step(np.zeros((2, N_JOINTS), dtype=np.float32))[0] for v in (venv, other)]
    np.testing.assert_array_equal(obs[0], obs[1])
    venv.close()
    other.close()


def test_the_curriculum_raises_d_after_each_validation_that_passes_its_bar_and_only_then(tmp_path: Path) -> None:
    """Each validation entry records d and its success rate; the next d is min(1, d + step) when the rate
    reached the bar, else d; the shipped checkpoint is validated at the highest d; the manifest ends at the last d."""
    args = ["--algo", "ars", "--timesteps", "300", "--out", str(tmp_path), "--net", "16,16", "--no-progress"]
    args += ["--action-scale", "feedback", "--action-center", "feedforward", "--obs-norm", "fixed"]
    args += ["--validation-episodes", "2", "--eval-every", "100", "--checkpoint-every", "200"]
    # An RMS bound no episode reaches: success is "did not diverge", which the feedforward alone earns at d = 0.
    args += ["--curriculum-start", "0", "--curriculum-step", "0.4", "--curriculum-bar", "0.5"]
    args += ["--curriculum-rms", "100"]
    assert train_main(args) == 0
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    history = manifest["history"]
    assert history[0]["difficulty"] == 0.0 and history[0]["success"] == 1.0

    def next_difficulty(entry: dict[str, float]) -> float:
        return min(1.0, entry["difficulty"] + 0.4) if entry["success"] >= 0.5 else entry["difficulty"]

    for now, after in itertools.pairwise(history):
        assert after["difficulty"] == next_difficulty(now)
    assert manifest["difficulty"] == next_difficulty(history[-1])
    top = max(h["difficulty"] for h in history)
    selected = next(h for h in history if h["timesteps"] == manifest["selected_at_timesteps"])
    assert selected["difficulty"] == top and top > 0.0
    assert manifest["validation"]["difficulty"] == top


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"curriculum_step": 0.5}, "--curriculum-step shape a curriculum: give --curriculum-start too"),
        ({"curriculum_start": 1.0}, r"--curriculum-start must be in \[0, 1\)"),
        ({"curriculum_start": 0.0, "curriculum_step": 0.0}, r"--curriculum-step must be in \(0, 1\]"),
        ({"curriculum_start": 0.0, "curriculum_bar": 1.5}, r"--curriculum-bar must be in \(0, 1\]"),
        ({"curriculum_start": 0.0, "curriculum_rms": 0.0}, "--curriculum-rms must be a finite number of rad > 0"),
    ],
)
def test_bad_curriculum_options_are_refused_naming_the_range(changes: dict[str, float], message: str) -> None:
    """Each curriculum option outside its range, or one given without --curriculum-start, is a ValueError."""
    with pytest.raises(ValueError, match=message):
        TrainConfig(algo="ppo", timesteps=10, **changes)  # type: ignore[arg-type]

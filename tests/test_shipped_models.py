"""The shipped models: intact, loadable, and reproducing the validation return recorded at training time."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from baselines.bench.compare import shipped_models
from baselines.evaluate import run_episode
from baselines.learning.learned import load_policy, read_manifest, sha256_of

ROOT = Path(__file__).resolve().parents[1]
MODELS = shipped_models(ROOT / "models")


def test_the_package_ships_an_outer_loop_a_torque_and_a_residual_model() -> None:
    """models/ holds at least one outer-loop model, one torque-mode model and one residual model."""
    stacks = [read_manifest(m)["stack"] for m in MODELS]
    assert any(s["env_id"] == "PumaTrackingOuterLoop-v0" and s["residual_on"] is None for s in stacks)
    assert any(s["env_id"] == "PumaTracking-v0" for s in stacks)
    assert any(s["residual_on"] for s in stacks)


@pytest.mark.parametrize("model", MODELS, ids=[m.name for m in MODELS])
def test_shipped_model_reproduces_its_validation_return(model: Path) -> None:
    """The zip matches its hash, the manifest is complete, and a validation episode's return is reproduced exactly."""
    manifest = read_manifest(model)
    assert sha256_of(model / "model.zip") == manifest["sha256"]
    assert (model / "training_curve.png").stat().st_size > 10_000
    for key in ("command", "seed", "versions", "normalization", "hyperparameters", "history"):
        assert manifest[key] is not None, key
    policy = load_policy(model)
    (scenario, seed), expected = manifest["validation"]["pairs"][0], manifest["validation"]["returns"][0]
    record = run_episode(policy, scenario, seed)
    assert float(np.sum(record.reward)) == expected

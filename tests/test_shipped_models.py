"""The shipped models: intact, loadable, and reproducing the validation return recorded for them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from baselines.bench.compare import shipped_models
from baselines.evaluate import run_episode
from baselines.learning.exported import FIXED_ORDER
from baselines.learning.learned import load_policy, sha256_of
from baselines.learning.manifest import read_manifest
from puma_envs.difficulty import at_difficulty
from puma_envs.scenario import resolve_scenario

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
    """The zip matches its hash, the manifest is complete, and a validation episode's return is reproduced exactly.

    The pinned episode is the first validation episode that did not diverge: a
    diverging one is chaotic, so its return would amplify any last-bit change.
    A model whose every validation episode diverges is pinned on the sum of its
    first ``prefix_steps`` rewards instead, long before the divergence.
    """
    manifest = read_manifest(model)
    assert sha256_of(model / "model.zip") == manifest["sha256"]
    assert (model / "training_curve.png").stat().st_size > 10_000
    for key in ("command", "seed", "versions", "normalization", "hyperparameters", "history"):
        assert manifest[key] is not None, key
    validation = manifest["validation"]
    assert validation["numerics"] == FIXED_ORDER
    for key in ("torch_cpu_capability", "mkl", "blas", "numpy", "libc"):
        assert manifest["versions"]["numerics"][key], key
    policy = load_policy(model)
    calm = [i for i, diverged in enumerate(validation["diverged"]) if not diverged]
    (name, seed) = validation["pairs"][calm[0] if calm else 0]
    # A curriculum's checkpoint was validated at the difficulty it had reached.
    scenario = (
        name if "difficulty" not in validation else at_difficulty(resolve_scenario(name), validation["difficulty"])
    )
    record = run_episode(policy, scenario, seed)
    if calm:
        assert not record.terminated
        assert float(np.sum(record.reward)) == validation["returns"][calm[0]]
    else:
        prefix = record.reward[: validation["prefix_steps"]]
        assert float(np.sum(prefix)) == validation["prefix_returns"][0]

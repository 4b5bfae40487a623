"""Validation: a learned policy's returns and errors on fixed (scenario, seed) pairs, as both trainers record them.

``puma-train`` validates every ``--eval-every`` steps and ships the best checkpoint;
``puma-train imitate`` validates its student once. Both go through the loader's path
(:func:`~baselines.learning.learned.load_policy`'s policy), so a model directory's
recorded validation replays bit for bit.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from baselines.evaluate import run_episode
from baselines.learning.exported import numerics_of
from baselines.learning.learned import LearnedPolicy
from puma_envs.difficulty import at_difficulty
from puma_envs.scenario import resolve_scenario

VALIDATION_PREFIX_STEPS = 50
"""Policy steps whose summed reward :func:`validate` also records: a replay check for models
whose every validation episode diverges (their whole returns amplify any change)."""


def validate(policy: LearnedPolicy, pairs: list[tuple[str, int]], difficulty: float | None = None) -> dict[str, Any]:
    """Returns and RMS errors of a policy on the validation pairs (the loader's path, so reproducible).

    ``rms_error`` is the RMS over time of the error norm, sqrt(mean_t ||e(t)||^2) (rad),
    sqrt(6) times the per-joint RMS the comparison tables report; ``diverged`` says which
    episodes terminated, and ``prefix_returns`` sums each episode's first
    :data:`VALIDATION_PREFIX_STEPS` rewards. Under a curriculum the pairs' scenarios are
    drawn at ``difficulty`` (:func:`~puma_envs.difficulty.at_difficulty`), which the result records.
    """
    returns, rms, diverged, prefix = [], [], [], []
    for scenario, seed in pairs:
        drawn: Any = scenario if difficulty is None else at_difficulty(resolve_scenario(scenario), difficulty)
        record = run_episode(policy, drawn, seed)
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
        **({} if difficulty is None else {"difficulty": difficulty}),
    }


def succeeded(result: dict[str, Any], rms_bound: float) -> float:
    """The share of a validation's episodes that did not diverge and kept their RMS error norm below ``rms_bound``."""
    ok = [not d and r < rms_bound for d, r in zip(result["diverged"], result["rms_error"], strict=True)]
    return sum(ok) / len(ok)

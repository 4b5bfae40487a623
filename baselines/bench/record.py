"""``puma-bench record``: a policy's episodes as a Minari dataset, for offline RL and imitation.

Each episode is one (scenario, seed) reset of the env the policy acts in (a learned
model's own stack, or ``PumaTrackingOuterLoop-v0`` at the given kwargs for a classical
law), recorded by Minari's ``DataCollector``: observations, actions, rewards,
terminations and truncations, exactly as the env returned them. The dataset's metadata
holds the scenario, the seeds, the env id and kwargs and the policy's provenance (its
spec and digest), and ``puma_dataset.json`` beside it names the dataset, so
``puma-train imitate --dataset DIR`` and :func:`baselines.datasets.read_demonstrations` find it.

Minari is an optional extra (``pip install puma-envs[data]``).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import puma_envs
from baselines.datasets import DATASET_FILE, dataset_id, dataset_root, minari_module
from baselines.jobs import PolicySpec, build_policy, make_job
from baselines.learning.artifacts import git_commit


def record(
    spec: str,
    scenario: str,
    seeds: Sequence[int],
    out: Path,
    env_kwargs: Mapping[str, Any] | None = None,
    env_id: str = puma_envs.DEFAULT_ENV_ID,
) -> dict[str, Any]:
    """Record the policy's episodes on (scenario, seed) for every seed into a Minari dataset under ``out``.

    Args:
        spec: A classical law, a model directory or an external spec (``puma-bench evaluate``'s).
        scenario: Scenario name.
        seeds: Reset seeds, one episode each.
        out: The dataset root to write (Minari's layout below it, plus ``puma_dataset.json``).
        env_kwargs: Env keyword arguments for a law or factory (a model brings its own).
        env_id: The env a law or factory acts in.

    Returns:
        What ``puma_dataset.json`` holds: the dataset id, the episodes, the metadata.

    Raises:
        ValueError: If the spec or scenario is not allowed, or ``out`` already holds a dataset.
    """
    minari = minari_module()
    if scenario not in puma_envs.SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}; choose one of {sorted(puma_envs.SCENARIOS)}")
    if (out / DATASET_FILE).exists():
        raise ValueError(f"{out} already holds a dataset ({DATASET_FILE}); choose another --out")
    if spec in puma_envs.ENV_IDS:
        raise ValueError(f"--policy must be a law, a model directory or a spec, got an env id {spec!r}")
    policy_spec = PolicySpec.external(spec)
    kwargs = dict(env_kwargs or {})
    first = make_job(policy_spec, scenario, int(seeds[0]), env_id, kwargs)
    policy = build_policy(first)
    make_env = getattr(policy, "make_env", None)
    env = make_env(scenario) if make_env is not None else gym.make(env_id, scenario=scenario, **kwargs)
    used_kwargs = dict(getattr(policy, "env_kwargs", kwargs))
    identifier = dataset_id(policy_spec.label, scenario)
    from minari.data_collector import EpisodeBuffer

    buffers, steps = [], 0
    for index, seed in enumerate(seeds):
        obs, _ = env.reset(seed=int(seed))
        observations: list[np.ndarray] = [obs]
        actions: list[np.ndarray] = []
        rewards: list[float] = []
        terminations: list[bool] = []
        truncations: list[bool] = []
        start = True
        while True:
            action, _ = policy.predict(obs, episode_start=np.array([start]), deterministic=True)
            start = False
            action = np.asarray(action)
            obs, reward, terminated, truncated, _ = env.step(action)
            observations.append(obs)
            actions.append(action)
            rewards.append(float(reward))
            terminations.append(bool(terminated))
            truncations.append(bool(truncated))
            if terminated or truncated:
                break
        steps += len(actions)
        buffers.append(
            EpisodeBuffer(
                id=index,
                seed=int(seed),
                observations=observations,
                actions=actions,
                rewards=rewards,
                terminations=terminations,
                truncations=truncations,
                infos={},
            )
        )
    metadata = {
        "scenario": scenario,
        "seeds": [int(s) for s in seeds],
        "env_id": env.spec.id if env.spec is not None else env_id,
        "env_kwargs": {k: (list(v) if isinstance(v, tuple) else v) for k, v in used_kwargs.items()},
        "policy": first.to_json()["policy"],
        "puma_envs": puma_envs.__version__,
    }
    out.mkdir(parents=True, exist_ok=True)
    with dataset_root(out):
        dataset = minari.create_dataset_from_buffers(
            dataset_id=identifier,
            buffer=buffers,
            env=env,
            eval_env=env.spec,
            author="puma-envs (puma-bench record)",
            author_email="none: generated locally",
            code_permalink=f"puma-envs {puma_envs.__version__}, commit {git_commit() or 'unknown'}",
            algorithm_name=f"puma-envs policy {policy_spec.label}",
            description=f"{policy_spec.label} on {scenario}, seeds {metadata['seeds']}: " + json.dumps(metadata),
        )
        dataset.storage.update_metadata({"puma": json.dumps(metadata)})
    env.close()
    summary = {"dataset_id": identifier, "episodes": len(seeds), "steps": steps, **metadata}
    (out / DATASET_FILE).write_text(json.dumps(summary, indent=2) + "\n")
    return summary

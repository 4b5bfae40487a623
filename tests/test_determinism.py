"""The same (scenario, seed, actions) gives the same bits in this process, a spawned child, a vector env and Ray."""

from __future__ import annotations

import functools
import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import gymnasium as gym
import numpy as np
import pytest

from puma_envs.env import OBSERVATION_EXTRAS
from tests.golden_traces import CASES, STEPS, _actions, trace

NAME = "outer-train-5-repeat10"
"""A randomized plant with disturbances at a policy rate: the case with the most ways to differ."""


@pytest.fixture(scope="module")
def parent() -> np.ndarray:
    """The trace computed in this process."""
    return trace(NAME)


@pytest.mark.timeout(120)
def test_a_spawned_child_computes_the_same_trace(parent: np.ndarray) -> None:
    """A fresh interpreter (spawn: no state shared with this one) produces the parent's trace bit for bit."""
    with ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn")) as pool:
        child = pool.submit(trace, NAME).result(timeout=100)
    assert np.array_equal(child, parent)


@pytest.mark.timeout(120)
def test_an_async_vector_env_computes_the_same_trace_in_every_copy(parent: np.ndarray) -> None:
    """Two copies in Gymnasium's AsyncVectorEnv (spawned workers), stepped with the same actions, match the parent."""
    env_id, scenario, seed, repeat = CASES[NAME]
    kwargs = {"scenario": scenario, "action_repeat": repeat, "observation_extras": OBSERVATION_EXTRAS}
    # "module:id" makes each spawned worker import puma_envs (and so register the ids) itself.
    make = functools.partial(gym.make, f"puma_envs:{env_id}", **kwargs)
    envs = gym.vector.AsyncVectorEnv([make, make], context="spawn")
    try:
        obs, _ = envs.reset(seed=[seed, seed])
        rows = [np.column_stack([obs, np.zeros(2)])]
        probe = gym.make(env_id, **kwargs)
        actions = _actions(probe, STEPS)
        probe.close()
        for action in actions[: len(parent) - 1]:
            obs, reward, _, _, _ = envs.step(np.stack([action, action]))
            rows.append(np.column_stack([obs, reward]))
    finally:
        envs.close()
    stacked = np.stack(rows, axis=1)  # (copy, row, obs + reward)
    for copy in stacked:
        assert np.array_equal(copy, parent)


@pytest.mark.xdist_group("ray")  # one Ray instance at a time when the suite runs on 2 workers
@pytest.mark.timeout(300)
def test_a_ray_worker_computes_the_same_trace(parent: np.ndarray) -> None:
    """A Ray task on a local instance on loopback produces the parent's trace bit for bit."""
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    assert {node["NodeManagerAddress"] for node in ray.nodes()} == {"127.0.0.1"}
    try:
        remote = ray.remote(num_cpus=1)(trace)
        result = ray.get(remote.remote(NAME), timeout=240)
    finally:
        ray.shutdown()
    assert np.array_equal(result, parent)

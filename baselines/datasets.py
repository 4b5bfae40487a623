"""Recorded datasets: reading what ``puma-bench record`` writes (a Minari dataset and ``puma_dataset.json``).

Below both the benchmarks (which record) and learning (``puma-train imitate --dataset`` reads the
demonstrations), so neither imports the other for it. Minari is an optional extra
(``pip install puma-envs[data]``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

DATASET_FILE = "puma_dataset.json"
"""Written beside the dataset: its id and what it holds (so a directory names its dataset)."""


def minari_module() -> Any:
    """The ``minari`` package, or a RuntimeError saying how to install it."""
    try:
        import minari
    except ImportError as exc:
        raise RuntimeError("recording datasets needs Minari: pip install 'puma-envs[data]' (minari[hdf5])") from exc
    return minari


@contextmanager
def dataset_root(directory: Path) -> Iterator[None]:
    """Minari's dataset root set to ``directory`` while inside (its ``MINARI_DATASETS_PATH``)."""
    before = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(directory.resolve())
    try:
        yield
    finally:
        if before is None:
            del os.environ["MINARI_DATASETS_PATH"]
        else:
            os.environ["MINARI_DATASETS_PATH"] = before


def dataset_id(policy: str, scenario: str) -> str:
    """Minari's ``namespace/name-vN`` id of a policy's episodes on a scenario."""
    safe = "".join(c if c.isalnum() or c in "-_" else "-" for c in f"{policy}-{scenario}")
    return f"puma/{safe}-v0"


def load(directory: Path) -> Any:
    """The Minari dataset a ``puma-bench record`` directory holds (``minari.load_dataset`` on its root)."""
    minari = minari_module()
    try:
        summary = json.loads((directory / DATASET_FILE).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{directory}: not a dataset written by puma-bench record ({DATASET_FILE}: {exc})") from exc
    with dataset_root(directory):
        return minari.load_dataset(summary["dataset_id"])


def read_demonstrations(directory: Path) -> tuple[np.ndarray, np.ndarray]:
    """Every (observation, action) pair of a recorded dataset, the observation the action was taken at.

    Returns:
        Observations (n, obs_dim) and actions (n, 6), raw env units, episodes in order.
    """
    dataset = load(directory)
    observations, actions = [], []
    for episode in dataset.iterate_episodes():
        # An episode holds one observation more than actions: the last one, after the last action.
        observations.append(np.asarray(episode.observations[:-1], dtype=np.float64))
        actions.append(np.asarray(episode.actions, dtype=np.float64))
    return np.concatenate(observations), np.concatenate(actions)

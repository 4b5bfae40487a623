"""The observation's one declaration (puma_envs/observation.py): layout, box, assembly and scales agree with it."""

from __future__ import annotations

from itertools import combinations

import gymnasium as gym
import numpy as np
import pytest

import puma_envs  # noqa: F401 (registers the ids)
from puma_envs import DEFAULT_ENV_ID, observation
from puma_envs.config import EnvConfig
from puma_envs.constants import N_JOINTS
from puma_envs.observation import BLOCKS, OBSERVATION_EXTRAS, ROWS, SOURCES

EXTRA_SETS = [tuple(c) for r in range(len(OBSERVATION_EXTRAS) + 1) for c in combinations(OBSERVATION_EXTRAS, r)]


def test_every_block_names_a_known_source_and_row_kind() -> None:
    """Each block's parts count joints, preview rows or one entry, and its source is one the module lists."""
    for block in BLOCKS:
        assert block.source in SOURCES
        assert all(part.rows in ROWS for part in block.parts)
    assert [b.name for b in BLOCKS if b.opt_in] == list(OBSERVATION_EXTRAS)


@pytest.mark.parametrize("extras", EXTRA_SETS)
@pytest.mark.parametrize("preview", [(), (3,), (10, 16, 32)])
def test_the_assembly_fills_the_declared_layout_and_box(extras: tuple[str, ...], preview: tuple[int, ...]) -> None:
    """For every set of extras and preview length, an assembled observation has the layout's width, each block
    holds the value its declaration names, and the box has one bound per entry."""
    config = EnvConfig(preview_steps=preview, observation_extras=extras)
    slices, n_preview = config.obs_slices, len(preview)
    width = max(s.stop for s in slices.values())
    assert width == sum(b.size(n_preview) for b in observation.blocks_of(extras))
    rng = np.random.default_rng(0)
    measurement = rng.normal(size=2 * N_JOINTS)
    ref_row = rng.normal(size=slices["time"].stop - 2 * N_JOINTS)
    integral, previous = rng.normal(size=N_JOINTS), rng.normal(size=N_JOINTS)
    obs = observation.assemble(extras, n_preview, measurement, ref_row, integral, previous)
    assert obs.shape == (width,)
    np.testing.assert_array_equal(obs[slices["q"]], measurement[:N_JOINTS])
    np.testing.assert_array_equal(obs[slices["q_ref"]], ref_row[:N_JOINTS])
    if "tracking_error" in extras:
        error = obs[slices["tracking_error"]]
        np.testing.assert_array_equal(error[:N_JOINTS], obs[slices["q"]] - obs[slices["q_ref"]])
        np.testing.assert_array_equal(error[N_JOINTS : 2 * N_JOINTS], obs[slices["qd"]] - obs[slices["qd_ref"]])
        np.testing.assert_array_equal(
            error[2 * N_JOINTS :], obs[slices["preview"]] - np.tile(obs[slices["q"]], n_preview)
        )
    if "error_integral" in extras:
        np.testing.assert_array_equal(obs[slices["error_integral"]], integral)
    if "previous_action" in extras:
        np.testing.assert_array_equal(obs[slices["previous_action"]], previous)
    box = config.observation_space()
    assert box.shape == (width,)
    assert (box.low[slices["time"]] == 0.0).all() and (box.low < box.high).all()


def test_a_batch_assembles_row_by_row_as_one_arm_does() -> None:
    """Row i of a batch's observation is, bit for bit, arm i's observation assembled alone."""
    extras, n_preview = OBSERVATION_EXTRAS, 3
    width = observation.layout(n_preview, extras)["time"].stop - 2 * N_JOINTS
    rng = np.random.default_rng(1)
    m, r = rng.normal(size=(5, 2 * N_JOINTS)), rng.normal(size=(5, width))
    i, p = rng.normal(size=(5, N_JOINTS)), rng.normal(size=(5, N_JOINTS))
    batch = observation.assemble(extras, n_preview, m, r, i, p)
    for row in range(5):
        np.testing.assert_array_equal(
            batch[row], observation.assemble(extras, n_preview, m[row], r[row], i[row], p[row])
        )


def test_network_scales_follow_each_part_and_the_action_box() -> None:
    """The fixed network scale of each entry is its part's scale; previous_action's follows the action bound."""
    env = gym.make(DEFAULT_ENV_ID, observation_extras=list(OBSERVATION_EXTRAS))
    try:
        slices = env.unwrapped.obs_slices
        bound = np.asarray(env.action_space.high, dtype=np.float64)
        scale = observation.scales(slices, bound)
        error = scale[slices["tracking_error"]]
        assert (error[:N_JOINTS] == 1e-2).all() and (error[N_JOINTS : 2 * N_JOINTS] == 0.1).all()
        np.testing.assert_array_equal(scale[slices["previous_action"]], 0.01 * bound)
        assert (scale[slices["error_integral"]] == 1e-3).all()
    finally:
        env.close()


def test_the_docs_table_has_a_row_per_part() -> None:
    """docs' observation table (rendered from the declaration) has one row per declared part."""
    lines = [line for line in observation.table().splitlines()[2:] if not line.startswith("| *opt-in*")]
    assert len(lines) == sum(len(b.parts) for b in BLOCKS)

"""Scenarios at a difficulty d (puma_envs.difficulty): sizes move linearly to none, the motion stays."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

import puma_envs
from puma_envs.difficulty import NEUTRAL, Difficulty, at_difficulty
from puma_envs.disturbance import DISTURBANCE_KINDS
from puma_envs.mismatch import MISMATCH_KINDS
from puma_envs.mix import ScenarioMix
from puma_envs.model import PAPER_ARM
from tests.conftest import make

SCALED = sorted(name for name, s in puma_envs.SCENARIOS.items() if s.mismatch or s.disturbances)


def test_every_mismatch_and_disturbance_kind_says_what_sizes_it() -> None:
    """NEUTRAL names every kind a scenario can hold, so no new kind stays at full size by omission."""
    assert set(NEUTRAL) == set(MISMATCH_KINDS) | set(DISTURBANCE_KINDS)


def _sizes(realized: dict[str, Any]) -> list[tuple[float, float]]:
    """Every (drawn value, neutral value) of an episode's sizing fields, per joint, in order."""
    out: list[tuple[float, float]] = []
    for entry in realized["mismatch"] + realized["disturbances"]:
        for key, neutral in NEUTRAL[entry["kind"]].items():
            values = entry.get(key, [])
            out += [(float(v), neutral) for v in (values if isinstance(values, list) else [values])]
    return out


@pytest.mark.parametrize("name", SCALED)
@pytest.mark.parametrize("d", [0.0, 0.3, 0.75])
def test_every_drawn_size_moves_linearly_to_its_neutral_value(name: str, d: float) -> None:
    """With the same seed, every size an episode draws at difficulty d is n + d (x - n) of the one drawn at
    d = 1 (a range's ends move so), and everything else drawn (motion, times, frequencies) is the same."""
    scenario = puma_envs.SCENARIOS[name]
    for seed in range(3):
        full = scenario.sample(np.random.default_rng(seed), 1e-3).realized
        at_d = at_difficulty(scenario, d).sample(np.random.default_rng(seed), 1e-3).realized
        for (x, n), (y, _) in zip(_sizes(full), _sizes(at_d), strict=True):
            assert y == pytest.approx(n + d * (x - n), rel=1e-12, abs=1e-15)
        assert at_d["reference"] == full["reference"]

        def unsized(realized: dict[str, Any]) -> list[dict[str, Any]]:
            return [
                {k: v for k, v in e.items() if k not in NEUTRAL[e["kind"]]}
                for e in realized["mismatch"] + realized["disturbances"]
            ]

        assert unsized(at_d) == unsized(full)
    scaled = at_difficulty(scenario, d)
    assert scaled.nominal == scenario.nominal and scaled.duration == scenario.duration


def test_full_difficulty_is_the_scenario_itself() -> None:
    """d = 1 returns the registered scenario, so its hash and episodes are exactly the held-out ones'."""
    scenario = puma_envs.SCENARIOS["train"]
    assert at_difficulty(scenario, 1.0) is scenario


def test_zero_difficulty_is_the_exact_arm_undisturbed_on_the_same_motion() -> None:
    """train at d = 0: the plant is the paper arm, no disturbance or noise, and the seed's motion is d = 1's."""
    full, easy = make("PumaTrackingOuterLoop-v0", scenario="train"), make("PumaTrackingOuterLoop-v0", scenario="train")
    easy_env = Difficulty(easy, 0.0)
    for seed in (0, 7):
        full.reset(seed=seed)
        easy_env.reset(seed=seed)
        a, b = full.unwrapped.episode, easy.unwrapped.episode
        assert b.plant == PAPER_ARM and b.nominal == PAPER_ARM and a.plant != PAPER_ARM
        schedule = b.schedule
        for array in (schedule.input_torque, schedule.output_offset, schedule.position_noise, schedule.velocity_noise):
            assert not np.any(array)
        assert all(mass == 0.0 for _, mass, _ in schedule.payload_events)
        np.testing.assert_array_equal(full.unwrapped.tables.ref_q, easy.unwrapped.tables.ref_q)
    full.close()
    easy_env.close()


def test_set_difficulty_applies_from_the_next_reset_to_the_scenario_a_mix_names() -> None:
    """The wrapper scales the scenario ScenarioMix picks, and a new difficulty holds from the next reset on."""
    env = ScenarioMix(Difficulty(make("PumaTrackingOuterLoop-v0", scenario="train"), 0.25), ("train", "train"), 0.5)
    _, info = env.reset(seed=1)
    assert info["scenario"] == "train@d=0.25"
    env.get_wrapper_attr("set_difficulty")(1.0)
    assert env.unwrapped.scenario.name == "train@d=0.25"  # the episode running keeps its draw
    _, info = env.reset()
    assert info["scenario"] == "train"
    env.close()


@pytest.mark.parametrize("bad", [-0.1, 1.5, float("nan"), "0.5", True, None])
def test_a_difficulty_outside_zero_one_is_refused(bad: object) -> None:
    """at_difficulty and the wrapper refuse anything but a number in [0, 1], naming the range."""
    with pytest.raises(ValueError, match=r"difficulty must be a number in \[0, 1\]"):
        at_difficulty(puma_envs.SCENARIOS["train"], bad)  # type: ignore[arg-type]
    env = make("PumaTrackingOuterLoop-v0", scenario="train")
    with pytest.raises(ValueError, match=r"difficulty must be a number in \[0, 1\]"):
        Difficulty(env, bad)  # type: ignore[arg-type]
    env.close()

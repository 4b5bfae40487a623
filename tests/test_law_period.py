"""Classical laws at the learners' policy periods: designed for the period they run at, or refused."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import puma_envs
from baselines.evaluate import run_episode
from controllers.ctc import TEXTBOOK_OMEGA, sampled_omega
from controllers.registry import CONTROLLER_NAMES, CONTROLLERS, RATE_AWARE, make_policy, policy_period
from controllers.residual import attach_residual
from puma_envs.constants import CONTROL_DT

PERIODS = (5, 10)
"""action_repeat values of the learners' periods (5 ms and 10 ms)."""

REFUSING = tuple(name for name in CONTROLLER_NAMES if name not in RATE_AWARE)


@pytest.mark.parametrize("repeat", PERIODS)
@pytest.mark.parametrize("name", REFUSING)
def test_a_law_not_designed_for_the_period_refuses_and_says_why(name: str, repeat: int) -> None:
    """A 1 ms law asked for a 5 or 10 ms policy period raises, naming itself, the period and what it supports."""
    env = gym.make("PumaTrackingOuterLoop-v0", action_repeat=repeat)
    try:
        with pytest.raises(ValueError) as caught:
            make_policy(name, env)
    finally:
        env.close()
    message = str(caught.value)
    assert CONTROLLERS[name].control_period_only
    assert name in message and f"{repeat:g} ms policy period" in message
    assert f"up to the env's control period, {CONTROL_DT * 1e3:g} ms" in message and str(list(RATE_AWARE)) in message


def _suite_medians(
    repeat: int, names: tuple[str, ...], pairs: int, suite: str = "robustness"
) -> dict[str, tuple[float, int]]:
    """(median RMS error, diverged episodes) of each law on the first pairs of a suite at this period."""
    out = {}
    for name in names:
        errors, diverged = [], 0
        for scenario, seed in puma_envs.evaluation_suite(suite)[:pairs]:
            env = gym.make("PumaTrackingOuterLoop-v0", scenario=scenario, action_repeat=repeat)
            policy = make_policy(name, env)
            env.close()
            record = run_episode(policy, scenario, seed, env_kwargs={"action_repeat": repeat})
            errors.append(float(np.sqrt(np.mean(record.error[np.isfinite(record.error).all(axis=1)] ** 2))))
            diverged += int(record.terminated)
        out[name] = (float(np.median(errors)), diverged)
    return out


@pytest.mark.parametrize("suite", ["robustness", "generalization"])
@pytest.mark.parametrize("repeat", PERIODS)
def test_every_rate_aware_law_tracks_at_least_as_well_as_ctc_at_its_period(repeat: int, suite: str) -> None:
    """At 5 and 10 ms, each law that accepts the period has a median at or below ctc's there, none diverged."""
    medians = _suite_medians(repeat, RATE_AWARE, 8, suite)
    ctc, _ = medians["ctc"]
    assert "ctc" in RATE_AWARE and set(RATE_AWARE) | set(REFUSING) == set(CONTROLLER_NAMES)
    for name, (median, diverged) in medians.items():
        assert diverged == 0, f"{name} diverged at {repeat} ms"
        assert median <= ctc, f"{name}: {median:.3g} rad against ctc's {ctc:.3g} at {repeat} ms"


@pytest.mark.parametrize("repeat", PERIODS)
def test_ctc_keeps_its_bandwidth_and_its_tracking_at_the_learners_periods(repeat: int) -> None:
    """omega T = 0.6 at 10 ms: ctc's gains are unchanged at 5 and 10 ms and its robustness median moves < 1 %."""
    fast, slow = _suite_medians(1, ("ctc",), 4)["ctc"], _suite_medians(repeat, ("ctc",), 4)["ctc"]
    assert sampled_omega(TEXTBOOK_OMEGA, repeat * CONTROL_DT) == (TEXTBOOK_OMEGA,) * 6
    assert slow[1] == 0 and abs(slow[0] / fast[0] - 1.0) < 0.01


@pytest.mark.parametrize("name", ["dob-ctc", "adaptive-ctc"])
def test_a_stateful_law_is_discretized_for_the_period_it_is_built_for(name: str) -> None:
    """Built for a period (make_policy's period), dob-ctc's observer and adaptive-ctc's adaptation integrate over it."""
    env = gym.make("PumaTrackingOuterLoop-v0", action_repeat=10)
    assert policy_period(env) == pytest.approx(10 * CONTROL_DT)
    policy = CONTROLLERS[name].build(env, 10 * CONTROL_DT)
    obs, _ = env.reset(seed=0)
    policy.predict(obs, episode_start=np.array([True]))
    law = policy._laws[0]
    dt = law.observer.dt if name == "dob-ctc" else law.dt
    env.close()
    assert dt == pytest.approx(10 * CONTROL_DT)


def test_a_residual_base_runs_every_control_period_whatever_the_policy_period() -> None:
    """The inner loop of a residual at action_repeat=10 is built for the 1 ms control period, not the 10 ms one."""
    env = gym.make("PumaTrackingOuterLoop-v0", action_repeat=10)
    loop = attach_residual(env, "dob-ctc")
    env.reset(seed=0)
    env.step(np.zeros(6))
    law = loop.base._laws[0]
    env.close()
    assert law.observer.dt == pytest.approx(CONTROL_DT)

"""How episodes end: truncation at the duration, termination on divergence, and the last observation."""

from __future__ import annotations

import numpy as np
import pytest

from puma_envs.constants import CONTROL_DT, JOINT_UPPER, N_JOINTS, PAPER_EPISODE_DURATION
from puma_envs.scenario import Scenario
from tests.conftest import make

# The one warning we accept: actions are in physical units (README: RL users
# wrap with gymnasium.wrappers.RescaleAction).


def test_episode_truncates_at_the_scenario_duration() -> None:
    """The default episode lasts the paper's 2 s: truncated exactly at step duration / control_dt."""
    env = make("PumaTrackingOuterLoop-v0")
    env.reset(seed=0)
    n_expected = round(PAPER_EPISODE_DURATION / CONTROL_DT)
    for k in range(1, n_expected + 1):
        _, _, terminated, truncated, info = env.step(np.zeros(N_JOINTS))
        assert not terminated
        assert truncated == (k == n_expected)
    assert info["time"] == pytest.approx(PAPER_EPISODE_DURATION)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(N_JOINTS))
    env.close()


def test_numerical_blow_up_terminates_with_a_reason() -> None:
    """Absurd torques make the state diverge; the episode terminates (no exception) with the reason in info."""
    env = make(torque_limits=None)
    env.reset(seed=0)
    for _ in range(2000):
        obs, reward, terminated, truncated, info = env.step(np.full(N_JOINTS, 1e5))
        if terminated:
            break
    assert terminated and not truncated
    assert info.get("termination_reason")
    assert env.observation_space.contains(obs)
    assert np.isfinite(reward) and reward == sum(info["reward_terms"].values())
    assert info["reward_terms"]["divergence"] < 0
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(N_JOINTS))
    env.close()


def test_non_finite_state_terminates_with_a_finite_in_bounds_observation(monkeypatch: pytest.MonkeyPatch) -> None:
    """A NaN plant state terminates with 'non-finite joint state'; the observation has 0 for NaN and lies in the box."""
    env = make()
    env.reset(seed=0)
    plant = env.unwrapped.plant
    poisoned = np.full(2 * N_JOINTS, np.nan)
    step = plant.step
    monkeypatch.setattr(plant, "step", lambda tau: (step(tau), poisoned)[1])  # the state the period ends in
    monkeypatch.setattr(plant, "state_vector", lambda: poisoned)
    monkeypatch.setattr(plant, "joint_state", lambda: (poisoned[:N_JOINTS], poisoned[N_JOINTS:]))
    obs, reward, terminated, truncated, info = env.step(np.zeros(N_JOINTS))
    assert terminated and not truncated
    assert info["termination_reason"] == "non-finite joint state"
    assert np.all(obs[: 2 * N_JOINTS] == 0.0)  # NaN becomes 0
    assert env.observation_space.contains(obs) and np.isfinite(reward)
    env.close()


def test_divergence_bound_is_beyond_the_joint_limits() -> None:
    """A joint driven past its limit is simulated (no hard stop) until far beyond it, then terminated."""
    env = make(torque_limits=None)
    env.reset(seed=0)
    q_max = 0.0
    for _ in range(3000):
        action = np.zeros(N_JOINTS)
        action[0] = 20.0  # joint 1 only: spins up about the vertical axis
        _, _, terminated, truncated, info = env.step(action)
        q_max = max(q_max, abs(env.unwrapped.plant.joint_state()[0][0]))
        if terminated or truncated:
            break
    assert terminated
    assert q_max > JOINT_UPPER[0] + 1.0
    assert "joint(s) [1]" in info["termination_reason"]
    env.close()


def test_a_joint_spun_past_the_speed_bound_terminates_with_that_reason() -> None:
    """Full torque on the 4e-5 kg m^2 wrist passes 500 rad/s within a step: terminated, reason names the speed."""
    env = make()
    env.reset(seed=0)
    action = np.zeros(N_JOINTS)
    action[5] = env.action_space.high[5]
    _, reward, terminated, truncated, info = env.step(action)
    assert terminated and not truncated
    assert info["termination_reason"] == "joint(s) [6] faster than 500.0 rad/s"
    assert reward == info["reward_terms"]["divergence"] < 0
    env.close()


def test_diverging_on_the_last_period_terminates_and_does_not_truncate() -> None:
    """A divergence on the episode's final period is terminated=True, truncated=False: the two never coincide."""
    from puma_envs.scenario import PAPER_REFERENCE

    short = Scenario("five-periods", PAPER_REFERENCE, 5 * CONTROL_DT)
    env = make(scenario=short, torque_limits=None)
    env.reset(seed=0)
    for _ in range(4):
        _, _, terminated, truncated, _ = env.step(np.zeros(N_JOINTS))
        assert not terminated and not truncated
    kick = np.zeros(N_JOINTS)
    kick[5] = 1e5  # the light wrist passes DIVERGENCE_SPEED within one period
    _, _, terminated, truncated, info = env.step(kick)
    assert terminated and not truncated
    assert info["termination_reason"].startswith("joint(s) [6]")
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(N_JOINTS))
    env.close()


def test_a_diverged_observation_is_clipped_into_the_box_from_below_too() -> None:
    """A joint spun far negative ends the episode with an observation inside the box (clipped at its low bound)."""
    env = make(torque_limits=None)
    env.reset(seed=0)
    kick = np.zeros(6)
    kick[5] = -1e6
    obs, _, terminated, _, _ = env.step(kick)
    assert terminated
    assert env.unwrapped.observation_space.contains(obs)
    assert (
        obs[env.unwrapped.obs_slices["qd"]][5] == env.unwrapped.observation_space.low[env.unwrapped.obs_slices["qd"]][5]
    )
    env.close()


def test_terminate_error_ends_the_episode_on_the_first_period_beyond_it() -> None:
    """With terminate_error, the first period whose ||y - q_ref|| exceeds it ends the episode, no earlier one did,
    and its charge is the divergence charge with the tracking bound shrunk to the threshold."""
    limit = 0.3
    env = make("PumaTrackingOuterLoop-v0", scenario="train", terminate_error=limit)
    base = env.unwrapped
    env.reset(seed=3)
    errors = []
    for _ in range(4000):
        _, reward, terminated, truncated, info = env.step(np.zeros(N_JOINTS))
        errors.append(float(np.linalg.norm(info["error"])))
        if terminated or truncated:
            break
    assert terminated and not truncated, "the feedforward alone was meant to drift off"
    assert errors[-1] > limit and max(errors[:-1]) <= limit
    assert info["termination_reason"].startswith(f"tracking error {errors[-1]:.4g} rad beyond terminate_error")
    config = base.config
    assert config.tracking_bound == limit
    left = base.tables.n_steps - base.periods_done
    bound = limit + config.reward_weights["effort"] * config.effort_bound + config.reward_weights["divergence"]
    assert reward == info["reward_terms"]["divergence"]
    assert reward == pytest.approx(-(left + 1) * base.control_dt * bound, rel=1e-12)
    env.close()


def test_without_terminate_error_the_same_drift_runs_on() -> None:
    """The default (None) keeps the v0 rule: the same drift is not ended by its tracking error."""
    env = make("PumaTrackingOuterLoop-v0", scenario="train")
    env.reset(seed=3)
    for _ in range(200):
        _, _, terminated, _, info = env.step(np.zeros(N_JOINTS))
        assert not terminated
    assert np.linalg.norm(info["error"]) > 0.3
    env.close()

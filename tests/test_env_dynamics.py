"""The control period: actuation (clipping, linearization, saturation), the motion, the measurement, the observation."""

from __future__ import annotations

import dataclasses
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import puma_envs
from puma_envs.constants import CONTROL_DT, N_JOINTS, PEAK_TORQUES
from puma_envs.env import DEFAULT_PREVIEW_STEPS
from puma_envs.model import RigidBodyModel
from puma_envs.scenario import Scenario
from tests.conftest import make, paper_tracking_drawn_by, unexpected_warnings

# The one warning we accept: actions are in physical units (README: RL users
# wrap with gymnasium.wrappers.RescaleAction).

NORMALIZE_ADVICE = "symmetric and normalized"


def test_observation_layout_decodes_state_reference_and_preview() -> None:
    """obs_slices decodes q, qd, the reference now and its preview at each preview step."""
    env = make("PumaTrackingOuterLoop-v0")
    layout = env.unwrapped.obs_slices
    assert {"q", "qd", "q_ref", "qd_ref", "qdd_ref", "preview", "time"} <= set(layout)
    sizes = [s.stop - s.start for s in layout.values()]
    assert sum(sizes) == env.observation_space.shape[0]
    obs, _ = env.reset(seed=0)
    episode_ref = env.unwrapped.episode.reference
    for _ in range(100):
        obs, *_ = env.step(np.zeros(N_JOINTS))
    t = obs[layout["time"]][0]
    assert t == pytest.approx(100 * CONTROL_DT)
    q_ref, qd_ref, qdd_ref = episode_ref.sample(np.array([t]))
    np.testing.assert_allclose(obs[layout["q_ref"]], q_ref[0])
    np.testing.assert_allclose(obs[layout["qd_ref"]], qd_ref[0])
    np.testing.assert_allclose(obs[layout["qdd_ref"]], qdd_ref[0])
    preview = obs[layout["preview"]].reshape(len(DEFAULT_PREVIEW_STEPS), N_JOINTS)
    future = episode_ref.sample(t + CONTROL_DT * np.array(DEFAULT_PREVIEW_STEPS))[0]
    np.testing.assert_allclose(preview, future)
    q, qd = env.unwrapped.plant.joint_state()
    np.testing.assert_array_equal(obs[layout["q"]], q)
    np.testing.assert_array_equal(obs[layout["qd"]], qd)
    env.close()


def test_an_env_without_preview_has_an_empty_preview_block_and_passes_the_checkers() -> None:
    """preview_steps=() is allowed: no preview entries, tracking_error of q and qd only, a valid Gymnasium env."""
    env = make("PumaTrackingOuterLoop-v0", preview_steps=(), observation_extras=("tracking_error",))
    layout = env.unwrapped.obs_slices
    assert layout["preview"].stop == layout["preview"].start
    assert layout["tracking_error"].stop - layout["tracking_error"].start == 2 * N_JOINTS
    assert env.observation_space.shape == (5 * N_JOINTS + 1 + 2 * N_JOINTS,)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(env.unwrapped, skip_render_check=True)
    assert unexpected_warnings(caught) == []
    obs, _ = env.reset(seed=0)
    for _ in range(50):
        obs, *_ = env.step(np.zeros(N_JOINTS))
        assert env.observation_space.contains(obs)
    env.close()


def test_outer_loop_linearizes_the_nominal_arm_exactly(rng: np.random.Generator) -> None:
    """In the nominal episode the measured joint acceleration equals the commanded u (to 1e-8 relative)."""
    env = make("PumaTrackingOuterLoop-v0", torque_limits=None)
    obs, _ = env.reset(seed=0)
    layout = env.unwrapped.obs_slices
    for _ in range(200):
        u = rng.uniform(-50.0, 50.0, N_JOINTS)
        qd_before = obs[layout["qd"]]
        obs, _, terminated, _, info = env.step(u)
        assert not terminated and not info["clipped"].any()
        measured = (obs[layout["qd"]] - qd_before) / CONTROL_DT
        np.testing.assert_allclose(measured, u, rtol=0, atol=1e-8 * np.max(np.abs(u)))
    env.close()


def test_gravity_compensation_holds_a_pose_for_two_seconds() -> None:
    """Torque = g_hat(q_measured) keeps the arm still for 2 s; zero torque lets it fall."""
    pose = np.array([0.4, -0.6, 0.9, 0.3, -0.8, 0.2])
    drift = {}
    for label, compensate in (("held", True), ("dropped", False)):
        env = make()
        env.reset(seed=0)
        env.unwrapped.place(pose, np.zeros(N_JOINTS))  # the pose set by hand becomes the measurement
        model = env.unwrapped.nominal_model
        layout = env.unwrapped.obs_slices
        q = pose
        for _ in range(round(2.0 / CONTROL_DT) - 1):
            action = model.gravity_torque(q) if compensate else np.zeros(N_JOINTS)
            obs, _, terminated, truncated, _ = env.step(action)
            q = obs[layout["q"]]
            if terminated or truncated:
                break
        drift[label] = float(np.max(np.abs(q - pose)))
        env.close()
    assert drift["held"] < 1e-9
    assert drift["dropped"] > 0.1


def test_out_of_range_torques_are_clipped_and_flagged() -> None:
    """A torque beyond the limit is applied at the limit and flagged in info['clipped'], never rescaled."""
    env = make()
    env.reset(seed=0)
    action = np.zeros(N_JOINTS)
    action[1] = 10 * PEAK_TORQUES[1]
    action[2] = 0.5 * PEAK_TORQUES[2]
    _, _, _, _, info = env.step(action)
    assert info["clipped"].tolist() == [False, True, False, False, False, False]
    assert info["torque"][1] == PEAK_TORQUES[1]
    assert info["torque"][2] == 0.5 * PEAK_TORQUES[2]
    env.close()


def test_out_of_range_outer_loop_actions_are_clipped_and_flagged() -> None:
    """An acceleration beyond accel_limits is applied at the limit and flagged, never rescaled."""
    env = make("PumaTrackingOuterLoop-v0", accel_limits=100.0, torque_limits=None)
    obs, _ = env.reset(seed=0)
    qd_before = obs[env.unwrapped.obs_slices["qd"]]
    u = np.array([500.0, -50.0, 0.0, 0.0, 0.0, -1e4])
    obs, _, _, _, info = env.step(u)
    assert info["clipped"].tolist() == [True, False, False, False, False, True]
    measured = (obs[env.unwrapped.obs_slices["qd"]] - qd_before) / CONTROL_DT
    np.testing.assert_allclose(measured, [100.0, -50.0, 0.0, 0.0, 0.0, -100.0], atol=1e-6)
    env.close()


def test_outer_loop_torque_saturation_is_flagged() -> None:
    """In outer-loop mode a linearized torque beyond the limits is saturated and flagged in info['saturated']."""
    env = make("PumaTrackingOuterLoop-v0")
    env.reset(seed=0)
    u = np.zeros(N_JOINTS)
    u[0] = 5000.0  # ~12 kN m on joint 1
    _, _, _, _, info = env.step(u)
    assert not info["clipped"].any()
    assert info["saturated"][0] and info["torque"][0] == PEAK_TORQUES[0]
    env.close()


def test_substeps_and_a_longer_control_period_integrate_the_same_motion() -> None:
    """substeps=4 and control_dt=2 ms follow the 1 ms trajectory of a held torque to O(dt); time is in seconds."""
    finals = {}
    for control_dt, substeps in ((1e-3, 1), (1e-3, 4), (2e-3, 1), (2e-3, 8)):
        env = make(control_dt=control_dt, substeps=substeps)
        env.reset(seed=0)
        torque = env.unwrapped.nominal_model.gravity_torque(np.zeros(N_JOINTS)) + np.array([2.0, 2.0, 1.0, 0, 0, 0])
        steps = round(0.2 / control_dt)
        for _ in range(steps):
            _, _, terminated, _, info = env.step(torque)
            assert not terminated
        assert info["time"] == pytest.approx(0.2)
        finals[(control_dt, substeps)] = env.unwrapped.plant.joint_state()[0]
        env.close()
    ref = finals[(1e-3, 1)]
    assert np.max(np.abs(ref)) > 0.01  # it moved
    for key, q in finals.items():
        # Semi-implicit Euler at 1/4 ms vs 1 ms: O(dt) apart, and not identical (the substeps are real).
        assert np.max(np.abs(q - ref)) < 5e-3 * np.max(np.abs(ref)) + 1e-6, key
        if key != (1e-3, 1):
            assert not np.array_equal(q, ref), key


def test_a_step_of_one_control_period_has_no_trace() -> None:
    """info["trace"] exists only when a step holds several control periods (action_repeat > 1)."""
    env = make()
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(6, dtype=np.float32))
    assert "trace" not in info
    env.close()
    env = make(action_repeat=2)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(6, dtype=np.float32))
    assert len(info["trace"]["time"]) == 2
    env.close()


def test_the_outer_loop_linearizes_with_the_measured_state_not_the_true_one() -> None:
    """Outer loop under sensor noise: tau = A_hat(q_meas) u + H_hat(q_meas, qd_meas), the state the agent observes."""
    from puma_envs.disturbance import SensorNoise
    from puma_envs.scenario import PAPER_REFERENCE

    noisy = Scenario(
        "noisy", PAPER_REFERENCE, 0.05, disturbances=(SensorNoise(position_std=(0.01,) * 6, velocity_std=(0.1,) * 6),)
    )
    env = gym.make("PumaTrackingOuterLoop-v0", scenario=noisy, torque_limits=None)
    obs, _ = env.reset(seed=3)
    base = env.unwrapped
    layout = base.obs_slices
    u = np.linspace(-20.0, 20.0, N_JOINTS)
    for _ in range(5):
        q_true, qd_true = (x.copy() for x in base.plant.joint_state())
        q_meas, qd_meas = obs[layout["q"]], obs[layout["qd"]]
        assert np.max(np.abs(q_meas - q_true)) > 1e-3  # the noise is there
        obs, _, _, _, info = env.step(u)
        np.testing.assert_array_equal(info["torque"], base.nominal_model.inverse_dynamics(q_meas, qd_meas, u))
        assert not np.allclose(info["torque"], base.nominal_model.inverse_dynamics(q_true, qd_true, u))
    env.close()


def test_reset_rebuilds_the_linearizer_on_the_episodes_nominal_model() -> None:
    """An episode with another nominal arm: reset linearizes with it; a paper-nominal episode restores the paper's."""
    from puma_envs.model import PAPER_ARM

    heavier = PAPER_ARM.with_payload(3.0)
    believing = paper_tracking_drawn_by(lambda sample, _: dataclasses.replace(sample(), nominal=heavier))
    paper = puma_envs.SCENARIOS["paper-tracking"]
    env = gym.make("PumaTrackingOuterLoop-v0", torque_limits=None)
    base = env.unwrapped
    u = np.linspace(-5.0, 5.0, N_JOINTS)
    for scenario, arm in ((believing, heavier), (paper, PAPER_ARM)):
        obs, _ = env.reset(seed=0, options={"scenario": scenario})
        assert base.nominal_model.arm == arm
        _, _, _, _, info = env.step(u)
        q, qd = obs[base.obs_slices["q"]], obs[base.obs_slices["qd"]]
        np.testing.assert_array_equal(info["torque"], RigidBodyModel(arm).inverse_dynamics(q, qd, u))
    env.close()


def test_the_measurement_is_the_true_state_plus_the_scheduled_offsets() -> None:
    """Observed q = q_true + output offset + position noise and qd = qd_true + velocity noise, exactly."""
    env = make(scenario="robustness")
    obs, _ = env.reset(seed=1000)
    base = env.unwrapped
    schedule = base.episode.schedule
    hold = base.nominal_model.gravity_torque(obs[:6])
    for k in range(1, 50):
        obs, *_ = env.step(hold)
        q, qd = base.plant.joint_state()
        np.testing.assert_array_equal(
            obs[:6],
            (
                np.concatenate([q, qd])
                + np.concatenate([schedule.output_offset[k] + schedule.position_noise[k], schedule.velocity_noise[k]])
            )[:6],
        )
        np.testing.assert_array_equal(obs[6:12], qd + schedule.velocity_noise[k])
    env.close()

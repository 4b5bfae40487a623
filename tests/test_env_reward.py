"""The reward: its terms, what each measures, and the divergence charge."""

from __future__ import annotations

import numpy as np
import pytest

from puma_envs.constants import CONTROL_DT, JOINT_UPPER, N_JOINTS, PEAK_TORQUES
from tests.conftest import ENV_IDS, make, random_actions

# The one warning we accept: actions are in physical units (README: RL users
# wrap with gymnasium.wrappers.RescaleAction).


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_reward_is_the_sum_of_its_terms(env_id: str, rng: np.random.Generator) -> None:
    """Each term is weight x rate x dt, recomputed from the true state and info; together they are the reward."""
    weights = {"tracking": 1.0, "velocity": 0.1, "effort": 0.01, "divergence": 1.0}
    # One control period per step, whatever the id's policy period, so each term is one period's
    # (test_policy_rate checks that k periods per step add up to k steps of one).
    env = make(env_id, reward_weights=weights, action_repeat=1)
    obs, _ = env.reset(seed=0)
    s = env.unwrapped.obs_slices
    for a in random_actions(env, rng, 200):
        obs, reward, terminated, _, info = env.step(a)
        terms = info["reward_terms"]
        assert set(terms) == set(weights)
        if terminated:
            assert terms["divergence"] < 0 and reward == terms["divergence"]
            break
        # Costs use the true state and the controlled output, never the noisy measurement.
        _, qd_true = env.unwrapped.plant.joint_state()
        velocity_error = qd_true - obs[s["qd_ref"]]
        effort = np.mean((info["torque"] / np.asarray(PEAK_TORQUES)) ** 2)
        assert terms["tracking"] == pytest.approx(-1.0 * np.linalg.norm(info["error"]) * CONTROL_DT)
        assert terms["velocity"] == pytest.approx(-0.1 * np.linalg.norm(velocity_error) * CONTROL_DT)
        assert terms["effort"] == pytest.approx(-0.01 * effort * CONTROL_DT)
        assert terms["divergence"] == 0.0
        assert reward == pytest.approx(terms["tracking"] + terms["velocity"] + terms["effort"], rel=1e-12)
    env.close()


def test_tracking_term_is_the_output_error_norm() -> None:
    """reward_terms['tracking'] = -w ||y - q_ref|| dt, with info['error'] = y - q_ref."""
    env = make(reward_weights={"tracking": 2.0})
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(N_JOINTS))
    assert info["reward_terms"]["tracking"] == pytest.approx(-2.0 * np.linalg.norm(info["error"]) * CONTROL_DT)
    env.close()


def test_the_divergence_charge_is_every_period_left_at_the_cost_bound() -> None:
    """Diverging at period k charges -(n - k + 1) dt (w_t C_t + w_v C_v + w_e C_e + w_d), the documented bound."""
    from puma_envs.constants import JOINT_LOWER, PEAK_TORQUES
    from puma_envs.disturbance import OUTPUT_AMPLITUDE
    from puma_envs.env import DIVERGENCE_MARGIN, DIVERGENCE_SPEED

    weights = {"tracking": 2.0, "velocity": 0.5, "effort": 0.3, "divergence": 7.0}
    env = make(torque_limits=None, reward_weights=weights)
    env.reset(seed=0)
    base = env.unwrapped
    n, dt = base.tables.n_steps, base.control_dt
    kick = np.zeros(6)
    kick[5] = 1e5  # the 4e-5 kg m^2 wrist: beyond DIVERGENCE_SPEED within a period
    terminated, k = False, 0
    while not terminated:
        _, _, terminated, _, info = env.step(kick)
        k += 1
    assert k == 1 and info["termination_reason"]
    lower, upper = np.asarray(JOINT_LOWER), np.asarray(JOINT_UPPER)
    tracking = np.linalg.norm(upper - lower + DIVERGENCE_MARGIN + OUTPUT_AMPLITUDE.high)
    ref_qd = base.episode.reference.sample(np.arange(n + 1) * dt)[1]
    velocity = np.linalg.norm(DIVERGENCE_SPEED + np.max(np.abs(ref_qd), axis=0))
    torque = np.full(6, 1e6)  # UNSATURATED_TORQUE_BOUND with torque_limits=None
    effort = float(torque**2 @ (1.0 / np.asarray(PEAK_TORQUES) ** 2 / 6))
    bound = 2.0 * tracking + 0.5 * velocity + 0.3 * effort + 7.0
    assert info["reward_divergence"] == pytest.approx(-(n - k + 1) * dt * bound, rel=1e-12)
    assert info["reward_tracking"] == info["reward_velocity"] == info["reward_effort"] == 0.0
    env.close()


def test_info_reports_the_true_error_beside_the_measured_output_error() -> None:
    """info["true_error"] is q - q_ref of the plant; info["error"] is y - q_ref, which an output step shifts."""
    env = make(scenario="paper-output-disturbance")
    obs, _ = env.reset(seed=0)
    base = env.unwrapped
    hold = base.nominal_model.gravity_torque(obs[:6])
    for _ in range(400):  # past the +0.2 rad output step at 0.3 s
        _, _, _, _, info = env.step(hold)
    q, _ = base.plant.joint_state()
    q_ref = base.episode.reference.sample(np.array([info["time"]]))[0][0]
    np.testing.assert_allclose(info["true_error"], q - q_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(info["error"] - info["true_error"], base.episode.schedule.output_offset[400], atol=1e-12)
    env.close()

"""The Gymnasium environment: API conformance, physics through the API, bad input."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import warnings
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from gymnasium.utils.passive_env_checker import env_render_passive_checker

import puma_envs
from puma_envs.constants import CONTROL_DT, JOINT_UPPER, N_JOINTS, PAPER_EPISODE_DURATION, PEAK_TORQUES
from puma_envs.env import DEFAULT_PREVIEW_STEPS, PumaTrackingEnv
from puma_envs.model import RigidBodyModel
from puma_envs.scenario import Episode, Scenario
from tests.conftest import ENV_IDS, make

# The one warning we accept: actions are in physical units (README: RL users
# wrap with gymnasium.wrappers.RescaleAction).
NORMALIZE_ADVICE = "symmetric and normalized"


def _unexpected(caught: list[warnings.WarningMessage]) -> list[str]:
    return [str(w.message) for w in caught if NORMALIZE_ADVICE not in str(w.message)]


def _random_actions(env: gym.Env, rng: np.random.Generator, n: int) -> list[np.ndarray]:
    """Actions that move the arm without diverging within a few hundred steps."""
    if env.unwrapped.action_mode == "outer_loop":
        scale = np.full(N_JOINTS, 20.0)  # rad/s^2
    else:
        # The wrist's inertia is tiny (M(0)[5, 5] ~ 4e-5 kg m^2): N m there is a lot.
        scale = np.array([5.0, 5.0, 2.0, 1e-2, 1e-2, 1e-3])
    return [rng.uniform(-1.0, 1.0, N_JOINTS) * scale for _ in range(n)]


# -- API conformance ---------------------------------------------------------------------


def _gymnasium_check(env: gym.Env) -> None:
    # The human render mode needs a display; rgb_array is checked below.
    gym_check_env(env, skip_render_check=True)


def _sb3_check(env: gym.Env) -> None:
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    sb3_check_env(env, warn=True)


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("checker", [_gymnasium_check, _sb3_check], ids=["gymnasium", "sb3"])
def test_env_checkers_pass_without_warnings(env_id: str, checker: object) -> None:
    """gymnasium's and SB3's env checkers accept every registered env, warning only about action normalization."""
    env = make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        checker(env.unwrapped)
    env.close()
    assert _unexpected(caught) == []


def test_rgb_array_render_gives_an_image_of_the_arm() -> None:
    """render_mode='rgb_array' returns an offscreen uint8 (H, W, 3) frame that shows something."""
    env = make(render_mode="rgb_array")
    env.reset(seed=0)
    env_render_passive_checker(env.unwrapped)
    frame = env.render()
    env.close()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 5.0  # not a blank image


def test_human_render_without_display_fails_politely(monkeypatch: pytest.MonkeyPatch) -> None:
    """render_mode='human' with no display raises ValueError instead of PyBullet killing the process."""
    monkeypatch.delenv("DISPLAY", raising=False)
    with pytest.raises(ValueError, match="rgb_array"):
        make(render_mode="human")


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_make_from_spec_rebuilds_the_same_env(env_id: str) -> None:
    """gym.make(env.spec) rebuilds an env with the same kwargs and the same rollout."""
    env = make(env_id, torque_limits=None, preview_steps=(5, 20))
    clone = gym.make(env.spec)
    assert clone.unwrapped.preview_steps == (5, 20)
    assert clone.unwrapped.torque_limits is None
    assert clone.unwrapped.action_mode == env.unwrapped.action_mode
    obs_a, _ = env.reset(seed=3)
    obs_b, _ = clone.reset(seed=3)
    np.testing.assert_array_equal(obs_a, obs_b)
    for _ in range(50):
        obs_a, *_ = env.step(np.zeros(N_JOINTS))
        obs_b, *_ = clone.step(np.zeros(N_JOINTS))
    np.testing.assert_array_equal(obs_a, obs_b)
    env.close()
    clone.close()


@pytest.mark.parametrize("env_id", ["PumaTracking-v0", "PumaTrackingOuterLoop-v0"])
@pytest.mark.parametrize("mode", ["sync", "async"])
def test_make_vec_runs_and_matches_single_envs(env_id: str, mode: str) -> None:
    """gym.make_vec (sync and async) steps like the same envs made one by one."""
    # Async workers are spawned, not forked: earlier tests import torch, whose
    # threads make a fork of this process unsafe.
    vector_kwargs = {"context": "spawn"} if mode == "async" else None
    envs = gym.make_vec(env_id, num_envs=2, vectorization_mode=mode, vector_kwargs=vector_kwargs)
    obs, _ = envs.reset(seed=[3, 4])
    single = make(env_id)
    single_obs, _ = single.reset(seed=4)
    np.testing.assert_array_equal(obs[1], single_obs)
    hold = np.zeros((2, N_JOINTS))
    for _ in range(20):
        obs, reward, terminated, truncated, _ = envs.step(hold)
        single_obs, single_reward, *_ = single.step(hold[1])
    assert not terminated.any() and not truncated.any()
    np.testing.assert_array_equal(obs[1], single_obs)
    assert reward[1] == single_reward
    envs.close()
    single.close()


@pytest.mark.parametrize("env_id", ["PumaTracking-v0", "PumaTrackingOuterLoop-v0"])
def test_sb3_subproc_vec_env_runs(env_id: str) -> None:
    """SB3's SubprocVecEnv steps the env in worker processes, in both action modes."""
    from stable_baselines3.common.vec_env import SubprocVecEnv

    # "module:id" makes each worker import puma_envs, which registers the ids.
    venv = SubprocVecEnv([lambda: gym.make(f"puma_envs:{env_id}") for _ in range(2)])
    obs = venv.reset()
    assert obs.shape == (2, venv.observation_space.shape[0])
    for _ in range(20):
        obs, rewards, dones, _ = venv.step(np.zeros((2, N_JOINTS)))
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(rewards)) and not dones.any()
    venv.close()


def test_package_import_registers_every_env_id() -> None:
    """Importing puma_envs registers each id in ENV_IDS with its entry point."""
    for env_id in puma_envs.ENV_IDS:
        assert gym.spec(env_id).entry_point == "puma_envs.env:PumaTrackingEnv"


def test_puma_envs_imports_no_controllers_sb3_or_torch() -> None:
    """Dependencies point one way: importing puma_envs loads neither controllers, baselines, SB3 nor torch."""
    code = (
        "import sys, gymnasium as gym, puma_envs; gym.make('PumaTracking-v0').reset(seed=0);"
        "bad = [m for m in ('controllers', 'baselines', 'stable_baselines3', 'torch') if m in sys.modules];"
        "print(bad); sys.exit(1 if bad else 0)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=dict(os.environ))
    assert result.returncode == 0, result.stdout + result.stderr


# -- episodes, determinism, layout ----------------------------------------------------------------


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_same_seed_same_actions_bit_identical_in_two_instances(env_id: str, rng: np.random.Generator) -> None:
    """Two env instances with the same seed and actions produce bit-identical observations and rewards."""
    actions = _random_actions(gym.make(env_id), rng, 300)
    runs = []
    for _ in range(2):
        env = make(env_id)
        obs, _ = env.reset(seed=42)
        trace = [obs]
        for a in actions:
            obs, reward, *_ = env.step(a)
            trace.extend([obs, np.array([reward])])
        runs.append(np.concatenate(trace))
        env.close()
    np.testing.assert_array_equal(runs[0], runs[1])


def test_reset_restores_the_initial_state(rng: np.random.Generator) -> None:
    """A second episode in the same instance replays the first bit for bit."""
    env = make()
    actions = _random_actions(env, rng, 200)
    traces = []
    for _ in range(2):
        obs, _ = env.reset(seed=7)
        traces.append(np.concatenate([obs] + [env.step(a)[0] for a in actions]))
    env.close()
    np.testing.assert_array_equal(traces[0], traces[1])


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
    assert _unexpected(caught) == []
    obs, _ = env.reset(seed=0)
    for _ in range(50):
        obs, *_ = env.step(np.zeros(N_JOINTS))
        assert env.observation_space.contains(obs)
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_reward_is_the_sum_of_its_terms(env_id: str, rng: np.random.Generator) -> None:
    """Each term is weight x rate x dt, recomputed from the true state and info; together they are the reward."""
    weights = {"tracking": 1.0, "velocity": 0.1, "effort": 0.01, "divergence": 1.0}
    env = make(env_id, reward_weights=weights)
    obs, _ = env.reset(seed=0)
    s = env.unwrapped.obs_slices
    for a in _random_actions(env, rng, 200):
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


# -- physics through the env -------------------------------------------------------------------------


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
        env.unwrapped.plant.reset(pose, np.zeros(N_JOINTS))
        env.unwrapped._measure()  # the pose set by hand becomes the measurement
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
    """If the simulator ever returns NaN, the step terminates with 'non-finite joint state' and a usable observation."""
    env = make()
    env.reset(seed=0)
    plant = env.unwrapped.plant
    poisoned = np.full(2 * N_JOINTS, np.nan)
    monkeypatch.setattr(plant, "state_vector", lambda: poisoned)
    monkeypatch.setattr(plant, "joint_state", lambda: (poisoned[:N_JOINTS], poisoned[N_JOINTS:]))
    obs, reward, terminated, truncated, info = env.step(np.zeros(N_JOINTS))
    assert terminated and not truncated
    assert info["termination_reason"] == "non-finite joint state"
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


# -- actions: clipping and bad input -----------------------------------------------------------------------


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


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize(
    ("action", "message"),
    [
        (np.zeros(5), r"shape \(6,\)"),
        (np.zeros((1, 6)), r"shape \(6,\)"),
        (np.array([np.nan, 0, 0, 0, 0, 0]), "finite"),
        (np.array([0, 0, np.inf, 0, 0, 0]), "finite"),
        (np.zeros(6, dtype=complex), "real numbers"),
        (["a", "b", "c", "d", "e", "f"], "real numbers"),
    ],
)
def test_malformed_actions_raise_value_error(env_id: str, action: np.ndarray, message: str) -> None:
    """Wrong-shape and non-finite actions raise ValueError and leave the episode untouched."""
    env = make(env_id)
    env.reset(seed=0)
    state_before = env.unwrapped.plant.state_vector().copy()
    with pytest.raises(ValueError, match=message):
        env.step(action)
    np.testing.assert_array_equal(env.unwrapped.plant.state_vector(), state_before)
    env.step(np.zeros(N_JOINTS))  # the episode goes on
    env.close()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"action_mode": "velocity"}, r"action_mode must be one of \('torque', 'outer_loop'\)"),
        ({"scenario": "no-such-scenario"}, "give a registered name"),
        ({"control_dt": 0.0}, r"control_dt must be in \(0, 0.1\]"),
        ({"control_dt": float("nan")}, r"control_dt must be in \(0, 0.1\]"),
        ({"control_dt": "1ms"}, "control_dt must be a number"),
        ({"substeps": 0}, r"substeps must be an integer in \[1, 100\]"),
        ({"substeps": 2.5}, r"substeps must be an integer in \[1, 100\]"),
        ({"torque_limits": [1.0, 2.0]}, "torque_limits must be a positive finite number or 6"),
        ({"torque_limits": -5.0}, "torque_limits must be a positive finite number or 6"),
        ({"accel_limits": [np.inf] * 6}, "accel_limits must be a positive finite number or 6"),
        ({"preview_steps": (16, 10)}, "preview_steps must be strictly increasing integers"),
        ({"preview_steps": (0, 10)}, "preview_steps must be strictly increasing integers"),
        ({"preview_steps": 10}, "preview_steps must be strictly increasing integers"),
        ({"reward_weights": {"tracknig": 1.0}}, "allowed terms"),
        ({"reward_weights": [1.0, 0.0]}, "reward_weights must be a mapping"),
        ({"torque_limits": "abc"}, "torque_limits must be a positive finite number or 6"),
        ({"torque_limits": True}, "torque_limits must be a positive finite number or 6"),
        ({"preview_steps": "ab"}, "preview_steps must be strictly increasing integers"),
        ({"preview_steps": (10.5, 16)}, "preview_steps must be strictly increasing integers"),
        ({"reward_weights": {"effort": -1.0}}, "must be a finite number >= 0"),
        ({"reward_weights": {"effort": True}}, "must be a finite number >= 0"),
        ({"reward_weights": {"effort": "1"}}, "must be a finite number >= 0"),
        ({"observation_extras": {"error_integral"}}, "observation_extras must be a list of distinct names"),
        ({"render_mode": "video"}, "render_mode must be one of"),
        ({"action_repeat": 0}, r"action_repeat must be an integer in \[1, 1000\]"),
        ({"action_repeat": 2.0}, r"action_repeat must be an integer in \[1, 1000\]"),
        ({"observation_extras": ("memory",)}, r"observation_extras must be a list of distinct names from \('tracking"),
        ({"observation_extras": "error_integral"}, "observation_extras must be a list of distinct names"),
        ({"observation_extras": ("error_integral",) * 2}, "observation_extras must be a list of distinct names"),
    ],
)
def test_bad_constructor_arguments_raise_value_error_naming_the_allowed_values(
    kwargs: dict[str, object], message: str
) -> None:
    """Every invalid keyword argument raises ValueError whose message names what is allowed."""
    with pytest.raises(ValueError, match=message):
        PumaTrackingEnv(**kwargs)


def test_unknown_reset_option_raises_value_error() -> None:
    """reset(options=...) accepts only known keys and says which."""
    env = make()
    with pytest.raises(ValueError, match=r"allowed: \['scenario'\]"):
        env.reset(options={"scenery": "paper-tracking"})
    env.close()


def test_reset_option_switches_scenario() -> None:
    """reset(options={'scenario': name}) switches away from the default: new name, hash, draws and plant."""
    env = make()
    _, default = env.reset(seed=1003)
    assert default["scenario"] == "paper-tracking"
    _, info = env.reset(seed=1003, options={"scenario": "robustness"})
    assert info["scenario"] == "robustness" and env.unwrapped.scenario.name == "robustness"
    assert info["scenario_hash"] != default["scenario_hash"]
    assert info["schedule"]["mismatch"] and not default["schedule"]["mismatch"]
    assert env.unwrapped.plant.arm != env.unwrapped.nominal_model.arm  # the payload and friction are in the plant
    _, again = env.reset(seed=1003)  # the switch persists for later resets
    assert again["episode_digest"] == info["episode_digest"]
    with pytest.raises(ValueError, match="give a registered name"):
        env.reset(options={"scenario": "nope"})
    env.close()


def test_a_pickled_env_rebuilds_itself_from_its_arguments() -> None:
    """pickle gives a fresh, working env with the same arguments: same first observation for the same seed."""
    import pickle

    env = PumaTrackingEnv(action_mode="outer_loop", scenario="robustness", action_repeat=5)
    obs, _ = env.reset(seed=1003)
    env.step(np.zeros(N_JOINTS))
    copy = pickle.loads(pickle.dumps(env))
    assert copy.action_repeat == 5 and copy.action_mode == "outer_loop" and copy.scenario.name == "robustness"
    with pytest.raises(RuntimeError, match="reset"):
        copy.step(np.zeros(N_JOINTS))  # no episode state travels
    copy_obs, _ = copy.reset(seed=1003)
    np.testing.assert_array_equal(copy_obs, obs)
    env.close()
    copy.close()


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


def test_the_divergence_charge_is_every_period_left_at_the_cost_bound() -> None:
    """Diverging at period k charges -(n - k + 1) dt (w_t C_t + w_v C_v + w_e C_e + w_d), the documented bound."""
    from puma_envs.constants import JOINT_LOWER, JOINT_UPPER, PEAK_TORQUES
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


def test_a_non_finite_state_ends_the_episode_with_a_finite_in_box_observation() -> None:
    """A NaN plant state (a numerical blow-up) terminates; the last observation has 0 for NaN and lies in the box."""
    env = make()
    env.reset(seed=0)
    base = env.unwrapped
    plant_step = base.plant.step

    def blow_up(tau: np.ndarray) -> None:
        plant_step(tau)
        base.plant._state = np.full(12, np.nan)
        base.plant._q, base.plant._qd = base.plant._state[:6], base.plant._state[6:]

    base.plant.step = blow_up
    obs, _, terminated, _, info = env.step(np.zeros(6, dtype=np.float32))
    assert terminated and info["termination_reason"] == "non-finite joint state"
    assert np.all(obs[:12] == 0.0) and base.observation_space.contains(obs)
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


def _paper_tracking_drawn_by(draw: Callable[[Callable[[], Episode], np.random.Generator], Episode]) -> Scenario:
    """paper-tracking whose episodes come from ``draw(sample, rng)``, ``sample()`` being its own draw.

    For reset paths no registered scenario reaches (another nominal arm, a failing draw).
    """

    @dataclasses.dataclass(frozen=True)
    class Drawn(Scenario):
        def sample(self, rng: np.random.Generator, control_dt: float) -> Episode:
            return draw(lambda: Scenario.sample(self, rng, control_dt), rng)

    paper = puma_envs.SCENARIOS["paper-tracking"]
    return Drawn(**{f.name: getattr(paper, f.name) for f in dataclasses.fields(paper)})


def test_reset_rebuilds_the_linearizer_on_the_episodes_nominal_model() -> None:
    """An episode with another nominal arm: reset linearizes with it; a paper-nominal episode restores the paper's."""
    from puma_envs.model import PAPER_ARM

    heavier = PAPER_ARM.with_payload(3.0)
    believing = _paper_tracking_drawn_by(lambda sample, _: dataclasses.replace(sample(), nominal=heavier))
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


def test_a_failing_episode_draw_leaves_the_generator_and_the_episode_as_they_were() -> None:
    """If the scenario cannot draw an episode, reset re-raises and keeps the previous seed, generator and episode."""

    def fail(sample: Callable[[], Episode], rng: np.random.Generator) -> Episode:
        rng.random()  # consumes randomness before failing
        raise ValueError("cannot draw")

    broken = _paper_tracking_drawn_by(fail)
    paper = puma_envs.SCENARIOS["paper-tracking"]
    env = gym.make("PumaTracking-v0")
    env.reset(seed=5)
    base = env.unwrapped
    episode, seed, state = base.episode, base.np_random_seed, base.np_random.bit_generator.state
    with pytest.raises(ValueError, match="cannot draw"):
        env.reset(seed=9, options={"scenario": broken})
    assert base.episode is episode and base.np_random_seed == seed
    assert base.np_random.bit_generator.state == state
    assert base.scenario is paper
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


def test_a_pickled_env_is_rebuilt_with_every_constructor_argument() -> None:
    """pickle/unpickle gives an env built from all the original's arguments, not some of them."""
    import pickle

    from puma_envs.env import PumaTrackingEnv

    kwargs = {
        "action_mode": "outer_loop",
        "scenario": "robustness",
        "control_dt": 2e-3,
        "substeps": 2,
        "action_repeat": 3,
        "torque_limits": 50.0,
        "accel_limits": 400.0,
        "preview_steps": (5, 10),
        "observation_extras": ("error_integral",),
        "reward_weights": {"velocity": 0.5},
        "render_mode": "rgb_array",
    }
    env = PumaTrackingEnv(**kwargs)
    copy = pickle.loads(pickle.dumps(env))
    assert copy.action_mode == "outer_loop" and copy.scenario.name == "robustness"
    assert copy.control_dt == 2e-3 and copy.plant.substeps == 2 and copy.action_repeat == 3
    np.testing.assert_array_equal(copy.torque_limits, env.torque_limits)
    np.testing.assert_array_equal(copy.action_space.high, env.action_space.high)
    assert copy.preview_steps == (5, 10) and copy.observation_extras == ("error_integral",)
    assert copy.reward_weights == env.reward_weights and copy.render_mode == "rgb_array"
    env.close()
    copy.close()


def test_counts_and_bounds_accept_their_documented_edges() -> None:
    """Closed ends are allowed (action_repeat 1000, control_dt 0.1 s, preview 1 and 10000); limits must be > 0."""
    from puma_envs.config import MAX_ACTION_REPEAT, MAX_CONTROL_DT, MAX_PREVIEW
    from puma_envs.env import PumaTrackingEnv

    PumaTrackingEnv(action_repeat=MAX_ACTION_REPEAT).close()
    PumaTrackingEnv(torque_limits=0.5, accel_limits=0.5).close()
    PumaTrackingEnv(control_dt=MAX_CONTROL_DT).close()
    PumaTrackingEnv(preview_steps=(1, MAX_PREVIEW)).close()
    for bad in (
        {"torque_limits": 0.0},
        {"accel_limits": 0.0},
        {"action_repeat": MAX_ACTION_REPEAT + 1},
        {"control_dt": MAX_CONTROL_DT * 1.001},
        {"preview_steps": (1, MAX_PREVIEW + 1)},
        {"preview_steps": (10, 10)},  # strictly increasing: a repeat is refused
    ):
        with pytest.raises(ValueError):
            PumaTrackingEnv(**bad)


@pytest.mark.parametrize("mode", ["torque", "outer_loop"])
@pytest.mark.parametrize("bound", [0.5, 3.0])
def test_every_action_in_the_float32_box_passes_the_clip_unchanged(mode: str, bound: float) -> None:
    """The float32 box is rounded towards zero (below 1 and above it): its corner is inside the bound, never clipped."""
    env = PumaTrackingEnv(action_mode=mode, torque_limits=bound, accel_limits=bound)
    high = env.action_space.high.astype(np.float64)
    assert np.all(high < bound) and np.all(np.nextafter(env.action_space.high, np.float32(np.inf)) >= bound)
    env.reset(seed=0)
    _, _, _, _, info = env.step(env.action_space.high)
    assert not info["clipped"].any()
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


def test_reset_info_keeps_the_monitor_key_free() -> None:
    """info["episode"] is SB3 Monitor's and RecordEpisodeStatistics' key: reset and step infos never use it."""
    env = make(scenario="robustness")
    _, info = env.reset(seed=1000)
    assert "episode" not in info and info["schedule"]["scenario"] == "robustness"
    _, _, _, _, info = env.step(np.zeros(6))
    assert "episode" not in info
    env.close()


def test_importing_and_connecting_prints_nothing() -> None:
    """A process that imports the package, makes an env and renders prints none of PyBullet's banner lines."""
    code = (
        "import gymnasium as gym, numpy as np, puma_envs\n"
        "env = gym.make('PumaTrackingOuterLoop-v0', render_mode='rgb_array')\n"
        "env.reset(seed=0); env.step(np.zeros(6)); env.render(); env.close()\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0
    assert result.stdout == "" and "pybullet build time" not in result.stderr and "argv[0]" not in result.stderr

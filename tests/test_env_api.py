"""Gymnasium and SB3 API conventions of the single env: checkers, registration, seeding, resets, arguments."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import puma_envs
from puma_envs.constants import N_JOINTS
from puma_envs.env import PumaTrackingEnv
from puma_envs.scenario import Episode
from tests.conftest import ENV_IDS, make, paper_tracking_drawn_by, random_actions, unexpected_warnings

# The one warning we accept: actions are in physical units (README: RL users
# wrap with gymnasium.wrappers.RescaleAction).

NORMALIZE_ADVICE = "symmetric and normalized"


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
    assert unexpected_warnings(caught) == []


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


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_same_seed_same_actions_bit_identical_in_two_instances(env_id: str, rng: np.random.Generator) -> None:
    """Two env instances with the same seed and actions produce bit-identical observations and rewards."""
    actions = random_actions(gym.make(env_id), rng, 300)
    runs = []
    for _ in range(2):
        env = make(env_id)
        obs, _ = env.reset(seed=42)
        trace = [obs]
        for a in actions:
            obs, reward, terminated, truncated, _ = env.step(a)
            trace.extend([obs, np.array([reward])])
            if terminated or truncated:  # a 10 ms policy runs 300 steps past a random walk's end
                break
        runs.append(np.concatenate(trace))
        env.close()
    np.testing.assert_array_equal(runs[0], runs[1])


def test_reset_restores_the_initial_state(rng: np.random.Generator) -> None:
    """A second episode in the same instance replays the first bit for bit."""
    env = make()
    actions = random_actions(env, rng, 200)
    traces = []
    for _ in range(2):
        obs, _ = env.reset(seed=7)
        traces.append(np.concatenate([obs] + [env.step(a)[0] for a in actions]))
    env.close()
    np.testing.assert_array_equal(traces[0], traces[1])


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
        ({"control_dt": 0.0}, r"control_dt must be in \[0.0001, 0.1\]"),
        ({"control_dt": float("nan")}, r"control_dt must be in \[0.0001, 0.1\]"),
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
        ({"terminate_error": 0.0}, "terminate_error must be None or a finite number of rad > 0"),
        ({"terminate_error": float("inf")}, "terminate_error must be None or a finite number of rad > 0"),
        ({"terminate_error": "0.1"}, "terminate_error must be None or a finite number of rad > 0"),
        ({"reward": "bounded"}, r"reward must be one of \('cost', 'kernel'\)"),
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


def test_counts_and_bounds_accept_their_documented_edges() -> None:
    """Closed ends are allowed (action_repeat 1000, control_dt 1e-4 and 0.1 s, preview 1 and 10000); limits > 0."""
    from puma_envs.config import MAX_ACTION_REPEAT, MAX_CONTROL_DT, MAX_PREVIEW, MIN_CONTROL_DT
    from puma_envs.env import PumaTrackingEnv

    PumaTrackingEnv(action_repeat=MAX_ACTION_REPEAT).close()
    PumaTrackingEnv(torque_limits=0.5, accel_limits=0.5).close()
    PumaTrackingEnv(control_dt=MAX_CONTROL_DT).close()
    PumaTrackingEnv(control_dt=MIN_CONTROL_DT).close()
    PumaTrackingEnv(preview_steps=(1, MAX_PREVIEW)).close()
    for bad in (
        {"torque_limits": 0.0},
        {"accel_limits": 0.0},
        {"action_repeat": MAX_ACTION_REPEAT + 1},
        {"control_dt": MAX_CONTROL_DT * 1.001},
        {"control_dt": MIN_CONTROL_DT * 0.999},
        {"control_dt": 4e-30},  # found by tests/test_fuzz.py: reset laid out 1e29 periods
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


def test_a_failing_episode_draw_leaves_the_generator_and_the_episode_as_they_were() -> None:
    """If the scenario cannot draw an episode, reset re-raises and keeps the previous seed, generator and episode."""

    def fail(sample: Callable[[], Episode], rng: np.random.Generator) -> Episode:
        rng.random()  # consumes randomness before failing
        raise ValueError("cannot draw")

    broken = paper_tracking_drawn_by(fail)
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

"""Policy rate, observation extras and the reward's learning properties."""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.monitor import Monitor

from puma_envs.constants import CONTROL_DT, JOINT_LOWER, JOINT_UPPER, N_JOINTS
from puma_envs.env import OBSERVATION_EXTRAS, REWARD_TERMS
from tests.conftest import make

ALL_WEIGHTS = {"tracking": 1.0, "velocity": 0.1, "effort": 0.01, "divergence": 1.0}


def _gravity_hold(env: gym.Env) -> np.ndarray:
    """The torque that holds the arm at its initial pose (paper scenarios start at q = 0)."""
    base = env.unwrapped
    return base.nominal_model.gravity_torque(base.episode.q0)


@pytest.mark.parametrize("env_id", ["PumaTracking-v0", "PumaTrackingOuterLoop-v0"])
def test_action_repeat_equals_that_many_single_steps(env_id: str, rng: np.random.Generator) -> None:
    """One step with action_repeat=k is k steps holding the action: same observations, trace and return."""
    fast, slow = make(env_id, action_repeat=10, scenario="train"), make(env_id, scenario="train")
    obs_f, _ = fast.reset(seed=3)
    obs_s, _ = slow.reset(seed=3)
    scale = 20.0 if fast.unwrapped.action_mode == "outer_loop" else np.array([5.0, 5.0, 2.0, 1e-2, 1e-2, 1e-3])
    for _ in range(20):
        action = rng.uniform(-1, 1, N_JOINTS) * scale
        obs_f, r_f, *_, info = fast.step(action)
        rewards, errors, torques = [], [], []
        for _ in range(10):
            obs_s, r_s, *_, info_s = slow.step(action)
            rewards.append(r_s)
            errors.append(info_s["error"])
            torques.append(info_s["torque"])
        np.testing.assert_array_equal(obs_f, obs_s)
        np.testing.assert_array_equal(info["trace"]["error"], np.array(errors))
        np.testing.assert_array_equal(info["trace"]["torque"], np.array(torques))
        assert r_f == pytest.approx(sum(rewards), rel=1e-12, abs=1e-15)
        assert info["time"] == pytest.approx(info_s["time"])
    fast.close()
    slow.close()


def test_returns_are_time_integrals_independent_of_policy_and_control_rate() -> None:
    """Holding the start pose, the return is -w integral ||q_ref(t) - q0|| dt at any action_repeat or control_dt."""
    returns = {}
    for control_dt, repeat in ((1e-3, 1), (1e-3, 20), (5e-4, 1)):
        env = make(control_dt=control_dt, action_repeat=repeat)
        env.reset(seed=0)
        hold, total, done = _gravity_hold(env), 0.0, False
        while not done:
            _, reward, terminated, truncated, _ = env.step(hold)
            total += reward
            done = terminated or truncated
        returns[(control_dt, repeat)] = total
        env.close()
    # The paper reference from rest at q = 0: the error is the reference itself.
    t = np.arange(1, 2001) * 1e-3
    q_ref, _, _ = puma_reference(t)
    expected = -float(np.sum(np.linalg.norm(q_ref, axis=1)) * 1e-3)
    assert returns[(1e-3, 1)] == pytest.approx(expected, rel=2e-3)
    assert returns[(1e-3, 20)] == pytest.approx(returns[(1e-3, 1)], rel=1e-12)
    assert returns[(5e-4, 1)] == pytest.approx(returns[(1e-3, 1)], rel=2e-3)


def puma_reference(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The paper-tracking reference sampled at times t (s)."""
    import puma_envs

    scenario = puma_envs.SCENARIOS["paper-tracking"]
    return scenario.reference.draw(np.random.default_rng(0), scenario.duration).sample(t)


def _divergence_cost_per_period(env: gym.Env) -> float:
    """The per-period charge of a divergence, read off a forced divergence at the first step."""
    base = env.unwrapped
    base.place(np.asarray(JOINT_UPPER) + 4.0, np.zeros(N_JOINTS))
    _, reward, terminated, _, info = env.step(np.zeros(N_JOINTS))
    assert terminated and reward == info["reward_terms"]["divergence"]
    return -reward / (base.tables.n_steps - base.periods_done + 1) / base.control_dt


@pytest.mark.parametrize("torque_limits", ["default", None])
def test_dying_early_never_pays_in_any_state(rng: np.random.Generator, torque_limits: object) -> None:
    """No non-diverged state costs more per period than a divergence charges for each period left."""
    kwargs = (
        {"reward_weights": ALL_WEIGHTS}
        if torque_limits == "default"
        else {"reward_weights": ALL_WEIGHTS, "torque_limits": None}
    )
    env = make(scenario="train", **kwargs)
    env.reset(seed=1)
    charge = _divergence_cost_per_period(env)
    low, high = np.asarray(JOINT_LOWER) - np.pi, np.asarray(JOINT_UPPER) + np.pi

    def extreme(_: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # The most expensive survivable states: joints at the edge of the bounds, fast, big torques.
        corner = np.where(rng.random(N_JOINTS) < 0.5, low, high) * 0.99
        q = np.where(rng.random(N_JOINTS) < 0.5, corner, rng.uniform(low, high))
        # ... moving inwards, so they are still inside after the step.
        return q, -np.sign(q) * rng.uniform(0.0, 1.0, N_JOINTS) * rng.choice([0.1, 300.0])

    worst, survived = _worst_surviving_cost(env, rng, extreme)
    assert survived > 60
    assert 0.0 < worst < charge
    env.close()


def _worst_surviving_cost(
    env: gym.Env, rng: np.random.Generator, state: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
) -> tuple[float, int]:
    """The largest cost per second of one step from 300 generated states that survive it, and how many did.

    ``state(q_ref)`` gives (q, qd) for an episode whose first reference is q_ref; each step's action is
    random at a random scale (full torque spins the light wrist past the speed bound within a step).
    """
    base = env.unwrapped
    worst, survived = 0.0, 0
    for i in range(300):
        env.reset(seed=i)
        base.place(*state(base.tables.ref_q[0]))
        action = rng.uniform(-1.0, 1.0, N_JOINTS) * env.action_space.high * rng.choice([1e-6, 1e-4, 1e-2, 1.0])
        _, reward, terminated, _, _ = env.step(action)
        if not terminated:
            survived += 1
            worst = max(worst, -reward / base.control_dt)
    return worst, survived


def test_dying_early_never_pays_under_terminate_error(rng: np.random.Generator) -> None:
    """With terminate_error, no surviving state (error within it) costs more per period than the charge per period
    left, though that charge shrinks with the threshold."""
    limit = 0.2
    env = make(scenario="train", reward_weights=ALL_WEIGHTS, terminate_error=limit)
    env.reset(seed=1)
    charge = _divergence_cost_per_period(env)
    assert charge < _divergence_cost_per_period_of(make(scenario="train", reward_weights=ALL_WEIGHTS))

    def near(q_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # States near the reference (inside the error ball), fast or slow.
        direction = rng.normal(size=N_JOINTS)
        q = q_ref + direction / np.linalg.norm(direction) * limit * rng.uniform(0.5, 0.99)
        return q, rng.uniform(-1.0, 1.0, N_JOINTS) * rng.choice([0.1, 300.0])

    worst, survived = _worst_surviving_cost(env, rng, near)
    assert survived > 60
    assert 0.0 < worst < charge
    env.close()


def test_dying_early_never_pays_under_the_kernel_reward(rng: np.random.Generator) -> None:
    """Under the kernel reward a divergence still charges each period left more than any surviving state costs,
    and its charge drops the tracking bound (the kernel's term only pays)."""
    env = make(scenario="train", reward_weights=ALL_WEIGHTS, reward="kernel")
    env.reset(seed=1)
    charge = _divergence_cost_per_period(env)
    base = env.unwrapped
    w = ALL_WEIGHTS
    expected = w["velocity"] * base.tables.velocity_bound + w["effort"] * base.config.effort_bound + w["divergence"]
    assert charge == pytest.approx(expected, rel=1e-9)

    def extreme(_: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        low, high = np.asarray(JOINT_LOWER) - np.pi, np.asarray(JOINT_UPPER) + np.pi
        q = np.where(rng.random(N_JOINTS) < 0.5, low, high) * 0.99
        return q, -np.sign(q) * rng.uniform(0.0, 1.0, N_JOINTS) * rng.choice([0.1, 300.0])

    worst, survived = _worst_surviving_cost(env, rng, extreme)
    assert survived > 60
    assert 0.0 < worst < charge
    env.close()


def test_kernel_reward_pays_the_two_gaussians_of_the_error() -> None:
    """Under the kernel reward the tracking term of a period is w (exp(-(e/0.05)^2) + exp(-(e/0.005)^2)) / 2 dt,
    in (0, w dt], with e = ||y - q_ref||; the reward still sums its terms."""
    env = make("PumaTrackingOuterLoop-v0", scenario="train", reward="kernel", reward_weights={"tracking": 2.0})
    env.reset(seed=2)
    paid = []
    for k in range(150):
        # A growing drift walks the error through both widths (and stays where exp does not underflow).
        _, reward, terminated, _, info = env.step(np.full(N_JOINTS, 0.02 * k, dtype=np.float32))
        assert not terminated
        e = float(np.linalg.norm(info["error"]))
        kernel = 0.5 * (np.exp(-((e / 0.05) ** 2)) + np.exp(-((e / 0.005) ** 2)))
        assert info["reward_terms"]["tracking"] == pytest.approx(2.0 * kernel * CONTROL_DT, rel=1e-12, abs=1e-300)
        assert reward == pytest.approx(sum(info["reward_terms"].values()), rel=1e-12)
        paid.append((e, info["reward_terms"]["tracking"]))
    errors = [e for e, _ in paid]
    assert min(errors) < 0.002 and 0.05 < max(errors) < 1.0, "the drift was meant to cross both widths"
    assert all(0.0 < r <= 2.0 * CONTROL_DT for _, r in paid)
    env.close()


def _divergence_cost_per_period_of(env: gym.Env) -> float:
    env.reset(seed=1)
    try:
        return _divergence_cost_per_period(env)
    finally:
        env.close()


def test_divergence_penalty_exceeds_the_old_one_rad_bound() -> None:
    """A 3 rad error (beyond the old unit penalty) still costs less per period than dying does."""
    env = make(reward_weights={"tracking": 1.0, "effort": 0.0, "divergence": 0.0})
    env.reset(seed=0)
    charge = _divergence_cost_per_period(env)
    env.reset(seed=0)
    base = env.unwrapped
    base.place(np.array([3.0, 0, 0, 0, 0, 0]), np.zeros(N_JOINTS))
    _, reward, terminated, _, info = env.step(np.zeros(N_JOINTS))
    assert not terminated
    assert -reward / base.control_dt == pytest.approx(np.linalg.norm(info["error"]))
    assert np.linalg.norm(info["error"]) > 2.9 and charge > 2.9
    env.close()


def test_reward_terms_appear_as_flat_info_keys_that_monitor_can_log() -> None:
    """info has reward_<term> per step and return_<term> since reset; SB3's Monitor logs the episode's returns."""
    keywords = tuple(f"return_{t}" for t in REWARD_TERMS)
    env = Monitor(make(reward_weights=ALL_WEIGHTS, action_repeat=50), info_keywords=keywords)
    env.reset(seed=0)
    hold = _gravity_hold(env)
    sums = dict.fromkeys(REWARD_TERMS, 0.0)
    done = False
    while not done:
        _, _, terminated, truncated, info = env.step(hold)
        for term in REWARD_TERMS:
            assert info[f"reward_{term}"] == info["reward_terms"][term]
            sums[term] += info[f"reward_{term}"]
            assert info[f"return_{term}"] == pytest.approx(sums[term], rel=1e-12, abs=1e-15)
        done = terminated or truncated
    logged = info["episode"]
    assert logged["r"] == pytest.approx(sum(sums.values()), rel=1e-6)
    for term in REWARD_TERMS:
        assert info[f"return_{term}"] == pytest.approx(sums[term])
    assert sums["tracking"] < 0 and sums["effort"] < 0 and sums["velocity"] < 0
    env.close()


def test_observation_extras_hold_error_integral_and_previous_action(rng: np.random.Generator) -> None:
    """tracking_error, error_integral and previous_action are what their names say, from the observation alone."""
    # No sensor noise here, so the measured error is info["error"] (the output step moves both).
    env = make(
        "PumaTrackingOuterLoop-v0",
        scenario="paper-output-disturbance",
        observation_extras=OBSERVATION_EXTRAS,
        action_repeat=5,
    )
    obs, _ = env.reset(seed=7)
    s = env.unwrapped.obs_slices
    n_preview = len(env.unwrapped.preview_steps)
    assert list(s)[-3:] == list(OBSERVATION_EXTRAS)
    assert s["tracking_error"].stop - s["tracking_error"].start == N_JOINTS * (2 + n_preview)
    assert not obs[s["error_integral"]].any() and not obs[s["previous_action"]].any()
    integral = np.zeros(N_JOINTS)
    for _ in range(100):  # 0.5 s: across the 0.3 s output step
        action = rng.uniform(-20, 20, N_JOINTS)
        obs, *_, info = env.step(action)
        assert env.observation_space.contains(obs)
        q, qd, q_ref, qd_ref = obs[s["q"]], obs[s["qd"]], obs[s["q_ref"]], obs[s["qd_ref"]]
        err = obs[s["tracking_error"]]
        np.testing.assert_array_equal(err[:N_JOINTS], q - q_ref)
        np.testing.assert_array_equal(err[N_JOINTS : 2 * N_JOINTS], qd - qd_ref)
        preview = obs[s["preview"]].reshape(n_preview, N_JOINTS)
        np.testing.assert_allclose(err[2 * N_JOINTS :].reshape(n_preview, N_JOINTS), preview - q, atol=1e-15)
        np.testing.assert_array_equal(obs[s["previous_action"]], action)
        for e in info["trace"]["error"]:
            integral = integral + e * CONTROL_DT
        np.testing.assert_allclose(obs[s["error_integral"]], integral, rtol=1e-12, atol=1e-15)
    assert np.all(np.abs(integral) > 1e-3)  # the step left a visible mark
    env.close()


def test_a_policy_period_that_does_not_divide_the_episode_ends_with_a_short_step() -> None:
    """With action_repeat=7 on a 2000-period episode the last step holds 5 periods and truncates at 2 s."""
    env = make(action_repeat=7)
    env.reset(seed=0)
    hold = _gravity_hold(env)
    steps, truncated = 0, False
    while not truncated:
        _, _, terminated, truncated, info = env.step(hold)
        steps += 1
        assert not terminated
    assert steps == 286 and len(info["trace"]["time"]) == 2000 - 7 * 285
    assert info["time"] == pytest.approx(2.0)
    env.close()


def test_an_env_with_an_inner_loop_refuses_to_pickle() -> None:
    """Pickling a residual env would drop its classical law silently, so it raises a TypeError saying what to do."""
    import pickle

    from controllers.residual import ResidualAction

    env = ResidualAction(make(), "ctc")
    with pytest.raises(TypeError, match="cannot be pickled"):
        pickle.dumps(env.unwrapped)
    env.close()

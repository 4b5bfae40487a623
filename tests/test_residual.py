"""Residual control and the one clip -> linearize -> saturate path."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from controllers.policy import ControllerPolicy
from controllers.registry import make_policy
from controllers.residual import BUDGET_SLACK, ResidualAction, residual_scale
from puma_envs.actuation import actuate, applied_acceleration
from puma_envs.constants import N_JOINTS, PEAK_TORQUES
from tests.conftest import make

OUTER = "PumaTrackingOuterLoop-v0"


def _run(env: gym.Env, act: object, steps: int | None = None) -> list[np.ndarray]:
    obs, _ = env.reset(seed=0)
    errors, n = [], 0
    while True:
        obs, _, terminated, truncated, info = env.step(act(obs))
        errors.append(info["error"])
        n += 1
        if terminated or truncated or (steps is not None and n >= steps):
            return errors


@pytest.mark.parametrize("env_id", ["PumaTracking-v0", OUTER])
@pytest.mark.parametrize("base", ["ctc", "pfc-robust", "adaptive-ctc", "dob-ctc"])
def test_zero_residual_is_the_classical_controller_bit_for_bit(env_id: str, base: str) -> None:
    """A residual policy that outputs 0 tracks exactly as the bare classical law (at any policy rate)."""
    env = make(env_id, scenario="paper-output-disturbance")
    policy = make_policy(base, env)
    bare = _run(env, lambda obs: policy.predict(obs)[0])
    env.close()
    wrapped = ResidualAction(make(env_id, scenario="paper-output-disturbance", action_repeat=10), base)
    wrapped.reset(seed=0)
    residual_errors = []
    while True:
        _, _, terminated, truncated, info = wrapped.step(np.zeros(N_JOINTS))
        residual_errors.extend(info["trace"]["error"])
        if terminated or truncated:
            break
    wrapped.close()
    np.testing.assert_array_equal(np.array(residual_errors), np.array(bare))


def test_pfc_internal_model_is_driven_by_the_applied_residual(monkeypatch: pytest.MonkeyPatch) -> None:
    """With a constant residual, PFC's model follows the plant (mrad); not told of it, the model is off by radians."""
    model_errors = {}
    for driven in (True, False):
        env = ResidualAction(make(OUTER, scenario="paper-tracking", torque_limits=None), "pfc-robust")
        loop = env.inner_loop
        if not driven:
            monkeypatch.setattr(loop.base, "applied", lambda u, index=0: None)
        env.reset(seed=0)
        law = loop.base._laws[0]
        residual = np.full(N_JOINTS, 0.05)
        worst = 0.0
        for _ in range(300):
            obs, *_ = env.step(residual)
            y_model, _ = law.model_state
            q = obs[env.unwrapped.obs_slices["q"]]
            # The model state is one step ahead of the observation it was computed from.
            worst = max(worst, float(np.max(np.abs(q - y_model))))
        model_errors[driven] = worst
        monkeypatch.undo()
        env.close()
    # Driven, what is left is the ZOH model against the semi-implicit Euler plant at up to 500 rad/s^2.
    assert model_errors[True] < 5e-3
    assert model_errors[False] > 1e3 * model_errors[True]


def test_residual_changes_the_motion_within_its_bound() -> None:
    """A full residual moves the arm away from the bare law's motion, and the agent's action is clipped to [-1, 1]."""
    env = ResidualAction(make(scenario="paper-tracking"), "ctc")
    inertia = np.diag(env.unwrapped.nominal_model.mass_matrix(np.zeros(N_JOINTS)))
    np.testing.assert_allclose(env.scale, np.minimum(0.25 * np.asarray(PEAK_TORQUES), inertia * 1e4))
    assert env.scale[0] == 0.25 * PEAK_TORQUES[0] and env.scale[5] < 0.25 * PEAK_TORQUES[5] / 10
    env.reset(seed=0)
    _, _, _, _, info_full = env.step(np.array([3.0, 0, 0, 0, 0, 0]))  # clipped to 1
    env.reset(seed=0)
    _, _, _, _, info_one = env.step(np.array([1.0, 0, 0, 0, 0, 0]))
    np.testing.assert_array_equal(info_full["torque"], info_one["torque"])
    env.reset(seed=0)
    _, _, _, _, info_zero = env.step(np.zeros(N_JOINTS))
    assert info_one["torque"][0] - info_zero["torque"][0] == pytest.approx(0.25 * PEAK_TORQUES[0])
    with pytest.raises(ValueError, match="residual base must be one of"):
        ResidualAction(make(), "lqr")
    with pytest.raises(ValueError, match=r"residual fraction must be a number in \(0, 1\]"):
        ResidualAction(make(), "ctc", fraction=2.0)
    with pytest.raises(ValueError, match="finite numbers"):
        env.step(np.full(N_JOINTS, np.nan))
    env.close()


def test_outer_loop_residual_scale_is_a_share_of_each_joints_actuator() -> None:
    """Outer-loop residual bound = fraction x peak torque / nominal inertia at q = 0, capped at the action bound."""
    env = make(OUTER)
    env.reset(seed=0)
    scale = residual_scale(env, 0.25)
    inertia = np.diag(env.unwrapped.nominal_model.mass_matrix(np.zeros(N_JOINTS)))
    expected = np.minimum(0.25 * np.asarray(PEAK_TORQUES) / inertia, env.unwrapped.actuator.action_bound)
    np.testing.assert_allclose(scale, expected)
    assert scale[5] == env.unwrapped.actuator.action_bound[5]  # the 4e-5 kg m^2 wrist hits the cap
    env.close()


@pytest.mark.parametrize("env_id", ["PumaTracking-v0", OUTER])
def test_env_torque_is_the_actuate_function(env_id: str, rng: np.random.Generator) -> None:
    """The env's applied torque and flags equal actuate() on the measured state, clipping and saturation included."""
    env = make(env_id, scenario="train")
    obs, _ = env.reset(seed=2)
    base = env.unwrapped
    s = base.obs_slices
    for _ in range(50):
        action = rng.uniform(-1.5, 1.5, N_JOINTS) * base.actuator.action_bound * rng.choice([1e-3, 1e-2, 1.0])
        expected = actuate(base.actuator, action, obs[s["q"]], obs[s["qd"]], base.nominal_model)
        obs, _, terminated, _, info = env.step(action)
        np.testing.assert_array_equal(info["torque"], expected.torque)
        np.testing.assert_array_equal(info["clipped"], expected.clipped)
        np.testing.assert_array_equal(info["saturated"], expected.saturated)
        if terminated:
            obs, _ = env.reset(seed=2)
    env.close()


def test_applied_acceleration_reproduces_the_saturated_torque(rng: np.random.Generator) -> None:
    """applied_acceleration gives u back unless limited, else A_hat^-1 (sat(tau) - H_hat), whose torque is sat(tau)."""
    env = make(OUTER)
    env.reset(seed=0)
    base = env.unwrapped
    model = base.nominal_model
    q, qd = rng.uniform(-1, 1, N_JOINTS), rng.uniform(-1, 1, N_JOINTS)
    small = np.full(N_JOINTS, 0.5)
    assert applied_acceleration(base.actuator, small, q, qd, model) is small
    big = np.array([5000.0, -5000.0, 0, 0, 0, 0])
    u_eff = applied_acceleration(base.actuator, big, q, qd, model)
    limits = base.actuator.torque_limits
    np.testing.assert_allclose(
        model.inverse_dynamics(q, qd, u_eff), np.clip(model.inverse_dynamics(q, qd, big), -limits, limits), atol=1e-8
    )
    env.close()


def test_controller_policy_law_action_matches_predict() -> None:
    """law_action's action is what predict returns, and in torque mode it is A_hat u + H_hat of its u."""
    env = make(scenario="paper-tracking")
    obs, _ = env.reset(seed=0)
    a = make_policy("ctc", env)
    b = make_policy("ctc", env)
    assert isinstance(a, ControllerPolicy)
    action, u = a.law_action(obs)
    np.testing.assert_array_equal(action, b.predict(obs)[0])
    s = env.unwrapped.obs_slices
    np.testing.assert_allclose(action, env.unwrapped.nominal_model.inverse_dynamics(obs[s["q"]], obs[s["qd"]], u))
    env.close()


def test_per_joint_residual_fractions_bound_each_joint_and_zero_switches_one_off() -> None:
    """A per-joint fraction scales each joint's bound; a 0 leaves that joint exactly as the bare law drives it."""
    fractions = (0.25, 0.25, 0.1, 0.25, 0.25, 0.0)
    env = ResidualAction(make(OUTER, scenario="paper-tracking"), "pfc-robust", fraction=fractions)
    full = residual_scale(env, 0.25)
    np.testing.assert_allclose(env.scale[[0, 1, 3, 4]], full[[0, 1, 3, 4]])
    assert env.scale[5] == 0.0 and env.scale[2] == pytest.approx(0.4 * full[2])
    obs, _ = env.reset(seed=0)
    total = env.inner_loop.command(obs, env.scale * np.ones(N_JOINTS))
    bare = make(OUTER, scenario="paper-tracking")
    alone = make_policy("pfc-robust", bare).predict(bare.reset(seed=0)[0])[0]
    assert total[5] == alone[5]  # bit for bit: joint 6 gets no residual
    np.testing.assert_allclose(total[:5] - alone[:5], env.scale[:5], rtol=1e-12)
    for bad in (0.0, 1.5, (0.1,) * 5, (0.0,) * 6, (0.5, 0.5, 0.5, 0.5, 0.5, -0.1), "0.25"):
        with pytest.raises(ValueError, match="residual fraction must be a number in"):
            residual_scale(env, bad)
    env.close()
    bare.close()


def test_a_residual_fraction_of_one_is_allowed_and_the_bounds_are_refused_beyond() -> None:
    """Fractions live in (0, 1] (one number) or [0, 1] per joint, not all zero: 1 is allowed, 0 and 1.01 are not."""
    from controllers.residual import residual_fractions

    np.testing.assert_array_equal(residual_fractions(1.0), np.ones(6))
    np.testing.assert_array_equal(residual_fractions((1.0, 0.0, 0.5, 0.5, 0.5, 0.0)), [1.0, 0.0, 0.5, 0.5, 0.5, 0.0])
    for bad in (0.0, 1.01, (0.0,) * 6, (1.01,) + (0.5,) * 5, True):
        with pytest.raises(ValueError, match="residual fraction must be"):
            residual_fractions(bad)


def test_the_residual_wrapper_offers_the_unit_box_and_clips_to_it() -> None:
    """ResidualAction's action space is Box(-1, 1, (6,), float32); an action beyond it acts as its clipped value."""
    from gymnasium import spaces

    from controllers.residual import ResidualAction

    results = []
    for action in (np.full(6, 2.0), np.ones(6), np.full(6, -3.0), -np.ones(6)):
        env = ResidualAction(gym.make("PumaTrackingOuterLoop-v0", scenario="paper-tracking"), base="ctc", fraction=0.5)
        assert env.action_space == spaces.Box(-1.0, 1.0, (6,), dtype=np.float32)
        env.reset(seed=0)
        results.append(env.step(action)[0])
        env.close()
    np.testing.assert_array_equal(results[0], results[1])
    np.testing.assert_array_equal(results[2], results[3])
    assert not np.array_equal(results[1], results[3])


def test_the_residual_wrapper_defaults_to_pfc_robust() -> None:
    """ResidualAction(env) adds the network's residual to pfc-robust unless told otherwise."""
    env = ResidualAction(gym.make("PumaTrackingOuterLoop-v0", scenario="paper-tracking"))
    explicit = ResidualAction(gym.make("PumaTrackingOuterLoop-v0", scenario="paper-tracking"), base="pfc-robust")
    assert env.base_name == explicit.base_name == "pfc-robust"
    env.reset(seed=0)
    explicit.reset(seed=0)
    for _ in range(5):
        a, b = env.step(np.full(6, 0.3)), explicit.step(np.full(6, 0.3))
        np.testing.assert_array_equal(a[0], b[0])
    env.close()
    explicit.close()


@pytest.mark.parametrize("env_id", ["PumaTracking-v0", OUTER])
def test_the_observer_takes_a_residual_as_a_known_input(env_id: str) -> None:
    """On the exact model, dob-ctc's observer stays at round-off under a constant residual: it is told of it."""
    from controllers.observer import ObserverGains
    from controllers.registry import dob_ctc_policy
    from controllers.residual import ResidualInnerLoop

    env = make(env_id, scenario="paper-tracking", torque_limits=None)
    inner = env.unwrapped
    base = dob_ctc_policy(env, ObserverGains(design_payload=0.0))
    inner.set_inner_loop(ResidualInnerLoop(base, inner.actuator, inner.nominal_model))
    env.reset(seed=0)
    law = base._laws[0]
    residual = np.full(N_JOINTS, 0.5 if env_id == OUTER else 0.01)
    estimates = []
    for _ in range(500):
        env.step(residual)
        estimates.append(np.abs(law.estimate).max())
    assert max(estimates) < 1e-8


def _true_errors(env: gym.Env, actions: object) -> np.ndarray:
    env.reset(seed=1000)
    rows, done = [], False
    while not done:
        _, _, terminated, truncated, info = env.step(actions())  # type: ignore[operator]
        rows.append(info["trace"]["true_error"])
        done = terminated or truncated
    return np.concatenate(rows)


@pytest.mark.parametrize("base", ["ctc", "dob-ctc"])
def test_a_residual_within_an_error_budget_moves_the_nominal_arm_at_most_that_budget(base: str) -> None:
    """|e| <= max|a| / K_P: a bang-bang residual at full budget authority moves the exact arm <= the budget."""
    budget = 1e-3

    def env() -> gym.Env:
        return ResidualAction(make(OUTER, scenario="generalization", action_repeat=10), base, budget=budget)

    rng = np.random.default_rng(0)
    alone = _true_errors(env(), lambda: np.zeros(N_JOINTS))
    pushed = _true_errors(env(), lambda: rng.choice([-1.0, 1.0], N_JOINTS))
    moved = np.max(np.abs(pushed - alone), axis=0)
    assert np.all(moved <= BUDGET_SLACK * budget), moved
    assert np.max(moved) > 0.5 * budget  # the bound is nearly reached: the test can fail


def test_an_error_budget_is_budget_times_the_base_laws_stiffness() -> None:
    """residual_budget_acceleration = budget * K_P (1/s^2) of the registered law; the env scale follows it."""
    from controllers.ctc import TEXTBOOK_OMEGA
    from controllers.observer import DOB_OMEGA
    from controllers.registry import STIFF_BASES, residual_budget_acceleration

    assert set(STIFF_BASES) == {"ctc", "dob-ctc"}
    np.testing.assert_allclose(residual_budget_acceleration("ctc", 2e-3), 2e-3 * TEXTBOOK_OMEGA**2)
    np.testing.assert_allclose(residual_budget_acceleration("dob-ctc", 1e-3), 1e-3 * np.asarray(DOB_OMEGA) ** 2)
    env = ResidualAction(make(OUTER), "dob-ctc", budget=1e-3)
    np.testing.assert_array_equal(env.scale, residual_budget_acceleration("dob-ctc", 1e-3))
    # In torque mode coupling and pose break the bound: the budget is refused there.
    with pytest.raises(ValueError, match="outer-loop residual"):
        ResidualAction(make("PumaTracking-v0"), "dob-ctc", budget=1e-3)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"base": "pfc-robust", "budget": 1e-3}, "base with position gains"),
        ({"base": "adaptive-ctc", "budget": 1e-3}, "base with position gains"),
        ({"base": "ctc", "budget": -1.0}, "positive number of radians"),
        ({"base": "ctc", "budget": float("nan")}, "positive number of radians"),
        ({"base": "ctc", "budget": 1e-3, "accel": [1.0] * N_JOINTS}, "not both"),
        ({"base": "ctc", "accel": [1.0] * 5}, "6 positive finite"),
        ({"base": "ctc", "accel": [1.0, 1.0, 1.0, 1.0, 1.0, 0.0]}, "6 positive finite"),
        ({"base": "ctc", "accel": [1.0] * 6, "fraction": 0.0}, "residual fraction"),
    ],
)
def test_a_bad_residual_bound_is_refused_and_leaves_the_env_alone(kwargs: dict, message: str) -> None:
    """ResidualAction refuses a bound it cannot honour, naming what is allowed, before attaching anything."""
    env = make(OUTER)
    with pytest.raises(ValueError, match=message):
        ResidualAction(env, **kwargs)
    assert env.unwrapped._inner_loop is None  # type: ignore[attr-defined]

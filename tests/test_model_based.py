"""Adaptive and observer-based computed torque, the controller registry and the nominal-model scenario field."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest

import puma_envs
from baselines.evaluate import run_episode
from controllers.adaptive import (
    AdaptiveComputedTorqueLaw,
    AdaptiveGains,
    dynamic_parameters,
    is_physically_consistent,
    project_psd,
    pseudo_inertia,
    pseudo_inertia_gradient,
)
from controllers.ctc import loop_inertia
from controllers.observer import DisturbanceObserverLaw, ObserverGains
from controllers.registry import CONTROLLER_NAMES, RESIDUAL_BASES, adaptive_ctc_policy, dob_ctc_policy, make_policy
from puma_envs.constants import N_JOINTS
from puma_envs.disturbance import TorqueStep
from puma_envs.mismatch import Payload, RealisticArm, ScaleFriction
from puma_envs.model import PAPER_ARM, RigidBodyModel, realistic_arm
from puma_envs.scenario import SCENARIOS, Scenario, ScenarioError

OUTER = "PumaTrackingOuterLoop-v0"
TORQUE = "PumaTracking-v0"


def _peak(policy_factory, scenario: str, env_id: str = OUTER, seed: int = 0) -> tuple[float, np.ndarray]:
    env = gym.make(env_id, scenario=scenario)
    policy = policy_factory(env)
    env.close()
    record = run_episode(policy, scenario, seed, env_id)
    return float(np.abs(record.error).max()), record.error


# -- adaptive-ctc -----------------------------------------------------------------------------


def test_pseudo_inertia_round_trips_and_its_gradient_is_the_linear_functional(rng: np.random.Generator) -> None:
    """J <-> theta are inverse linear maps, and <G(y), J> = y' theta(J) for any y."""
    link6 = RigidBodyModel(PAPER_ARM.with_payload(2.0)).pinocchio_model.inertias[6].toDynamicParameters()
    assert np.linalg.eigvalsh(pseudo_inertia(link6)).min() >= 0.0
    np.testing.assert_allclose(dynamic_parameters(pseudo_inertia(link6)), link6, rtol=1e-12, atol=1e-15)
    for _ in range(5):
        y, J = rng.normal(size=10), rng.normal(size=(4, 4))
        J = J + J.T
        assert np.sum(pseudo_inertia_gradient(y) * J) == pytest.approx(y @ dynamic_parameters(J), rel=1e-12)


def test_a_real_link_is_consistent_and_the_projection_lands_in_the_consistent_set(rng: np.random.Generator) -> None:
    """A real body's pseudo-inertia is PSD; projecting any symmetric J gives one; a PSD J is left alone."""
    link6 = pseudo_inertia(RigidBodyModel(PAPER_ARM).pinocchio_model.inertias[6].toDynamicParameters())
    assert np.linalg.eigvalsh(link6).min() >= 0.0
    assert project_psd(link6) is link6
    for _ in range(20):
        J = rng.normal(size=(4, 4))
        assert is_physically_consistent(dynamic_parameters(project_psd(J + J.T)))


def test_adaptive_ctc_on_the_exact_model_tracks_like_ctc() -> None:
    """On paper-tracking (exact model, no noise) adaptive-ctc's peak error is within 5% of ctc's, or below."""
    ctc_peak, _ = _peak(lambda env: make_policy("ctc", env), "paper-tracking")
    peak, _ = _peak(lambda env: make_policy("adaptive-ctc", env), "paper-tracking")
    assert peak <= 1.05 * ctc_peak


def test_the_rnea_path_equals_the_regressor_path(rng: np.random.Generator) -> None:
    """With a point payload the law's two-model RNEA torque equals Y_SL theta_hat from pinocchio's regressor."""
    fast = AdaptiveComputedTorqueLaw(realistic_arm(), 1e-3)
    slow = AdaptiveComputedTorqueLaw(realistic_arm(), 1e-3)
    slow._fast = False
    for _ in range(20):
        parts = {key: rng.uniform(-1, 1, N_JOINTS) for key in ("q", "qd", "q_ref", "qd_ref", "qdd_ref")}
        for law in (fast, slow):
            law.payload_mass = 2.5
            law.set_friction_change(np.full(N_JOINTS, 0.1), np.full(N_JOINTS, 0.05))
        np.testing.assert_allclose(fast.torque(parts), slow.torque(parts), rtol=1e-10, atol=1e-10)
        assert fast.payload_mass == pytest.approx(slow.payload_mass, rel=1e-10)


def test_the_estimate_stays_physically_consistent_however_badly_it_is_excited(rng: np.random.Generator) -> None:
    """Wild observations (errors of radians, 50 rad/s) for 2000 steps never make link 6 or friction unphysical."""
    law = AdaptiveComputedTorqueLaw(realistic_arm(), 1e-3, AdaptiveGains(rate=1000.0, payload_model="rigid-body"))
    law.reset({})
    for _ in range(2000):
        parts = {
            "q": rng.uniform(-3, 3, N_JOINTS),
            "qd": rng.uniform(-50, 50, N_JOINTS),
            "q_ref": rng.uniform(-3, 3, N_JOINTS),
            "qd_ref": rng.uniform(-5, 5, N_JOINTS),
            "qdd_ref": rng.uniform(-50, 50, N_JOINTS),
        }
        assert np.isfinite(law.torque(parts)).all()
        eig = np.linalg.eigvalsh(law.link6_pseudo_inertia)
        assert eig.min() >= -1e-12 * max(eig.max(), 1.0)  # PSD up to round-off
        assert law.link6_mass >= 0.0
        assert (law.viscous_friction >= 0.0).all()
        pos, neg = law.coulomb_friction
        assert (pos >= 0.0).all() and (neg >= 0.0).all()


@pytest.mark.parametrize("mass", [0.5, 2.0, 4.0])
def test_the_payload_estimate_converges_on_a_persistently_exciting_reference(mass: float) -> None:
    """Multi-sine motion, unknown payload: after 2 s the estimate is within 5 % of it and the error has decayed."""
    scenario = Scenario(
        name=f"payload-{mass:g}",
        reference=SCENARIOS["generalization"].reference,
        duration=2.0,
        mismatch=(Payload(mass=mass),),
    )
    env = gym.make(OUTER, scenario=scenario)
    policy = adaptive_ctc_policy(env)
    obs, _ = env.reset(seed=5)  # a training seed
    law = policy._laws[0]
    errors, done = [], False
    while not done:
        action, _ = policy.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        errors.append(np.abs(info["error"]).max())
        done = terminated or truncated
    assert not terminated
    assert law.payload_mass == pytest.approx(mass, rel=0.05)
    assert max(errors[-500:]) < 0.25 * max(errors[:300])


# -- dob-ctc ----------------------------------------------------------------------------------


def _observer_run(scenario: Scenario, gains: ObserverGains, steps: int) -> tuple[np.ndarray, np.ndarray]:
    env = gym.make(OUTER, scenario=scenario, torque_limits=None)
    policy = dob_ctc_policy(env, gains)
    obs, _ = env.reset(seed=0)
    law = policy._laws[0]
    estimates, times = [], []
    for _ in range(steps):
        action, _ = policy.predict(obs)
        estimates.append(law.estimate.copy())
        times.append(float(obs[env.unwrapped.obs_slices["time"]][0]))
        obs, _, terminated, _, _ = env.step(action)
        assert not terminated
    env.close()
    return np.array(times), np.array(estimates)


def test_the_observer_estimates_a_torque_step_with_time_constant_one_over_k() -> None:
    """A constant input torque step d is estimated as d (1 - (1 - K_O dt)^n): a first-order lag of 1/K_O."""
    k_o, start = 50.0, 0.5
    amplitude = np.array([2.0, -2.0, 1.0, 0.02, -0.02, 0.01])
    scenario = Scenario(
        name="step",
        reference=SCENARIOS["paper-tracking"].reference,
        duration=1.0,
        disturbances=(TorqueStep(amplitude=tuple(amplitude), start=start),),
    )
    times, r = _observer_run(scenario, ObserverGains(observer=k_o, design_payload=0.0), 900)
    n = np.round((times - start) / 1e-3).astype(int)
    # n periods after the step began, r = d (1 - (1 - K_O dt)^n): the discrete first-order lag.
    expected = amplitude[None, :] * np.where(n >= 0, 1.0 - (1.0 - k_o * 1e-3) ** np.maximum(n, 0), 0.0)[:, None]
    np.testing.assert_allclose(r, expected, atol=1e-6 * np.abs(amplitude).max() + 1e-9)
    tau = int(np.argmax(n >= round(1.0 / k_o / 1e-3)))
    np.testing.assert_allclose(r[tau] / amplitude, 1.0 - np.exp(-1.0), atol=0.01)


def test_on_the_exact_model_the_observer_estimate_stays_zero() -> None:
    """No disturbance, observer model = plant: |r| stays at round-off (< 1e-9 N m) over the paper motion."""
    _, r = _observer_run(SCENARIOS["paper-tracking"], ObserverGains(design_payload=0.0), 2000)
    assert np.abs(r).max() < 1e-9


def test_dob_ctc_on_the_exact_model_is_ctc() -> None:
    """With ctc's omega and its loop model equal to the plant, dob-ctc's errors equal ctc's to 1e-12 rad."""
    _, ctc = _peak(lambda env: make_policy("ctc", env), "paper-tracking")
    gains = ObserverGains(omega=60.0, design_payload=0.0)
    _, dob = _peak(lambda env: dob_ctc_policy(env, gains), "paper-tracking")
    np.testing.assert_allclose(dob, ctc, atol=1e-12)


def test_the_loop_inertia_centres_only_joints_the_payload_at_least_doubles() -> None:
    """loop_inertia is >= 0, zero on joints 1, 2 and 6 of the paper arm and everywhere on the realistic arm."""
    extra = loop_inertia(PAPER_ARM)
    assert (extra >= 0.0).all()
    assert extra[0] == extra[1] == extra[5] == 0.0 and extra[4] > 0.0
    np.testing.assert_array_equal(loop_inertia(realistic_arm()), 0.0)


def test_the_gain_rule_keeps_a_factor_two_from_instability() -> None:
    """choose() takes the best median among cells at most half the unstable margin of their row and the next."""
    from baselines.bench.gains import choose

    def cell(omega: float, margin: float, rms: float, peak: float) -> list[dict]:
        common = {"omega": omega, "margin": margin, "diverged": False}
        return [
            {**common, "scenario": "robustness", "seed": 0, "rms": rms, "peak": 0.0},
            {**common, "scenario": "paper-tracking", "seed": 0, "rms": 0.0, "peak": peak},
        ]

    records: list[dict] = []
    for omega, unstable in ((1.0, 4.0), (2.0, 2.0), (3.0, 1.0)):
        for margin in (0.5, 1.0, 2.0, 4.0):
            records += cell(omega, margin, rms=1.0 / (omega * margin), peak=1.0 if margin >= unstable else 1e-4)
    # Row 1: limit 0.5 x min(4, 2) = 1 -> best (1, 1); row 2: 0.5 x min(2, 1) = 0.5 -> (2, 0.5), rms 1.0 = (1, 1)'s.
    assert choose(records) == (1.0, 1.0)


def test_the_shipped_gains_are_the_rule_s_choice() -> None:
    """docs/gains/gains.json's records give, by the rule, the package's dob-ctc defaults."""
    import json
    from pathlib import Path

    from baselines.bench.gains import choose
    from controllers.observer import DOB_OMEGA, OBSERVER_MARGIN

    data = json.loads((Path(__file__).parent.parent / "docs" / "gains" / "gains.json").read_text())
    assert choose(data["records"]) == (data["chosen"]["omega"], data["chosen"]["margin"])
    assert (DOB_OMEGA[0], OBSERVER_MARGIN) == (data["chosen"]["omega"], data["chosen"]["margin"])
    assert (DOB_OMEGA[0],) * 5 + (2 * DOB_OMEGA[0],) == DOB_OMEGA


# -- both laws ----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["adaptive-ctc", "dob-ctc"])
def test_both_action_modes_give_the_same_episode(name: str) -> None:
    """Outer-loop mode sends the law's torque through A_hat^-1 (tau - H_hat) and back: torque mode's errors."""
    _, outer = _peak(lambda env: make_policy(name, env), "paper-model-error", OUTER)
    _, torque = _peak(lambda env: make_policy(name, env), "paper-model-error", TORQUE)
    np.testing.assert_allclose(outer, torque, atol=1e-8)


@pytest.mark.parametrize("name", ["adaptive-ctc", "dob-ctc"])
def test_state_resets_per_episode_and_a_pickled_copy_acts_identically(name: str) -> None:
    """A second episode equals a fresh policy's first, and a pickled policy gives the same actions bit for bit."""
    env = gym.make(OUTER, scenario="robustness")

    def actions(policy, seed: int) -> np.ndarray:
        obs, _ = env.reset(seed=seed)
        out = []
        for _ in range(300):
            action, _ = policy.predict(obs)
            out.append(action)
            obs, *_ = env.step(action)
        return np.array(out)

    used = make_policy(name, env)
    actions(used, 1000)
    copy = pickle.loads(pickle.dumps(used))
    second = actions(used, 1001)
    np.testing.assert_array_equal(second, actions(make_policy(name, env), 1001))
    np.testing.assert_array_equal(second, actions(copy, 1001))


def test_registry_names_every_controller_and_rejects_others() -> None:
    """make_policy builds each registered name under that name; an unknown one lists the registry."""
    env = gym.make(OUTER)
    for name in CONTROLLER_NAMES:
        assert make_policy(name, env).name == name
    assert set(RESIDUAL_BASES) == set(CONTROLLER_NAMES)
    with pytest.raises(ValueError, match="adaptive-ctc"):
        make_policy("lqr", env)


def test_gains_refuse_bad_values() -> None:
    """Negative rates, seven bandwidths or a negative design payload raise ValueError naming the field."""
    with pytest.raises(ValueError, match="rate"):
        AdaptiveGains(rate=-1.0)
    with pytest.raises(ValueError, match="omega"):
        AdaptiveGains(omega=(60.0,) * 7)
    with pytest.raises(ValueError, match="observer gain"):
        ObserverGains(observer=(10.0,) * 7)
    with pytest.raises(ValueError, match="design_payload"):
        ObserverGains(design_payload=-1.0)
    with pytest.raises(ValueError, match="observer gain"):
        DisturbanceObserverLaw(PAPER_ARM, 1e-3, ObserverGains(observer=2000.0))


# -- the nominal model of a scenario --------------------------------------------------------------


def test_a_scenario_gives_the_controllers_its_nominal_model() -> None:
    """robustness-realistic's env linearizes with the realistic arm; the paper scenarios keep the paper arm."""
    env = gym.make(OUTER, scenario="robustness-realistic")
    assert env.unwrapped.nominal_model.arm == realistic_arm()
    _, info = env.reset(seed=3000)
    assert info["schedule"]["nominal"] == [{"kind": "realistic_arm"}]
    assert gym.make(OUTER).unwrapped.nominal_model.arm == PAPER_ARM


def test_nominal_entries_round_trip_and_refuse_ranges() -> None:
    """A nominal list survives JSON; a range in it is refused naming the field; old scenarios' JSON has no key."""
    s = SCENARIOS["robustness-realistic"]
    assert Scenario.from_json(s.to_json()) == s
    assert "nominal" not in SCENARIOS["robustness"].to_json()
    raw = {**s.to_json(), "nominal": [{"kind": "payload", "mass": {"uniform": [0, 1]}}]}
    with pytest.raises(ScenarioError, match=r"nominal\[0\]"):
        Scenario.from_json(raw)


def test_friction_scaling_scales_both_directions() -> None:
    """scale_friction multiplies viscous and both Coulomb magnitudes of the plant by the joint's factor."""
    arm = realistic_arm()
    factor = (0.5, 1.0, 1.5, 2.0, 0.0, 1.0)
    scaled, realized = ScaleFriction(factor=factor).apply(arm, np.random.default_rng(0))
    np.testing.assert_allclose(scaled.viscous_friction, np.asarray(arm.viscous_friction) * factor)
    np.testing.assert_allclose(scaled.coulomb_friction, np.asarray(arm.coulomb_friction) * factor)
    np.testing.assert_allclose(scaled.coulomb_friction_negative, np.asarray(arm.coulomb_friction_negative) * factor)
    assert realized == {"kind": "scale_friction", "factor": list(factor)}
    assert RealisticArm().apply(PAPER_ARM, np.random.default_rng(0))[0] == arm


def test_the_realistic_suites_are_held_out_evaluation_suites() -> None:
    """Both realistic suites hold 20 fixed seeds of their own scenario, none below 1000."""
    for name in ("robustness-realistic", "generalization-realistic"):
        pairs = puma_envs.evaluation_suite(name)
        assert len(pairs) == 20 and {s for s, _ in pairs} == {name} and min(seed for _, seed in pairs) >= 1000

"""ictc: integral computed torque designed on the sampled loop over the train scenario's inertia range."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from baselines.evaluate import run_episode
from controllers.integral import (
    IntegralComputedTorqueLaw,
    closed_loop_coefficients,
    design,
    jury_stable,
    loop_gain_range,
    step_iae,
)
from controllers.registry import make_policy
from puma_envs.model import PAPER_ARM


def _loop(kp: float, kd: float, ki: float, g: float, t: float) -> np.ndarray:
    a, b = 0.5 * g * t * t, g * t
    return np.array([[1.0, t, 0.0], [-a * ki, 1.0 - a * kp, t - a * kd], [-b * ki, -b * kp, 1.0 - b * kd]])


def test_the_closed_form_characteristic_polynomial_and_jury_test_match_the_eigenvalues() -> None:
    """On 2000 random gains and loop gains, (c2, c1, c0) are np.poly(F)'s and Jury's test is max |eig| < 1."""
    rng = np.random.default_rng(0)
    kp, kd, ki = rng.uniform(1, 5e4, 2000), rng.uniform(0, 400, 2000), rng.uniform(0, 1e6, 2000)
    g, t = rng.uniform(0.01, 1.5, 2000), 0.005
    c2, c1, c0 = closed_loop_coefficients(kp, kd, ki, g, t)
    stable = jury_stable(c2, c1, c0)
    assert 0.2 < stable.mean() < 0.8  # both outcomes occur: the comparison can fail
    for i in range(2000):
        loop = _loop(kp[i], kd[i], ki[i], g[i], t)
        np.testing.assert_allclose(np.poly(loop)[1:], [c2[i], c1[i], c0[i]], rtol=1e-9, atol=1e-9)
        assert stable[i] == (np.max(np.abs(np.linalg.eigvals(loop))) < 1.0)


def test_the_textbook_triple_pole_pid_is_unstable_below_a_ninth_of_the_loop_gain() -> None:
    """K_P = 3w^2, K_D = 3w, K_I = w^3: Routh gives stability only for g > 1/9, which a loaded wrist violates."""
    w, t = 15.0, 1e-4  # a fast sample: the continuous-time limit
    kp, kd, ki = np.array([3 * w * w]), np.array([3 * w]), np.array([w**3])
    for g, expected in ((0.2, True), (0.05, False)):
        assert bool(jury_stable(*closed_loop_coefficients(kp, kd, ki, np.array([g]), t))[0]) is expected
    assert loop_gain_range(PAPER_ARM)[0][4] < 1.0 / 9.0  # joint 5 under the train payload


@pytest.mark.parametrize("period", [0.005, 0.01])
def test_the_designed_gains_are_stable_over_the_whole_inertia_range(period: float) -> None:
    """Every joint's loop has all eigenvalues inside the unit circle for 200 loop gains from g_min to g_max."""
    gains = design(PAPER_ARM, period)
    for j in range(6):
        for g in np.geomspace(gains.g_min[j], gains.g_max[j], 200):
            loop = _loop(gains.kp[j], gains.kd[j], gains.ki[j], g, period)
            assert np.max(np.abs(np.linalg.eigvals(loop))) < 1.0, (j, g)
        assert gains.ki[j] > 0.0  # integral action on every joint


def test_the_integral_removes_the_steady_sag_a_constant_disturbance_leaves() -> None:
    """Under a constant missed acceleration the sampled loop's error decays to 0 at every g of the design range,
    where without K_I it settles at w / (g K_P)."""
    gains = design(PAPER_ARM, 0.01)
    for j in range(6):
        kp, kd, ki = (np.array([v[j]]) for v in (gains.kp, gains.kd, gains.ki))
        g = np.geomspace(gains.g_min[j], gains.g_max[j], 5)
        e, z, de = np.zeros(5), np.zeros(5), np.zeros(5)
        for _ in range(6000):  # 60 s: past the slowest mode's 5 s many times over
            accel = 1.0 - g * (kp * e + kd * de + ki * z)
            z, e, de = z + 0.01 * e, e + 0.01 * de + 0.5e-4 * accel, de + 0.01 * accel
        assert np.all(np.abs(e) < 1e-3 / (g * kp)), j
        assert np.all(step_iae(kp, kd, ki, g, 0.01) < step_iae(kp, kd, 0 * ki, g, 0.01)), j


def test_the_law_resets_its_integral_and_follows_the_reference_feedforward() -> None:
    """u = qdd_ref on a zero error; the integral grows with a constant error and is 0 after reset."""
    gains = design(PAPER_ARM, 0.01)
    law = IntegralComputedTorqueLaw(gains)
    parts = {k: np.zeros(6) for k in ("q", "qd", "q_ref", "qd_ref")}
    parts["qdd_ref"] = np.arange(6.0)
    np.testing.assert_array_equal(law.acceleration(parts), np.arange(6.0))
    parts["q"] = np.full(6, 1e-3)
    first, second = law.acceleration(parts), law.acceleration(parts)
    np.testing.assert_allclose(first - second, np.asarray(gains.ki) * 0.01 * 1e-3)
    law.reset(parts)
    np.testing.assert_array_equal(law.acceleration(parts), first)


def test_conditional_integration_keeps_a_saturating_episode_stable() -> None:
    """generalization 2013 at 5 ms saturates joint 1: with anti-windup ictc tracks it, without it the arm diverges."""
    kwargs = {"action_repeat": 5}
    env = gym.make("PumaTrackingOuterLoop-v0", scenario="generalization", **kwargs)
    policy = make_policy("ictc", env)
    env.close()
    record = run_episode(policy, "generalization", 2013, env_kwargs=kwargs)
    assert not record.terminated and float(np.sqrt(np.mean(record.error**2))) < 1e-3
    policy._make_law = lambda: IntegralComputedTorqueLaw(design(PAPER_ARM, 0.005))  # the same gains, no anti-windup
    policy._laws = [policy._make_law()]
    assert run_episode(policy, "generalization", 2013, env_kwargs=kwargs).terminated

"""CTC and PFC: offline design against the analytic values, closed-loop behaviour, adapters."""

from __future__ import annotations

import subprocess
import sys
from itertools import pairwise

import gymnasium as gym
import numpy as np
import pytest

import puma_envs
from baselines.evaluate import evaluate
from baselines.metrics import episode_metrics
from baselines.paper import SETTINGS
from controllers.ctc import PAPER_KP, PAPER_KV, ComputedTorqueGains
from controllers.observation import ObservationLayout
from controllers.pfc import PFCDesign, PFCLaw, _error_map, design_pfc, naive_lambda_raw, reference_step
from controllers.policy import AchievableAcceleration, make_policy, pfc_policy
from puma_envs.constants import CONTROL_DT, N_JOINTS, PAPER_OUTPUT_STEP_TIME
from puma_envs.model import RigidBodyModel

OUTER = "PumaTrackingOuterLoop-v0"
IDEAL = SETTINGS["ideal"]  # the paper's simulation: no torque saturation, no action clipping


def _closed_loop_radius(design: PFCDesign, beta: float = 1.0, dt: float = CONTROL_DT) -> float:
    """Spectral radius of one joint's PFC on a semi-implicit Euler plant q'' = beta u (c = 0)."""
    law = PFCLaw(design_pfc(design), list(range(len(design.coincidence))))
    n = law._n_state
    a = np.zeros((n + 2, n + 2))
    for k in range(n + 2):
        z = np.zeros(n + 2)
        z[k] = 1.0
        out = law._matrix @ np.concatenate([z[:n], [z[n], z[n + 1], 0.0], np.zeros(len(design.coincidence))])
        qd = z[n + 1] + dt * beta * out[n]
        a[:, k] = np.concatenate([out[:n], [z[n] + dt * qd, qd]])
    return float(np.max(np.abs(np.linalg.eigvals(a))))


def _run(name: str, scenario: str, env_id: str = OUTER, kwargs: dict | None = None):
    return evaluate(lambda env: make_policy(name, env), [(scenario, 0)], env_id, IDEAL if kwargs is None else kwargs)[0]


# -- PFC design --------------------------------------------------------------------------------


def test_pfc_gains_match_the_analytic_design() -> None:
    """lambda = 0, h = {10, 16, 32}, CLTR = 32 Ts: v, k0, Vx and closed-loop poles equal docs/pfc.md's values."""
    gains = design_pfc(PFCDesign(smoothing=0.0))
    np.testing.assert_allclose(gains.w, [68514.796, -21813.926, 722.1435], rtol=1e-6)
    assert gains.k0 == pytest.approx(25423.625, rel=1e-6)
    np.testing.assert_allclose(gains.Vx, [2.0, -352.23279], rtol=1e-6)
    assert gains.alpha == pytest.approx(np.exp(-3.0 / 32.0), rel=1e-12)
    poles = np.sort(np.abs(gains.closed_loop_poles()))[::-1][:2]
    np.testing.assert_allclose(poles, [0.909604, 0.719734], rtol=1e-6)


def test_pfc_gains_follow_the_design_parameters() -> None:
    """A slower CLTR lowers k0 and moves the dominant pole towards alpha; other points give other weights."""
    fast, slow = design_pfc(PFCDesign(cltr_steps=32)), design_pfc(PFCDesign(cltr_steps=64))
    assert slow.k0 < fast.k0
    assert slow.alpha == pytest.approx(np.exp(-3.0 / 64.0))
    dominant = float(np.max(np.abs(slow.closed_loop_poles())))
    assert dominant == pytest.approx(slow.alpha, abs=1e-3) and dominant > float(
        np.max(np.abs(fast.closed_loop_poles()))
    )
    other = design_pfc(PFCDesign(coincidence=(8, 20, 40), smoothing=0.0))
    assert not np.allclose(other.w, fast.w)
    # With as many bases as points, the law meets the reference trajectory exactly at
    # every new coincidence point: w' Y = e1, and Y holds the model's forced responses.
    np.testing.assert_allclose(other.w @ other.Y, [1.0, 0.0, 0.0], atol=1e-9)
    for j, h in enumerate((8, 20, 40)):
        for k in range(3):
            x = np.zeros(2)
            for i in range(h):
                x = other.F @ x + other.G * float(i) ** k
            assert other.Y[j, k] == pytest.approx(x[0], rel=1e-12)
    assert other.k0 == pytest.approx(float(np.sum(other.w * (1 - other.alpha ** np.array([8, 20, 40])))), rel=1e-12)


def test_smoothing_is_exact_exponential_smoothing_under_our_normalization() -> None:
    """With lambda_raw = lambda / p: k_u = lambda / (1 + lambda) and every gain shrinks by 1 / (1 + lambda)."""
    base = design_pfc(PFCDesign(smoothing=0.0))
    for lam in (0.1, 0.35, 2.0):
        g = design_pfc(PFCDesign(smoothing=lam))
        assert g.k_u == pytest.approx(lam / (1 + lam), rel=1e-9)
        np.testing.assert_allclose(g.w, base.w / (1 + lam), rtol=1e-9)
        assert float(np.max(np.abs(g.closed_loop_poles()))) < 1.0


def test_naive_smoothing_normalization_destabilizes() -> None:
    """Scaling lambda by the step response instead puts a design pole outside the unit circle at lambda = 0.35."""
    base = design_pfc(PFCDesign(smoothing=0.0))
    naive = design_pfc(PFCDesign(smoothing=0.0), lambda_raw=naive_lambda_raw(0.35, base))
    assert naive.k_u > 0.97
    assert float(np.max(np.abs(naive.closed_loop_poles()))) > 1.0


def test_matrix_form_equals_the_term_by_term_law(rng: np.random.Generator) -> None:
    """PFCLaw's one-matrix step reproduces reference_step for every joint."""
    gains = design_pfc(PFCDesign(smoothing=0.35))
    law = PFCLaw(gains, [0, 1, 2])
    n = law._n_state
    law._buffer[:n] = rng.normal(size=(n, N_JOINTS))
    states = law._buffer[:n].copy()
    parts = {
        "q": rng.normal(size=N_JOINTS),
        "qd": rng.normal(size=N_JOINTS),
        "q_ref": rng.normal(size=N_JOINTS),
        "preview": rng.normal(size=(3, N_JOINTS)),
    }
    u = law.acceleration(parts)
    for j in range(N_JOINTS):
        nxt, u_j = reference_step(
            gains, states[:, j], parts["q"][j], parts["qd"][j], parts["q_ref"][j], parts["preview"][:, j]
        )
        assert u[j] == pytest.approx(u_j, rel=1e-9, abs=1e-9)
        np.testing.assert_allclose(law._buffer[:n, j], nxt, rtol=1e-9, atol=1e-12)


def test_error_fit_extrapolates_a_quadratic_exactly() -> None:
    """The degree-2 anchored least-squares fit predicts e(n + h) of a quadratic error exactly."""
    window, horizons = 20, np.array([10, 16, 32])
    i = np.arange(-(window - 1), 1)
    past = 0.3 + 0.01 * i - 0.002 * i**2
    growth = _error_map(window, 2, horizons) @ (past - past[-1])
    np.testing.assert_allclose(growth, 0.01 * horizons - 0.002 * horizons**2, rtol=1e-9)


def test_three_sample_error_fit_diverges_on_the_semi_implicit_euler_plant() -> None:
    """On PyBullet's integrator, a 3-sample degree-2 fit is unstable; the 20-sample fit is not."""
    assert _closed_loop_radius(PFCDesign(smoothing=0.0, error_window=3)) > 1.0
    assert _closed_loop_radius(PFCDesign(smoothing=0.0, error_window=20)) < 1.0
    short = evaluate(
        lambda env: pfc_policy(
            ObservationLayout.from_env(env), "outer_loop", design=PFCDesign(error_window=3, smoothing=0)
        ),
        [("paper-tracking", 0)],
        OUTER,
        IDEAL,
    )[0]
    assert (
        episode_metrics(short)["overall_max_error"]
        > 1000 * episode_metrics(_run("pfc", "paper-tracking"))["overall_max_error"]
    )


def test_degree_two_error_fit_tolerates_less_inertia_underestimate_than_degree_one() -> None:
    """Plant gain beta = A_hat / A: degree 2 is unstable at beta = 0.2 (5x heavier plant), degree 1 not even at 0.07."""
    assert _closed_loop_radius(PFCDesign(smoothing=0.35, error_degree=2), beta=0.2) > 1.0
    assert _closed_loop_radius(PFCDesign(smoothing=0.35, error_degree=2), beta=0.5) < 1.0
    assert _closed_loop_radius(PFCDesign(smoothing=0.35, error_degree=1), beta=0.067) < 1.0
    assert _closed_loop_radius(PFCDesign(smoothing=0.35, error_degree=2), beta=3.0) < 1.0


# -- closed loop on the arm --------------------------------------------------------------------------


def test_ctc_paper_error_matches_the_closed_form_of_eq_18() -> None:
    """On the exact model, CTC-paper's error is the discrete e'' + Kv e' + Kp e = qdd_ref + Kv qd_ref response."""
    record = _run("ctc-paper", "paper-tracking")
    scenario = puma_envs.SCENARIOS["paper-tracking"]
    reference = scenario.reference.draw(np.random.default_rng(0), scenario.duration)
    kp, kv, dt = np.asarray(PAPER_KP), np.asarray(PAPER_KV), CONTROL_DT
    # The linearized arm is q'' = u integrated by semi-implicit Euler, exactly.
    t = np.arange(len(record.time) + 1) * dt
    q_ref, qd_ref, qdd_ref = reference.sample(t)
    q, qd, predicted = np.zeros(N_JOINTS), np.zeros(N_JOINTS), []
    for k in range(len(record.time)):
        u = kp * (q_ref[k] - q) - kv * qd
        qd = qd + dt * u
        q = q + dt * qd
        predicted.append(q - q_ref[k + 1])
    np.testing.assert_allclose(record.error, np.array(predicted), atol=1e-9)
    # ... and its quasi-static approximation (Kv qd_ref + qdd_ref) / Kp holds at the peak.
    quasi = np.max(np.abs((kv * qd_ref + qdd_ref) / kp), axis=0)
    np.testing.assert_allclose(np.max(np.abs(record.error), axis=0), quasi, rtol=0.05)


def _discrete_mode(kp: float, kv: float, dt: float = CONTROL_DT) -> tuple[float, float]:
    """(frequency Hz, damping ratio) of e'' + Kv e' + Kp e = 0 under semi-implicit Euler at dt."""
    loop = np.array([[1 - dt * dt * kp, dt - dt * dt * kv], [-dt * kp, 1 - dt * kv]])
    s = np.log(np.linalg.eigvals(loop)[0]) / dt
    return abs(s.imag) / (2 * np.pi), -s.real / abs(s)


def _ringing(t: np.ndarray, e: np.ndarray) -> tuple[float, float]:
    """(frequency Hz, damping ratio) of a decaying oscillation from its zero crossings and half-period peaks."""
    crossings = t[1:][np.diff(np.sign(e)) != 0][:12]
    frequency = 1.0 / (2.0 * np.mean(np.diff(crossings)))
    peaks = np.array([np.max(np.abs(e[(t >= a) & (t < b)])) for a, b in pairwise(crossings)])
    decrement = np.mean(np.log(peaks[:-1] / peaks[1:]))  # per half period
    return frequency, decrement / np.sqrt(np.pi**2 + decrement**2)


def test_ctc_paper_rings_at_the_frequency_and_damping_its_gains_imply() -> None:
    """After an impulse, each joint's error rings at the frequency and damping of e'' + Kv e' + Kp e = 0."""
    from puma_envs.disturbance import TorqueImpulse
    from puma_envs.scenario import PAPER_REFERENCE, Scenario

    gains = ComputedTorqueGains.paper()
    # Size the kick per joint for ~0.02 rad of ringing: impulse = A_jj * 0.02 * omega_j.
    mass = np.diag(RigidBodyModel().mass_matrix(np.zeros(N_JOINTS)))
    impulse = tuple((mass * 0.02 * gains.natural_frequency()).tolist())
    kicked = Scenario("kick", PAPER_REFERENCE, 0.8, disturbances=(TorqueImpulse(amplitude=impulse, start=0.3),))
    plain = Scenario("plain", PAPER_REFERENCE, 0.8)
    plain_run, kicked_run = (
        evaluate(lambda env: make_policy("ctc-paper", env), [(s, 0)], OUTER, IDEAL)[0] for s in (plain, kicked)
    )
    after = kicked_run.time > 0.3 + CONTROL_DT
    t = kicked_run.time[after]
    # The error dynamics are linear: subtracting the undisturbed run leaves the free ringing.
    ringing = kicked_run.error[after] - plain_run.error[after]
    for j in range(N_JOINTS):
        frequency, zeta = _ringing(t, ringing[:, j])
        implied_f, implied_zeta = _discrete_mode(gains.kp[j], gains.kv[j])
        assert frequency == pytest.approx(implied_f, rel=0.01), j
        assert zeta == pytest.approx(implied_zeta, rel=0.05), j
        assert implied_f == pytest.approx(gains.natural_frequency()[j] / (2 * np.pi), rel=0.02)


def test_ctc_paper_output_step_ringing_is_shifted_by_the_disturbed_linearization() -> None:
    """After the output step the linearizer sees q + 0.2 rad, so the ringing differs from the gains' by < 10 %."""
    record = _run("ctc-paper", "paper-output-disturbance")
    gains = ComputedTorqueGains.paper()
    after = record.time > PAPER_OUTPUT_STEP_TIME + 1e-9
    shifts = []
    for j in range(N_JOINTS):
        e = record.error[after, j] - np.mean(record.error[after, j][-300:])
        frequency, _ = _ringing(record.time[after], e)
        implied_f, _ = _discrete_mode(gains.kp[j], gains.kv[j])
        assert frequency == pytest.approx(implied_f, rel=0.10), j
        shifts.append(frequency / implied_f - 1.0)
    # The shift is there: an impulse (linearizer at the true q) rings within 1 % of the gains,
    # the output step moves at least one joint by more than 3 % (joint 5 the most, downwards).
    assert max(abs(x) for x in shifts) > 0.03
    assert int(np.argmax(np.abs(shifts))) == 4 and shifts[4] < 0


def test_pfc_tracks_100x_better_than_ctc_paper_and_recovers_faster() -> None:
    """Nominal paper scenario: PFC's peak error is < 1 % of CTC-paper's, and it settles sooner after the output step."""
    pfc_track, ctc_track = (episode_metrics(_run(n, "paper-tracking")) for n in ("pfc", "ctc-paper"))
    assert pfc_track["overall_max_error"] * 100 < ctc_track["overall_max_error"]
    pfc_step, ctc_step = (episode_metrics(_run(n, "paper-output-disturbance")) for n in ("pfc", "ctc-paper"))
    assert np.all(np.isfinite(pfc_step["recovery_time"]))
    assert np.max(pfc_step["recovery_time"]) < np.min(ctc_step["recovery_time"])


def test_pfc_rejects_the_output_step_in_about_forty_milliseconds() -> None:
    """After +0.2 rad on the output, PFC's error is inside 0.01 rad within ~40 ms on every joint."""
    recovery = episode_metrics(_run("pfc", "paper-output-disturbance"))["recovery_time"]
    assert np.all(recovery < 0.050) and np.all(recovery > 0.020)


# -- adapters ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["ctc-paper", "ctc", "pfc", "pfc-robust"])
def test_torque_mode_adapter_linearizes_like_the_env(name: str) -> None:
    """In torque mode the adapter's own linearization reproduces the outer-loop trajectory."""
    outer = _run(name, "paper-output-disturbance", OUTER, IDEAL)
    torque = _run(name, "paper-output-disturbance", "PumaTracking-v0", {"torque_limits": None})
    np.testing.assert_allclose(torque.error, outer.error, atol=1e-9)


def test_adapter_resets_its_state_between_episodes() -> None:
    """A PFC policy reused for a second episode replays the first exactly (its memory is cleared)."""
    env = gym.make(OUTER, torque_limits=None)
    policy = make_policy("pfc", env)
    runs = []
    for _ in range(2):
        obs, _ = env.reset(seed=0)
        trace = []
        for _ in range(300):
            action, _ = policy.predict(obs)
            obs, *_ = env.step(action)
            trace.append(obs)
        runs.append(np.array(trace))
    env.close()
    np.testing.assert_array_equal(runs[0], runs[1])


def test_batched_predict_equals_single_predicts() -> None:
    """predict on (n_envs, obs_dim) with episode_start flags matches per-env policies."""
    envs = [gym.make(OUTER, torque_limits=None) for _ in range(2)]
    obs = np.stack([e.reset(seed=s)[0] for e, s in zip(envs, (0, 1), strict=True)])
    batched = make_policy("pfc", envs[0])
    singles = [make_policy("pfc", e) for e in envs]
    start = np.ones(2, dtype=bool)
    for _ in range(50):
        actions, _ = batched.predict(obs, episode_start=start)
        expected = np.stack([p.predict(o)[0] for p, o in zip(singles, obs, strict=True)])
        np.testing.assert_array_equal(actions, expected)
        obs = np.stack([e.step(a)[0] for e, a in zip(envs, actions, strict=True)])
        start = np.zeros(2, dtype=bool)
    for e in envs:
        e.close()


def test_pfc_needs_its_coincidence_points_in_the_preview() -> None:
    """A PFC for an env that does not preview its coincidence points fails with a clear ValueError."""
    env = gym.make(OUTER, preview_steps=(5, 20))
    with pytest.raises(ValueError, match=r"previews steps \[5, 20\], but \[10, 16, 32\] are needed"):
        make_policy("pfc", env)
    with pytest.raises(ValueError, match="choose one of"):
        make_policy("lqr", env)
    env.close()


def test_achievable_acceleration_respects_the_torque_limits(rng: np.random.Generator) -> None:
    """Anti-windup's u_eff is u when nothing saturates, else the nominal model's response to the clipped torque."""
    model = RigidBodyModel()
    limits = np.array([97.6, 186.4, 89.4, 24.2, 20.1, 21.3])
    achievable = AchievableAcceleration(model, limits, None)
    q, qd = rng.uniform(-1, 1, N_JOINTS), rng.uniform(-1, 1, N_JOINTS)
    small = np.full(N_JOINTS, 0.5)
    assert achievable(q, qd, small) is small
    big = np.array([5000.0, -5000.0, 0.0, 0.0, 0.0, 0.0])
    u_eff = achievable(q, qd, big)
    tau = model.inverse_dynamics(q, qd, u_eff)
    assert np.all(np.abs(tau) <= limits + 1e-9)
    np.testing.assert_allclose(tau, np.clip(model.inverse_dynamics(q, qd, big), -limits, limits), atol=1e-8)


@pytest.mark.parametrize("name", ["ctc-paper", "ctc", "pfc-robust"])
def test_robust_baselines_stay_stable_on_robustness_seeds(name: str) -> None:
    """CTC, CTC-paper and PFC-robust do not diverge on the first robustness-suite episodes (PUMA peak torques)."""
    pairs = list(puma_envs.evaluation_suite("robustness"))[:3]
    records = evaluate(lambda env: make_policy(name, env), pairs, OUTER, {})
    assert not any(r.terminated for r in records)


def test_controllers_import_neither_sb3_nor_torch() -> None:
    """The controllers package is plain numpy (plus puma_envs): no SB3, no torch."""
    code = (
        "import sys, controllers.ctc, controllers.pfc, controllers.policy;"
        "bad = [m for m in ('stable_baselines3', 'torch', 'baselines') if m in sys.modules];"
        "print(bad); sys.exit(1 if bad else 0)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr

"""CTC and PFC: offline design against the analytic values, closed-loop behaviour, adapters."""

from __future__ import annotations

import subprocess
import sys
from itertools import pairwise

import gymnasium as gym
import numpy as np
import pytest

import puma_envs
from baselines.bench.paper import SETTINGS
from baselines.evaluate import evaluate
from baselines.metrics import episode_metrics
from controllers.ctc import PAPER_KP, PAPER_KV, ComputedTorqueGains
from controllers.observation import ObservationLayout
from controllers.pfc import PFCDesign, PFCGains, PFCLaw, _error_map, design_pfc, naive_lambda_raw, reference_step
from controllers.policy import AchievableAcceleration, pfc_policy
from controllers.registry import make_policy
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


def test_textbook_ctc_error_obeys_its_critically_damped_error_dynamics() -> None:
    """On the exact model, ctc's error follows the discrete e'' + 2w e' + w^2 e = 0 recursion of its linearized arm."""
    record = _run("ctc", "paper-tracking")
    scenario = puma_envs.SCENARIOS["paper-tracking"]
    reference = scenario.reference.draw(np.random.default_rng(0), scenario.duration)
    gains = ComputedTorqueGains.critically_damped()
    kp, kv, dt = np.asarray(gains.kp), np.asarray(gains.kv), CONTROL_DT
    t = np.arange(len(record.time) + 1) * dt
    q_ref, qd_ref, qdd_ref = reference.sample(t)
    # The linearized arm is q'' = u integrated by semi-implicit Euler, exactly; the
    # feedforward leaves only the discretization's residue to be damped out.
    q, qd, predicted = np.zeros(N_JOINTS), np.zeros(N_JOINTS), []
    for k in range(len(record.time)):
        u = qdd_ref[k] + kv * (qd_ref[k] - qd) + kp * (q_ref[k] - q)
        qd = qd + dt * u
        q = q + dt * qd
        predicted.append(q - q_ref[k + 1])
    np.testing.assert_allclose(record.error, np.array(predicted), atol=1e-9)
    # With feedforward and ten times the damping the error is an order of magnitude below CTC-paper's.
    paper = _run("ctc-paper", "paper-tracking")
    assert np.max(np.abs(record.error)) < 0.1 * np.max(np.abs(paper.error))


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
    start: np.ndarray | None = np.ones(2, dtype=bool)
    for step in range(50):
        # No flags after the first step: a batch without episode_start is a batch of continuing episodes.
        actions, _ = batched.predict(obs, episode_start=start if step == 0 else None)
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


def test_achievable_acceleration_clips_to_the_outer_loop_action_bound(rng: np.random.Generator) -> None:
    """Without torque limits, anti-windup's u_eff is u clipped to the env's action bound, per joint."""
    bound = np.array([10.0, 20.0, 30.0, 40.0, 50.0, 60.0])
    achievable = AchievableAcceleration(RigidBodyModel(), None, bound)
    q, qd = rng.uniform(-1, 1, N_JOINTS), rng.uniform(-1, 1, N_JOINTS)
    u = np.array([100.0, -100.0, 5.0, -5.0, 55.0, -61.0])
    np.testing.assert_array_equal(achievable(q, qd, u), np.clip(u, -bound, bound))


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


# -- found by mutation testing: configuration and reset paths no test pinned down ---------------------
def _rollout_actions(policy: object, env: gym.Env, steps: int = 600) -> np.ndarray:
    obs, _ = env.reset(seed=0)
    actions = []
    for _ in range(steps):
        action, _ = policy.predict(obs)
        actions.append(action)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    return np.array(actions)


@pytest.mark.parametrize(
    ("env_id", "kwargs"), [("PumaTracking-v0", {}), ("PumaTrackingOuterLoop-v0", {"accel_limits": 300.0})]
)
def test_pfc_robust_is_pfc_with_a_degree_one_fit_and_the_envs_own_actuator_limits(env_id: str, kwargs: dict) -> None:
    """pfc-robust acts exactly as PFC(error_degree=1) with anti-windup from the env's torque and action bounds."""
    from controllers.pfc import PAPER_SMOOTHING

    env = gym.make(env_id, scenario="paper-output-disturbance", **kwargs)
    base = env.unwrapped
    layout = ObservationLayout.from_env(env)
    design = PFCDesign(ts=layout.control_dt, smoothing=PAPER_SMOOTHING, error_degree=1)
    accel = None if base.action_mode == "torque" else np.asarray(base.action_space.high, dtype=float)
    limits = AchievableAcceleration(RigidBodyModel(base.nominal_model.arm), base.torque_limits, accel)
    expected = pfc_policy(layout, base.action_mode, base.nominal_model.arm, design=design, achievable=limits)
    robust = make_policy("pfc-robust", env)
    assert robust.name == "pfc-robust"
    actions = _rollout_actions(robust, env)
    np.testing.assert_array_equal(actions, _rollout_actions(expected, env))
    # Sensitive to both parts: without the anti-windup, or with the paper's degree-2 fit, it acts differently.
    plain = pfc_policy(layout, base.action_mode, base.nominal_model.arm, design=design)
    assert not np.array_equal(actions, _rollout_actions(plain, env)[: len(actions)])
    env.close()


@pytest.mark.parametrize("omega", [30.0, (10.0, 20.0, 30.0, 40.0, 50.0, 60.0)])
def test_critically_damped_gains_are_omega_squared_and_two_omega(omega: float | tuple[float, ...]) -> None:
    """ctc: Kp = w^2, Kv = 2 w per joint (damping ratio 1), with feedforward; w <= 0 or non-finite is refused."""
    gains = ComputedTorqueGains.critically_damped(omega)
    w = np.broadcast_to(np.asarray(omega, dtype=float), (N_JOINTS,))
    assert gains.kp == tuple((w**2).tolist()) and gains.kv == tuple((2.0 * w).tolist())
    assert gains.feedforward is True
    np.testing.assert_allclose(gains.damping_ratio(), 1.0, rtol=1e-12)
    for bad in (0.0, -1.0, float("nan"), (30.0,) * 5 + (0.0,)):
        with pytest.raises(ValueError):
            ComputedTorqueGains.critically_damped(bad)
    assert ComputedTorqueGains.critically_damped(0.5).kp == (0.25,) * N_JOINTS  # slow but valid
    assert ComputedTorqueGains.paper().feedforward is False  # eq. 18 has no feedforward


@pytest.mark.parametrize("name", ["ctc-paper", "ctc", "pfc", "pfc-robust"])
def test_every_baseline_is_labelled_with_its_name(name: str) -> None:
    """make_policy(name).name is the name tables and records use."""
    for env_id, mode in (("PumaTrackingOuterLoop-v0", "outer_loop"), ("PumaTracking-v0", "torque")):
        env = gym.make(env_id)
        policy = make_policy(name, env)
        assert policy.name == name and policy.action_mode == mode
        env.close()


def test_a_pfc_reset_starts_its_model_at_the_measurement_so_a_held_arm_gets_no_kick(rng: np.random.Generator) -> None:
    """After reset the internal model is (q, qd) measured, and an arm at rest on a constant reference gets u = 0."""
    design = PFCDesign()
    law = PFCLaw(design_pfc(design), list(range(len(design.coincidence))))
    q = rng.uniform(-1.0, 1.0, N_JOINTS)
    parts = {"q": q, "qd": np.zeros(N_JOINTS), "q_ref": q, "preview": np.tile(q, (len(design.coincidence), 1))}
    law.reset(parts)
    y, yd = law.model_state
    np.testing.assert_array_equal(y, q)
    np.testing.assert_array_equal(yd, np.zeros(N_JOINTS))
    np.testing.assert_allclose(law.acceleration(parts), 0.0, atol=1e-9)


@pytest.mark.parametrize("ts", [1e-3, 0.5, 5.0])
def test_zero_order_hold_of_a_double_integrator_is_exact_at_any_period(ts: float) -> None:
    """With a0 = a1 = 0 the ZOH model is [[1, T], [0, 1]], B = [T^2 / 2, T], also at periods that need squaring."""
    from controllers.pfc import _zoh

    a, b = _zoh(0.0, 0.0, ts)
    np.testing.assert_allclose(a, [[1.0, ts], [0.0, 1.0]], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(b, [ts**2 / 2.0, ts], rtol=1e-12, atol=1e-15)


def test_zero_order_hold_of_a_damped_oscillator_matches_its_closed_form() -> None:
    """For y'' = v - 2 y' - y (double pole at -1), A_d = e^{-T} [[1 + T, T], [-T, 1 - T]] at T = 2 s."""
    from controllers.pfc import _zoh

    t = 2.0
    a, b = _zoh(1.0, 2.0, t)
    e = np.exp(-t)
    np.testing.assert_allclose(a, e * np.array([[1 + t, t], [-t, 1 - t]]), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(b, [1 - e * (1 + t), t * e], rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("degree", [0, 1, 2])
def test_the_error_fit_of_degree_d_extrapolates_degree_d_polynomials_exactly(degree: int) -> None:
    """Degree 0 predicts a constant error, degree 1 a line, degree 2 a parabola: exact on such histories."""
    horizons = np.array([10, 16, 32])
    window = 20
    i = np.arange(-(window - 1), 1, dtype=float)
    coefficients = [0.3, -0.02, 0.004][: degree + 1]
    history = sum(c * i**m for m, c in enumerate(coefficients))
    future = sum(c * horizons.astype(float) ** m for m, c in enumerate(coefficients))
    predicted = history[-1] + _error_map(window, degree, horizons) @ (history - history[-1])
    np.testing.assert_allclose(predicted, future, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"coincidence": (), "n_base": 1},
        {"coincidence": (0, 5), "n_base": 1},
        {"coincidence": (5, 5), "n_base": 1},
        {"coincidence": (5, 4), "n_base": 1},
        {"coincidence": (2.5, 5), "n_base": 1},
        {"n_base": 0},
        {"n_base": 4},
        {"ts": 0.0},
        {"ts": float("inf")},
        {"cltr_steps": 0.0},
        {"smoothing": -0.1},
        {"smoothing": float("nan")},
        {"error_degree": -1},
        {"error_degree": 4},
        {"error_window": 2, "error_degree": 2},
    ],
    ids=str,
)
def test_a_pfc_design_outside_its_domain_is_refused(kwargs: dict) -> None:
    """PFCDesign refuses each invalid parameter with a ValueError."""
    with pytest.raises(ValueError):
        PFCDesign(**kwargs)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"coincidence": (1,), "n_base": 1},
        {"ts": 1e-6, "cltr_steps": 1e-3},
        {"smoothing": 0.0},
        {"error_degree": 0, "error_window": 1},
        {"error_degree": 3, "error_window": 4},
    ],
    ids=str,
)
def test_a_pfc_design_at_the_edge_of_its_domain_is_accepted(kwargs: dict) -> None:
    """The boundary values of PFCDesign's domain are valid designs."""
    assert PFCDesign(**kwargs)


def test_ctc_gains_need_six_finite_non_negative_values_each() -> None:
    """ComputedTorqueGains refuses 5 gains, a negative or non-finite one, naming kp or kv; zero gains are allowed."""
    good = (1.0,) * N_JOINTS
    assert ComputedTorqueGains((0.0,) * N_JOINTS, good, feedforward=True)
    for bad in ((1.0,) * 5, (1.0,) * 5 + (-1.0,), (1.0,) * 5 + (float("inf"),)):
        with pytest.raises(ValueError, match=r"^kp needs 6"):
            ComputedTorqueGains(bad, good, feedforward=True)
        with pytest.raises(ValueError, match=r"^kv needs 6"):
            ComputedTorqueGains(good, bad, feedforward=True)


@pytest.mark.parametrize("name", ["ctc-paper", "ctc", "pfc", "pfc-robust"])
def test_torque_mode_baselines_linearize_with_the_envs_nominal_model(name: str) -> None:
    """In torque mode a baseline's torque is A_hat u + H_hat of the env's published nominal arm, not the paper's."""
    from puma_envs.model import PAPER_ARM

    env = gym.make("PumaTracking-v0", scenario="paper-tracking")
    arm = PAPER_ARM.with_payload(2.0)
    env.unwrapped._nominal = RigidBodyModel(arm)  # as a scenario whose model knows the payload would
    policy = make_policy(name, env)
    obs, _ = env.reset(seed=0)
    env.unwrapped._nominal = RigidBodyModel(arm)
    layout = ObservationLayout.from_env(env)
    parts = layout.split(obs)
    action, u = policy.law_action(obs, episode_start=True)
    np.testing.assert_allclose(action, RigidBodyModel(arm).inverse_dynamics(parts["q"], parts["qd"], u), rtol=1e-12)
    assert not np.allclose(action, RigidBodyModel(PAPER_ARM).inverse_dynamics(parts["q"], parts["qd"], u))
    env.close()


def test_pfc_policy_designs_with_the_given_smoothing() -> None:
    """pfc_policy(smoothing=s) acts as the PFC designed with that smoothing (and differs from another smoothing)."""
    env = gym.make("PumaTrackingOuterLoop-v0", scenario="paper-output-disturbance")
    layout = ObservationLayout.from_env(env)
    zero = pfc_policy(layout, "outer_loop", smoothing=0.0)
    designed = pfc_policy(layout, "outer_loop", design=PFCDesign(ts=layout.control_dt, smoothing=0.0))
    np.testing.assert_array_equal(_rollout_actions(zero, env, 400), _rollout_actions(designed, env, 400))
    assert not np.array_equal(
        _rollout_actions(zero, env, 400), _rollout_actions(pfc_policy(layout, "outer_loop", smoothing=3.0), env, 400)
    )
    env.close()


@pytest.mark.parametrize("batched", [False, True])
def test_episode_start_resets_a_law_even_mid_episode(batched: bool) -> None:
    """predict(obs, episode_start=True) at t != 0 acts as a fresh policy would on that observation."""
    env = gym.make("PumaTrackingOuterLoop-v0", scenario="paper-output-disturbance")
    used, fresh = make_policy("pfc", env), make_policy("pfc", env)
    obs, _ = env.reset(seed=0)
    for _ in range(250):  # mid-move: the law's memory (model state, error history) matters
        action, _ = used.predict(obs)
        obs, *_ = env.step(action)
    start = np.array([True])
    if batched:
        got, _ = used.predict(obs[None], episode_start=start)
        want, _ = fresh.predict(obs[None], episode_start=start)
    else:
        got, _ = used.predict(obs, episode_start=start)
        want, _ = fresh.predict(obs, episode_start=start)
    np.testing.assert_array_equal(got, want)
    env.close()


@pytest.mark.parametrize("name", ["pfc", "pfc-robust"])
def test_pfc_baselines_design_for_the_envs_control_period(name: str) -> None:
    """On a 2 ms env the PFC baselines are designed for Ts = 2 ms; a design for another period is refused."""
    env = gym.make("PumaTrackingOuterLoop-v0", control_dt=2e-3)
    layout = ObservationLayout.from_env(env)
    policy = make_policy(name, env)
    actions = _rollout_actions(policy, env, 200)
    assert np.all(np.isfinite(actions))
    with pytest.raises(ValueError, match="PFC designed for Ts"):
        pfc_policy(layout, "outer_loop", design=PFCDesign(ts=1e-3))
    env.close()


def test_closed_loop_poles_come_largest_first() -> None:
    """closed_loop_poles() lists the design's poles by decreasing magnitude (the first is the slowest)."""
    poles = design_pfc(PFCDesign(smoothing=1.0)).closed_loop_poles()
    magnitudes = np.abs(poles)
    assert len(poles) > 1 and np.all(np.diff(magnitudes) <= 0.0)


@pytest.mark.parametrize("preview", [(5, 10, 16, 20, 32, 40), (5, 10, 16, 32, 40)], ids=["scattered", "contiguous"])
def test_pfc_reads_its_coincidence_points_wherever_the_preview_puts_them(preview: tuple[int, ...]) -> None:
    """With extra preview steps around the coincidence points, PFC acts exactly as with the default preview."""
    default = gym.make("PumaTrackingOuterLoop-v0", scenario="paper-tracking")
    wide = gym.make("PumaTrackingOuterLoop-v0", scenario="paper-tracking", preview_steps=preview)
    a = _rollout_actions(make_policy("pfc", default), default, 300)
    b = _rollout_actions(make_policy("pfc", wide), wide, 300)
    np.testing.assert_array_equal(a, b)
    default.close()
    wide.close()


def test_a_pfc_reset_takes_a_moving_arms_speed_into_its_model(rng: np.random.Generator) -> None:
    """Reset from a moving arm: the internal model starts at the measured angle and speed, not at rest."""
    design = PFCDesign()
    law = PFCLaw(design_pfc(design), list(range(len(design.coincidence))))
    q, qd = rng.uniform(-1.0, 1.0, N_JOINTS), rng.uniform(-2.0, 2.0, N_JOINTS)
    law.reset({"q": q, "qd": qd})
    y, yd = law.model_state
    np.testing.assert_array_equal(y, q)
    np.testing.assert_array_equal(yd, qd)


def _pfc_parts(rng: np.random.Generator, n_h: int) -> dict[str, np.ndarray]:
    return {
        "q": rng.normal(size=N_JOINTS),
        "qd": rng.normal(size=N_JOINTS),
        "q_ref": rng.normal(size=N_JOINTS),
        "preview": rng.normal(size=(n_h, N_JOINTS)),
    }


def _reset_smoothed_pfc(rng: np.random.Generator) -> tuple[PFCDesign, PFCGains, PFCLaw, dict[str, np.ndarray]]:
    """A smoothed degree-1 PFC law, reset from random parts (returned with its design and gains)."""
    design = PFCDesign(smoothing=0.35, error_degree=1)
    gains = design_pfc(design)
    law = PFCLaw(gains, list(range(len(design.coincidence))))
    parts = _pfc_parts(rng, len(design.coincidence))
    law.reset(parts)
    return design, gains, law, parts


def _term_by_term(gains: PFCGains, states: np.ndarray, parts: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """reference_step for each joint: (next states (n_state, 6), u (6,))."""
    out = [
        reference_step(gains, states[:, j], parts["q"][j], parts["qd"][j], parts["q_ref"][j], parts["preview"][:, j])
        for j in range(N_JOINTS)
    ]
    return np.stack([o[0] for o in out], axis=1), np.array([o[1] for o in out])


def test_a_pfc_reset_holds_the_model_with_v_at_a0_y_plus_a1_yd(rng: np.random.Generator) -> None:
    """After reset(y, y') the law acts as reference_step from (y, y', v(n-1) = a0 y + a1 y', errors 0)."""
    design, gains, law, parts = _reset_smoothed_pfc(rng)
    a0, a1 = design.inner_loop
    states = np.zeros((3 + design.error_window, N_JOINTS))
    states[0], states[1], states[2] = parts["q"], parts["qd"], a0 * parts["q"] + a1 * parts["qd"]
    _, u = _term_by_term(gains, states, parts)
    np.testing.assert_allclose(law.acceleration(parts), u, rtol=1e-9, atol=1e-9)


def test_pfc_applied_re_drives_the_model_as_if_v_had_been_the_applied_one(rng: np.random.Generator) -> None:
    """applied(u') after a step leaves the state reference_step gives for v' = u' + a0 y + a1 y' (model, v(n-1))."""
    design, gains, law, parts = _reset_smoothed_pfc(rng)
    states = law._buffer[: law._n_state].copy()
    law.acceleration(parts)
    applied = rng.normal(size=N_JOINTS) * 100.0
    law.applied(applied)
    a0, a1 = design.inner_loop
    v = applied + a0 * parts["q"] + a1 * parts["qd"]
    expected, _ = _term_by_term(gains, states, parts)
    expected[:2] = gains.F @ states[:2] + np.outer(gains.G, v)
    expected[2] = v
    np.testing.assert_allclose(law._buffer[: law._n_state], expected, rtol=1e-9, atol=1e-9)
    # ... and the next step continues from there.
    following = _pfc_parts(rng, len(design.coincidence))
    _, u = _term_by_term(gains, expected, following)
    np.testing.assert_allclose(law.acceleration(following), u, rtol=1e-9, atol=1e-9)


def test_design_pfc_reports_the_si_smoothing_weight_it_used() -> None:
    """gains.lambda_raw is the SI weight behind the gains: passing it back reproduces them, an override is kept."""
    design = PFCDesign(smoothing=0.35)
    gains = design_pfc(design)
    again = design_pfc(design, lambda_raw=gains.lambda_raw)
    assert again.lambda_raw == gains.lambda_raw
    assert again.k_u == gains.k_u
    np.testing.assert_array_equal(again.w, gains.w)
    assert design_pfc(design, lambda_raw=2.5e-9).lambda_raw == 2.5e-9


def test_the_naive_weight_scales_by_the_squared_step_response_at_the_coincidence_points() -> None:
    """naive_lambda_raw = lambda mean_j y_step(h_j)^2, the step response simulated from the ZOH model."""
    design = PFCDesign()
    gains = design_pfc(design)
    x, response = np.zeros(2), {}
    for k in range(1, max(design.coincidence) + 1):
        x = gains.F @ x + gains.G  # v = 1 from rest
        response[k] = x[0]
    expected = 0.35 * np.mean([response[h] ** 2 for h in design.coincidence])
    assert naive_lambda_raw(0.35, gains) == pytest.approx(expected, rel=1e-12)


def test_an_observation_layout_must_have_every_block_a_law_reads() -> None:
    """ObservationLayout refuses slices without q, qd, q_ref, qd_ref, qdd_ref, preview or time, naming the missing."""
    env = gym.make("PumaTrackingOuterLoop-v0")
    layout = ObservationLayout.from_env(env)
    env.close()
    slices = dict(layout.slices)
    del slices["qd_ref"]
    with pytest.raises(ValueError, match="qd_ref"):
        ObservationLayout(slices, layout.preview_steps, layout.control_dt)


def test_design_options_are_the_registry_entrys_and_change_only_their_fields() -> None:
    """pfc with a changed smoothing acts as pfc_policy with that design; undeclared options are refused by name."""
    from controllers.pfc import PAPER_SMOOTHING
    from controllers.registry import CONTROLLERS, PFC_DESIGN_OPTIONS

    assert CONTROLLERS["pfc"].design_options == PFC_DESIGN_OPTIONS
    env = gym.make("PumaTrackingOuterLoop-v0")
    obs, _ = env.reset(seed=0)
    layout = ObservationLayout.from_env(env)
    smoothing = PAPER_SMOOTHING + 0.3
    changed = make_policy("pfc", env, options={"smoothing": smoothing})
    direct = pfc_policy(layout, "outer_loop", design=PFCDesign(ts=layout.control_dt, smoothing=smoothing))
    paper = make_policy("pfc", env)
    trajectories: list[list[np.ndarray]] = [[], [], []]
    for _ in range(50):  # the changed policy drives; all three see its observations
        actions = [policy.predict(obs, deterministic=True)[0] for policy in (changed, direct, paper)]
        for trajectory, action in zip(trajectories, actions, strict=True):
            trajectory.append(action)
        obs, *_ = env.step(actions[0])
    np.testing.assert_array_equal(trajectories[0], trajectories[1])
    assert not np.array_equal(trajectories[0], trajectories[2])
    with pytest.raises(ValueError, match=r"unknown pfc design options \['coincidence'\]; allowed"):
        make_policy("pfc", env, options={"coincidence": 3})
    with pytest.raises(ValueError, match=r"'ctc' has no design options .*laws with some: \['pfc'\]"):
        make_policy("ctc", env, options={"smoothing": 0.5})
    env.close()


def test_the_paper_laws_are_the_registered_paper_ctc_and_pfc() -> None:
    """PAPER_LAWS, which the paper's reproduction and perf's episode timings read, is the paper's eq. 18 and its PFC."""
    from controllers.registry import CONTROLLERS, PAPER_LAWS

    assert PAPER_LAWS == ("ctc-paper", "pfc")
    assert all(CONTROLLERS[name].description.startswith("the paper's") for name in PAPER_LAWS)

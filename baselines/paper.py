"""The paper reproduction: CTC and PFC on the paper's three tests, ideal and torque-limited.

Writes, into the output directory:
    paper.csv                per-joint metrics of every episode (rows appear as episodes finish)
    paper.md                 the tables below, in Markdown
    fig5_6_tracking_error.png, fig7_8_torque.png, fig9_10_output_disturbance.png,
    model_error.png, torque_limited_disturbance.png, pfc_smoothing.png, robustness.png
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np

import puma_envs
from baselines.evaluate import EpisodeRecord, evaluate
from baselines.metrics import episode_metrics
from baselines.report import (
    CsvLog,
    markdown_table,
    per_joint_table,
    plot_joints,
    plot_robustness,
    plot_sensitivity,
    summary_table,
)
from controllers.ctc import ComputedTorqueGains
from controllers.observation import ObservationLayout
from controllers.pfc import PAPER_SMOOTHING, PFCDesign, design_pfc
from controllers.policy import ControllerPolicy, make_policy, pfc_policy
from puma_envs.constants import PAPER_OUTPUT_STEP_TIME

PAPER_SCENARIOS = ("paper-tracking", "paper-output-disturbance", "paper-model-error")
CONTROLLERS = ("ctc-paper", "ctc", "pfc", "pfc-robust")
IDEAL_ACCEL_LIMIT = 1e7
"""Outer-loop bound (rad/s^2) of the ideal setting: far above anything the laws ask for."""

SETTINGS: dict[str, dict[str, object]] = {
    # The paper's simulation: no actuator saturation and no clipping of the outer loop.
    "ideal": {"torque_limits": None, "accel_limits": IDEAL_ACCEL_LIMIT},
    "peak-torques": {},  # the env default: PUMA peak torques
}
SMOOTHING_SWEEP = (0.0, 0.1, 0.35, 1.0, 3.0, 10.0)
ENV_ID = "PumaTrackingOuterLoop-v0"


def _named(name: str) -> Callable[[gym.Env], ControllerPolicy]:
    return lambda env: make_policy(name, env)


def _pfc_with(smoothing: float, window: int = 20, degree: int = 2) -> Callable[[gym.Env], ControllerPolicy]:
    def build(env: gym.Env) -> ControllerPolicy:
        layout = ObservationLayout.from_env(env)
        design = PFCDesign(ts=layout.control_dt, smoothing=smoothing, error_window=window, error_degree=degree)
        return pfc_policy(layout, getattr(env.unwrapped, "action_mode", "outer_loop"), design=design)

    return build


def ctc_prediction_table(record: EpisodeRecord) -> str:
    """CTC-paper on the exact model: measured peak error vs eq. 18's quasi-static (Kv qd_ref + qdd_ref) / Kp."""
    gains = ComputedTorqueGains.paper()
    scenario = puma_envs.SCENARIOS[record.scenario]
    reference = scenario.reference.draw(np.random.default_rng(record.seed), scenario.duration)
    _, qd_ref, qdd_ref = reference.sample(record.time)
    predicted = (np.asarray(gains.kv) * qd_ref + qdd_ref) / np.asarray(gains.kp)
    measured = -record.error  # eq. 18's error is q_ref - q
    rows = [
        [
            j + 1,
            float(np.max(np.abs(predicted[:, j]))),
            float(np.max(np.abs(measured[:, j]))),
            float(np.max(np.abs(measured[:, j] - predicted[:, j]))),
        ]
        for j in range(6)
    ]
    return markdown_table(
        ["joint", "predicted peak (rad)", "measured peak (rad)", "max abs(measured − predicted) (rad)"], rows
    )


def ringing_table(record: EpisodeRecord, onset: float) -> str:
    """CTC-paper after the output step: measured ringing frequency and damping vs sqrt(Kp), Kv / (2 sqrt(Kp))."""
    gains = ComputedTorqueGains.paper()
    rows = []
    after = record.time >= onset + 1e-9
    t = record.time[after]
    for j in range(6):
        e = record.error[after, j] - np.median(record.error[after, j][-200:])
        peaks = [k for k in range(1, len(e) - 1) if abs(e[k]) >= abs(e[k - 1]) and abs(e[k]) > abs(e[k + 1])]
        peaks = [k for k in peaks if abs(e[k]) > 1e-3][:12]
        if len(peaks) < 4:
            rows.append([j + 1, float("nan"), float("nan"), float("nan"), float("nan")])
            continue
        half_period = float(np.mean(np.diff(t[peaks])))
        decrement = float(np.mean(np.log(np.abs(e[peaks[:-1]]) / np.abs(e[peaks[1:]]))))  # per half period
        zeta = decrement / np.sqrt(np.pi**2 + decrement**2)
        wn, zeta_gain = gains.natural_frequency()[j], gains.damping_ratio()[j]
        f_implied = wn * np.sqrt(1 - zeta_gain**2) / (2 * np.pi)
        rows.append([j + 1, 1.0 / (2 * half_period), f_implied, zeta, zeta_gain])
    return markdown_table(["joint", "measured f (Hz)", "implied f (Hz)", "measured ζ", "implied ζ"], rows)


def compute_time_table() -> str:
    """predict() time per step of each controller over a live, saturating episode, in both action modes.

    The episode is ``paper-output-disturbance`` with the PUMA peak torques, so the
    anti-windup path of ``pfc-robust`` (and every law's reset at t = 0) is included.
    """
    rows = []
    for env_id, mode in (("PumaTrackingOuterLoop-v0", "outer_loop"), ("PumaTracking-v0", "torque")):
        for name in CONTROLLERS:
            env = gym.make(env_id, scenario="paper-output-disturbance")
            policy = make_policy(name, env)
            obs, _ = env.reset(seed=0)
            times, probe = [], obs
            while True:
                tic = time.perf_counter()
                action, _ = policy.predict(obs)
                times.append(time.perf_counter() - tic)
                obs, _, terminated, truncated, _ = env.step(action)
                if len(times) == 250:
                    probe = obs  # mid-move, before the disturbance (the paper's PFC may diverge after it)
                if terminated or truncated:
                    break
            env.close()
            # The same call in a tight loop: the cost without the env evicting caches.
            n = 20_000
            tic = time.perf_counter()
            for _ in range(n):
                policy.predict(probe)
            hot = (time.perf_counter() - tic) / n * 1e6
            t = np.array(times) * 1e6
            rows.append([name, mode, len(t), float(np.mean(t)), float(np.percentile(t, 99)), hot])
    header = ["controller", "action mode", "live steps", "live mean µs", "live 99th pct µs", "tight-loop mean µs"]
    return markdown_table(header, rows)


def realistic_arm_study(log: CsvLog) -> str:
    """Every controller, designed on the paper's model, driving the realistic arm (gear-reflected inertia, friction)."""
    records = []
    for name in CONTROLLERS:
        record = evaluate(_named(name), [("realistic-arm", 0)], ENV_ID, SETTINGS["peak-torques"], name)[0]
        log.add_record("realistic-arm", record)
        records.append(record)
    return summary_table(records)


def _track_and_reject(
    make: Callable[[gym.Env], ControllerPolicy], label: str, setting: str, log: CsvLog
) -> tuple[EpisodeRecord, EpisodeRecord]:
    """One policy on ``paper-tracking`` and ``paper-output-disturbance`` (ideal arm), logged as they finish."""
    pairs = [("paper-tracking", 0), ("paper-output-disturbance", 0)]
    tracking, step = evaluate(make, pairs, ENV_ID, SETTINGS["ideal"], label, lambda r: log.add_record(setting, r))
    return tracking, step


def smoothing_study(out: Path, log: CsvLog) -> str:
    """Sweep the PFC smoothing weight: design poles, tracking error and disturbance recovery."""
    rows, track, recover, torque = [], [], [], []
    for lam in SMOOTHING_SWEEP:
        gains = design_pfc(PFCDesign(smoothing=lam))
        radius = float(np.max(np.abs(gains.closed_loop_poles())))
        label = f"pfc λ={lam:g}"
        tr, od = _track_and_reject(_pfc_with(lam), label, "pfc-smoothing", log)
        m_tr, m_od = episode_metrics(tr), episode_metrics(od)
        rec = float(np.max(m_od["recovery_time"]) * 1e3)
        peak = float(np.max(m_od["peak_torque"]))
        rows.append([lam, gains.k_u, gains.lambda_raw, radius, m_tr["overall_max_error"], rec, peak])
        track.append(m_tr["overall_max_error"])
        recover.append(rec)
        torque.append(peak)
    plot_sensitivity(
        list(SMOOTHING_SWEEP),
        {
            "tracking: peak error (rad)": track,
            "output step: recovery (ms)": recover,
            "output step: peak τ (N m)": torque,
        },
        out / "pfc_smoothing.png",
        "smoothing λ (normalized)",
    )
    header = ["λ", "k_u = λ/(1+λ)", "λ_raw (SI)", "design pole radius", "tracking peak err (rad)"]
    return markdown_table([*header, "recovery (ms)", "peak τ after step (N m)"], rows)


def error_window_study(log: CsvLog) -> str:
    """PFC error extrapolation: window and degree, on tracking and on the output step."""
    rows = []
    for window, degree in ((3, 2), (20, 2), (20, 0)):
        for lam in (0.0, PAPER_SMOOTHING):
            label = f"pfc W={window} deg={degree} λ={lam:g}"
            tr, od = _track_and_reject(_pfc_with(lam, window, degree), label, "pfc-error-fit", log)
            m_tr, m_od = episode_metrics(tr), episode_metrics(od)
            diverged = ", ".join(r.scenario for r in (tr, od) if r.terminated) or "no"
            recovery = float(np.max(m_od["recovery_time"]) * 1e3)
            rows.append([window, degree, lam, m_tr["overall_max_error"], recovery, diverged])
    header = ["window", "degree", "λ", "tracking peak err (rad)", "output-step recovery (ms)", "diverged"]
    return markdown_table(header, rows)


def robustness_study(out: Path, log: CsvLog, n_seeds: int) -> str:
    """Every controller on the held-out robustness suite, PUMA peak torques."""
    pairs = list(puma_envs.evaluation_suite("robustness"))[:n_seeds]
    rms, rows = {}, []
    for name in CONTROLLERS:
        records = evaluate(
            _named(name), pairs, ENV_ID, SETTINGS["peak-torques"], name, lambda r: log.add_record("robustness", r)
        )
        metrics = [episode_metrics(r) for r in records]
        failures = [r for r in records if r.terminated]
        overall = np.array([m["overall_rms_error"] for m in metrics])
        worst_joint = np.array([int(np.argmax(m["rms_error"])) + 1 for m in metrics])
        rms[name] = overall
        rows.append(
            [
                name,
                len(records),
                int(sum(m["diverged"] for m in metrics)),
                float(np.median(overall)),
                float(np.max(overall)),
                float(np.max([m["overall_max_error"] for m in metrics])),
                int(np.bincount(worst_joint, minlength=7).argmax()),
                _failure_summary(failures),
            ]
        )
    plot_robustness(
        rms, out / "robustness.png", f"robustness suite ({len(pairs)} seeds, peak torques)", "RMS error (rad)"
    )
    header = [
        "controller",
        "episodes",
        "diverged",
        "median RMS err (rad)",
        "worst RMS err (rad)",
        "worst peak err (rad)",
    ]
    return markdown_table([*header, "most often worst joint", "how it fails"], rows)


def _failure_summary(failures: list[EpisodeRecord]) -> str:
    """The commonest termination reason and when divergences happen (read from the records)."""
    if not failures:
        return "–"
    reasons = [r.termination_reason for r in failures]
    common = max(set(reasons), key=reasons.count)
    ends = np.array([r.time[-1] for r in failures])
    return f"{reasons.count(common)}× {common}; at {np.min(ends):.2f}–{np.max(ends):.2f} s"


def run(out: Path, robustness_seeds: int = 20, progress: Callable[[str], None] = print) -> Path:
    """Run the whole reproduction and write its files; returns the Markdown report's path."""
    out.mkdir(parents=True, exist_ok=True)
    log = CsvLog(out / "paper.csv")
    records: dict[tuple[str, str, str], EpisodeRecord] = {}
    for setting, kwargs in SETTINGS.items():
        for scenario in PAPER_SCENARIOS:
            for name in CONTROLLERS:
                record = evaluate(_named(name), [(scenario, 0)], ENV_ID, kwargs, name)[0]
                log.add_record(setting, record)
                records[(setting, scenario, name)] = record
                m = episode_metrics(record)
                progress(f"[{setting}] {scenario:25s} {name:9s} peak err {m['overall_max_error']:.3e} rad")

    def pick(setting: str, scenario: str, names: tuple[str, ...] = ("ctc-paper", "pfc")) -> list[EpisodeRecord]:
        return [records[(setting, scenario, n)] for n in names]

    plot_joints(
        pick("ideal", "paper-tracking"),
        "error",
        out / "fig5_6_tracking_error.png",
        "Tracking error, exact model, no saturation (paper Figs. 5 and 6)",
        "q_ref − y (rad)",
        sign=-1.0,
    )
    plot_joints(
        pick("ideal", "paper-tracking"),
        "torque",
        out / "fig7_8_torque.png",
        "Joint torque incl. gravity, exact model (paper Figs. 7 and 8)",
        "τ (N m)",
    )
    plot_joints(
        pick("ideal", "paper-output-disturbance"),
        "error",
        out / "fig9_10_output_disturbance.png",
        "+0.2 rad output step at 300 ms, no saturation (paper Figs. 9 and 10)",
        "y − q_ref (rad)",
    )
    plot_joints(
        pick("ideal", "paper-model-error", CONTROLLERS),
        "error",
        out / "model_error.png",
        "Model error: plant links ×1.2 and a 1 kg payload, no saturation",
        "y − q_ref (rad)",
    )
    plot_joints(
        pick("peak-torques", "paper-output-disturbance"),
        "error",
        out / "torque_limited_disturbance.png",
        "+0.2 rad output step with PUMA peak torques",
        "y − q_ref (rad)",
    )
    progress("figures written")

    sections = ["# Paper reproduction (generated by `puma-bench paper`)\n"]
    for setting in SETTINGS:
        chosen = [records[(setting, s, n)] for s in PAPER_SCENARIOS for n in CONTROLLERS]
        sections += [f"## Summary, {setting}\n", summary_table(chosen)]
    sections += [
        "## CTC-paper vs the closed form of eq. 18 (exact model)\n",
        ctc_prediction_table(records[("ideal", "paper-tracking", "ctc-paper")]),
    ]
    onset = float(PAPER_OUTPUT_STEP_TIME)
    sections += [
        "## CTC-paper ringing after the output step\n",
        ringing_table(records[("ideal", "paper-output-disturbance", "ctc-paper")], onset),
    ]
    progress("running the PFC smoothing and error-fit studies")
    progress("running the realistic-arm comparison")
    sections += ["## Paper model vs realistic arm (peak torques)\n", realistic_arm_study(log)]
    sections += ["## PFC smoothing sensitivity (ideal arm)\n", smoothing_study(out, log)]
    sections += ["## PFC error extrapolation (ideal arm)\n", error_window_study(log)]
    progress(f"running the robustness suite ({robustness_seeds} seeds x {len(CONTROLLERS)} controllers)")
    sections += ["## Robustness suite (peak torques)\n", robustness_study(out, log, robustness_seeds)]
    sections += ["## Compute time per control step\n", compute_time_table()]
    for setting in SETTINGS:
        chosen = [records[(setting, s, n)] for s in PAPER_SCENARIOS for n in CONTROLLERS]
        sections += [f"## Per joint, {setting}\n", per_joint_table(chosen)]
    hashes = {s: puma_envs.SCENARIOS[s].hash for s in (*PAPER_SCENARIOS, "robustness")}
    sections += ["## Scenarios\n", "```json\n" + json.dumps(hashes, indent=2) + "\n```\n"]
    report = out / "paper.md"
    report.write_text("\n".join(sections))
    progress(f"wrote {report}")
    return report

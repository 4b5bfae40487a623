"""The paper reproduction: CTC and PFC on the paper's three tests, ideal and torque-limited.

Three phases: :func:`paper_jobs` lists every episode as a :class:`~baselines.jobs.Job`
(data), :func:`run_paper_jobs` runs them on an executor (serial, worker
processes or Ray, the same records on each), and :func:`write_report` builds
every table and figure from the records alone.

Writes, into the output directory:
    paper.csv                per-joint metrics of every episode (rows appear as episodes finish)
    paper.md                 the tables below, in Markdown
    fig5_6_tracking_error.png, fig7_8_torque.png, fig9_10_output_disturbance.png,
    model_error.png, torque_limited_disturbance.png, pfc_smoothing.png, robustness.png
"""

from __future__ import annotations

import json
from collections.abc import Callable, Hashable, Mapping
from pathlib import Path

import numpy as np

import puma_envs
from baselines.evaluate import EpisodeRecord
from baselines.executors import execute
from baselines.jobs import Job, PolicySpec, make_job, run_job_record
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
from baselines.stats import DIVERGED_SCORE
from controllers.ctc import ComputedTorqueGains
from controllers.pfc import PAPER_SMOOTHING, PFCDesign, design_pfc
from controllers.registry import CONTROLLER_NAMES, PAPER_LAWS
from puma_envs.constants import PAPER_OUTPUT_STEP_TIME

PAPER_SCENARIOS = ("paper-tracking", "paper-output-disturbance", "paper-model-error")
CONTROLLERS = CONTROLLER_NAMES
IDEAL_ACCEL_LIMIT = 1e7
"""Outer-loop bound (rad/s^2) of the ideal setting: far above anything the laws ask for."""

SETTINGS: dict[str, dict[str, object]] = {
    # The paper's simulation: no actuator saturation and no clipping of the outer loop.
    "ideal": {"torque_limits": None, "accel_limits": IDEAL_ACCEL_LIMIT},
    "peak-torques": {},  # the env default: PUMA peak torques
}
SMOOTHING_SWEEP = (0.0, 0.1, 0.35, 1.0, 3.0, 10.0)
ERROR_FITS = ((3, 2), (20, 2), (20, 0))
"""(window, degree) of the PFC error-extrapolation study, each at smoothing 0 and the paper's."""
TRACK_AND_REJECT = ("paper-tracking", "paper-output-disturbance")
"""The two episodes of every PFC design study (ideal arm)."""
ENV_ID = puma_envs.DEFAULT_ENV_ID
# The outer loop first, as the compute table lists the modes.
COMPUTE_ENV_IDS = {mode: puma_envs.ENV_ID_OF_MODE[mode] for mode in ("outer_loop", "torque")}

JobName = tuple[Hashable, ...]
"""A job's place in the reproduction, e.g. ``("main", "ideal", "paper-tracking", "pfc")``."""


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


def compute_time_table(records: Mapping[JobName, EpisodeRecord]) -> str:
    """predict() time per policy step of each controller, measured live in its episode, in both action modes.

    The episode is ``paper-output-disturbance`` with the PUMA peak torques, so the
    anti-windup path of ``pfc-robust`` (and every law's reset at t = 0) is included.
    """
    rows = []
    for mode in COMPUTE_ENV_IDS:
        for name in CONTROLLERS:
            record = records[("compute", mode, name)]
            rows.append([name, mode, len(record.reward), record.step_time_median * 1e6, record.step_time * 1e6])
    return markdown_table(["controller", "action mode", "live steps", "live median µs", "live mean µs"], rows)


def realistic_arm_study(records: Mapping[JobName, EpisodeRecord]) -> str:
    """Every controller, designed on the paper's model, driving the realistic arm (gear-reflected inertia, friction)."""
    return summary_table([records[("realistic", name)] for name in CONTROLLERS])


def smoothing_study(records: Mapping[JobName, EpisodeRecord], out: Path) -> str:
    """Sweep the PFC smoothing weight: design poles, tracking error and disturbance recovery."""
    rows, track, recover, torque = [], [], [], []
    for lam in SMOOTHING_SWEEP:
        gains = design_pfc(PFCDesign(smoothing=lam))
        radius = float(np.max(np.abs(gains.closed_loop_poles())))
        tr, od = (records[("smoothing", lam, scenario)] for scenario in TRACK_AND_REJECT)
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


def error_window_study(records: Mapping[JobName, EpisodeRecord]) -> str:
    """PFC error extrapolation: window and degree, on tracking and on the output step."""
    rows = []
    for window, degree in ERROR_FITS:
        for lam in (0.0, PAPER_SMOOTHING):
            tr, od = (records[("error-fit", window, degree, lam, scenario)] for scenario in TRACK_AND_REJECT)
            m_tr, m_od = episode_metrics(tr), episode_metrics(od)
            diverged = ", ".join(r.scenario for r in (tr, od) if r.terminated) or "no"
            recovery = float(np.max(m_od["recovery_time"]) * 1e3)
            rows.append([window, degree, lam, m_tr["overall_max_error"], recovery, diverged])
    header = ["window", "degree", "λ", "tracking peak err (rad)", "output-step recovery (ms)", "diverged"]
    return markdown_table(header, rows)


def robustness_study(records: Mapping[JobName, EpisodeRecord], out: Path) -> str:
    """Every controller on the held-out robustness suite, PUMA peak torques."""
    rms, rows = {}, []
    n_seeds = 0
    for name in CONTROLLERS:
        chosen = [r for key, r in records.items() if key[:2] == ("robustness", name)]
        n_seeds = len(chosen)
        metrics = [episode_metrics(r) for r in chosen]
        failures = [r for r in chosen if r.terminated]
        # A diverged episode's RMS error covers only the periods before it: it scores pi rad, as in compare.
        overall = np.array([DIVERGED_SCORE if m["diverged"] else m["overall_rms_error"] for m in metrics])
        worst_joint = np.array([int(np.argmax(m["rms_error"])) + 1 for m in metrics])
        rms[name] = overall
        rows.append(
            [
                name,
                len(chosen),
                int(sum(m["diverged"] for m in metrics)),
                float(np.median(overall)),
                float(np.max(overall)),
                float(np.max([DIVERGED_SCORE if m["diverged"] else m["overall_max_error"] for m in metrics])),
                int(np.bincount(worst_joint, minlength=7).argmax()),
                _failure_summary(failures),
            ]
        )
    ylabel = "RMS error (rad; a diverged episode pi)"
    plot_robustness(rms, out / "robustness.png", f"robustness suite ({n_seeds} seeds, peak torques)", ylabel)
    header = [
        "controller",
        "episodes",
        "diverged",
        "median RMS err (rad; diverged = pi)",
        "worst RMS err (rad; diverged = pi)",
        "worst peak err (rad; diverged = pi)",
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


# -- phase 1: the jobs -------------------------------------------------------------------
def paper_jobs(robustness_seeds: int = 20) -> dict[JobName, Job]:
    """Every episode of the reproduction, named by its place in the report.

    Raises:
        ValueError: If ``robustness_seeds`` is not in 1..20 (the suite's size).
    """
    suite = puma_envs.evaluation_suite("robustness")
    if isinstance(robustness_seeds, bool) or not 1 <= robustness_seeds <= len(suite):
        raise ValueError(f"robustness_seeds must be in [1, {len(suite)}], got {robustness_seeds!r}")
    jobs: dict[JobName, Job] = {}
    for setting, kwargs in SETTINGS.items():
        for scenario in PAPER_SCENARIOS:
            for name in CONTROLLERS:
                jobs[("main", setting, scenario, name)] = make_job(
                    PolicySpec.classical(name), scenario, 0, ENV_ID, kwargs
                )
    for name in CONTROLLERS:
        jobs[("realistic", name)] = make_job(
            PolicySpec.classical(name), "realistic-arm", 0, ENV_ID, SETTINGS["peak-torques"]
        )
    for lam in SMOOTHING_SWEEP:
        spec = PolicySpec.classical("pfc", {"smoothing": lam}, f"pfc λ={lam:g}")
        for scenario in TRACK_AND_REJECT:
            jobs[("smoothing", lam, scenario)] = make_job(spec, scenario, 0, ENV_ID, SETTINGS["ideal"])
    for window, degree in ERROR_FITS:
        for lam in (0.0, PAPER_SMOOTHING):
            options = {"smoothing": lam, "error_window": window, "error_degree": degree}
            spec = PolicySpec.classical("pfc", options, f"pfc W={window} deg={degree} λ={lam:g}")
            for scenario in TRACK_AND_REJECT:
                jobs[("error-fit", window, degree, lam, scenario)] = make_job(
                    spec, scenario, 0, ENV_ID, SETTINGS["ideal"]
                )
    for name in CONTROLLERS:
        for scenario, seed in suite[:robustness_seeds]:
            jobs[("robustness", name, seed)] = make_job(
                PolicySpec.classical(name), scenario, seed, ENV_ID, SETTINGS["peak-torques"]
            )
    for mode, env_id in COMPUTE_ENV_IDS.items():
        for name in CONTROLLERS:
            jobs[("compute", mode, name)] = make_job(PolicySpec.classical(name), "paper-output-disturbance", 0, env_id)
    return jobs


# -- phase 2: run them ------------------------------------------------------------------------
def run_paper_jobs(
    jobs: Mapping[JobName, Job],
    executor: str = "serial",
    workers: int = 1,
    progress: Callable[[str], None] = print,
) -> dict[JobName, EpisodeRecord]:
    """Run every distinct job once on the executor; the full record of each, by name."""
    unique = list({job.key: job for job in jobs.values()}.values())
    done: dict[str, EpisodeRecord] = {}
    for count, (job, record) in enumerate(execute(run_job_record, unique, executor, workers), start=1):
        done[job.key] = record
        peak = episode_metrics(record)["overall_max_error"]
        progress(f"[{count}/{len(unique)}] {job.scenario:25s} {record.policy:22s} peak err {peak:.3e} rad")
    return {name: done[job.key] for name, job in jobs.items()}


# -- phase 3: the report, from the records alone -------------------------------------------------
CSV_SETTINGS = {"realistic": "realistic-arm", "smoothing": "pfc-smoothing", "error-fit": "pfc-error-fit"}
"""paper.csv's ``setting`` column for each study (the main runs use their setting's name)."""


def write_csv(records: Mapping[JobName, EpisodeRecord], path: Path) -> None:
    """paper.csv: per-joint metrics of every episode, one row per joint, in the jobs' order."""
    log = CsvLog(path)
    for name, record in records.items():
        study = str(name[0])
        if study == "compute":
            continue  # the compute-time runs repeat main ones; they are not results
        setting = str(name[1]) if study == "main" else CSV_SETTINGS.get(study, study)
        log.add_record(setting, record)


def write_figures(records: Mapping[JobName, EpisodeRecord], out: Path) -> None:
    """The paper's figures and the extra ones, from the main records."""

    def pick(setting: str, scenario: str, names: tuple[str, ...] = PAPER_LAWS) -> list[EpisodeRecord]:
        return [records[("main", setting, scenario, n)] for n in names]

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


def report_markdown(records: Mapping[JobName, EpisodeRecord], out: Path) -> str:
    """paper.md's text (the studies that plot write their figures into ``out``)."""

    def main(setting: str) -> list[EpisodeRecord]:
        return [records[("main", setting, s, n)] for s in PAPER_SCENARIOS for n in CONTROLLERS]

    sections = ["# Paper reproduction (generated by `puma-bench paper`)\n"]
    for setting in SETTINGS:
        sections += [f"## Summary, {setting}\n", summary_table(main(setting))]
    sections += [
        "## CTC-paper vs the closed form of eq. 18 (exact model)\n",
        ctc_prediction_table(records[("main", "ideal", "paper-tracking", "ctc-paper")]),
        "## CTC-paper ringing after the output step\n",
        ringing_table(
            records[("main", "ideal", "paper-output-disturbance", "ctc-paper")], float(PAPER_OUTPUT_STEP_TIME)
        ),
        "## Paper model vs realistic arm (peak torques)\n",
        realistic_arm_study(records),
        "## PFC smoothing sensitivity (ideal arm)\n",
        smoothing_study(records, out),
        "## PFC error extrapolation (ideal arm)\n",
        error_window_study(records),
        "## Robustness suite (peak torques)\n",
        robustness_study(records, out),
        "## Compute time per control step\n",
        compute_time_table(records),
    ]
    for setting in SETTINGS:
        sections += [f"## Per joint, {setting}\n", per_joint_table(main(setting))]
    hashes = {s: puma_envs.SCENARIOS[s].hash for s in (*PAPER_SCENARIOS, "robustness")}
    sections += ["## Scenarios\n", "```json\n" + json.dumps(hashes, indent=2) + "\n```\n"]
    return "\n".join(sections)


def write_report(records: Mapping[JobName, EpisodeRecord], out: Path) -> Path:
    """Write paper.csv, every figure and paper.md from the records; returns paper.md's path."""
    out.mkdir(parents=True, exist_ok=True)
    write_csv(records, out / "paper.csv")
    write_figures(records, out)
    report = out / "paper.md"
    report.write_text(report_markdown(records, out))
    return report


def run(
    out: Path,
    robustness_seeds: int = 20,
    progress: Callable[[str], None] = print,
    executor: str = "serial",
    workers: int = 1,
) -> Path:
    """The whole reproduction: list the jobs, run them, write the report; returns paper.md's path."""
    jobs = paper_jobs(robustness_seeds)
    records = run_paper_jobs(jobs, executor, workers, progress)
    report = write_report(records, out)
    progress(f"wrote {report}")
    return report

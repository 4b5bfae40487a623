"""``puma-bench gains``: the observer-gain / tracking-gain trade-off of ``dob-ctc``, on training seeds.

The gains of ``dob-ctc`` are chosen here, on the ``robustness`` scenario's
*training* seeds (below 1000) and on ``paper-tracking``; the held-out suites
(``robustness``'s seeds 1000-1019) never enter the choice. The grid scales the
tracking bandwidth omega (all joints together) and the observer margin kappa
(K_O dt rho <= kappa, :func:`~controllers.observer.default_observer_gain`).

Writes ``gains.json`` (every cell's records) and ``gains.md`` (tables) into the
output directory.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from baselines.evaluate import run_episode
from baselines.jobs import execute
from baselines.report import markdown_table
from controllers.ctc import loop_inertia
from controllers.observer import DOB_OMEGA, OBSERVER_MARGIN, ObserverGains, default_observer_gain
from controllers.registry import dob_ctc_policy

OMEGA_SCALES = (0.5, 0.75, 1.0, 1.33, 1.67, 2.0)
"""Multiples of :data:`~controllers.observer.DOB_OMEGA` on the grid."""

MARGINS = (0.25, 0.5, 0.75, 1.0, 1.25, 1.5)
"""Observer margins kappa on the grid (the default is :data:`~controllers.observer.OBSERVER_MARGIN`)."""

TRAINING_SEEDS = tuple(range(10))
"""``robustness`` seeds the sweep runs: training seeds, disjoint from the evaluation suite's."""

ENV_ID = "PumaTrackingOuterLoop-v0"


def _gains(env: gym.Env, omega_scale: float, margin: float) -> ObserverGains:
    base: Any = env.unwrapped
    nominal = base.nominal_model.arm
    extra = loop_inertia(nominal)
    gain = np.asarray(default_observer_gain(nominal, base.control_dt, extra, margin=margin))
    return ObserverGains(omega=tuple((np.asarray(DOB_OMEGA) * omega_scale).tolist()), observer=tuple(gain.tolist()))


def run_cell(cell: tuple[float, float, str, int]) -> dict[str, Any]:
    """One episode of dob-ctc at (omega scale, margin) on (scenario, seed): its errors."""
    omega_scale, margin, scenario, seed = cell
    probe = gym.make(ENV_ID, scenario=scenario)
    policy = dob_ctc_policy(probe, _gains(probe, omega_scale, margin), name=f"dob-ctc w{omega_scale} k{margin}")
    probe.close()
    record = run_episode(policy, scenario, seed, ENV_ID)
    error = np.nan_to_num(record.error, nan=np.pi)
    return {
        "omega_scale": omega_scale,
        "margin": margin,
        "scenario": scenario,
        "seed": seed,
        "diverged": record.terminated,
        "rms": float(np.sqrt(np.mean(error**2))),
        "peak": float(np.abs(error).max()),
        "rms_joint": np.sqrt(np.mean(error**2, axis=0)).tolist(),
    }


def _cells(omega_scales: Sequence[float], margins: Sequence[float], seeds: Sequence[int]) -> list[tuple]:
    pairs = [("paper-tracking", 0)] + [("robustness", s) for s in seeds]
    return [(w, k, s, seed) for w in omega_scales for k in margins for s, seed in pairs]


def table(records: Sequence[dict[str, Any]], value: str) -> str:
    """One row per omega scale, one column per margin: the robustness median RMS (or the paper-tracking peak)."""
    omegas = sorted({r["omega_scale"] for r in records})
    margins = sorted({r["margin"] for r in records})
    rows = []
    for w in omegas:
        row: list[Any] = [f"{w:g} x omega"]
        for k in margins:
            cell = [r for r in records if r["omega_scale"] == w and r["margin"] == k]
            if value == "robustness":
                rob = [r for r in cell if r["scenario"] == "robustness"]
                diverged = sum(r["diverged"] for r in rob)
                row.append(f"{diverged} diverged" if diverged else float(np.median([r["rms"] for r in rob])))
            else:
                pt = [r for r in cell if r["scenario"] == "paper-tracking"]
                row.append("diverged" if pt[0]["diverged"] else pt[0]["peak"])
        rows.append(row)
    return markdown_table(["omega \\ kappa", *[f"{k:g}" for k in margins]], rows)


def run(
    out: Path,
    omega_scales: Sequence[float] = OMEGA_SCALES,
    margins: Sequence[float] = MARGINS,
    seeds: Sequence[int] = TRAINING_SEEDS,
    executor: str = "process",
    workers: int = 2,
) -> str:
    """Run the grid and write gains.json and gains.md; return the Markdown."""
    out.mkdir(parents=True, exist_ok=True)
    cells = _cells(omega_scales, margins, seeds)
    records = [record for _, record in execute(run_cell, cells, executor, workers)]  # type: ignore[arg-type]
    records.sort(key=lambda r: (r["omega_scale"], r["margin"], r["scenario"], r["seed"]))
    (out / "gains.json").write_text(json.dumps(records, indent=1) + "\n")
    text = "\n".join(
        [
            "# dob-ctc: tracking bandwidth against observer margin",
            "",
            f"`robustness` on training seeds {seeds[0]}-{seeds[-1]} (not the evaluation suite's), PUMA peak torques."
            f" omega = scale x {list(DOB_OMEGA)} rad/s; K_O = min(0.5, kappa / rho) / dt per joint."
            f" The default is 1 x omega, kappa = {OBSERVER_MARGIN:g}.",
            "",
            "## Median RMS error (rad) on robustness (training seeds)",
            "",
            table(records, "robustness"),
            "",
            "## Peak error (rad) on paper-tracking (exact model)",
            "",
            table(records, "paper"),
            "",
        ]
    )
    (out / "gains.md").write_text(text)
    return text

"""``puma-bench gains``: the observer-gain / tracking-gain trade-off of ``dob-ctc``, on training seeds.

The gains of ``dob-ctc`` are chosen here, on the ``robustness`` scenario's
*training* seeds (below 1000) and on ``paper-tracking``; the held-out suites
(``robustness``'s seeds 1000-1019) never enter the choice. The grid sets the
tracking bandwidth omega of joints 1-5 (joint 6, the lightest, gets twice it)
and the observer margin kappa (K_O dt rho <= kappa,
:func:`~controllers.observer.default_observer_gain`).

The choice (:func:`choose`) is a rule, not the grid's best cell: on the exact
model (``paper-tracking``) a cell is unstable when its peak error exceeds ten
times the smallest of its row, kappa*(omega) is the smallest unstable margin of
a row, and a cell is admissible when its margin is at most half of kappa* of its
own row and of the next faster row (a factor 2 in observer gain and a step in
bandwidth from instability). The admissible cell with the lowest robustness
median wins; the fastest row has no faster neighbour to check and is left out.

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
from baselines.executors import execute
from baselines.report import markdown_table
from controllers.ctc import loop_inertia
from controllers.observer import DOB_OMEGA, OBSERVER_MARGIN, ObserverGains, default_observer_gain
from controllers.registry import dob_ctc_policy
from puma_envs import DEFAULT_ENV_ID

OMEGAS = (30.0, 45.0, 60.0, 80.0, 100.0, 120.0)
"""Bandwidths (rad/s) of joints 1-5 on the grid; joint 6 gets twice each."""

MARGINS = (0.25, 0.5, 0.75, 1.0, 1.25, 1.5)
"""Observer margins kappa on the grid (the default is :data:`~controllers.observer.OBSERVER_MARGIN`)."""

TRAINING_SEEDS = tuple(range(10))
"""``robustness`` seeds the sweep runs: training seeds, disjoint from the evaluation suite's."""

ENV_ID = DEFAULT_ENV_ID


def _gains(env: gym.Env, omega: float, margin: float) -> ObserverGains:
    base: Any = env.unwrapped
    nominal = base.nominal_model.arm
    extra = loop_inertia(nominal)
    gain = np.asarray(default_observer_gain(nominal, base.control_dt, extra, margin=margin))
    return ObserverGains(omega=(omega,) * 5 + (2.0 * omega,), observer=tuple(gain.tolist()))


def run_cell(cell: tuple[float, float, str, int]) -> dict[str, Any]:
    """One episode of dob-ctc at (omega, margin) on (scenario, seed): its errors."""
    omega, margin, scenario, seed = cell
    probe = gym.make(ENV_ID, scenario=scenario)
    policy = dob_ctc_policy(probe, _gains(probe, omega, margin), name=f"dob-ctc w{omega} k{margin}")
    probe.close()
    record = run_episode(policy, scenario, seed, ENV_ID)
    error = np.nan_to_num(record.error, nan=np.pi)
    return {
        "omega": omega,
        "margin": margin,
        "scenario": scenario,
        "seed": seed,
        "diverged": record.terminated,
        "rms": float(np.sqrt(np.mean(error**2))),
        "peak": float(np.abs(error).max()),
        "rms_joint": np.sqrt(np.mean(error**2, axis=0)).tolist(),
    }


def _cells(omegas: Sequence[float], margins: Sequence[float], seeds: Sequence[int]) -> list[tuple]:
    pairs = [("paper-tracking", 0)] + [("robustness", s) for s in seeds]
    return [(w, k, s, seed) for w in omegas for k in margins for s, seed in pairs]


def table(records: Sequence[dict[str, Any]], value: str) -> str:
    """One row per omega scale, one column per margin: the robustness median RMS (or the paper-tracking peak)."""
    omegas = sorted({r["omega"] for r in records})
    margins = sorted({r["margin"] for r in records})
    rows = []
    for w in omegas:
        row: list[Any] = [f"{w:g}"]
        for k in margins:
            cell = [r for r in records if r["omega"] == w and r["margin"] == k]
            if value == "robustness":
                rob = [r for r in cell if r["scenario"] == "robustness"]
                diverged = sum(r["diverged"] for r in rob)
                row.append(f"{diverged} diverged" if diverged else float(np.median([r["rms"] for r in rob])))
            else:
                pt = [r for r in cell if r["scenario"] == "paper-tracking"]
                row.append("diverged" if pt[0]["diverged"] else pt[0]["peak"])
        rows.append(row)
    return markdown_table(["omega (rad/s) \\ kappa", *[f"{k:g}" for k in margins]], rows)


def _median_rms(records: Sequence[dict[str, Any]], omega: float, margin: float) -> float:
    rob = [r for r in records if r["omega"] == omega and r["margin"] == margin and r["scenario"] == "robustness"]
    return float("inf") if any(r["diverged"] for r in rob) else float(np.median([r["rms"] for r in rob]))


def choose(records: Sequence[dict[str, Any]]) -> tuple[float, float]:
    """The (omega, kappa) the rule in the module docstring picks from the grid's records."""
    omegas = sorted({r["omega"] for r in records})
    margins = sorted({r["margin"] for r in records})

    def unstable_from(omega: float) -> float:
        peaks = {
            r["margin"]: (np.inf if r["diverged"] else r["peak"])
            for r in records
            if r["omega"] == omega and r["scenario"] == "paper-tracking"
        }
        floor = min(peaks.values())
        bad = [k for k in margins if peaks[k] > 10.0 * floor]
        return min(bad) if bad else np.inf

    best, best_rms = None, np.inf
    for i, omega in enumerate(omegas[:-1]):
        limit = 0.5 * min(unstable_from(omega), unstable_from(omegas[i + 1]))
        for margin in margins:
            rms = _median_rms(records, omega, margin)
            if margin <= limit and rms < best_rms:
                best, best_rms = (omega, margin), rms
    if best is None:
        raise ValueError("no admissible cell: every margin on the grid is within 2x of instability")
    return best


def run(
    out: Path,
    omegas: Sequence[float] = OMEGAS,
    margins: Sequence[float] = MARGINS,
    seeds: Sequence[int] = TRAINING_SEEDS,
    executor: str = "process",
    workers: int = 2,
) -> str:
    """Run the grid and write gains.json and gains.md; return the Markdown."""
    out.mkdir(parents=True, exist_ok=True)
    cells = _cells(omegas, margins, seeds)
    records = [record for _, record in execute(run_cell, cells, executor, workers)]  # type: ignore[arg-type]
    records.sort(key=lambda r: (r["omega"], r["margin"], r["scenario"], r["seed"]))
    omega, margin = choose(records)
    (out / "gains.json").write_text(
        json.dumps({"chosen": {"omega": omega, "margin": margin}, "records": records}) + "\n"
    )
    text = "\n".join(
        [
            "# dob-ctc: tracking bandwidth against observer margin",
            "",
            f"`robustness` on training seeds {seeds[0]}-{seeds[-1]} (not the evaluation suite's), PUMA peak torques."
            " omega on joints 1-5, twice it on joint 6; K_O = min(0.5, kappa / rho) / dt per joint.",
            "",
            f"Chosen by the rule (module `baselines.bench.gains`): omega = {omega:g} rad/s, kappa = {margin:g}"
            f" (median RMS {_median_rms(records, omega, margin):.3g} rad). The package's defaults:"
            f" omega = {DOB_OMEGA[0]:g} rad/s, kappa = {OBSERVER_MARGIN:g}.",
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

"""Tables (CSV, Markdown) and figures (PNG) from episode records."""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from baselines.evaluate import EpisodeRecord
from baselines.metrics import JOINT_METRICS, episode_metrics

JOINT_COLUMNS = (
    "setting",
    "scenario",
    "seed",
    "controller",
    "joint",
    *JOINT_METRICS,
    "diverged",
    "termination_time",
    "termination_reason",
    "step_time_us",
)


class CsvLog:
    """A CSV file that gains one row per joint as each episode completes (an interrupted run keeps them)."""

    def __init__(self, path: Path, columns: Sequence[str] = JOINT_COLUMNS) -> None:
        self.path = path
        self.columns = tuple(columns)
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w", newline="") as f:
            csv.writer(f).writerow(self.columns)

    def add_record(self, setting: str, record: EpisodeRecord) -> None:
        """Append the per-joint metrics of one episode."""
        m = episode_metrics(record)
        end_time = float(record.time[-1]) if len(record.time) else float("nan")
        with self.path.open("a", newline="") as f:
            writer = csv.writer(f)
            for j in range(record.error.shape[1]):
                writer.writerow(
                    [setting, record.scenario, record.seed, record.policy, j + 1]
                    + [_fmt(m[k][j]) for k in JOINT_METRICS]
                    + [int(m["diverged"]), _fmt(end_time if m["diverged"] else float("nan")), record.termination_reason]
                    + [_fmt(m["step_time_us"])]
                )


def _fmt(x: float) -> str:
    if isinstance(x, (bool, np.bool_)):
        return str(int(x))
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return ""
    return f"{float(x):.6g}"


def markdown_table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """A GitHub Markdown table; floats in 3 significant digits, NaN as a dash."""

    def cell(x: Any) -> str:
        if isinstance(x, (float, np.floating)):
            return "–" if math.isnan(x) else f"{x:.3g}"
        return str(x)

    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(x) for x in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def per_joint_table(records: Sequence[EpisodeRecord]) -> str:
    """Per joint: RMS and peak error, RMS and peak torque, recovery time, for each record."""
    rows = []
    for r in records:
        m = episode_metrics(r)
        for j in range(r.error.shape[1]):
            rows.append(
                [
                    r.scenario,
                    r.policy,
                    j + 1,
                    m["rms_error"][j],
                    m["max_error"][j],
                    m["rms_torque"][j],
                    m["peak_torque"][j],
                    m["recovery_time"][j] * 1e3,
                ]
            )
    header = ["scenario", "controller", "joint", "RMS err (rad)", "peak err (rad)", "RMS τ (N m)", "peak τ (N m)"]
    return markdown_table([*header, "recovery (ms)"], rows)


def summary_table(records: Sequence[EpisodeRecord]) -> str:
    """One row per record: overall and worst-joint numbers."""
    rows = []
    for r in records:
        m = episode_metrics(r)
        rec = m["recovery_time"]
        rows.append(
            [
                r.scenario,
                r.policy,
                m["overall_rms_error"],
                m["overall_max_error"],
                float(np.max(m["peak_torque"])),
                float(np.max(m["saturation"])),
                float(np.max(rec) * 1e3) if not np.all(np.isnan(rec)) else float("nan"),
                "yes" if m["diverged"] else "no",
            ]
        )
    header = ["scenario", "controller", "RMS err (rad)", "peak err (rad)", "peak τ (N m)", "max sat. frac."]
    return markdown_table([*header, "recovery, worst joint (ms)", "diverged"], rows)


# -- figures --------------------------------------------------------------------------------


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_joints(
    records: Sequence[EpisodeRecord],
    quantity: str,
    path: Path,
    title: str,
    ylabel: str,
    xlim: tuple | None = None,
    sign: float = 1.0,
) -> None:
    """One panel per record, six joint traces each (the layout of the paper's Figs. 5-10).

    Args:
        records: The episodes, one panel each.
        quantity: ``"error"`` or ``"torque"``.
        path: Output PNG.
        title: Figure title.
        ylabel: Axis label with unit.
        xlim: Optional time window (ms).
        sign: Multiplies the values (-1 plots q_ref - y, the paper's eq. 18 convention).
    """
    plt = _pyplot()
    cols = min(len(records), 2)
    rows = (len(records) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(5.6 * cols, 3.4 * rows), squeeze=False)
    for ax, r in zip(axes.flat, records, strict=False):
        values = sign * getattr(r, quantity)
        for j in range(values.shape[1]):
            ax.plot(r.time * 1e3, values[:, j], lw=1.0, label=f"joint {j + 1}")
        ax.set_title(f"{r.policy} — {r.scenario}", fontsize=10)
        ax.set_xlabel("time (ms)")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        if xlim:
            ax.set_xlim(*xlim)
    for ax in list(axes.flat)[len(records) :]:
        ax.set_visible(False)
    axes[0][0].legend(fontsize=7, ncol=2)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_robustness(values: dict[str, np.ndarray], path: Path, title: str, ylabel: str) -> None:
    """Box plot of one scalar per episode, for each controller (log scale)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.0, 3.6))
    names = list(values)
    ax.boxplot([values[n] for n in names], showfliers=True)
    ax.set_xticks(range(1, len(names) + 1), names)
    ax.set_yscale("log")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_sensitivity(x: Sequence[float], series: dict[str, Sequence[float]], path: Path, xlabel: str) -> None:
    """Lines of several metrics against a swept parameter (log y)."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(series), figsize=(4.4 * len(series), 3.4), squeeze=False)
    for ax, (name, ys) in zip(axes[0], series.items(), strict=True):
        ax.plot(x, ys, "o-")
        ax.set_xlabel(xlabel)
        ax.set_title(name, fontsize=10)
        ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)

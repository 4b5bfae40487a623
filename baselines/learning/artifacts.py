"""What a training run leaves on disk: files written atomically, directories swapped in whole, provenance, the curve."""

from __future__ import annotations

import json
import os
import platform
import shutil
import subprocess
import zipfile
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from baselines.learning.config import TrainConfig
from baselines.learning.exported import evaluation_setup
from baselines.learning.manifest import MANIFEST
from baselines.learning.training_env import NATIVE_MONITOR


def versions() -> dict[str, Any]:
    """Package versions, the checkout's commit and the numeric setup (``exported.evaluation_setup``)."""
    out: dict[str, Any] = {"python": platform.python_version()}
    for dist in ("puma-envs", "numpy", "torch", "stable-baselines3", "sb3-contrib", "gymnasium", "pybullet", "pin"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "not installed"
    out["git_commit"] = git_commit()
    out["numerics"] = evaluation_setup()
    return out


def git_commit() -> str:
    """The checkout's HEAD commit, marked ``+dirty`` when tracked files differ from it; "unknown" outside git."""
    here = Path(__file__).resolve().parent
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=10)
        if commit.returncode != 0:
            return "unknown"
        status = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=here,
            capture_output=True,
            text=True,
            timeout=10,
        )
        return commit.stdout.strip() + ("+dirty" if status.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)
"""The modification time every member of a written model zip carries: the earliest a zip can hold."""


def fixed_zip(path: Path) -> None:
    """Rewrite a zip with each member's time set to :data:`ZIP_EPOCH`, in the same order, atomically.

    SB3's ``save`` stamps every member with the wall clock, so the same training
    written in another 2-second window gives other bytes and another manifest
    hash. Without the stamps the bytes depend on the contents alone.
    """
    with zipfile.ZipFile(path) as archive:
        members = [(info, archive.read(info)) for info in archive.infolist()]
    tmp = path.with_name(path.name + ".tmp")
    with zipfile.ZipFile(tmp, "w") as archive:
        for info, data in members:
            fixed = zipfile.ZipInfo(info.filename, date_time=ZIP_EPOCH)
            fixed.compress_type = info.compress_type
            fixed.external_attr = info.external_attr
            fixed.create_system = 3  # Unix, whatever machine writes it
            archive.writestr(fixed, data)
    os.replace(tmp, path)


CLOCK_ATTRIBUTES = ("start_time", "ep_info_buffer", "ep_success_buffer")
"""What an SB3 model holds of the wall clock: when ``learn`` started (ns), and the recent episodes'
Monitor infos (each with its wall time ``t``). Left out of a saved zip: they serve logging only, and
``learn`` sets them up again on a resumed run."""


def save_model(model: Any, path: Path) -> None:
    """``model.save(path)`` (SB3) without :data:`CLOCK_ATTRIBUTES` and with fixed member times (:func:`fixed_zip`):
    the same training writes the same bytes whenever it runs."""
    model.save(path, exclude=list(CLOCK_ATTRIBUTES))
    fixed_zip(path)


def _class_name(value: Any) -> str:
    if isinstance(value, type):
        return f"{value.__module__}.{value.__qualname__}"
    raise TypeError(f"Object of type {type(value).__name__} is not JSON serializable")


def write_json(path: Path, data: Any) -> None:
    """Write JSON atomically: a reader sees the old file or the new one, never half of one."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    # A class (an activation function in the hyperparameters) is written as its dotted name.
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True, default=_class_name) + "\n")
    os.replace(tmp, path)


def plot_training_curve(directory: Path) -> None:
    """``training_curve.png``: episode returns (monitor) and validation return/RMS error against steps."""
    import textwrap

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter

    manifest = json.loads((directory / MANIFEST).read_text())
    history = manifest["history"]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.4))
    # A native run monitors every env; a DummyVecEnv run env 0, while the others step alongside it.
    every = directory / f"{NATIVE_MONITOR}.monitor.csv"
    monitor = every if every.exists() else directory / "monitor_0.monitor.csv"
    if monitor.exists() and monitor.read_text().count("\n") > 2:  # two header lines, then episodes
        rows = np.genfromtxt(monitor, delimiter=",", skip_header=2, usecols=(0, 1), ndmin=2)
        if rows.size:
            n_envs = 1 if every.exists() else TrainConfig.from_json(manifest["config"]).envs
            steps = np.cumsum(rows[:, 1]) * n_envs
            label = "training episodes (all envs)" if every.exists() else "training episodes (env 0)"
            ax1.plot(steps, rows[:, 0], ".", ms=2, alpha=0.4, label=label)
    ax1.plot([h["timesteps"] for h in history], [h["mean_return"] for h in history], "o-", label="validation (mean)")
    ax1.axvline(manifest["selected_at_timesteps"], color="k", ls=":", label="shipped checkpoint")
    ax1.set_ylabel("return (training reward weights)")
    ax1.set_yscale("symlog", linthresh=1.0)
    ax1.legend(fontsize=8)
    ax2.semilogy([h["timesteps"] for h in history], [h["mean_rms_error"] for h in history], "o-")
    ax2.set_ylabel("validation: RMS over time of ||y - q_ref|| (rad)")
    thousands = FuncFormatter(lambda x, _: f"{x / 1000:g}k")
    for ax in (ax1, ax2):
        ax.set_xlabel("policy steps")
        ax.xaxis.set_major_formatter(thousands)
        ax.grid(True, which="both", alpha=0.3)
    fig.suptitle("\n".join(textwrap.wrap(manifest["command"], 150)), fontsize=7)
    fig.tight_layout()
    fig.savefig(directory / "training_curve.png", dpi=110)
    plt.close(fig)


def swap_in(parent: Path, name: str, write: Callable[[Path], None]) -> None:
    """Fill ``parent/<name>`` through ``write(tmp_dir)`` and swap it in whole: a reader sees the old or the new one.

    A kill between the two renames leaves ``<name>.old`` complete (the loader falls back to it).
    """
    final, tmp, old = (parent / (name + suffix) for suffix in ("", ".tmp", ".old"))
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    write(tmp)
    shutil.rmtree(old, ignore_errors=True)
    if final.exists():
        os.replace(final, old)
    os.replace(tmp, final)
    shutil.rmtree(old, ignore_errors=True)

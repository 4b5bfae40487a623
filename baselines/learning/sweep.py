"""``puma-train sweep FILE``: a grid of training configurations x seeds, resumable, on any executor.

The sweep file is TOML::

    out = "models"                 # where the model directories go (--out overrides)

    [defaults]                     # puma-train options every run shares
    algo = "ars"
    timesteps = 2560000

    [runs.ars-feedback]            # one configuration: models/ars-feedback-s0, -s1, ...
    seeds = [0, 1, 2]
    action_scale = "feedback"
    action_center = "feedforward"

Keys are :class:`~baselines.learning.config.TrainConfig`'s fields (``puma-train``'s
options with ``_`` for ``-``). Every run's config is built and checked before any
trains, so a bad file writes nothing. Each run is one ``puma-train`` in its own
directory (:class:`~baselines.learning.train.Trainer`): a sweep that is killed
and started again skips the finished models and resumes the others from their
checkpoints. The executors are :func:`baselines.executors.execute`'s, as for
``puma-bench compare``: ``serial``, ``process`` (local worker processes) or
``ray`` (a local cluster, or the one RAY_ADDRESS names). A worker sends the
finished directory's files back, so on a cluster every model lands in ``out``
on the driver's machine. A worker trains in ``out``'s path on its own machine:
on a cluster without a shared filesystem, a run's checkpoints stay on the node
that ran it, so a run killed there resumes only if it lands on that node again
(otherwise it starts over), and ``init_from`` must name a student every node has.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from baselines.executors import EXECUTORS, execute
from baselines.learning.config import TrainConfig, settings_differ
from baselines.learning.manifest import MANIFEST, MODEL_ZIP

NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
"""A run's name: it becomes a directory name."""

RETURNED_FILES = (MANIFEST, MODEL_ZIP, "training_curve.png")
"""What a worker sends back of a finished model directory: what load_policy and the benchmark read."""

TOP_LEVEL = ("out", "defaults", "runs")
"""Keys a sweep file may have at its top level."""


@dataclass(frozen=True)
class SweepRun:
    """One training run of a sweep: a picklable work item for :func:`baselines.executors.execute`.

    Attributes:
        name: The configuration's name (the model directory is ``<name>-s<seed>``).
        config: Its :meth:`~baselines.learning.config.TrainConfig.to_json`.
        out: The model directory (relative to the working directory, or absolute, as the file or --out gave it).
    """

    name: str
    config: Mapping[str, Any]
    out: str

    def describe(self) -> str:
        """How errors name this run."""
        return f"training run {Path(self.out).name}"

    def train_config(self) -> TrainConfig:
        return TrainConfig.from_json(dict(self.config))


def _fail(path: Path, message: str) -> ValueError:
    return ValueError(f"{path}: {message}")


def read_toml(path: Path, kind: str, top_level: Sequence[str]) -> dict[str, Any]:
    """A TOML file's tables, with only ``top_level`` keys at the top (a ValueError naming the file, else)."""
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise _fail(path, f"not a readable TOML {kind} file ({exc})") from exc
    unknown = sorted(set(raw) - set(top_level))
    if unknown:
        raise _fail(path, f"unknown top-level keys {unknown}; a {kind} file has {list(top_level)}")
    return raw


def load_sweep(path: Path, out: Path | None = None) -> list[SweepRun]:
    """The runs of a sweep file, every config checked.

    Args:
        path: The TOML file.
        out: Where model directories go (default: the file's ``out``, else ``models``), relative to
            the working directory.

    Raises:
        ValueError: If the file is unreadable or not TOML, has unknown keys, a run has no seeds or
            a bad name, or any run's options are refused (the message names the run and the option).
    """
    raw = read_toml(path, "sweep", TOP_LEVEL)
    defaults, runs = raw.get("defaults", {}), raw.get("runs", {})
    if not isinstance(defaults, dict) or not isinstance(runs, dict) or not runs:
        raise _fail(path, "needs a [runs.<name>] table per configuration (and an optional [defaults] table)")
    if "seeds" in defaults or "seed" in defaults:
        raise _fail(path, "seeds belong to each [runs.<name>] table ('seeds = [0, 1, 2]'), not to [defaults]")
    if out is None and not isinstance(raw.get("out", "models"), str):
        raise _fail(path, f"'out' must be a directory path (a string), got {raw['out']!r}")
    options = {f.name for f in fields(TrainConfig)}
    # As given: a relative path stays relative (worker processes share the working directory, and the
    # recorded commands name no machine's absolute path).
    root = Path(out if out is not None else raw.get("out", "models"))
    result = []
    for name, table in runs.items():
        if not NAME.match(name) or not isinstance(table, dict):
            raise _fail(path, f"run {name!r}: a name of letters, digits, '_', '.', '-' naming a table")
        seeds = table.get("seeds")
        if (
            not isinstance(seeds, list)
            or not seeds
            or len(set(seeds)) != len(seeds)
            or not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds)
        ):
            raise _fail(path, f"run {name!r}: 'seeds' must be a non-empty list of distinct integers")
        given = {**defaults, **{k: v for k, v in table.items() if k != "seeds"}}
        bad = sorted(set(given) - options - {"seed"})
        if bad or "seed" in given:
            raise _fail(path, f"run {name!r}: unknown options {bad or ['seed']}; use 'seeds' and {sorted(options)}")
        for seed in seeds:
            try:
                config = TrainConfig(**{**given, "seed": seed})
            except (TypeError, ValueError) as exc:
                raise _fail(path, f"run {name!r} seed {seed}: {exc}") from None
            result.append(SweepRun(name, config.to_json(), str(root / f"{name}-s{seed}")))
    return result


def finished(run: SweepRun) -> bool:
    """Whether the run's directory holds a finished model of its config (at least its steps).

    Its manifest's config is compared as a resumed ``puma-train`` compares one
    (:func:`~baselines.learning.config.settings_differ`).
    """
    path = Path(run.out) / MANIFEST
    if not path.is_file():
        return False
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return False
    same = not settings_differ(run.train_config(), manifest.get("config", {}))
    return same and int(manifest.get("total_timesteps", 0)) >= int(run.config["timesteps"])


def _conflict(run: SweepRun) -> str | None:
    """Why the run's directory holds a run of other settings (as ``puma-train`` would refuse it), or None."""
    path = Path(run.out) / "config.json"
    if not path.is_file():
        return None
    try:
        recorded = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        return f"{path} is unreadable ({exc})"
    differ = settings_differ(run.train_config(), recorded)
    return f"{run.out} holds a run with other settings ({', '.join(differ)})" if differ else None


def train_run(run: SweepRun) -> dict[str, bytes]:
    """Train (or resume) one run where it is, and return its finished directory's files.

    What every executor's worker calls; the driver writes the files back (:func:`land`).
    """
    from baselines.learning.train import Trainer

    config = run.train_config()
    out = Path(run.out)
    Trainer(config, out, progress=False, command=config.command(out)).run()
    return {name: (out / name).read_bytes() for name in RETURNED_FILES if (out / name).is_file()}


def land(run: SweepRun, files: Mapping[str, bytes]) -> None:
    """Write a worker's finished files into the run's directory on this machine (each file swapped in whole)."""
    out = Path(run.out)
    out.mkdir(parents=True, exist_ok=True)
    # The manifest last: it is what says the directory is finished.
    for name in sorted(files, key=lambda n: n == MANIFEST):
        target = out / name
        if target.is_file() and target.read_bytes() == files[name]:
            continue
        staging = target.with_name(target.name + ".landing")
        staging.write_bytes(files[name])
        staging.replace(target)


def run_sweep(runs: Sequence[SweepRun], executor: str = "serial", workers: int = 1) -> list[tuple[SweepRun, str]]:
    """Train every unfinished run on the executor; ``(run, "finished" | "trained")`` for each, in file order.

    Raises:
        ValueError: If a run's directory holds a run of other settings (before anything trains).
    """
    todo = [run for run in runs if not finished(run)]
    conflicts = [why for run in todo if (why := _conflict(run)) is not None]
    if conflicts:  # before anything trains: a clash found mid-sweep would leave it half done
        raise ValueError("; ".join(conflicts) + "; use another out or the same options")
    for run, files in execute(train_run, todo, executor, workers):
        land(run, files)
        print(f"puma-train sweep: {Path(run.out).name} done", flush=True)
    return [(run, "trained" if run in todo else "finished") for run in runs]


def main(argv: Sequence[str]) -> int:
    """``puma-train sweep FILE [--executor E] [--workers N] [--out DIR]``."""
    parser = argparse.ArgumentParser(
        prog="puma-train sweep", description="Train a grid of configurations x seeds (resumable)"
    )
    parser.add_argument("file", type=Path, help="the TOML sweep file (see baselines/learning/sweep.py)")
    parser.add_argument("--executor", choices=EXECUTORS, default="serial", help="where the runs train")
    parser.add_argument("--workers", type=int, default=1, help="runs trained at once (process, local ray)")
    parser.add_argument("--out", type=Path, default=None, help="model directories go here (default: the file's out)")
    args = parser.parse_args(list(argv))
    if args.workers < 1:
        parser.error(f"--workers must be >= 1, got {args.workers}")
    try:
        runs = load_sweep(args.file, args.out)
        statuses = run_sweep(runs, args.executor, args.workers)
    except ValueError as exc:
        parser.error(str(exc))
    for run, status in statuses:
        print(f"{Path(run.out).name}: {status}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

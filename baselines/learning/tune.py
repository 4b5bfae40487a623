"""``puma-train tune FILE``: an Optuna search over hyperparameters and task options, resumable.

The tuning file is TOML::

    out = "runs/tune-ppo"          # the study (study.db) and one directory per trial
    trials = 40                    # the study's total: a rerun adds only what is missing

    [fixed]                        # puma-train options every trial shares (timesteps: the budget per trial)
    algo = "ppo"
    timesteps = 300000

    [space]                        # what the sampler chooses, per trial
    learning_rate = {low = 1e-5, high = 1e-3, log = true}
    n_steps = {choices = [256, 512, 1024]}
    reward = {choices = ["cost", "kernel"]}

A name in ``[space]`` is a :data:`~baselines.learning.config.TUNABLE` hyperparameter of the
algorithm (it goes into ``--hyperparams``) or any other ``puma-train`` option (``reward``,
``curriculum_start``, ``net`` as "64,64", ...). A range has ``low`` and ``high`` (integers give an
integer range) and an optional ``log``; a list of ``choices`` may hold numbers, strings or booleans, and
``"none"`` (:data:`UNSET`), which leaves the option unset (``curriculum_start = {choices = ["none", 0.5]}``:
no curriculum, or one from d = 0.5).
Every sampled trial is a :class:`~baselines.learning.config.TrainConfig` checked as the command line
checks it: a trial Optuna proposes that the rules refuse is recorded as pruned, with the reason.

Each trial trains with :class:`~baselines.learning.train.Trainer` into ``out/trial-<number>``. Its
objective, minimized, is the validation score of the checkpoint it ships: the mean over the validation
episodes of the RMS error norm (rad), a diverged episode scoring pi, as the benchmark scores it, at full
difficulty (a curriculum's checkpoint chosen below it is validated again at d = 1). Every validation at
full difficulty is reported to the pruner at its step count (Optuna's median rule, from the sixth trial
and after two validations' worth of steps), which stops the trials that trail the others there. The
sampler is TPE seeded by the file's ``seed`` (default 0). The study lives in ``out/study.db``
(SQLite) with heartbeats, so a killed run, started again, marks its stale trial failed and goes on;
two processes started on the same file share the study, each trial's values drawn by a sampler seeded by
the file's seed and the trial's number, and both stop once the study holds ``trials`` complete or pruned
trials (a failed one is replaced; a process may finish the one trial it had begun beyond that).
``out/best.toml`` is then a ``puma-train sweep`` file of the best trial's configuration over three seeds.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import fields
from pathlib import Path
from typing import Any

from baselines.learning.config import TUNABLE, TrainConfig
from baselines.learning.sweep import read_toml
from baselines.lock import exclusive

TOP_LEVEL = ("out", "trials", "seed", "fixed", "space")
"""Keys a tuning file may have at its top level."""

PRUNER_STARTUP_TRIALS = 5
"""Trials that run to the end before the median rule prunes any."""

PRUNER_WARMUP_VALIDATIONS = 2
"""Validations' worth of steps (``eval_every`` each) before a trial may be pruned."""

HEARTBEAT_SECONDS = 60
"""How often a running trial tells the study it is alive; one silent for three beats is failed."""

BEST_SEEDS = (0, 1, 2)
"""The seeds of best.toml's sweep."""

UNSET = "none"
"""The choice that leaves an option unset (None; for a hyperparameter, the algorithm's default): TOML has no null."""


def _fail(path: Path, message: str) -> ValueError:
    return ValueError(f"{path}: {message}")


def load_tuning(path: Path) -> dict[str, Any]:
    """A tuning file, checked: ``out``, ``trials``, ``seed``, ``fixed`` (a checked config) and ``space``.

    Raises:
        ValueError: Naming the file and what is wrong (unknown keys, a bad range, an option that does not exist).
    """
    raw = read_toml(path, "tuning", TOP_LEVEL)
    fixed, space = raw.get("fixed", {}), raw.get("space", {})
    trials, seed, out = raw.get("trials"), raw.get("seed", 0), raw.get("out")
    if not isinstance(out, str) or not out:
        raise _fail(path, "'out' must name the study's directory")
    if not isinstance(trials, int) or isinstance(trials, bool) or trials < 1:
        raise _fail(path, f"'trials' must be an integer >= 1, got {trials!r}")
    if not isinstance(seed, int) or isinstance(seed, bool):
        raise _fail(path, f"'seed' must be an integer, got {seed!r}")
    if not isinstance(fixed, dict) or not isinstance(space, dict) or not space:
        raise _fail(path, "needs a [fixed] table of puma-train options and a non-empty [space] table")
    try:
        base = TrainConfig(**fixed)
    except (TypeError, ValueError) as exc:
        raise _fail(path, f"[fixed]: {exc}") from None
    options = {f.name for f in fields(TrainConfig)} - {"hyperparams", "seed", "timesteps", "algo"}
    tunable = TUNABLE[base.algo]
    for name, spec in space.items():
        if name in fixed:
            raise _fail(path, f"[space] {name}: also in [fixed]; a name is one or the other")
        if name not in tunable and name not in options:
            raise _fail(path, f"[space] {name}: not a {base.algo} hyperparameter {sorted(tunable)} nor an option")
        _check_spec(path, name, spec)
    return {"out": Path(out), "trials": trials, "seed": seed, "fixed": base.to_json(), "space": space}


def _check_spec(path: Path, name: str, spec: Any) -> None:
    if isinstance(spec, dict) and set(spec) == {"choices"}:
        choices = spec["choices"]
        if isinstance(choices, list) and choices and all(isinstance(c, (int, float, str, bool)) for c in choices):
            return
    elif isinstance(spec, dict) and {"low", "high"} <= set(spec) <= {"low", "high", "log"}:
        low, high, log = spec["low"], spec["high"], spec.get("log", False)
        numbers = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (low, high))
        ordered = numbers and math.isfinite(low) and math.isfinite(high) and low < high
        if ordered and isinstance(log, bool) and (not log or low > 0):
            return
    raise _fail(
        path,
        f"[space] {name}: a range {{low = a, high = b, log = true|false}} with a < b (a > 0 for log),"
        f" or {{choices = [...]}}; got {spec!r}",
    )


def sample(trial: Any, space: Mapping[str, Any]) -> dict[str, Any]:
    """One trial's values of the space, from Optuna's ``trial``."""
    values: dict[str, Any] = {}
    for name, spec in space.items():
        if "choices" in spec:
            choice = trial.suggest_categorical(name, spec["choices"])
            values[name] = None if choice == UNSET else choice
        elif all(isinstance(spec[k], int) for k in ("low", "high")):
            values[name] = trial.suggest_int(name, spec["low"], spec["high"], log=spec.get("log", False))
        else:
            values[name] = trial.suggest_float(name, spec["low"], spec["high"], log=spec.get("log", False))
    return values


def trial_config(fixed: Mapping[str, Any], values: Mapping[str, Any]) -> TrainConfig:
    """The config of a trial: ``fixed``, the sampled options, the sampled hyperparameters as ``--hyperparams``.

    Raises:
        ValueError: If the rules refuse the combination.
    """
    tunable = TUNABLE[str(fixed["algo"])]
    options = {k: v for k, v in values.items() if k not in tunable}
    chosen = {k: v for k, v in values.items() if k in tunable and v is not None}
    given = {**json.loads(fixed["hyperparams"] or "{}"), **chosen}
    return TrainConfig(**{**fixed, **options, "hyperparams": json.dumps(given, sort_keys=True) if given else None})


def score(validation: Mapping[str, Any]) -> float:
    """A validation's score: the mean over its episodes of the RMS error norm (rad), a diverged one pi."""
    values = [math.pi if d else r for d, r in zip(validation["diverged"], validation["rms_error"], strict=True)]
    return float(sum(values) / len(values))


def _objective(fixed: Mapping[str, Any], space: Mapping[str, Any], out: Path) -> Any:
    import optuna

    from baselines.learning.learned import load_policy
    from baselines.learning.manifest import read_manifest
    from baselines.learning.train import Trainer
    from baselines.learning.validation import validate

    def objective(trial: Any) -> float:
        try:
            config = trial_config(fixed, sample(trial, space))
        except ValueError as exc:
            trial.set_user_attr("refused", str(exc))
            raise optuna.TrialPruned(f"refused: {exc}") from None
        directory = out / f"trial-{trial.number}"
        trial.set_user_attr("directory", directory.name)
        trial.set_user_attr("config", config.to_json())

        def report(entry: dict[str, Any], result: dict[str, Any]) -> None:
            if entry.get("difficulty", 1.0) < 1.0:
                return  # a curriculum's easier validations do not compare with other trials'
            trial.report(score(result), int(entry["timesteps"]))
            if trial.should_prune():
                raise optuna.TrialPruned(f"pruned at {entry['timesteps']} steps")

        Trainer(config, directory, progress=False, command=config.command(directory), on_validation=report).run()
        validation = read_manifest(directory)["validation"]
        if validation.get("difficulty", 1.0) < 1.0:
            # A curriculum that never reached full difficulty is still ranked there, as every trial is.
            validation = validate(load_policy(directory), config.validation_pairs())
        return score(validation)

    return objective


def run_study(path: Path) -> Any:
    """Run (or resume) the study of a tuning file up to its ``trials``; returns the Optuna study."""
    import optuna

    spec = load_tuning(path)
    out: Path = spec["out"]
    out.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():  # heartbeats are "experimental" in Optuna 4-5, and what resuming needs
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        # Two processes opening a new database at once both stamp its schema version, and one dies of the
        # other's row (sqlite3.IntegrityError on alembic_version, seen when CI started both within half a
        # second); the lock makes the first create the schema and the study, and the second find them.
        with exclusive(out, wait=True):
            storage = optuna.storages.RDBStorage(
                f"sqlite:///{out / 'study.db'}",
                heartbeat_interval=HEARTBEAT_SECONDS,
                grace_period=3 * HEARTBEAT_SECONDS,
            )
            study = optuna.create_study(
                study_name=path.stem,
                storage=storage,
                load_if_exists=True,
                direction="minimize",
                sampler=_sampler(spec["seed"], 0),
                pruner=optuna.pruners.MedianPruner(
                    n_startup_trials=PRUNER_STARTUP_TRIALS,
                    n_warmup_steps=PRUNER_WARMUP_VALIDATIONS * int(spec["fixed"]["eval_every"]),
                ),
            )
        optuna.storages.fail_stale_trials(study)
    counted = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    remaining = spec["trials"] - sum(t.state in counted for t in study.trials)
    if remaining > 0:
        objective = _objective(spec["fixed"], spec["space"], out)

        def seeded(trial: Any) -> float:
            # Values are drawn inside the objective (TPE's independent sampling), by this sampler.
            trial.study.sampler = _sampler(spec["seed"], trial.number)
            return float(objective(trial))

        # A trial whose training fails (a NaN in the networks, say) is recorded failed and replaced; the study
        # goes on. The callback stops this process once the study as a whole (every process's trials) is full.
        study.optimize(
            seeded,
            n_trials=remaining,
            catch=(ValueError, RuntimeError),
            callbacks=[optuna.study.MaxTrialsCallback(spec["trials"], states=counted)],
        )
    write_best(study, out)
    (out / "trials.md").write_text(trials_table(study) + "\n")
    return study


def _sampler(seed: int, number: int) -> Any:
    """TPE for trial ``number``, seeded by the file's seed and that number, which the study gives once.

    One sampler seeded once per process would make two processes on one study draw the same values trial for
    trial (tuning/ppo-scratch.toml's first two trials did). Seeded per trial, no two trials share a stream,
    and a study that one process runs draws the same values from the same file.
    """
    import optuna

    return optuna.samplers.TPESampler(seed=seed * 1_000_003 + number)


def write_best(study: Any, out: Path) -> Path | None:
    """``out/best.toml``: a sweep file of the best finished trial's configuration, or None if none finished."""
    import optuna

    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    if not complete:
        return None
    best = min(complete, key=lambda t: t.value)
    config = {k: v for k, v in best.user_attrs["config"].items() if k != "seed" and v is not None}
    lines = [
        f"# The best trial of {study.study_name} (trial {best.number}, validation score {best.value:.4g} rad),",
        "# written by puma-train tune: train it over seeds with",
        f"#   puma-train sweep {out.as_posix()}/best.toml --executor process --workers 2",
        'out = "models"',
        "",
        "[defaults]",
    ]
    lines += [f"{k} = {_toml(v)}" for k, v in sorted(config.items())]
    lines += ["", f"[runs.{study.study_name}]", f"seeds = {list(BEST_SEEDS)}", ""]
    target = out / "best.toml"
    target.write_text("\n".join(lines))
    return target


def trials_table(study: Any) -> str:
    """A Markdown table of the study's trials, best score first: state, score (rad) and every sampled value.

    A trial still running or failed has no score and comes last; one pruned shows its last reported score.
    """
    names: list[str] = []
    for trial in study.trials:
        names += [name for name in trial.params if name not in names]

    def scored(trial: Any) -> float | None:
        if trial.value is not None:
            return float(trial.value)
        reported = trial.intermediate_values
        return float(reported[max(reported)]) if reported else None

    def key(trial: Any) -> tuple[bool, float, int]:
        value = scored(trial)
        return (value is None, math.inf if value is None else value, trial.number)

    def cell(value: Any) -> str:
        if isinstance(value, float):
            return f"{value:.3g}"
        return "–" if value is None else str(value)

    lines = [
        "| trial | state | score (rad) | " + " | ".join(names) + " |",
        "|" + "---|" * (3 + len(names)),
    ]
    for trial in sorted(study.trials, key=key):
        values = [cell(trial.params.get(name)) for name in names]
        lines.append(
            f"| {trial.number} | {trial.state.name.lower()} | {cell(scored(trial))} | " + " | ".join(values) + " |"
        )
    return "\n".join(lines)


def load_study(database: Path, name: str) -> Any:
    """The study ``name`` in the SQLite file ``database`` (e.g. tuning/studies/ppo-scratch.db), to read.

    Raises:
        ValueError: If the file does not exist (Optuna would create an empty one).
    """
    import optuna

    if not database.is_file():
        raise ValueError(f"no study database at {database}")
    return optuna.load_study(study_name=name, storage=f"sqlite:///{database}")


def _toml(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return json.dumps(value)


def main(argv: Sequence[str]) -> int:
    """``puma-train tune FILE``."""
    parser = argparse.ArgumentParser(prog="puma-train tune", description="Optuna search over a tuning file")
    parser.add_argument("file", type=Path, help="the TOML tuning file (see baselines/learning/tune.py)")
    args = parser.parse_args(list(argv))
    try:
        study = run_study(args.file)
    except ValueError as exc:
        parser.error(str(exc))
    import optuna

    states = [t.state for t in study.trials]
    complete = states.count(optuna.trial.TrialState.COMPLETE)
    pruned = states.count(optuna.trial.TrialState.PRUNED)
    print(f"puma-train tune: {len(states)} trials ({complete} complete, {pruned} pruned or refused)")
    if complete:
        print(
            f"puma-train tune: best {study.best_value:.4g} rad (trial {study.best_trial.number}): {study.best_params}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

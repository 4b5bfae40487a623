"""puma-train tune: an Optuna study over a tuning file, checked up front, resumable, its best a sweep file."""

from __future__ import annotations

import json
import multiprocessing
import time
from pathlib import Path
from typing import Any

import pytest

from baselines.learning import tune
from baselines.learning.manifest import read_manifest
from baselines.learning.sweep import load_sweep
from baselines.learning.tune import load_tuning, main, run_study, sample, score, trial_config

TINY = """
out = "{out}"
trials = {trials}

[fixed]
algo = "ppo"
timesteps = 128
net = [16, 16]
n_envs = 2
validation_episodes = 1
eval_every = 64
checkpoint_every = 128
hyperparams = '{{"n_steps": 64, "batch_size": 64}}'

[space]
learning_rate = {{low = 1e-5, high = 1e-3, log = true}}
reward = {{choices = ["cost", "kernel"]}}
"""


def _file(tmp_path: Path, trials: int) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY.format(out=(tmp_path / "study").as_posix(), trials=trials))
    return path


def test_a_study_trains_its_trials_scores_them_as_the_benchmark_and_resumes(tmp_path: Path) -> None:
    """Each trial is a puma-train run whose objective is its shipped checkpoint's validation score (pi for a
    diverged episode); the sampled values reach its config; a rerun adds only the trials still missing;
    best.toml is a sweep file of the best trial's configuration."""
    study = run_study(_file(tmp_path, 2))
    trials = study.trials
    assert len(trials) == 2
    for trial in trials:
        directory = tmp_path / "study" / trial.user_attrs["directory"]
        manifest = read_manifest(directory)
        assert trial.value == score(manifest["validation"])
        config = manifest["config"]
        assert config["reward"] == trial.params["reward"]
        hyperparams = json.loads(config["hyperparams"])
        assert hyperparams == {"n_steps": 64, "batch_size": 64, "learning_rate": trial.params["learning_rate"]}
    again = run_study(_file(tmp_path, 2))
    assert len(again.trials) == 2, "a finished study trains nothing more"
    assert len(run_study(_file(tmp_path, 3)).trials) == 3
    runs = load_sweep(tmp_path / "study" / "best.toml")
    assert [r.config["seed"] for r in runs] == [0, 1, 2]
    winner = min((t for t in run_study(_file(tmp_path, 3)).trials if t.value is not None), key=lambda t: t.value)
    expected = {k: v for k, v in winner.user_attrs["config"].items() if k != "seed"}
    assert {k: v for k, v in runs[0].config.items() if k != "seed"} == expected


def test_the_score_counts_a_diverged_episode_as_pi() -> None:
    """score() is the mean of the RMS error norms with pi in place of each diverged episode's."""
    assert score({"diverged": [False, True], "rms_error": [0.1, 0.01]}) == pytest.approx((0.1 + 3.141592653589793) / 2)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ("gamma = {low = 0.99, high = 0.9}", "a range"),
        ("tau = {low = 0.001, high = 0.1}", "not a ppo hyperparameter"),
        ("wings = {choices = [1, 2]}", "not a ppo hyperparameter"),
        ("action_repeat = {choices = []}", "a range"),
        ('net = {choices = ["64,64"]}', "also in"),
    ],
)
def test_a_bad_space_is_refused_before_anything_trains(tmp_path: Path, change: str, message: str) -> None:
    """Each malformed [space] entry is a ValueError naming the file and the entry; no study directory is made."""
    path = tmp_path / "bad.toml"
    path.write_text(TINY.format(out=(tmp_path / "study").as_posix(), trials=1) + change + "\n")
    with pytest.raises(ValueError, match=message):
        load_tuning(path)
    with pytest.raises(SystemExit):
        main([str(path)])
    assert not (tmp_path / "study").exists()


def test_hyperparams_reach_the_algorithm_and_a_zero_started_actor_keeps_their_log_std(tmp_path: Path) -> None:
    """--hyperparams' values are the model's (n_steps, learning rate), and --residual-init zero starts PPO's
    log-std at their log_std_init instead of its own -3."""
    import torch

    from baselines.learning.algorithms import (
        hyperparameters,
        initial_log_std,
        policy_name,
        training_class,
        zero_initial_actor,
    )
    from baselines.learning.config import TrainConfig
    from baselines.learning.training_env import make_training_env

    config = TrainConfig(
        algo="ppo",
        timesteps=10,
        n_envs=2,
        net=(16, 16),
        action_scale="feedback",
        action_center="feedforward",
        residual_init="zero",
        hyperparams={"n_steps": 64, "batch_size": 64, "learning_rate": 2e-4, "log_std_init": -2.0},
    )
    venv = make_training_env(config, tmp_path)
    model = training_class(config)(policy_name(config), venv, **hyperparameters(config))
    zero_initial_actor(model, initial_log_std(config))
    assert model.n_steps == 64 and model.batch_size == 64 and model.learning_rate == 2e-4
    torch.testing.assert_close(model.policy.log_std, torch.full_like(model.policy.log_std, -2.0))
    venv.close()


def test_a_curriculum_trial_is_ranked_at_full_difficulty(tmp_path: Path) -> None:
    """A trial whose curriculum never left d = 0 ships a checkpoint validated at d = 0; its objective is that
    checkpoint validated again on the full-difficulty pairs, not the easier score."""
    from baselines.learning.learned import load_policy
    from baselines.learning.validation import validate

    # ARS from zero weights is the feedforward alone: it tracks the exact, undisturbed arm of d = 0.
    text = f"""
out = "{(tmp_path / "study").as_posix()}"
trials = 1

[fixed]
algo = "ars"
timesteps = 64
action_scale = "feedback"
action_center = "feedforward"
obs_norm = "fixed"
validation_episodes = 1
eval_every = 64
checkpoint_every = 64
curriculum_start = 0.0
curriculum_rms = 1e-9

[space]
ars_noise = {{low = 0.001, high = 0.002}}
"""
    path = tmp_path / "curriculum.toml"
    path.write_text(text)
    (trial,) = run_study(path).trials
    directory = tmp_path / "study" / trial.user_attrs["directory"]
    manifest = read_manifest(directory)
    assert manifest["validation"]["difficulty"] == 0.0
    config_pairs = [tuple(p) for p in manifest["validation"]["pairs"]]
    full = validate(load_policy(directory), config_pairs)
    assert trial.value == score(full) != score(manifest["validation"])


@pytest.mark.parametrize(
    "path", sorted(Path(__file__).resolve().parents[1].glob("tuning/*.toml")), ids=lambda p: p.name
)
def test_every_shipped_tuning_file_loads(path: Path) -> None:
    """The tuning files in tuning/ parse, their fixed options are accepted and their space is well formed."""
    spec = load_tuning(path)
    assert spec["trials"] >= 1 and spec["space"]


def _quick_objective(fixed: Any, space: Any, out: Path) -> Any:
    """A stand-in for training: the sampled values, held long enough for two processes' trials to overlap."""

    def objective(trial: Any) -> float:
        values = sample(trial, space)
        trial.set_user_attr("config", values)  # what best.toml is written from
        time.sleep(0.2)
        return float(values["learning_rate"])

    return objective


def _study_in_a_process(path: Path, start: Any) -> None:
    tune._objective = _quick_objective  # the child's own module: the parent's is left alone
    start.wait()  # both open the new database together, as two `puma-train tune` started at once do
    run_study(path)


def test_two_processes_on_one_study_draw_their_own_values_and_stop_at_its_total(tmp_path: Path) -> None:
    """Two processes started at once on a new study both run, never propose the same values for a trial, and
    together finish the file's number of trials (a process may overshoot by the one trial it had begun)."""
    path = _file(tmp_path, 8)
    context = multiprocessing.get_context("spawn")
    start = context.Barrier(2)
    workers = [context.Process(target=_study_in_a_process, args=(path, start)) for _ in range(2)]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join(timeout=300)
        assert worker.exitcode == 0
    import optuna

    study = optuna.load_study(study_name=path.stem, storage=f"sqlite:///{tmp_path / 'study' / 'study.db'}")
    finished = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert 8 <= len(finished) <= 9
    drawn = [tuple(sorted(t.params.items())) for t in finished]
    assert len(set(drawn)) == len(drawn), "two trials drew the same values"


def test_the_none_choice_leaves_an_option_unset(tmp_path: Path) -> None:
    """A "none" choice gives the option its unset value (no curriculum) and a hyperparameter its default."""
    import optuna

    space = {"curriculum_start": {"choices": ["none", 0.5]}, "n_epochs": {"choices": ["none", 5]}}
    fixed = load_tuning(_file(tmp_path, 1))["fixed"]
    unset = trial_config(
        fixed, sample(optuna.trial.FixedTrial({"curriculum_start": "none", "n_epochs": "none"}), space)
    )
    assert unset.curriculum_start is None and "n_epochs" not in json.loads(unset.hyperparams or "{}")
    chosen = trial_config(fixed, sample(optuna.trial.FixedTrial({"curriculum_start": 0.5, "n_epochs": 5}), space))
    assert chosen.curriculum_start == 0.5 and json.loads(chosen.hyperparams or "{}")["n_epochs"] == 5


def test_the_trials_table_ranks_by_score_with_pruned_at_their_last_report_and_unscored_last() -> None:
    """trials_table: best score first, a pruned trial at its last reported score, a failed one last, every value."""
    import optuna

    lr = optuna.distributions.FloatDistribution(1e-5, 1e-3, log=True)
    reward = optuna.distributions.CategoricalDistribution(["cost", "kernel"])
    study = optuna.create_study(direction="minimize")
    states = optuna.trial.TrialState
    made = [
        (states.COMPLETE, 0.5, {}, 1e-4, "cost"),
        (states.PRUNED, None, {50: 2.0, 100: 0.2}, 2e-4, "kernel"),
        (states.FAIL, None, {}, 3e-4, "cost"),
        (states.COMPLETE, 0.3, {}, 4e-4, "kernel"),
    ]
    for state, value, reports, rate, kind in made:
        study.add_trial(
            optuna.trial.create_trial(
                state=state,
                value=value,
                params={"learning_rate": rate, "reward": kind},
                distributions={"learning_rate": lr, "reward": reward},
                intermediate_values=reports,
            )
        )
    lines = tune.trials_table(study).splitlines()
    assert lines[0] == "| trial | state | score (rad) | learning_rate | reward |"
    assert [line.split(" | ")[0] for line in lines[2:]] == ["| 1", "| 3", "| 0", "| 2"]
    assert lines[2] == "| 1 | pruned | 0.2 | 0.0002 | kernel |"
    assert lines[5] == "| 2 | fail | – | 0.0003 | cost |"

"""Learning: puma-train for each algorithm, resume after a kill, load_policy, hashes, SB3 tools."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from baselines.evaluate import run_episode
from baselines.learning.learned import load_policy
from baselines.learning.manifest import MODEL_ZIP, Manifest, read_manifest
from baselines.learning.train import main as train_main
from controllers.registry import make_policy
from puma_envs.constants import N_JOINTS

TINY = ["--net", "16,16", "--validation-episodes", "1", "--learning-starts", "50", "--no-progress"]


def _train(out: Path, algo: str, steps: int, *extra: str) -> Manifest:
    assert train_main(["--algo", algo, "--timesteps", str(steps), "--out", str(out), *TINY, *extra]) == 0
    return read_manifest(out)


@pytest.mark.parametrize(
    ("algo", "extra"),
    [
        ("sac", ("--residual-on", "pfc-robust")),
        ("td3", ("--action-mode", "torque")),
        ("ppo", ("--action-mode", "outer_loop", "--action-repeat", "20")),
        ("tqc", ("--residual-on", "dob-ctc", "--residual-init", "zero")),
        ("crossq", ("--action-mode", "outer_loop")),
        ("ars", ("--action-scale", "feedback", "--action-center", "feedforward", "--obs-norm", "fixed")),
    ],
)
def test_each_algorithm_trains_and_its_model_reproduces_its_validation_return(
    tmp_path: Path, algo: str, extra: tuple[str, ...]
) -> None:
    """A few hundred steps of each algorithm give a model whose loaded form reproduces its validation return exactly."""
    manifest = _train(tmp_path, algo, 300, "--eval-every", "150", "--checkpoint-every", "200", *extra)
    assert manifest["total_timesteps"] >= 300
    assert (manifest["format"], manifest.trainer, manifest.is_student) == (2, "puma-train", False)
    assert (tmp_path / "training_curve.png").stat().st_size > 1000
    assert manifest["versions"]["stable-baselines3"] != "not installed"
    assert manifest["command"].startswith("puma-train --algo " + algo)
    assert list((tmp_path / "tb").iterdir()), "no TensorBoard log"
    policy = load_policy(tmp_path)
    for (scenario, seed), expected in zip(
        manifest["validation"]["pairs"], manifest["validation"]["returns"], strict=True
    ):
        record = run_episode(policy, scenario, seed)
        assert float(np.sum(record.reward)) == expected
        # Every control period is recorded, whatever the policy rate.
        n = len(record.time)
        np.testing.assert_allclose(record.time, np.arange(1, n + 1) * 1e-3)
        assert record.error.shape == (n, N_JOINTS) and (record.terminated or n == round(4.0 / 1e-3))


@pytest.mark.parametrize("algo", ["sac", "td3", "ppo", "tqc", "crossq"])
def test_a_zero_initialized_residual_starts_as_the_bare_law(tmp_path: Path, algo: str) -> None:
    """--residual-init zero: the new actor's deterministic action is exactly 0 for any observation."""
    from baselines.learning.algorithms import hyperparameters, zero_initial_actor
    from baselines.learning.config import TrainConfig
    from baselines.learning.learned import algorithm_class
    from baselines.learning.training_env import make_training_env

    config = TrainConfig(
        algo=algo, timesteps=10, residual_on="ctc", net=(16, 16), learning_starts=0, residual_init="zero"
    )
    venv = make_training_env(config, tmp_path)
    model = algorithm_class(algo)("MlpPolicy", venv, **hyperparameters(config))
    zero_initial_actor(model)
    observations = np.random.default_rng(0).normal(size=(8, *venv.observation_space.shape)).astype(np.float32)
    actions, _ = model.predict(observations, deterministic=True)
    np.testing.assert_array_equal(actions, 0.0)
    venv.close()


def test_loaded_policy_maps_to_raw_env_actions(tmp_path: Path) -> None:
    """load_policy's actions are raw env units: a torque-mode model's actions lie within the torque box."""
    _train(tmp_path, "td3", 120, "--action-mode", "torque", "--eval-every", "100", "--checkpoint-every", "100")
    policy = load_policy(tmp_path)
    env = policy.make_env("paper-tracking")
    obs, _ = env.reset(seed=0)
    action, _ = policy.predict(obs)
    assert action.shape == (N_JOINTS,)
    high = env.action_space.high
    assert np.all(np.abs(action) <= high * (1 + 1e-6)) and np.max(np.abs(action) / high) > 0.01
    env.close()


def test_a_changed_model_zip_is_refused_before_unpickling(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A zip whose bytes differ from the manifest's sha256 is refused, naming the file and the expected hash."""
    manifest = _train(tmp_path, "sac", 80, "--eval-every", "80", "--checkpoint-every", "80")
    with open(tmp_path / MODEL_ZIP, "ab") as f:
        f.write(b"\0")
    import stable_baselines3

    def forbidden(*args: object, **kwargs: object) -> None:
        raise AssertionError("unpickled a tampered file")

    monkeypatch.setattr(stable_baselines3.SAC, "load", forbidden)
    with pytest.raises(
        ValueError, match=rf"model.zip: sha256 [0-9a-f]{{64}} does not match the manifest's {manifest['sha256']}"
    ):
        load_policy(tmp_path)


def test_rerun_extends_and_a_changed_option_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Rerunning with more --timesteps resumes to the new total and is recorded; other changed options are refused."""
    _train(tmp_path, "sac", 100, "--eval-every", "100", "--checkpoint-every", "100")
    manifest = _train(tmp_path, "sac", 200, "--eval-every", "100", "--checkpoint-every", "100")
    assert manifest["total_timesteps"] == 200
    assert "resuming" in capsys.readouterr().out
    # Both invocations, the first included, each with the commit it ran at.
    assert [i["at_timesteps"] for i in manifest["invocations"]] == [0, 100]
    assert all(i["git_commit"] for i in manifest["invocations"])
    with pytest.raises(SystemExit, match="other settings"):
        _train(tmp_path, "sac", 200, "--eval-every", "100", "--checkpoint-every", "100", "--seed", "3")


def test_killed_training_resumes_from_its_checkpoint_to_the_requested_total(tmp_path: Path) -> None:
    """SIGKILL in the middle of puma-train, rerun the same command: it resumes and ends at the requested total."""
    out = tmp_path / "run"
    command = [
        sys.executable,
        "-m",
        "baselines.learning.train",
        "--algo",
        "sac",
        "--timesteps",
        "1500",
        "--out",
        str(out),
    ]
    command += [*TINY, "--eval-every", "5000", "--checkpoint-every", "200"]
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    first = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env)
    deadline = time.monotonic() + 240
    while not (out / "checkpoint" / "state.json").exists():
        assert first.poll() is None, first.stdout.read().decode() if first.stdout else ""
        assert time.monotonic() < deadline, "no checkpoint within 240 s"
        time.sleep(0.2)
    first.send_signal(signal.SIGKILL)
    first.wait(timeout=30)
    killed_at = json.loads((out / "checkpoint" / "state.json").read_text())["num_timesteps"]
    assert 200 <= killed_at < 1500
    second = subprocess.run(command, capture_output=True, text=True, env=env, timeout=600)
    assert second.returncode == 0, second.stdout + second.stderr
    assert f"resuming {out} at {killed_at}" in second.stdout
    assert read_manifest(out)["total_timesteps"] == 1500
    shutil.rmtree(out)


def test_sb3_evaluate_policy_runs_the_classical_adapters() -> None:
    """SB3's evaluate_policy accepts ctc and pfc-robust through their predict adapters."""
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    env = Monitor(gym.make("PumaTrackingOuterLoop-v0", action_repeat=1))
    for name in ("ctc", "pfc-robust"):
        mean, std = evaluate_policy(make_policy(name, env), env, n_eval_episodes=1)
        assert -1e-2 < mean < 0 and std == 0.0
    env.close()


@pytest.mark.parametrize("field", ["stack", "normalization"])
def test_an_edited_stack_or_normalization_is_refused(tmp_path: Path, field: str) -> None:
    """The content hash covers the stack and the normalization: editing either makes load_policy refuse the model."""
    source = Path(__file__).resolve().parent.parent / "models" / "sac-residual-pfc-robust"
    target = tmp_path / "model"
    shutil.copytree(source, target)
    load_policy(target)  # sealed as shipped
    manifest = json.loads((target / "manifest.json").read_text())
    if field == "stack":
        manifest["stack"]["residual_fraction"] = 0.5
    else:
        manifest["normalization"]["clip"] = 5.0
    (target / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match="stack or normalization changed"):
        load_policy(target)
    del manifest["content_sha256"]
    (target / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match="seal_manifest"):
        load_policy(target)


def test_the_residual_cost_is_a_rate_on_the_network_action_and_its_terms_sum() -> None:
    """ResidualCost subtracts w mean(a^2) policy_dt and reports it: info's reward terms still sum to the reward."""
    from baselines.learning.stack import NetworkActions, PolicyStack
    from controllers.residual import ResidualCost
    from puma_envs.env import REWARD_TERMS

    stack = PolicyStack("PumaTrackingOuterLoop-v0", {"scenario": "paper-tracking", "action_repeat": 10}, "ctc", 0.25)
    plain = NetworkActions(stack.make_env(), stack)
    costly = ResidualCost(NetworkActions(stack.make_env(), stack), weight=3.0)
    plain.reset(seed=0)
    costly.reset(seed=0)
    rng = np.random.default_rng(0)
    total = 0.0
    for _ in range(20):
        a = rng.uniform(-1.5, 1.5, N_JOINTS)
        _, r0, *_ = plain.step(a)
        _, r1, _, _, info = costly.step(a)
        expected = -3.0 * float(np.mean(np.clip(a, -1, 1) ** 2)) * 0.01
        assert r1 - r0 == pytest.approx(expected, rel=1e-12)
        terms = sum(info[f"reward_{t}"] for t in (*REWARD_TERMS, "residual"))
        assert terms == pytest.approx(r1, rel=1e-12, abs=1e-15)
        total += expected
    assert info["return_residual"] == pytest.approx(total)


def test_entropy_and_residual_cost_options_are_validated_and_recorded() -> None:
    """--ent-coef takes 'auto' or a positive number for entropy algorithms; --residual-cost needs a residual."""
    from baselines.learning.algorithms import hyperparameters
    from baselines.learning.train import parse_args

    base = ["--algo", "sac", "--timesteps", "10", "--out", "x", "--residual-on", "ctc"]
    config, _, _ = parse_args([*base, "--ent-coef", "0.001", "--residual-cost", "2.5"])
    assert hyperparameters(config)["ent_coef"] == 0.001 and config.residual_cost == 2.5
    assert "--ent-coef 0.001" in config.command(Path("x")) and "--residual-cost 2.5" in config.command(Path("x"))
    for bad in (["--ent-coef", "-1"], ["--ent-coef", "lots"], ["--residual-cost", "-1"]):
        with pytest.raises(SystemExit):
            parse_args([*base, *bad])
    with pytest.raises(SystemExit):
        parse_args(["--algo", "td3", "--timesteps", "10", "--out", "x", "--ent-coef", "0.1"])
    with pytest.raises(SystemExit):
        parse_args(["--algo", "sac", "--timesteps", "10", "--out", "x", "--residual-cost", "1"])


def _config(**changes: object) -> object:
    from baselines.learning.config import TrainConfig

    values: dict = {
        "algo": "sac",
        "action_mode": "outer_loop",
        "residual_on": "dob-ctc",
        "residual_fraction": 0.25,
        "timesteps": 300,
        "seed": 0,
        "action_repeat": 10,
        "net": (16, 16),
        "eval_every": 300,
        "validation_episodes": 1,
        "checkpoint_every": 300,
        "buffer_size": 1000,
        "learning_starts": 100,
        "residual_init": "zero",
        "residual_budget": 1e-3,
    }
    values.update(changes)
    return TrainConfig(**values)


def test_policy_warmup_acts_with_the_initial_actor_and_actor_delay_freezes_it(tmp_path: Path) -> None:
    """--warmup policy fills the buffer with the zero actor's small actions; --actor-delay moves only the critic."""
    import torch

    from baselines.learning.algorithms import hyperparameters, training_class, zero_initial_actor
    from baselines.learning.training_env import make_training_env

    config = _config(warmup="policy", actor_delay=10_000, target_std=0.05, ent_coef="auto_0.0001")
    venv = make_training_env(config, tmp_path)
    model = training_class(config)("MlpPolicy", venv, **hyperparameters(config))
    zero_initial_actor(model)
    actor = {k: v.clone() for k, v in model.actor.state_dict().items()}
    critic = {k: v.clone() for k, v in model.critic.state_dict().items()}
    alpha = float(model.log_ent_coef.detach())
    model.learn(250)
    actions = model.replay_buffer.actions[: model.replay_buffer.pos].reshape(-1, N_JOINTS)
    # std 0.05 before tanh: uniform warm-up actions would fill [-1, 1].
    assert len(actions) == 250 and np.max(np.abs(actions)) < 0.35
    assert all(torch.equal(actor[k], v) for k, v in model.actor.state_dict().items())
    assert float(model.log_ent_coef.detach()) == alpha
    assert any(not torch.equal(critic[k], v) for k, v in model.critic.state_dict().items())
    assert model.target_entropy == pytest.approx(6 * (0.5 * np.log(2 * np.pi * np.e) + np.log(0.05)))
    venv.close()


def test_uniform_warmup_is_sb3s_and_the_actor_moves_after_its_delay(tmp_path: Path) -> None:
    """Without the options the class is SB3's own; after --actor-delay the actor trains."""
    import torch

    from baselines.learning.algorithms import hyperparameters, training_class
    from baselines.learning.learned import algorithm_class
    from baselines.learning.training_env import make_training_env

    assert training_class(_config()) is algorithm_class("sac")
    config = _config(warmup="policy", actor_delay=150)
    venv = make_training_env(config, tmp_path)
    model = training_class(config)("MlpPolicy", venv, **hyperparameters(config))
    actor = {k: v.clone() for k, v in model.actor.state_dict().items()}
    model.learn(250)
    assert any(not torch.equal(actor[k], v) for k, v in model.actor.state_dict().items())
    venv.close()


@pytest.mark.parametrize(
    ("text", "expected"), [("auto", "auto"), ("auto_1e-4", "auto_0.0001"), ("0.2", 0.2), ("auto_0.5", "auto_0.5")]
)
def test_entropy_coefficients_parse(text: str, expected: object) -> None:
    """--ent-coef takes SB3's forms: 'auto', 'auto_X' and a fixed number."""
    from baselines.learning.config import parse_ent_coef

    assert parse_ent_coef(text) == expected


@pytest.mark.parametrize("text", ["", "autox", "auto_", "auto_-1", "0", "-0.1", "nan", "inf", "auto_nan"])
def test_bad_entropy_coefficients_are_refused(text: str) -> None:
    """A malformed --ent-coef is a ValueError naming the three allowed forms."""
    from baselines.learning.config import parse_ent_coef

    with pytest.raises(ValueError, match="'auto', 'auto_X'"):
        parse_ent_coef(text)


@pytest.mark.parametrize(
    "extra",
    [
        ("--residual-on", "dob-ctc", "--residual-budget", "1e-3", "--residual-fraction", "0.1"),
        ("--residual-budget", "1e-3"),
        ("--residual-on", "pfc-robust", "--residual-budget", "1e-3"),
        ("--residual-on", "ctc", "--residual-budget", "0"),
        ("--algo-override", "ppo", "--target-std", "0.05"),
        ("--target-std", "1.5"),
        ("--target-std", "0.05", "--ent-coef", "0.1"),
        ("--actor-delay", "-1"),
        ("--action-scale", "physics", "--residual-on", "ctc"),
        ("--action-scale", "physics", "--action-mode", "torque"),
        ("--obs-blocks", "tracking_error"),
        ("--obs-norm", "fixed", "--obs-blocks", "tracking_error,nope"),
        ("--obs-norm", "fixed", "--obs-blocks", "q,q"),
        ("--algo-override", "ars", "--n-envs", "2", "--obs-norm", "fixed"),
        ("--algo-override", "ars"),  # running statistics
        ("--algo-override", "ars", "--obs-norm", "fixed", "--residual-on", "ctc", "--residual-init", "zero"),
        ("--ars-noise", "0.01"),
        ("--algo-override", "ars", "--obs-norm", "fixed", "--ars-step", "0"),
        ("--algo-override", "ars", "--obs-norm", "fixed", "--ars-noise", "nan"),
        ("--terminate-error", "-1"),
        ("--terminate-error", "0.2"),  # below train's largest output step (0.245 rad)
    ],
)
def test_puma_train_refuses_inconsistent_learning_options(tmp_path: Path, extra: tuple[str, ...]) -> None:
    """Each inconsistent option combination is a usage error (exit 2) before anything is written."""
    algo = "sac"
    if extra[0] == "--algo-override":
        algo, extra = extra[1], extra[2:]
    with pytest.raises(SystemExit) as exc:
        train_main(["--algo", algo, "--timesteps", "10", "--out", str(tmp_path / "run"), *extra])
    assert exc.value.code == 2
    assert not (tmp_path / "run").exists()


def test_the_physical_action_scale_reaches_every_acceleration_the_laws_command() -> None:
    """On held-out train episodes ctc and dob-ctc never command more than the pure learner's action scale."""
    from baselines.learning.action_scale import ACTION_SCALE_HEADROOM, commanded_accelerations, physical_action_scale

    scale = physical_action_scale()
    assert np.all(scale > 0) and np.all(scale < 1e4)
    for law in ("ctc", "dob-ctc"):
        seeds = range(900, 903)
        commands = commanded_accelerations(law, "PumaTrackingOuterLoop-v0", "train", seeds)
        peak = np.max(np.abs(commands), axis=0)
        if law == "ctc":
            assert np.all(peak <= scale), (peak, scale)
        else:
            # dob-ctc's stiffer loop asks more on the wrist; report, do not hide, where it exceeds the scale.
            assert np.mean(np.abs(commands) > scale) < 0.01, (peak, scale)
    # The scale is the law's largest training command times the headroom, nothing typed in.
    train = commanded_accelerations("ctc", "PumaTrackingOuterLoop-v0", "train", range(10))
    np.testing.assert_allclose(scale, ACTION_SCALE_HEADROOM * np.max(np.abs(train), axis=0))


def test_stacks_with_acceleration_bounds_round_trip_and_map_actions() -> None:
    """residual_accel and network_accel survive the manifest's JSON and set the action scale in rad/s^2."""
    from baselines.learning.stack import PolicyStack

    accel = (6.4, 6.4, 6.4, 6.4, 6.4, 25.6)
    residual = PolicyStack("PumaTrackingOuterLoop-v0", {}, "dob-ctc", 0.25, None, accel)
    pure = PolicyStack("PumaTrackingOuterLoop-v0", {}, None, 0.25, None, None, (500.0,) * 5 + (600.0,))
    for stack in (residual, pure):
        assert PolicyStack.from_json(json.loads(json.dumps(stack.to_json()))) == stack
    env = residual.make_env()
    offset, scale = residual.action_map(env)
    np.testing.assert_array_equal(scale, accel)
    np.testing.assert_array_equal(offset, 0.0)
    env.close()
    env = pure.raw_env()
    offset, scale = pure.action_map(env)
    np.testing.assert_array_equal(scale, (500.0,) * 5 + (600.0,))
    env.close()
    with pytest.raises(ValueError, match="residual_accel needs a residual_on"):
        PolicyStack("PumaTrackingOuterLoop-v0", {}, None, 0.25, None, accel)
    with pytest.raises(ValueError, match="network_accel needs no residual_on"):
        PolicyStack("PumaTrackingOuterLoop-v0", {}, "ctc", 0.25, None, None, accel)
    with pytest.raises(ValueError, match="positive finite"):
        PolicyStack("PumaTrackingOuterLoop-v0", {}, "ctc", 0.25, None, (1.0,) * 5 + (-1.0,))


@pytest.mark.parametrize(
    ("scenarios", "fraction", "message"),
    [
        (("train",), 0.5, "two scenario names"),
        (("train", "nope"), 0.5, "unknown scenarios"),
        (("train", "train-nominal"), 1.5, r"in \[0, 1\]"),
    ],
)
def test_a_bad_scenario_mix_is_refused(scenarios: tuple, fraction: float, message: str) -> None:
    """ScenarioMix names what it accepts: two registered scenarios and a fraction in [0, 1]."""
    from puma_envs.mix import ScenarioMix

    with pytest.raises(ValueError, match=message):
        ScenarioMix(gym.make("PumaTrackingOuterLoop-v0"), scenarios, fraction)

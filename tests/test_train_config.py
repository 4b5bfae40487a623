"""puma-train's configuration: one declaration per option, the same checks from the command line and from code."""

from __future__ import annotations

import shlex
from dataclasses import fields
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

from baselines.learning.config import TrainConfig
from baselines.learning.train import parse_args

BASE = {"algo": "sac", "timesteps": 10}

BAD = [
    ({"timesteps": 0}, ["--timesteps", "0"], "--timesteps must be >= 1"),
    ({"residual_fraction": 0.5}, ["--residual-fraction", "0.5"], "--residual-fraction needs --residual-on"),
    ({"residual_cost": 1.0}, ["--residual-cost", "1"], "--residual-cost needs --residual-on"),
    ({"algo": "td3", "ent_coef": 0.1}, ["--algo", "td3", "--ent-coef", "0.1"], "apply to ['sac', 'tqc', 'crossq']"),
    ({"ent_coef": "lots"}, ["--ent-coef", "lots"], "--ent-coef: must be 'auto'"),
    ({"net": "a,b"}, ["--net", "a,b"], "--net must be comma-separated positive integers"),
    ({"net": (0,)}, ["--net", "0"], "--net must be comma-separated positive integers"),
    ({"seed": 900}, ["--seed", "900"], "--seed must be in [0, 899]"),
    ({"algo": "ppo", "seed": 899}, ["--algo", "ppo", "--seed", "899"], "--seed must be in [0, 896]"),
    ({"residual_budget": 1e-3}, ["--residual-budget", "0.001"], "--residual-budget needs --residual-on"),
    ({"nominal_fraction": 1.0}, ["--nominal-fraction", "1"], "--nominal-fraction must be in [0, 1)"),
    ({"vec_env": "native", "residual_on": "ctc"}, ["--vec-env", "native", "--residual-on", "ctc"], "--vec-env native"),
    ({"action_mode": "sideways"}, None, "--action-mode must be one of"),
    ({"target_std": 2.0}, ["--target-std", "2"], "--target-std must be in (0, 1]"),
    ({"algo": "td3", "sde": "on"}, ["--algo", "td3", "--sde", "on"], "--sde on applies to ['ppo', 'sac']"),
    ({"action_center": "feedforward"}, ["--action-center", "feedforward"], "--action-center feedforward and"),
    ({"action_scale": "feedback"}, ["--action-scale", "feedback"], "--action-center feedforward and"),
    ({"init_from": "models/ppo-torque"}, ["--init-from", "models/ppo-torque"], "--init-from must be a student"),
    (
        {"algo": "ppo", "init_from": "models/dagger-ctc-s0"},
        ["--algo", "ppo", "--init-from", "models/dagger-ctc-s0"],
        "--init-from applies to ['sac']",
    ),
    (
        {"init_from": "models/dagger-ctc-s0", "action_repeat": 5},
        ["--init-from", "models/dagger-ctc-s0", "--action-repeat", "5"],
        "--action-repeat must be the student's (10)",
    ),
    ({"init_from": "/nonexistent"}, ["--init-from", "/nonexistent"], "--init-from: "),
]


@pytest.mark.parametrize(("values", "argv", "message"), BAD, ids=[m for _, _, m in BAD])
def test_a_config_built_in_code_raises_the_command_lines_error(
    values: dict, argv: list[str] | None, message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """TrainConfig(...) raises a ValueError whose message is the one puma-train prints for the same options."""
    with pytest.raises(ValueError) as raised:
        TrainConfig(**{**BASE, **values})
    assert message in str(raised.value)
    if argv is None:
        return
    command = ["--algo", "sac", "--timesteps", "10", "--out", "x", *argv]
    with pytest.raises(SystemExit):
        parse_args(command)
    assert str(raised.value) in capsys.readouterr().err


def test_every_field_is_one_option_and_the_recorded_command_rebuilds_the_config(tmp_path: Path) -> None:
    """Each TrainConfig field is a --field-name option; parsing a config's own command gives the config back."""
    config = TrainConfig(
        algo="sac",
        timesteps=1000,
        residual_on="dob-ctc",
        residual_fraction=(0.1, 0.2, 0.3, 0.4, 0.5, 0.6),
        net=(64, 32),
        ent_coef="auto_0.1",
        target_std=0.2,
        n_envs=2,
    )
    words = shlex.split(config.command(tmp_path))
    assert words[0] == "puma-train"
    again, out, _ = parse_args(words[1:])
    assert again == config and out == tmp_path
    flags = {word for word in words if word.startswith("--")}
    given = {f"--{f.name.replace('_', '-')}" for f in fields(TrainConfig) if getattr(config, f.name) is not None}
    assert flags == given | {"--out"}
    assert TrainConfig.from_json(config.to_json()) == config

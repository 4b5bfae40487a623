"""rl-baselines3-zoo: the shipped hyperparameter files load and train."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import puma_envs
from baselines.learning.config import TRAIN_REWARD_WEIGHTS
from puma_envs.env import OBSERVATION_EXTRAS

yaml = pytest.importorskip("yaml")
ROOT = Path(__file__).resolve().parents[1]
FILES = sorted((ROOT / "hyperparams").glob("*.yml"))


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_zoo_files_name_registered_ids_and_puma_train_settings(path: Path) -> None:
    """Every entry is a registered env id and its env_kwargs are puma-train's (one source for the numbers)."""
    entries = yaml.safe_load(path.read_text())
    assert entries
    for env_id, params in entries.items():
        assert env_id in puma_envs.ENV_IDS
        kwargs = params["env_kwargs"]
        assert kwargs["reward_weights"] == TRAIN_REWARD_WEIGHTS
        assert tuple(kwargs["observation_extras"]) == OBSERVATION_EXTRAS
        assert kwargs["action_repeat"] == 10


def test_rl_zoo_trains_a_few_hundred_steps(tmp_path: Path) -> None:
    """python -m rl_zoo3.train with the shipped SAC file trains 300 steps and saves a model."""
    pytest.importorskip("rl_zoo3")
    command = [sys.executable, "-m", "rl_zoo3.train", "--algo", "sac", "--env", "PumaTrackingOuterLoopTrain-v0"]
    command += ["--gym-packages", "puma_envs", "--conf-file", str(ROOT / "hyperparams" / "sac.yml"), "-n", "300"]
    command += ["--log-folder", str(tmp_path), "--eval-freq", "-1", "--seed", "0", "-params", "learning_starts:100"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    result = subprocess.run(command, capture_output=True, text=True, timeout=600, env=env, cwd=tmp_path)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    assert list(tmp_path.glob("sac/PumaTrackingOuterLoopTrain-v0_1/*.zip"))


def test_the_zoo_residual_file_builds_puma_trains_env_bit_for_bit(tmp_path: Path) -> None:
    """hyperparams/sac_residual.yml's wrappers and puma-train's stack give identical episodes on the same seed."""
    pytest.importorskip("rl_zoo3")
    import gymnasium as gym
    import numpy as np
    from rl_zoo3.utils import get_wrapper_class

    from baselines.learning.algorithms import gaussian_entropy
    from baselines.learning.train import parse_args
    from baselines.learning.training_env import make_training_env

    command = "--algo sac --residual-on dob-ctc --residual-budget 1e-3 --nominal-fraction 0.25 --residual-cost 0.05"
    config, _, _ = parse_args([*command.split(), "--timesteps", "10", "--out", str(tmp_path)])
    params = yaml.safe_load((ROOT / "hyperparams" / "sac_residual.yml").read_text())["PumaTrackingOuterLoopTrain-v0"]
    assert params["target_entropy"] == gaussian_entropy(0.05)
    zoo = get_wrapper_class(params)(gym.make("PumaTrackingOuterLoopTrain-v0", **params["env_kwargs"]))
    ours = make_training_env(config, tmp_path).envs[0]
    rng = np.random.default_rng(0)
    for seed in (3, 4, 5, 6):  # the mix draws nominal and train episodes among these
        a, b = zoo.reset(seed=seed), ours.reset(seed=seed)
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1]["schedule"] == b[1]["schedule"]
        done = False
        while not done:
            action = rng.uniform(-1.2, 1.2, 6).astype(np.float32)
            oa, ra, ta, tra, ia = zoo.step(action)
            ob, rb, tb, trb, ib = ours.step(action)
            np.testing.assert_array_equal(oa, ob)
            assert (ra, ta, tra) == (rb, tb, trb)
            assert ia["reward_residual"] == ib["reward_residual"]
            done = ta or tra

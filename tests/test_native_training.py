"""SB3 on the native vector env: NativeVecEnv acts as DummyVecEnv of the same single envs; PPO learns the same."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

import puma_envs  # noqa: F401  (registers the environments)
from baselines.learning.vec_env import NativeVecEnv, unbatch_infos
from puma_envs.vector import PumaTrackingVectorEnv
from tests.test_learning import _config


def _pairs(values: Any, expected: Any, where: str) -> None:
    a, e = np.asarray(values), np.asarray(expected)
    assert a.shape == e.shape and a.tobytes() == e.astype(a.dtype).tobytes(), where


def test_native_vec_env_steps_as_dummy_vec_env_with_same_step_autoreset() -> None:
    """Observations, rewards, dones, terminal observations, truncation flags and infos equal DummyVecEnv's."""
    kwargs = {"scenario": "paper-output-disturbance", "action_repeat": 9}
    n = 3
    dummy = DummyVecEnv([lambda: gym.make("PumaTrackingOuterLoop-v0", **kwargs) for _ in range(n)])
    native = NativeVecEnv(PumaTrackingVectorEnv(n, action_mode="outer_loop", **kwargs))
    for venv in (dummy, native):
        venv.seed(21)
    _pairs(native.reset(), dummy.reset(), "reset")
    for i in range(n):
        assert native.reset_infos[i]["episode_digest"] == dummy.reset_infos[i]["episode_digest"]
    rng = np.random.default_rng(0)
    high = native.action_space.high
    dones_seen = [0, 0]
    for t in range(700):
        # Arm 2 is pushed hard enough to diverge now and then; arms 0 and 1 run to their time limit.
        actions = (rng.uniform(-1, 1, (n, 6)) * 2.0 + np.array([0.0, 0.0, 0.6])[:, None] * high).astype(np.float32)
        d_obs, d_rew, d_done, d_infos = dummy.step(actions)
        n_obs, n_rew, n_done, n_infos = native.step(actions)
        _pairs(n_obs, d_obs, f"step {t}: observations")
        _pairs(n_rew, d_rew, f"step {t}: rewards")
        _pairs(n_done, d_done, f"step {t}: dones")
        for i in range(n):
            assert n_infos[i].keys() == d_infos[i].keys(), f"step {t}, env {i}"
            for key, value in d_infos[i].items():
                if key not in ("trace", "reward_terms", "termination_reason"):
                    _pairs(n_infos[i][key], value, f"step {t}, env {i}: {key}")
            if d_done[i]:
                dones_seen[int(d_infos[i]["TimeLimit.truncated"])] += 1
                assert native.reset_infos[i]["episode_digest"] == dummy.reset_infos[i]["episode_digest"]
    assert dones_seen[0] >= 1 and dones_seen[1] >= 2, dones_seen
    native.close()
    dummy.close()


def test_ppo_through_the_native_adapter_learns_exactly_what_it_learns_through_dummy_vec_env(tmp_path: Path) -> None:
    """Two PPO rollouts and updates on 4 envs, same seeds: every weight equal, via NativeVecEnv or DummyVecEnv."""
    import torch

    from baselines.learning.algorithms import hyperparameters
    from baselines.learning.learned import algorithm_class
    from baselines.learning.training_env import make_training_env

    weights = []
    for vec_env in ("native", "dummy"):
        config = _config(
            algo="ppo",
            action_mode="torque",
            residual_on=None,
            residual_budget=None,
            residual_init="default",
            n_envs=4,
            vec_env=vec_env,
        )
        venv = make_training_env(config, tmp_path / vec_env)
        is_native = "NativeVecEnv" in repr(type(venv.venv)) if hasattr(venv, "venv") else False
        assert is_native == (vec_env == "native")
        params = {**hyperparameters(config), "n_steps": 128, "batch_size": 128}
        model = algorithm_class("ppo")("MlpPolicy", venv, **params)
        model.learn(2 * 128 * 4)
        weights.append({k: v.clone() for k, v in model.policy.state_dict().items()})
        venv.close()
    assert weights[0].keys() == weights[1].keys()
    assert all(torch.equal(weights[0][k], weights[1][k]) for k in weights[0])


def test_unbatch_infos_gives_each_env_only_its_own_keys() -> None:
    """A batched info becomes one dict per env with exactly the keys whose mask is set, nested dicts included."""
    infos = {
        "a": np.array([1.0, 2.0]),
        "_a": np.array([True, False]),
        "d": {"x": np.array([3, 4]), "_x": np.array([True, True])},
        "_d": np.array([False, True]),
    }
    assert unbatch_infos(infos, 2) == [{"a": 1.0}, {"d": {"x": 4}}]
    assert unbatch_infos(infos, 2, keys=("d",)) == [{}, {"d": {"x": 4}}]


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--vec-env", "native", "--residual-on", "ctc"], "residual stack"),
        (["--vec-env", "native", "--nominal-fraction", "0.2"], "nominal-fraction"),
        (["--n-envs", "0"], "--n-envs must be in"),
        (["--n-envs", "2000"], "--n-envs must be in"),
    ],
)
def test_puma_train_refuses_what_the_native_env_cannot_run(
    extra: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """--vec-env native with a residual or a scenario mix, or an --n-envs out of range, is a usage error naming why."""
    from baselines.learning.train import parse_args

    with pytest.raises(SystemExit) as exc:
        parse_args(["--algo", "ppo", "--timesteps", "10", "--out", "x", *extra])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_auto_picks_native_only_where_it_runs_and_pays() -> None:
    """--vec-env auto: native for a pure learner from NATIVE_MIN_ENVS envs on; DummyVecEnv below or for a residual."""
    from baselines.learning.config import NATIVE_MIN_ENVS

    base = {"residual_on": None, "residual_budget": None, "residual_init": "default"}
    assert not _config(algo="ppo", **base).native  # PPO's default 4 envs: the single envs are as fast
    assert not _config(algo="sac", **base).native  # one env
    assert _config(algo="ppo", n_envs=NATIVE_MIN_ENVS, **base).native
    assert not _config(algo="ppo", n_envs=16).native  # a residual stack
    assert _config(algo="sac", n_envs=1, vec_env="native", **base).native


def test_puma_train_on_the_native_env_trains_resumes_and_logs_every_env(tmp_path: Path) -> None:
    """puma-train --n-envs 8 --vec-env native: trains, resumes to a larger --timesteps, monitors every env."""
    from baselines.learning.manifest import read_manifest
    from baselines.learning.train import main as train_main
    from baselines.learning.training_env import NATIVE_MONITOR

    args = ["--algo", "ppo", "--action-mode", "torque", "--n-envs", "8", "--vec-env", "native", "--out", str(tmp_path)]
    # One PPO rollout is 512 steps x 8 envs = 4096 steps.
    tiny = ["--net", "16,16", "--validation-episodes", "1", "--no-progress", "--eval-every", "4096"]
    assert train_main([*args, "--timesteps", "4096", *tiny, "--checkpoint-every", "4096"]) == 0
    first = (tmp_path / f"{NATIVE_MONITOR}.monitor.csv").read_text().splitlines()
    assert train_main([*args, "--timesteps", "8192", *tiny, "--checkpoint-every", "4096"]) == 0
    manifest = read_manifest(tmp_path)
    assert manifest["total_timesteps"] >= 8192 and manifest["resumes"] == 1
    assert manifest["config"]["n_envs"] == 8 and "--n-envs 8 --vec-env native" in manifest["command"]
    lines = (tmp_path / f"{NATIVE_MONITOR}.monitor.csv").read_text().splitlines()
    # The resumed run appended to the same file; episodes of several envs are in it.
    assert lines[: len(first)] == first and len(lines) > len(first)
    assert not (tmp_path / "monitor_0.monitor.csv").exists()
    assert (tmp_path / "training_curve.png").stat().st_size > 1000


def test_native_vec_env_takes_seeds_and_options_and_refuses_calls_that_would_leave_the_batch() -> None:
    """seed() and set_options() reach every arm; per-env options, env_method and set_attr are refused, naming why."""
    from puma_envs.env import PumaTrackingEnv

    native = NativeVecEnv(PumaTrackingVectorEnv(2))
    native.seed(5)
    native.set_options({"scenario": "train"})
    obs = native.reset()
    single = PumaTrackingEnv()
    expected, _ = single.reset(seed=6, options={"scenario": "train"})
    _pairs(obs[1], expected, "arm 1: seed 5 + 1 on train")
    native.set_options([{}, {"scenario": "robustness"}])
    with pytest.raises(ValueError, match="same options"):
        native.reset()
    with pytest.raises(AttributeError, match="cannot call 'reset'"):
        native.env_method("reset")
    with pytest.raises(AttributeError, match="cannot set"):
        native.set_attr("scenario", "train")
    assert native.get_attr("render_mode") == [None, None]
    native.close()
    single.close()


def test_a_feedforward_centred_action_is_the_reference_acceleration_plus_the_scaled_network_action() -> None:
    """action_center='feedforward': a = 0 applies qdd_ref; the native adapter steps as DummyVecEnv of the wrappers."""
    from baselines.learning.stack import PolicyStack

    kwargs = {"scenario": "train", "action_repeat": 10}
    stack = PolicyStack("PumaTrackingOuterLoop-v0", kwargs, network_accel=(50.0,) * 6, action_center="feedforward")
    raw, wrapped = gym.make(stack.env_id, **kwargs), stack.network_env(gym.make(stack.env_id, **kwargs))
    obs, _ = raw.reset(seed=5)
    wrapped.reset(seed=5)
    qdd_ref = raw.unwrapped.obs_slices["qdd_ref"]
    for a in (np.zeros(6), np.full(6, 0.5)):
        expected, *_ = raw.step(obs[qdd_ref] + 50.0 * a)
        got, *_ = wrapped.step(a.astype(np.float32))
        np.testing.assert_array_equal(got, expected)
        obs = expected
    n = 3
    dummy = DummyVecEnv([lambda: stack.network_env(gym.make(stack.env_id, **kwargs)) for _ in range(n)])
    vector = PumaTrackingVectorEnv(n, action_mode="outer_loop", **kwargs)
    native = NativeVecEnv(vector, stack.action_map(vector.envs[0]), center=stack.center(vector.envs[0]))
    for venv in (dummy, native):
        venv.seed(8)
    _pairs(native.reset(), dummy.reset(), "reset")
    rng = np.random.default_rng(1)
    for t in range(120):
        actions = rng.uniform(-1, 1, (n, 6)).astype(np.float32)
        d_obs, d_rew, d_done, _ = dummy.step(actions)
        n_obs, n_rew, n_done, _ = native.step(actions)
        _pairs(n_obs, d_obs, f"step {t}: observations")
        _pairs(n_rew, d_rew, f"step {t}: rewards")
        _pairs(n_done, d_done, f"step {t}: dones")
    for env in (native, dummy, raw, wrapped):
        env.close()

"""The RL training task's options: fixed observation scales and puma-train's paired ARS."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from baselines.learning.algorithms import hyperparameters, policy_name, training_class
from baselines.learning.config import TrainConfig
from baselines.learning.learned import ObservationNormalizer
from baselines.learning.observation_scale import FixedNormalize, fixed_normalize, fixed_statistics
from baselines.learning.training_env import make_training_env
from puma_envs.constants import N_JOINTS

BLOCKS = ("tracking_error", "error_integral")


def _config(**changes: object) -> TrainConfig:
    options: dict[str, object] = {
        "algo": "ars",
        "timesteps": 10,
        "action_scale": "feedback",
        "action_center": "feedforward",
        "obs_norm": "fixed",
        "obs_blocks": BLOCKS,
    }
    return TrainConfig(**{**options, **changes})  # type: ignore[arg-type]


def _fixed_venv(config: TrainConfig, out: Path) -> FixedNormalize:
    return fixed_normalize(make_training_env(config, out), config.stack(), config.obs_blocks)


def test_fixed_scales_put_a_centiradian_error_at_one_unit_and_hide_the_unchosen_blocks(tmp_path: Path) -> None:
    """--obs-norm fixed: 1e-2 rad of error and 1e-3 rad s of integral are 1, unchosen blocks 0, frozen, as evaluated."""
    config = _config()
    venv = _fixed_venv(config, tmp_path)
    layout = venv.venv.envs[0].unwrapped.obs_slices  # type: ignore[attr-defined]
    obs = np.zeros(venv.observation_space.shape)
    obs[layout["q"]] = 1.0
    error = layout["tracking_error"]
    obs[error.start : error.start + N_JOINTS] = 1e-2
    obs[error.start + N_JOINTS : error.start + 2 * N_JOINTS] = -0.1
    obs[layout["error_integral"]] = 1e-3
    z = venv.normalize_obs(obs[None])[0]
    np.testing.assert_allclose(z[error.start : error.start + N_JOINTS], 1.0, rtol=1e-4)
    np.testing.assert_allclose(z[error.start + N_JOINTS : error.start + 2 * N_JOINTS], -1.0, rtol=1e-4)
    np.testing.assert_allclose(z[layout["error_integral"]], 1.0, rtol=1e-2)  # the 1e-8 epsilon: 0.5 %
    np.testing.assert_array_equal(z[layout["q"]], 0.0)
    assert np.count_nonzero(venv.keep) == N_JOINTS * (2 + 3) + N_JOINTS
    # Evaluation's frozen normalizer, through its JSON, is training's transform.
    frozen = ObservationNormalizer.from_json(
        json.loads(json.dumps(ObservationNormalizer.from_vec_normalize(venv).to_json()))
    )
    np.testing.assert_allclose(frozen(obs), z, rtol=1e-6, atol=1e-7)  # VecNormalize hands float32
    # Stepping does not move fixed statistics.
    before = venv.obs_rms.var.copy()  # type: ignore[union-attr]
    venv.reset()
    venv.step(np.zeros((1, N_JOINTS)))
    np.testing.assert_array_equal(venv.obs_rms.var, before)  # type: ignore[union-attr]
    venv.close()


def test_an_unknown_block_is_refused_with_the_blocks_there_are() -> None:
    """fixed_statistics names the env's blocks when asked for one it does not have."""
    env = _config().stack().make_env()
    with pytest.raises(ValueError, match=r"choose from \['q', 'qd'"):
        fixed_statistics(env, ("velocity",))
    env.close()


def test_paired_ars_plays_each_directions_two_candidates_on_one_episode(tmp_path: Path) -> None:
    """w + d_k and w - d_k meet one episode: equal weights give equal returns within a pair, and pairs differ."""
    config = _config(nominal_fraction=0.3)
    venv = _fixed_venv(config, tmp_path)
    model = training_class(config)(policy_name(config), venv, **hyperparameters(config))
    model.n_delta, model.pop_size = 3, 6
    _, callback = model._setup_learn(total_timesteps=10)
    gains = torch.zeros(model.n_params)
    gains[0] = -0.5  # some feedback on joint 1's error, so the episodes run on
    returns = model.evaluate_candidates(gains.repeat(6, 1), callback, None).numpy()
    np.testing.assert_array_equal(returns[:3], returns[3:])
    assert len(set(returns[:3].tolist())) == 3
    venv.close()


def test_a_loaded_ars_model_resumes_its_search_from_its_weights(tmp_path: Path) -> None:
    """sb3-contrib's load() zeroes ARS's search point; puma-train's ARS restarts from the loaded parameters."""
    config = _config()
    venv = _fixed_venv(config, tmp_path)
    cls = training_class(config)
    model = cls(policy_name(config), venv, **hyperparameters(config))
    vector = torch.linspace(-1.0, 1.0, model.n_params)
    model.policy.load_from_vector(vector)
    model.save(tmp_path / "model.zip")
    loaded = cls.load(tmp_path / "model.zip", env=venv, device="cpu")
    loaded._setup_learn(total_timesteps=10)
    torch.testing.assert_close(loaded.weights, vector)
    venv.close()


def _two_arms(vec_env: str, **shaping: object) -> TrainConfig:
    """A pure PPO learner's config on two arms of ``vec_env``, with the training-episode options given."""
    options: dict[str, object] = {"algo": "ppo", "timesteps": 10, "action_scale": "feedback"}
    options |= {"action_center": "feedforward", "vec_env": vec_env, "n_envs": 2}
    return TrainConfig(**options, **shaping)  # type: ignore[arg-type]


@pytest.mark.parametrize("vec_env", ["dummy", "native"])
def test_terminate_error_shapes_the_training_episodes_only(tmp_path: Path, vec_env: str) -> None:
    """--terminate-error ends training episodes at the threshold; the stack that validation, manifests and
    evaluation build keeps the env's default."""
    config = _two_arms(vec_env, terminate_error=0.3)
    assert "terminate_error" not in config.stack().env_kwargs
    venv = make_training_env(config, tmp_path)
    venv.reset()
    reasons: list[str] = []
    for _ in range(400):
        _, _, dones, infos = venv.step(np.zeros((2, N_JOINTS), dtype=np.float32))
        ended = [info for info, done in zip(infos, dones, strict=True) if done]
        assert not any(info.get("TimeLimit.truncated") for info in ended), "ended by the clock, not the threshold"
        reasons += [info.get("termination_reason") for info in ended]
        if len(reasons) >= 2:
            break
    assert len(reasons) >= 2
    if vec_env == "dummy":
        assert all("beyond terminate_error 0.3 rad" in str(r) for r in reasons)
    else:  # NativeVecEnv passes on the monitor's keys only: ask the arms' shared config
        assert venv.venv.vector.config.terminate_error == 0.3  # type: ignore[attr-defined]
    venv.close()


@pytest.mark.parametrize("vec_env", ["dummy", "native"])
def test_the_kernel_reward_shapes_the_training_episodes_only(tmp_path: Path, vec_env: str) -> None:
    """--reward kernel makes a training step near the reference pay (a positive reward, the cost's is negative);
    the stack that validation, manifests and evaluation build keeps the env's cost."""
    config = _two_arms(vec_env, reward="kernel")
    assert "reward" not in config.stack().env_kwargs
    venv = make_training_env(config, tmp_path)
    venv.reset()
    # The arms start on the reference: the first step's error is small.
    assert np.all(venv.step(np.zeros((2, N_JOINTS), dtype=np.float32))[1] > 0.0)
    baseline = make_training_env(dataclasses.replace(config, reward="cost"), tmp_path / "cost")
    baseline.reset()
    assert np.all(baseline.step(np.zeros((2, N_JOINTS), dtype=np.float32))[1] < 0.0)
    venv.close()
    baseline.close()


def test_the_ars_noise_and_step_options_reach_the_algorithm(tmp_path: Path) -> None:
    """--ars-noise and --ars-step are sb3-contrib's delta_std and learning_rate of the model built."""
    config = _config(ars_noise=0.003, ars_step=0.004)
    venv = _fixed_venv(config, tmp_path)
    model = training_class(config)(policy_name(config), venv, **hyperparameters(config))
    assert model.delta_std_schedule(1.0) == 0.003 and model.lr_schedule(1.0) == 0.004
    venv.close()


def test_an_ars_checkpoint_waits_for_the_iterations_end() -> None:
    """A checkpoint due inside an ARS iteration is taken at the next rollout's start, between iterations."""
    from types import SimpleNamespace

    from baselines.learning.callbacks import CheckpointCallback

    calls: list[int] = []
    model = SimpleNamespace(num_timesteps=0)
    hook = CheckpointCallback(100, 100, lambda m: calls.append(m.num_timesteps), at_rollout_start=True)
    hook.model = model  # type: ignore[assignment]
    model.num_timesteps = 150
    hook._on_step()
    assert calls == []
    hook._on_rollout_start()
    assert calls == [150] and hook.next_call == 200
    every_step = CheckpointCallback(100, 100, lambda m: calls.append(-m.num_timesteps))
    every_step.model = model  # type: ignore[assignment]
    every_step._on_step()
    assert calls == [150, -150]

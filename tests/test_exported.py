"""The fixed-order float64 evaluation of a learned policy (baselines.learning.exported) is the network's own action."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("sb3_contrib")

import sb3_contrib
import stable_baselines3 as sb3
import torch

from baselines.learning.exported import FIXED_ORDER, TORCH, fixed_order, numerics_of


def _small(**extra: object) -> dict[str, object]:
    """Small actor networks (a fresh dict each time: SB3 writes into the policy_kwargs it is given)."""
    return {"net_arch": [32, 16], **extra}


MODELS = {
    "sac": lambda env: sb3.SAC("MlpPolicy", env, policy_kwargs=_small()),
    "sac-gsde": lambda env: sb3.SAC("MlpPolicy", env, use_sde=True, policy_kwargs=_small()),
    "td3": lambda env: sb3.TD3("MlpPolicy", env, policy_kwargs=_small()),
    "ppo": lambda env: sb3.PPO("MlpPolicy", env, policy_kwargs=_small()),
    "ppo-relu": lambda env: sb3.PPO("MlpPolicy", env, policy_kwargs=_small(activation_fn=torch.nn.ReLU)),
    "ppo-gsde-squashed": lambda env: sb3.PPO("MlpPolicy", env, use_sde=True, policy_kwargs=_small(squash_output=True)),
    "a2c-elu": lambda env: sb3.A2C("MlpPolicy", env, policy_kwargs=_small(activation_fn=torch.nn.ELU)),
    "tqc": lambda env: sb3_contrib.TQC("MlpPolicy", env, policy_kwargs=_small()),
    "crossq": lambda env: sb3_contrib.CrossQ("MlpPolicy", env, policy_kwargs=_small()),
    "ars-linear": lambda env: sb3_contrib.ARS("LinearPolicy", env, policy_kwargs={"with_bias": True}),
    "ars-mlp-squashed": lambda env: sb3_contrib.ARS("MlpPolicy", env, policy_kwargs=_small()),
}


def _perturbed(model: object) -> None:
    """Move every parameter and buffer off its initial value, so biases, norms and scales all matter."""
    generator = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for tensor in [*model.policy.parameters(), *model.policy.buffers()]:  # type: ignore[attr-defined]
            if tensor.dtype.is_floating_point:
                tensor.add_(0.3 * torch.randn(tensor.shape, generator=generator))
                if tensor.ndim == 1 and (tensor < 0).any():
                    tensor.abs_()  # running variances stay positive


@pytest.mark.parametrize("kind", sorted(MODELS))
def test_the_fixed_order_pass_gives_the_networks_deterministic_action(kind: str) -> None:
    """For each covered algorithm, the float64 pass agrees with SB3's float32 predict to float32 rounding."""
    env = gym.make("Pendulum-v1")
    model = MODELS[kind](env)
    _perturbed(model)
    model.policy.set_training_mode(False)
    wrapped = fixed_order(model)
    assert numerics_of(wrapped) == FIXED_ORDER
    obs = np.random.default_rng(1).uniform(-2.0, 2.0, (64, 3))
    expected, _ = model.predict(obs, deterministic=True)
    actual, state = wrapped.predict(obs, deterministic=True)
    assert state is None and actual.shape == expected.shape == (64, 1)
    np.testing.assert_allclose(actual, expected, rtol=1e-5, atol=2e-5)
    single, _ = wrapped.predict(obs[0], deterministic=True)
    assert single.shape == (1,) and single[0] == actual[0, 0]
    assert np.all(actual >= -2.0) and np.all(actual <= 2.0)  # inside Pendulum's action box
    env.close()


def test_an_untranslated_network_keeps_torchs_predict_and_says_so() -> None:
    """A policy with a layer the export does not cover (here GELU) is evaluated by torch, labelled as such."""

    env = gym.make("Pendulum-v1")
    model = sb3.SAC("MlpPolicy", env, policy_kwargs=_small(activation_fn=torch.nn.GELU))
    assert fixed_order(model) is model
    assert numerics_of(model) == TORCH
    env.close()


def test_stochastic_calls_go_to_sb3() -> None:
    """Only deterministic actions take the fixed-order pass; sampling stays SB3's."""
    env = gym.make("Pendulum-v1")
    model = sb3.SAC("MlpPolicy", env, policy_kwargs=_small(), seed=0)
    wrapped = fixed_order(model)
    obs = np.zeros(3)
    draws = {float(wrapped.predict(obs, deterministic=False)[0][0]) for _ in range(5)}
    assert len(draws) > 1
    env.close()

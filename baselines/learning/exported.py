"""A learned policy's deterministic action from a fixed-order float64 pass of its network.

torch's CPU kernels choose their summation order and vector width by CPU
vendor and instruction set (MKL, oneDNN), so the same float32 network gives
actions that differ in the last bits from one machine to the next, and a
chaotic episode amplifies them into a different result. Evaluation therefore
does not call torch: :func:`export` copies the actor's weights to float64
numpy arrays once, and :class:`FixedOrderNetwork` evaluates them with the
fixed-order sums of :mod:`puma_envs.numerics` (each output a left-to-right
sum over the layer's inputs) and :mod:`math`'s functions for the
activations. The result is the same on every x86-64 CPU with AVX2 and FMA,
and is closer to the network's real-number value than float32 is.

Covered: SB3's and sb3-contrib's MLP actors of SAC, TD3, TQC, CrossQ (Batch
Renorm in evaluation mode), PPO/A2C (``ActorCriticPolicy``, Gaussian or
gSDE) and ARS (linear or MLP, squashed or clipped), on flat ``Box`` observations, with the layers in :data:`LAYERS`.
Anything else raises :class:`UnsupportedNetworkError`; the loaders then keep
torch's ``predict`` and say so (``numerics == "torch"``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from puma_envs import numerics

Layer = Callable[[np.ndarray], np.ndarray]

FIXED_ORDER = "fixed-order-float64"
"""The ``numerics`` label of a policy evaluated by :class:`FixedOrderNetwork`."""

TORCH = "torch"
"""The ``numerics`` label of a policy evaluated by torch (its result depends on the CPU)."""

_expm1 = numerics.elementwise(math.expm1)


class UnsupportedNetworkError(ValueError):
    """The policy's network has a part :func:`export` does not translate (the message names it)."""


@dataclass(frozen=True)
class Linear:
    """y = sum_j W[:, j] x[j] (left to right) + b, in float64; W (out, in), b (out,)."""

    weight: np.ndarray
    bias: np.ndarray | None

    def __call__(self, x: np.ndarray) -> np.ndarray:
        # (n, 1, in) * (out, in) -> (n, out, in), summed over the inputs in a fixed order.
        y = numerics.total(x[:, None, :] * self.weight)
        return y + self.bias if self.bias is not None else y


def _relu(x: np.ndarray) -> np.ndarray:
    return np.maximum(x, 0.0)


def _tanh(x: np.ndarray) -> np.ndarray:
    return numerics.tanh(x)


def _identity(x: np.ndarray) -> np.ndarray:
    return x


@dataclass(frozen=True)
class _Elu:
    alpha: float

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return np.where(x > 0.0, x, self.alpha * _expm1(np.minimum(x, 0.0)))


@dataclass(frozen=True)
class _LeakyRelu:
    slope: float

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return np.where(x >= 0.0, x, self.slope * x)


@dataclass(frozen=True)
class _Clip:
    low: float
    high: float

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return np.clip(x, self.low, self.high)


@dataclass(frozen=True)
class _Renorm:
    """Batch Renorm in evaluation mode: (x - mean) / sqrt(var + eps), then scale and bias."""

    mean: np.ndarray
    std: np.ndarray
    scale: np.ndarray | None
    bias: np.ndarray | None

    def __call__(self, x: np.ndarray) -> np.ndarray:
        y = (x - self.mean) / self.std
        return self.scale * y + self.bias if self.scale is not None and self.bias is not None else y


def _array(tensor: Any) -> np.ndarray:
    return np.asarray(tensor.detach().cpu().numpy(), dtype=np.float64)


def _renorm(module: Any) -> Layer:
    std = np.sqrt(_array(module.ra_var) + float(module.eps))
    scale, bias = (_array(module.scale), _array(module.bias)) if module.affine else (None, None)
    return _Renorm(_array(module.ra_mean), std, scale, bias)


_TRANSLATIONS: dict[str, Callable[[Any], Layer]] = {
    "Linear": lambda m: Linear(_array(m.weight), _array(m.bias) if m.bias is not None else None),
    "BatchRenorm1d": _renorm,
    "ReLU": lambda m: _relu,
    "Tanh": lambda m: _tanh,
    "Identity": lambda m: _identity,
    "Dropout": lambda m: _identity,  # evaluation mode
    "Flatten": lambda m: _identity,  # observations reach the network flat already
    "ELU": lambda m: _Elu(float(m.alpha)),
    "LeakyReLU": lambda m: _LeakyRelu(float(m.negative_slope)),
    "Hardtanh": lambda m: _Clip(float(m.min_val), float(m.max_val)),
}
"""How each torch module type becomes a layer."""

LAYERS = tuple(_TRANSLATIONS)
"""torch module types :func:`export` translates (``Sequential`` of them included)."""


def _layers(module: Any, where: str) -> list[Layer]:
    """The translated layers of a torch module (a Sequential is flattened)."""
    type_name = type(module).__name__
    if type_name == "Sequential":
        return [layer for i, child in enumerate(module) for layer in _layers(child, f"{where}[{i}]")]
    translate = _TRANSLATIONS.get(type_name)
    if translate is None:
        raise UnsupportedNetworkError(f"{where} is a {type_name}; the fixed-order evaluation translates {LAYERS}")
    return [translate(module)]


@dataclass(frozen=True)
class FixedOrderNetwork:
    """The deterministic action of an exported actor, in the action space's units (SB3 ``predict``'s).

    Attributes:
        layers: Observation -> pre-squash action, applied in order to (n, obs_dim) float64.
        squash: tanh on the network's output, then the [-1, 1] -> [low, high] map (SAC, TD3 and
            squashed gSDE policies); otherwise the output is clipped to [low, high] (PPO).
        low: The action space's lower bound, shape (action_dim,).
        high: Its upper bound.
    """

    layers: tuple[Layer, ...]
    squash: bool
    low: np.ndarray
    high: np.ndarray

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        """Actions (n, action_dim) for observations (n, obs_dim), float64 throughout."""
        x = np.asarray(observation, dtype=np.float64)
        for layer in self.layers:
            x = layer(x)
        if self.squash:
            # SB3's unscale_action: low + (a + 1) (high - low) / 2 with a = tanh(mean).
            return self.low + 0.5 * (numerics.tanh(x) + 1.0) * (self.high - self.low)
        return np.clip(x, self.low, self.high)


def _features(policy: Any, extractor: Any) -> list[Layer]:
    if type(extractor).__name__ != "FlattenExtractor":
        raise UnsupportedNetworkError(
            f"the features extractor is a {type(extractor).__name__}; the fixed-order evaluation takes flat"
            " Box observations (FlattenExtractor)"
        )
    if len(policy.observation_space.shape) != 1:
        raise UnsupportedNetworkError(
            f"observations of shape {policy.observation_space.shape}; only flat ones are translated"
        )
    return []


def export(model: Any) -> FixedOrderNetwork:
    """Translate an SB3 model's deterministic actor (see the module docstring for what is covered).

    Raises:
        UnsupportedNetworkError: Naming the part that is not translated.
    """
    policy = model.policy
    space = policy.action_space
    if type(space).__name__ != "Box" or type(policy.observation_space).__name__ != "Box":
        raise UnsupportedNetworkError("the fixed-order evaluation covers Box observations and Box actions")
    low, high = np.asarray(space.low, dtype=np.float64), np.asarray(space.high, dtype=np.float64)
    policy_type = type(policy).__name__
    actor = getattr(policy, "actor", None)
    if actor is not None and hasattr(actor, "latent_pi"):  # SAC, TQC, CrossQ
        layers = _features(policy, actor.features_extractor)
        layers += _layers(actor.latent_pi, "actor.latent_pi") + _layers(actor.mu, "actor.mu")
        return FixedOrderNetwork(tuple(layers), True, low, high)
    if actor is not None and hasattr(actor, "mu"):  # TD3, DDPG: mu ends in its own Tanh
        layers = _features(policy, actor.features_extractor) + _layers(actor.mu, "actor.mu")
        if not layers or layers[-1] is not _tanh:
            raise UnsupportedNetworkError("a TD3/DDPG actor whose mu does not end in Tanh")
        return FixedOrderNetwork(tuple(layers[:-1]), True, low, high)
    if policy_type in ("ARSPolicy", "ARSLinearPolicy"):  # sb3-contrib's ARS: features -> action_net
        layers = _features(policy, policy.features_extractor) + _layers(policy.action_net, "action_net")
        if policy.squash_output:  # create_mlp ended the net in Tanh; the squash applies it
            if not layers or layers[-1] is not _tanh:
                raise UnsupportedNetworkError("a squashed ARS policy whose action_net does not end in Tanh")
            return FixedOrderNetwork(tuple(layers[:-1]), True, low, high)
        return FixedOrderNetwork(tuple(layers), False, low, high)
    if hasattr(policy, "mlp_extractor") and hasattr(policy, "action_net"):  # PPO, A2C
        if type(policy.action_dist).__name__ not in ("DiagGaussianDistribution", "StateDependentNoiseDistribution"):
            raise UnsupportedNetworkError(f"a {type(policy.action_dist).__name__} action distribution")
        layers = _features(policy, getattr(policy, "pi_features_extractor", policy.features_extractor))
        layers += _layers(policy.mlp_extractor.policy_net, "mlp_extractor.policy_net")
        layers += _layers(policy.action_net, "action_net")
        return FixedOrderNetwork(tuple(layers), bool(policy.squash_output), low, high)
    raise UnsupportedNetworkError(f"a {policy_type} (recurrent and other policies are evaluated by torch)")


class FixedOrderModel:
    """An SB3 model whose deterministic ``predict`` runs :class:`FixedOrderNetwork`; stochastic calls go to SB3.

    Args:
        model: The SB3 model.
        network: Its export (:func:`export`).
    """

    numerics = FIXED_ORDER

    def __init__(self, model: Any, network: FixedOrderNetwork) -> None:
        self.model = model
        self.network = network
        self._obs_shape = tuple(model.observation_space.shape)

    def __getattr__(self, name: str) -> Any:
        # Everything but predict (policy, action_space, ...) is the SB3 model's.
        return getattr(self.model, name)

    def predict(
        self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = False
    ) -> Any:
        """SB3's ``predict``: (action_dim,) for one observation, (n, action_dim) for a batch, and no state."""
        if not deterministic:
            return self.model.predict(observation, state, episode_start, deterministic)
        obs = np.asarray(observation, dtype=np.float64)
        single = obs.shape == self._obs_shape
        actions = self.network(obs.reshape((-1, *self._obs_shape)))
        return (actions[0] if single else actions), None


def fixed_order(model: Any) -> Any:
    """``model`` with a fixed-order deterministic ``predict`` where :func:`export` covers it, else as it is."""
    try:
        return FixedOrderModel(model, export(model))
    except UnsupportedNetworkError:
        return model


def numerics_of(model: Any) -> str:
    """How a (possibly wrapped) model computes its actions: :data:`FIXED_ORDER` or :data:`TORCH`."""
    return str(getattr(model, "numerics", TORCH))


def evaluation_setup() -> dict[str, str]:
    """The numeric setup of an evaluation: numpy's, the BLAS's and the C library's, torch's CPU path and MKL mode.

    Recorded in every manifest's ``versions``: with the fixed-order evaluation the
    torch entries do not change a replayed episode, but they say where the
    training's own (torch) numbers came from.
    """
    import os

    import torch

    setup = numerics.numeric_setup()
    setup["torch_cpu_capability"] = str(torch.backends.cpu.get_cpu_capability())
    setup["mkl"] = os.environ.get("MKL_CBWR", "default") if torch.backends.mkl.is_available() else "not used"
    setup["policy_evaluation"] = FIXED_ORDER
    return setup

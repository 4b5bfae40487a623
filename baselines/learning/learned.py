"""Learned policies behind SB3's ``predict``, on raw observations and raw actions.

A model directory (``models/<name>/``) holds ``model.zip`` (SB3), ``manifest.json``
(the :class:`~baselines.learning.stack.PolicyStack`, the observation normalization, the
command, seed, versions and the validation returns) and a training curve.
SB3 zips contain pickled Python objects, and unpickling runs code: the manifest
records the zip's SHA-256, and :func:`load_policy` refuses a zip whose bytes
differ *before* anything is unpickled. The manifest itself is plain JSON.
"""

from __future__ import annotations

import hashlib
import io
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from baselines.learning.exported import fixed_order
from baselines.learning.manifest import MANIFEST, MODEL_ZIP, content_sha256, read_manifest
from baselines.learning.stack import PolicyStack, centered_offset
from controllers.residual import to_raw_action

ALGORITHMS = ("sac", "td3", "ppo", "tqc", "crossq", "ars")
"""Algorithms ``puma-train`` trains and :func:`load_policy` loads: SB3's, and sb3-contrib's TQC, CrossQ and ARS."""

LINEAR_ALGORITHMS = ("ars",)
"""Algorithms of :data:`ALGORITHMS` that puma-train trains with a linear policy (not a deep network)."""


def algorithm_class(name: str) -> Any:
    """The SB3 class of an algorithm name in :data:`ALGORITHMS`."""
    if name not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {name!r}; choose one of {ALGORITHMS}")
    if name in ("tqc", "crossq", "ars"):
        import sb3_contrib

        return {"tqc": sb3_contrib.TQC, "crossq": sb3_contrib.CrossQ, "ars": sb3_contrib.ARS}[name]
    import stable_baselines3

    return {"sac": stable_baselines3.SAC, "td3": stable_baselines3.TD3, "ppo": stable_baselines3.PPO}[name]


def sha256_of(path: Path) -> str:
    """SHA-256 hex digest of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


@dataclass(frozen=True)
class ObservationNormalizer:
    """SB3 ``VecNormalize``'s observation transform, frozen: clip((obs - mean) / sqrt(var + eps), +-clip).

    Attributes:
        mean: Running mean per observation entry.
        var: Running variance per entry.
        clip: Clip bound of the normalized observation.
        epsilon: Added to the variance.
        keep: Which entries the network sees (bool per entry); the others are fed as 0.
            None: all of them (see :mod:`baselines.learning.observation_scale`).
    """

    mean: np.ndarray
    var: np.ndarray
    clip: float
    epsilon: float
    keep: np.ndarray | None = None

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        z = np.clip((obs - self.mean) / np.sqrt(self.var + self.epsilon), -self.clip, self.clip)
        return z if self.keep is None else np.where(self.keep, z, 0.0)

    def to_json(self) -> dict[str, Any]:
        raw = {"mean": self.mean.tolist(), "var": self.var.tolist(), "clip": self.clip, "epsilon": self.epsilon}
        # Written only when set, so the manifests (and content hashes) of unmasked models keep their bytes.
        return raw if self.keep is None else {**raw, "keep": self.keep.tolist()}

    @classmethod
    def from_json(cls, raw: Mapping[str, Any]) -> ObservationNormalizer:
        keep = raw.get("keep")
        return cls(
            np.asarray(raw["mean"], dtype=np.float64),
            np.asarray(raw["var"], dtype=np.float64),
            float(raw["clip"]),
            float(raw["epsilon"]),
            None if keep is None else np.asarray(keep, dtype=bool),
        )

    @classmethod
    def from_vec_normalize(cls, venv: Any) -> ObservationNormalizer:
        """A frozen copy of a ``VecNormalize``'s current observation statistics (and mask, if it has one)."""
        rms = venv.obs_rms
        # vars(), not getattr: a VecNormalize unpickled without its venv recurses on unknown attributes.
        keep = vars(venv).get("keep")
        return cls(
            np.array(rms.mean, dtype=np.float64),
            np.array(rms.var, dtype=np.float64),
            venv.clip_obs,
            venv.epsilon,
            None if keep is None else np.array(keep, dtype=bool),
        )


class LearnedPolicy:
    """An SB3 model with its stack: raw observation in, raw env action out.

    Args:
        model: The SB3 model (anything with ``predict``).
        stack: How its env is built and how its actions map to env units.
        normalizer: Observation normalization (None: the network sees raw observations).
        name: Label for reports.
    """

    def __init__(
        self, model: Any, stack: PolicyStack, normalizer: ObservationNormalizer | None, name: str = "learned"
    ) -> None:
        self.model = model
        self.stack = stack
        self.normalizer = normalizer
        self.name = name
        probe = stack.make_env()
        try:
            self._offset, self._scale = stack.action_map(probe)
            self._center = stack.center(probe)
        finally:
            probe.close()

    @property
    def env_id(self) -> str:
        return self.stack.env_id

    @property
    def env_kwargs(self) -> dict[str, Any]:
        """The env keyword arguments the policy was trained with (scenario excluded)."""
        return {k: v for k, v in self.stack.env_kwargs.items() if k != "scenario"}

    def make_env(self, scenario: str, **overrides: Any) -> gym.Env:
        """The env this policy acts in (its training-time kwargs and inner loop) on another scenario.

        ``overrides`` are further ``gym.make`` keyword arguments (e.g. ``render_mode``).
        """
        return self.stack.make_env(scenario, **overrides)

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """Raw env action(s) for raw observation(s), shape (6,) or (n, 6)."""
        action, state = normalized_predict(
            self.model, self.normalizer, observation, state, episode_start, deterministic
        )
        offset = centered_offset(self._offset, self._center, observation)
        return to_raw_action(action, offset, self._scale), state


def normalized_predict(
    model: Any,
    normalizer: ObservationNormalizer | None,
    observation: np.ndarray,
    state: Any,
    episode_start: np.ndarray | None,
    deterministic: bool,
) -> tuple[np.ndarray, Any]:
    """``model.predict`` on the observation as the network saw it in training (normalized, if it was)."""
    obs = np.asarray(observation, dtype=np.float64)
    net_obs = normalizer(obs) if normalizer is not None else obs
    return model.predict(net_obs, state=state, episode_start=episode_start, deterministic=deterministic)


def verified_model_bytes(directory: str | Path) -> bytes:
    """The model zip's bytes, after checking their SHA-256 against the manifest.

    The bytes are read once and the same bytes are then loaded, so the file
    cannot be swapped between the check and the unpickling.

    Raises:
        ValueError: If the zip is missing or its bytes differ (names the file and the expected hash).
    """
    directory = Path(directory)
    manifest = read_manifest(directory)
    path = directory / MODEL_ZIP
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ValueError(f"{path}: cannot be read ({exc}); the manifest expects sha256 {manifest['sha256']}") from exc
    actual = hashlib.sha256(data).hexdigest()
    if actual != manifest["sha256"]:
        raise ValueError(
            f"{path}: sha256 {actual} does not match the manifest's {manifest['sha256']}; refusing to unpickle it"
        )
    expected = manifest.get("content_sha256")
    if expected != content_sha256(manifest):
        where = directory / MANIFEST
        if expected is None:
            raise ValueError(f"{where}: no content_sha256 (python scripts/seal_manifest.py {directory} adds it)")
        raise ValueError(f"{where}: its stack or normalization changed since training (content_sha256 differs)")
    return data


def load_policy(directory: str | Path, name: str | None = None) -> LearnedPolicy:
    """Load a shipped or trained model as a raw-observation, raw-action policy.

    The zip's hash and the manifest's content hash (zip, stack and normalization,
    :func:`content_sha256`) are checked before SB3 unpickles anything.

    Args:
        directory: A model directory (``models/<name>/`` or ``puma-train --out``).
        name: Label for reports (default: the directory's name).

    Raises:
        ValueError: If the manifest is unreadable, the algorithm unknown, or the zip's or the content hash differs.
    """
    directory = Path(directory)
    manifest = read_manifest(directory)
    data = verified_model_bytes(directory)
    cls = algorithm_class(manifest["algorithm"])
    # Evaluated by a fixed-order float64 pass where the network allows (the same actions on every CPU).
    model = fixed_order(cls.load(io.BytesIO(data), device="cpu"))
    raw_norm = manifest.get("normalization")
    normalizer = ObservationNormalizer.from_json(raw_norm) if raw_norm else None
    return LearnedPolicy(model, PolicyStack.from_json(manifest["stack"]), normalizer, name or directory.name)

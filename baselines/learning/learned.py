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
import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from baselines.learning.exported import fixed_order
from baselines.learning.stack import PolicyStack, centered_offset
from baselines.results import canonical_json
from controllers.residual import to_raw_action
from puma_envs.constants import CONTROL_DT

ALGORITHMS = ("sac", "td3", "ppo", "tqc", "crossq", "ars")
"""Algorithms ``puma-train`` trains and :func:`load_policy` loads: SB3's, and sb3-contrib's TQC, CrossQ and ARS."""

LINEAR_ALGORITHMS = ("ars",)
"""Algorithms of :data:`ALGORITHMS` that puma-train trains with a linear policy (not a deep network)."""

MANIFEST = "manifest.json"
MODEL_ZIP = "model.zip"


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


def read_manifest(directory: str | Path) -> dict[str, Any]:
    """A model directory's manifest (JSON only).

    Raises:
        ValueError: If the directory has no readable manifest.
    """
    path = Path(directory) / MANIFEST
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not a readable model manifest (a UTF-8 JSON file; {exc})") from exc
    if not isinstance(manifest, dict):
        raise ValueError(f"{path}: a model manifest is a JSON object, got {type(manifest).__name__}")
    for key in ("algorithm", "stack", "sha256"):
        if key not in manifest:
            raise ValueError(f"{path}: manifest lacks {key!r}")
    return manifest


def configuration_key(manifest: Mapping[str, Any]) -> str:
    """SHA-256 (16 hex digits) of what a model was trained with (algorithm, stack, config), its seed left out.

    The config has every ``puma-train`` option, those its manifest predates at their defaults, so seeds
    trained before and after an option was added still share the key.

    A student of ``puma-train imitate`` is described by its imitation settings; its network action scale
    is left out with the seed, since each seed measures it on its own episodes.
    """
    from baselines.learning.config import option_defaults

    # An option added after a seed was trained is at its default there: filled in, as a resumed run reads it.
    recorded = {**option_defaults(), **manifest.get("config", {})}
    config = {k: v for k, v in recorded.items() if k != "seed"}
    stack = manifest.get("stack")
    imitation = manifest.get("imitation")
    if imitation is not None:
        # A student's settings; its action scale and the rest are measured from its own seed's episodes.
        derived = ("seed", "samples", "env_steps", "wall_seconds", "history")
        config = {k: v for k, v in imitation.items() if k not in derived}
        stack = {k: v for k, v in (stack or {}).items() if k != "network_accel"}
    described = {"algorithm": manifest.get("algorithm"), "stack": stack, "config": config}
    return hashlib.sha256(canonical_json(described).encode()).hexdigest()[:16]


def training_budget(manifest: Mapping[str, Any]) -> dict[str, Any]:
    """What training a model cost and the period it acts at, from its manifest.

    Returns:
        ``method`` (how it was trained: ``"DAgger from ctc"``, ``"sac from a student"``, ``"ppo"``),
        ``training`` (its kind: ``"imitation"``, ``"rl-from-student"`` or ``"rl-from-scratch"``),
        ``period_ms`` (its policy period), ``env_steps`` (policy steps of training: DAgger's episodes for a
        student, plus the student's for a run started from one) and ``wall_seconds`` (from each invocation's
        start to its last validation, or the imitation's own clock; absent when the manifest cannot tell).
    """
    kwargs = manifest.get("stack", {}).get("env_kwargs", {})
    out: dict[str, Any] = {
        "period_ms": float(kwargs.get("action_repeat", 1)) * float(kwargs.get("control_dt", CONTROL_DT)) * 1e3
    }
    imitation = manifest.get("imitation")
    if imitation is not None:
        method = "BC" if imitation["method"] == "bc" else "DAgger"
        out["method"] = f"{method} from {Path(imitation['expert']).name}"
        out["training"] = "imitation"
        out["env_steps"] = float(imitation["env_steps"])
        out["wall_seconds"] = float(imitation["wall_seconds"])
        return out
    out["method"] = str(manifest.get("algorithm", ""))
    out["training"] = "rl-from-scratch"
    out["env_steps"] = float(manifest.get("total_timesteps", 0))
    invocations, history = manifest.get("invocations", []), manifest.get("history", [])
    starts = [float(i["time"]) for i in invocations if "time" in i]
    walls = [float(h["wall_time"]) for h in history if "wall_time" in h]
    if starts and walls and len(walls) == len(history) and starts[0] <= walls[0]:
        wall = 0.0
        for k, start in enumerate(starts):
            end = starts[k + 1] if k + 1 < len(starts) else float("inf")
            inside = [w for w in walls if start <= w < end]
            wall += max(inside) - start if inside else 0.0
        out["wall_seconds"] = wall
    elif len(walls) >= 2 and len(walls) == len(history) and history[-1]["timesteps"] > history[0]["timesteps"]:
        # Older manifests recorded no start: the validations' span, scaled to every step.
        first, last = history[0]["timesteps"], history[-1]["timesteps"]
        out["wall_seconds"] = (walls[-1] - walls[0]) * last / (last - first)
        out["wall_estimated"] = 1.0
    student = manifest.get("config", {}).get("init_from")
    if student:
        out["method"] = f"{out['method']} from a student ({manifest.get('student_budget', {}).get('method', '?')})"
        out["training"] = "rl-from-student"
        before = manifest.get("student_budget", {})
        out["env_steps"] += float(before.get("env_steps", 0.0))
        if "wall_seconds" in out and "wall_seconds" in before:
            out["wall_seconds"] += float(before["wall_seconds"])
    return out


def content_sha256(manifest: dict[str, Any]) -> str:
    """SHA-256 of what a model directory means: its zip's hash, its stack and its normalization.

    ``load_policy`` checks it, so an edited stack (another env, residual base or
    action scale) or normalization is refused like a changed zip.
    """
    described = {
        "model": manifest["sha256"],
        "stack": manifest["stack"],
        "normalization": manifest.get("normalization"),
    }
    return hashlib.sha256(json.dumps(described, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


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

"""A model directory's manifest: one typed, versioned value, read and written here only.

``manifest.json`` is plain JSON (nothing in it is unpickled). Both trainers write
it through :func:`sealed` -- ``puma-train`` (:data:`RL_TRAINER`) and ``puma-train
imitate`` (:data:`IMITATION_TRAINER`) -- and every reader (the loader, the jobs,
the comparison, the configuration key) reads a :class:`Manifest`'s attributes:
which trainer wrote it is :attr:`Manifest.trainer`, never guessed from its keys.

Format 1 manifests (the shipped models up to the trainer field) name no trainer;
:meth:`Manifest.from_json` reads theirs off the one section only a student has,
in this one place. A manifest is still a read-only mapping of its JSON, so a
reader that wants a recorded field (``validation``, ``history``) reads it by name.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from puma_envs.constants import CONTROL_DT

MANIFEST = "manifest.json"
MODEL_ZIP = "model.zip"

MANIFEST_FORMAT = 2
"""The format :func:`sealed` writes: 2 names its trainer; 1 (older manifests) does not."""

RL_TRAINER = "puma-train"
IMITATION_TRAINER = "puma-train imitate"
TRAINERS = (RL_TRAINER, IMITATION_TRAINER)
"""What may write a manifest."""

_REQUIRED = ("algorithm", "stack", "sha256")


class Manifest(Mapping[str, Any]):
    """A model directory's manifest, its JSON as written plus typed views of what readers ask.

    Attributes:
        data: The JSON object as written (read-only through the mapping interface).
        trainer: One of :data:`TRAINERS`.
    """

    def __init__(self, data: Mapping[str, Any], trainer: str) -> None:
        if trainer not in TRAINERS:
            raise ValueError(f"manifest trainer must be one of {TRAINERS}, got {trainer!r}")
        self.data = dict(data)
        self.trainer = trainer

    @classmethod
    def from_json(cls, data: Any, where: str = "manifest") -> Manifest:
        """The manifest a JSON object holds.

        Raises:
            ValueError: Naming ``where``, if it is not an object, lacks a required key, or
                names an unknown trainer or format.
        """
        if not isinstance(data, dict):
            raise ValueError(f"{where}: a model manifest is a JSON object, got {type(data).__name__}")
        for key in _REQUIRED:
            if key not in data:
                raise ValueError(f"{where}: manifest lacks {key!r}")
        form = data.get("format", 1)
        if form not in (1, MANIFEST_FORMAT):
            raise ValueError(f"{where}: manifest format {form!r}; this version reads 1 and {MANIFEST_FORMAT}")
        if form == 1:
            # Format 1 named no trainer; only puma-train imitate wrote an "imitation" section.
            trainer = IMITATION_TRAINER if "imitation" in data else RL_TRAINER
        else:
            named = data.get("trainer")
            if named not in TRAINERS:
                raise ValueError(f"{where}: manifest trainer must be one of {TRAINERS}, got {named!r}")
            trainer = str(named)
        return cls(data, trainer)

    # -- the mapping of the JSON ----------------------------------------------------------
    def __getitem__(self, key: str) -> Any:
        return self.data[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self.data)

    def __len__(self) -> int:
        return len(self.data)

    # -- typed views ------------------------------------------------------------------------
    @property
    def is_student(self) -> bool:
        """Whether ``puma-train imitate`` wrote it (a student of a law or a model)."""
        return self.trainer == IMITATION_TRAINER

    @property
    def algorithm(self) -> str:
        """The SB3 algorithm whose zip the directory holds."""
        return str(self.data["algorithm"])

    @property
    def stack(self) -> dict[str, Any]:
        """The :class:`~baselines.learning.stack.PolicyStack`'s JSON."""
        return dict(self.data["stack"])

    @property
    def imitation(self) -> dict[str, Any]:
        """A student's imitation settings and cost (empty for a model trained by RL)."""
        return dict(self.data.get("imitation", {})) if self.is_student else {}

    @property
    def config(self) -> dict[str, Any]:
        """The ``puma-train`` options an RL run was trained with (empty for a student)."""
        return {} if self.is_student else dict(self.data.get("config", {}))

    @property
    def period_ms(self) -> float:
        """The policy period (ms): action_repeat control periods."""
        kwargs = self.stack.get("env_kwargs", {})
        return float(kwargs.get("action_repeat", 1)) * float(kwargs.get("control_dt", CONTROL_DT)) * 1e3


def read_manifest(directory: str | Path) -> Manifest:
    """A model directory's manifest (JSON only).

    Raises:
        ValueError: If the directory has no readable manifest.
    """
    path = Path(directory) / MANIFEST
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not a readable model manifest (a UTF-8 JSON file; {exc})") from exc
    return Manifest.from_json(data, str(path))


def content_sha256(manifest: Mapping[str, Any]) -> str:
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


def sealed(trainer: str, fields: Mapping[str, Any]) -> Manifest:
    """The manifest a trainer writes: ``fields`` with the format, the trainer and the content hash.

    Raises:
        ValueError: If the trainer is not one of :data:`TRAINERS` or a required field is missing.
    """
    data = {"format": MANIFEST_FORMAT, "trainer": trainer, **fields}
    data["content_sha256"] = content_sha256(data)
    return Manifest.from_json(data, f"{trainer}'s manifest")


def training_budget(manifest: Manifest) -> dict[str, Any]:
    """What training a model cost and the period it acts at, from its manifest.

    Returns:
        ``method`` (how it was trained: ``"DAgger from ctc"``, ``"sac from a student"``, ``"ppo"``),
        ``training`` (its kind: ``"imitation"``, ``"rl-from-student"`` or ``"rl-from-scratch"``),
        ``period_ms`` (its policy period), ``env_steps`` (policy steps of training: DAgger's episodes for a
        student, plus the student's for a run started from one) and ``wall_seconds`` (from each invocation's
        start to its last validation, or the imitation's own clock; absent when the manifest cannot tell).
    """
    out: dict[str, Any] = {"period_ms": manifest.period_ms}
    if manifest.is_student:
        imitation = manifest.imitation
        method = "BC" if imitation["method"] == "bc" else "DAgger"
        out["method"] = f"{method} from {Path(imitation['expert']).name}"
        out["training"] = "imitation"
        out["env_steps"] = float(imitation["env_steps"])
        out["wall_seconds"] = float(imitation["wall_seconds"])
        return out
    out["method"] = manifest.algorithm
    out["training"] = "rl-from-scratch"
    out["env_steps"] = float(manifest.get("total_timesteps", 0))
    out.update(_wall_seconds(manifest.get("invocations", []), manifest.get("history", [])))
    student = manifest.config.get("init_from")
    if student:
        out["method"] = f"{out['method']} from a student ({manifest.get('student_budget', {}).get('method', '?')})"
        out["training"] = "rl-from-student"
        before = manifest.get("student_budget", {})
        out["env_steps"] += float(before.get("env_steps", 0.0))
        if "wall_seconds" in out and "wall_seconds" in before:
            out["wall_seconds"] += float(before["wall_seconds"])
    return out


def _wall_seconds(invocations: list[dict[str, Any]], history: list[dict[str, Any]]) -> dict[str, float]:
    """An RL run's wall time: each invocation's start to its last validation (``wall_seconds``), or for
    manifests that recorded no start the validations' span scaled to every step (and ``wall_estimated``)."""
    out: dict[str, float] = {}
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
    return out

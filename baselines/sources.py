"""Where a policy comes from: one class per kind, each knowing its digest, its files and how to build it.

A job (:class:`baselines.jobs.Job`) names its policy by a :class:`PolicySource`.
The kinds, in :data:`SOURCES`:

- ``classical``: a registered law (``controllers.registry``), optionally ``pfc``
  with a changed design;
- ``model``: a ``puma-train`` model directory, loaded by ``load_policy``
  (hash-checked before anything is unpickled);
- ``sb3-zip``: a bare SB3 zip, with its ``vecnormalize.pkl`` if one lies beside it;
- ``zoo``: an rl-baselines3-zoo run folder, its env rebuilt from the saved config;
- ``factory``: ``package.module:function``, called with the env;
- ``callable``: a Python object handed to ``evaluate_policy`` (runs in this process only).

Each source has a content :meth:`~PolicySource.digest` (part of the job's key,
so a retrained model or an edited factory is a new job), the
:meth:`~PolicySource.files` a worker on another machine needs, and
:meth:`~PolicySource.build`, the fresh policy for one episode. New kinds (an
imitation student, a dataset) are a class here and an entry in
:data:`SOURCES`; nothing else branches on the kind.
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import re
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym

from baselines.learning import external
from baselines.learning.config import configuration_key
from baselines.learning.learned import load_policy
from baselines.learning.manifest import MANIFEST, MODEL_ZIP, read_manifest, training_budget
from controllers.registry import CONTROLLER_NAMES, check_design_options, make_policy


class PolicySource(ABC):
    """Where one policy comes from (a frozen, picklable value).

    Attributes:
        kind: The registry key (:data:`SOURCES`).
        recorded_kind: What a job's record names as the policy's kind ("" for the
            classical laws and model directories, whose records name none).
        portable: Whether a worker process or another machine can rebuild it.
    """

    kind: ClassVar[str]
    recorded_kind: ClassVar[str] = ""
    portable: ClassVar[bool] = True

    @property
    @abstractmethod
    def name(self) -> str:
        """What the source names: a law, an absolute path or a factory spec."""

    @property
    def default_label(self) -> str:
        """The policy's name in tables when none is given."""
        return self.name

    @property
    def recorded_name(self) -> str:
        """What a job's record and key call the policy: what it names, never where it lies on this machine."""
        return self.name

    def digest(self) -> str:
        """A content hash of what the source names ("" for a registered law, which the code digest covers)."""
        return ""

    def files(self) -> tuple[Path, str, list[str]] | None:
        """(root, what the source names relative to it, its files relative to it), or None: nothing to ship."""
        return None

    def located(self, path: Path) -> PolicySource:
        """The same source, read from a copy of its files whose named part is at ``path``."""
        return self

    @property
    def design_options(self) -> tuple[tuple[str, float], ...]:
        """A law's changed design fields, as sorted pairs (empty but for a classical source)."""
        return ()

    def spec_fields(self) -> dict[str, Any]:
        """What a :class:`~baselines.jobs.PolicySpec` of this source records beside it (none but a model's)."""
        return {}

    @abstractmethod
    def build(self, env_id: str, env_kwargs: Mapping[str, Any], scenario: str, label: str) -> Any:
        """A fresh policy (SB3's ``predict``) for an episode of ``scenario`` in ``env_id``."""


def _probe(env_id: str, env_kwargs: Mapping[str, Any], scenario: str) -> gym.Env:
    # Made on the episode's scenario: a controller is built for the nominal model the scenario gives it.
    return gym.make(env_id, **{"scenario": scenario, **dict(env_kwargs)})


@dataclass(frozen=True)
class ClassicalSource(PolicySource):
    """A registered classical law, with changed design options its registry entry declares (``pfc``'s)."""

    law: str
    options: tuple[tuple[str, float], ...] = ()
    kind: ClassVar[str] = "classical"

    def __post_init__(self) -> None:
        check_design_options(self.law, dict(self.options))

    @property
    def name(self) -> str:
        return self.law

    @property
    def design_options(self) -> tuple[tuple[str, float], ...]:
        return self.options

    def build(self, env_id: str, env_kwargs: Mapping[str, Any], scenario: str, label: str) -> Any:
        probe = _probe(env_id, env_kwargs, scenario)
        try:
            return make_policy(self.law, probe, options=dict(self.options))
        finally:
            probe.close()


@dataclass(frozen=True)
class ModelSource(PolicySource):
    """A ``puma-train`` model directory (absolute path) and its content hash (zip, stack, normalization)."""

    path: str
    sha256: str
    kind: ClassVar[str] = "model"

    @classmethod
    def of(cls, directory: str | Path) -> ModelSource:
        """The directory's source; its manifest is read, nothing is unpickled."""
        manifest = read_manifest(directory)
        return cls(str(Path(directory).resolve()), manifest.get("content_sha256") or manifest["sha256"])

    @property
    def name(self) -> str:
        return self.path

    @property
    def default_label(self) -> str:
        return Path(self.path).name

    @property
    def recorded_name(self) -> str:
        return Path(self.path).name

    def digest(self) -> str:
        return self.sha256

    def files(self) -> tuple[Path, str, list[str]]:
        return Path(self.path), ".", [MANIFEST, MODEL_ZIP]

    def located(self, path: Path) -> ModelSource:
        return dataclasses.replace(self, path=str(path))

    def spec_fields(self) -> dict[str, Any]:
        """The directory's training configuration (name and key), residual base and budget, and cost."""
        manifest = read_manifest(self.path)
        return {
            "configuration": re.sub(r"-s\d+$", "", Path(self.path).name),
            "configuration_key": configuration_key(manifest),
            "residual_on": str(manifest.get("stack", {}).get("residual_on") or ""),
            "residual_budget": float(manifest.get("config", {}).get("residual_budget") or 0.0),
            "budget": tuple(sorted(training_budget(manifest).items())),
        }

    def build(self, env_id: str, env_kwargs: Mapping[str, Any], scenario: str, label: str) -> Any:
        return load_policy(self.path, name=label)


@dataclass(frozen=True)
class _SavedRun(PolicySource):
    """An SB3 zip or a zoo run: a path and the hash of its files."""

    path: str
    sha256: str = ""

    def __post_init__(self) -> None:
        if not self.sha256:
            root, _, names = self.files()
            object.__setattr__(self, "sha256", external.files_digest(root, names))

    @property
    def name(self) -> str:
        return self.path

    @property
    def default_label(self) -> str:
        return Path(self.path).name.removesuffix(".zip")

    @property
    def recorded_name(self) -> str:
        return Path(self.path).name

    def digest(self) -> str:
        return self.sha256

    @abstractmethod
    def files(self) -> tuple[Path, str, list[str]]: ...

    def located(self, path: Path) -> PolicySource:
        return dataclasses.replace(self, path=str(path))


@dataclass(frozen=True)
class SB3ZipSource(_SavedRun):
    """A bare SB3 zip (absolute path), acting in the job's env."""

    kind: ClassVar[str] = "sb3-zip"
    recorded_kind: ClassVar[str] = "sb3-zip"

    def files(self) -> tuple[Path, str, list[str]]:
        path = Path(self.path)
        return path.parent, path.name, [path.name, external.VECNORMALIZE]

    def build(self, env_id: str, env_kwargs: Mapping[str, Any], scenario: str, label: str) -> Any:
        return external.load_sb3_zip(self.path, env_id, dict(env_kwargs), name=label)


@dataclass(frozen=True)
class ZooRunSource(_SavedRun):
    """An rl-baselines3-zoo run folder (absolute path), in the env its saved config describes."""

    kind: ClassVar[str] = "zoo"
    recorded_kind: ClassVar[str] = "zoo"

    def files(self) -> tuple[Path, str, list[str]]:
        return external.zoo_run_files(self.path)

    def build(self, env_id: str, env_kwargs: Mapping[str, Any], scenario: str, label: str) -> Any:
        return external.load_zoo_run(self.path, name=label)


def _checked(policy: Any, who: str) -> Any:
    if not callable(getattr(policy, "predict", None)):
        raise ValueError(f"policy {who!r}: the factory returned {type(policy).__name__}, which has no predict")
    return policy


@dataclass(frozen=True)
class FactorySource(PolicySource):
    """``package.module:function``: called with the env, returns a policy."""

    spec: str
    sha256: str = ""
    kind: ClassVar[str] = "factory"
    recorded_kind: ClassVar[str] = "factory"

    def __post_init__(self) -> None:
        if not self.sha256:
            object.__setattr__(self, "sha256", external.factory_digest(self.spec))

    @property
    def name(self) -> str:
        return self.spec

    @property
    def default_label(self) -> str:
        return self.spec.split(":", 1)[1]

    def digest(self) -> str:
        return self.sha256

    def build(self, env_id: str, env_kwargs: Mapping[str, Any], scenario: str, label: str) -> Any:
        factory = external.load_factory(self.spec)
        probe = _probe(env_id, env_kwargs, scenario)
        try:
            return _checked(factory(probe), self.spec)
        finally:
            probe.close()


@dataclass(frozen=True)
class CallableSource(PolicySource):
    """A Python factory object (``evaluate_policy(factory, ...)``): built in this process, never shipped."""

    factory: Callable[[gym.Env], Any] = field(compare=False)
    qualname: str = ""
    sha256: str = ""
    kind: ClassVar[str] = "callable"
    recorded_kind: ClassVar[str] = "callable"
    portable: ClassVar[bool] = False

    def __post_init__(self) -> None:
        if not self.qualname:
            object.__setattr__(self, "qualname", getattr(self.factory, "__qualname__", type(self.factory).__name__))
        if not self.sha256:
            try:
                digest = hashlib.sha256(inspect.getsource(self.factory).encode()).hexdigest()
            except (OSError, TypeError):
                digest = ""  # no source to hash (a builtin, an object made at run time)
            object.__setattr__(self, "sha256", digest)

    @property
    def name(self) -> str:
        return self.qualname

    def digest(self) -> str:
        return self.sha256

    def build(self, env_id: str, env_kwargs: Mapping[str, Any], scenario: str, label: str) -> Any:
        probe = _probe(env_id, env_kwargs, scenario)
        try:
            return _checked(self.factory(probe), self.qualname)
        finally:
            probe.close()


SOURCES: dict[str, type[PolicySource]] = {
    source.kind: source
    for source in (ClassicalSource, ModelSource, SB3ZipSource, ZooRunSource, FactorySource, CallableSource)
}
"""Every kind of policy source, by kind."""

_FACTORY = re.compile(r"[A-Za-z_][\w.]*:[A-Za-z_]\w*")

SPEC_HELP = "a registered classical law, " + external.SPEC_HELP
"""What a policy spec string may be (for error messages and ``--help``)."""


def spec_kind(spec: str) -> str:
    """Which kind of :data:`SOURCES` a spec string names, without loading or hashing anything.

    Raises:
        ValueError: If it names none (the message lists what is accepted).
    """
    if spec in CONTROLLER_NAMES:
        return ClassicalSource.kind
    path = Path(spec)
    if path.is_dir():
        if (path / MANIFEST).is_file():
            return ModelSource.kind
        if external.is_zoo_run(path):
            return ZooRunSource.kind
        raise ValueError(f"policy {spec!r}: a directory, but neither a puma-train model nor a zoo run; {SPEC_HELP}")
    if path.is_file() and path.suffix == ".zip":
        return SB3ZipSource.kind
    if _FACTORY.fullmatch(spec):
        return FactorySource.kind
    raise ValueError(f"policy {spec!r} is not {SPEC_HELP}")


_FROM_SPEC: dict[str, Callable[[str], PolicySource]] = {
    ClassicalSource.kind: ClassicalSource,
    ModelSource.kind: ModelSource.of,
    SB3ZipSource.kind: lambda spec: SB3ZipSource(str(Path(spec).resolve())),
    ZooRunSource.kind: lambda spec: ZooRunSource(str(Path(spec).resolve())),
    FactorySource.kind: FactorySource,
}


def source_of(spec: str) -> PolicySource:
    """The source a spec string names (:func:`spec_kind`), its digest computed.

    Raises:
        ValueError: If the spec names nothing, or what it names cannot be read.
    """
    return _FROM_SPEC[spec_kind(spec)](spec)

"""Policies from outside the package: a factory, an SB3 zip, an rl-baselines3-zoo run, a ``puma-train`` directory.

A policy spec is one string (``puma-bench evaluate --policy SPEC``); the kinds
(:data:`baselines.sources.SOURCES` builds each) are:

- ``factory``: ``package.module:function``; the function takes the env and
  returns an object with SB3's ``predict``.
- ``model``: a ``puma-train`` model directory (``manifest.json``), loaded by
  :func:`baselines.learning.learned.load_policy`.
- ``sb3-zip``: a bare SB3 zip, with a ``vecnormalize.pkl`` beside it if there is
  one; it acts in the env named by ``env_id`` and ``env_kwargs``.
- ``zoo``: an rl-baselines3-zoo run folder (e.g. ``logs/sac/<env>_1``); its saved
  ``<env>/config.yml`` and ``args.yml`` rebuild the env kwargs and wrappers it
  was trained with (training-only wrappers, :data:`TRAINING_ONLY_WRAPPERS`, are
  left out), and its ``vecnormalize.pkl`` the observation normalization.

SB3 zips and VecNormalize files hold pickled Python objects, and loading them
runs code: evaluate only models you trust. Every spec has a content digest
(:func:`files_digest`, :func:`factory_digest`), part of a job's key, so a retrained model or an edited
factory module is never mistaken for the old one.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import io
import os
import pickle
import sys
import zipfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from baselines.learning.exported import fixed_order
from baselines.learning.learned import ALGORITHMS, ObservationNormalizer, algorithm_class, normalized_predict

TRAINING_ONLY_WRAPPERS = ("puma_envs.mix.ScenarioMix", "controllers.residual.ResidualCost")
"""Zoo ``env_wrapper`` entries left out at evaluation: the episode mix would replace the evaluation
scenario, and the residual cost only shapes the training reward."""

VECNORMALIZE = "vecnormalize.pkl"

_ALGO_OF_POLICY_MODULE = {
    "stable_baselines3.sac.policies": "sac",
    "stable_baselines3.td3.policies": "td3",
    "stable_baselines3.common.policies": "ppo",
    "stable_baselines3.ppo.policies": "ppo",
    "sb3_contrib.tqc.policies": "tqc",
    "sb3_contrib.crossq.policies": "crossq",
}

SPEC_HELP = (
    "a 'package.module:factory' callable (takes the env, returns an object with SB3's predict), a puma-train"
    " model directory (manifest.json), an SB3 .zip file, or an rl-baselines3-zoo run folder (<env>/config.yml)"
)


def _zoo_files(folder: Path) -> tuple[Path, Path] | None:
    """(model zip, saved-config directory) of a zoo run folder, or None if it is not one."""
    configs = sorted(p.parent for p in folder.glob("*/config.yml") if (p.parent / "args.yml").exists())
    if len(configs) != 1:
        return None
    env_dir = configs[0]
    for name in (f"{env_dir.name}.zip", "best_model.zip"):
        if (folder / name).is_file():
            return folder / name, env_dir
    return None


def is_zoo_run(folder: Path) -> bool:
    """Whether a directory is an rl-baselines3-zoo run folder (one ``<env>/config.yml`` with ``args.yml``, a zip)."""
    return _zoo_files(folder) is not None


def _sha256(*parts: bytes) -> str:
    digest = hashlib.sha256()
    for part in parts:
        digest.update(hashlib.sha256(part).digest())
    return digest.hexdigest()


def _read(path: Path) -> bytes:
    return path.read_bytes() if path.is_file() else b""


def zoo_run_files(folder: str | Path) -> tuple[Path, str, list[str]]:
    """The files of a zoo run folder: (the folder, ".", its zip and saved config, relative to the folder).

    Raises:
        ValueError: If the folder is not a zoo run.
    """
    files = _zoo_files(Path(folder))
    if files is None:
        raise ValueError(f"{folder}: not an rl-baselines3-zoo run folder (needs <env>/config.yml, args.yml, a zip)")
    zip_path, env_dir = files
    return (
        Path(folder),
        ".",
        [zip_path.name] + [f"{env_dir.name}/{n}" for n in ("config.yml", "args.yml", VECNORMALIZE)],
    )


def files_digest(root: Path, names: list[str]) -> str:
    """A content hash of files under ``root`` (a missing optional one counts as empty)."""
    return _sha256(*(_read(root / name) for name in names))


def factory_digest(spec: str) -> str:
    """A content hash of a factory spec: the spec and its module's source (the module is imported)."""
    module = spec.split(":", 1)[0]
    load_factory(spec)  # importable, with the working directory on the path
    found = importlib.util.find_spec(module)
    origin = Path(found.origin) if found is not None and found.origin else None
    return _sha256(spec.encode(), _read(origin) if origin else b"")


def load_factory(spec: str) -> Callable[[gym.Env], Any]:
    """Import ``package.module:function``.

    Raises:
        ValueError: If the module or the attribute is missing, or it is not callable.
    """
    module_name, attribute = spec.split(":", 1)
    # As ``python -m`` does: a module in the working directory is importable.
    if os.getcwd() not in sys.path and "" not in sys.path:
        sys.path.insert(0, os.getcwd())
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:  # the module is the user's: any failure while importing it is theirs to see
        raise ValueError(f"policy {spec!r}: cannot import {module_name!r} ({type(exc).__name__}: {exc})") from exc
    factory = getattr(module, attribute, None)
    if not callable(factory):
        raise ValueError(f"policy {spec!r}: {module_name} has no callable {attribute!r}")
    return factory


def zip_algorithm(data: bytes, where: str) -> str:
    """The algorithm of an SB3 zip, from the policy class recorded in its ``data`` (JSON; nothing unpickled).

    Raises:
        ValueError: If the zip is not an SB3 save or its policy class is not one of :data:`ALGORITHMS`'.
    """
    import json

    try:
        with zipfile.ZipFile(io.BytesIO(data)) as archive:
            meta = json.loads(archive.read("data"))
        module = meta["policy_class"]["__module__"]
    except (zipfile.BadZipFile, KeyError, ValueError, TypeError) as exc:
        raise ValueError(f"{where}: not an SB3 model zip ({exc})") from exc
    if module not in _ALGO_OF_POLICY_MODULE:
        raise ValueError(f"{where}: policy class from {module!r}; loadable algorithms are {ALGORITHMS}")
    return _ALGO_OF_POLICY_MODULE[module]


def _normalizer(path: Path) -> ObservationNormalizer | None:
    """The observation statistics of a pickled VecNormalize, or None if there is none (or it does not normalize)."""
    if not path.is_file():
        return None
    with open(path, "rb") as f:
        saved = pickle.load(f)
    if not getattr(saved, "norm_obs", False):
        return None
    return ObservationNormalizer.from_vec_normalize(saved)


class SB3Policy:
    """An SB3 model in the env it was trained in: raw env observations in, that env's actions out.

    Args:
        model: The loaded SB3 model.
        env_id: Registered env id.
        env_kwargs: ``gym.make`` keyword arguments (the scenario is set per episode).
        wrap: Rebuilds the training-time wrappers around a new env (identity if None).
        normalizer: Observation normalization, or None.
        name: Label for reports.
    """

    def __init__(
        self,
        model: Any,
        env_id: str,
        env_kwargs: Mapping[str, Any],
        wrap: Callable[[gym.Env], gym.Env] | None,
        normalizer: ObservationNormalizer | None,
        name: str,
    ) -> None:
        self.model = model
        self.env_id = env_id
        self.env_kwargs = {k: v for k, v in env_kwargs.items() if k != "scenario"}
        self._wrap = wrap
        self.normalizer = normalizer
        self.name = name
        probe = self.make_env(None)
        try:
            mine, theirs = model.action_space, probe.action_space
            if getattr(mine, "shape", None) != getattr(theirs, "shape", None):
                raise ValueError(
                    f"policy {name!r}: its action space {mine} does not fit the env's {theirs};"
                    " give the env it was trained in (env_id, env_kwargs) or its zoo run folder"
                )
        finally:
            probe.close()

    def make_env(self, scenario: str | None, **overrides: Any) -> gym.Env:
        """The env this policy acts in (its training-time kwargs and wrappers), on ``scenario``.

        ``overrides`` are further ``gym.make`` keyword arguments (e.g. ``render_mode``).
        """
        kwargs = {**self.env_kwargs, **overrides}
        if scenario is not None:
            kwargs["scenario"] = scenario
        env = gym.make(self.env_id, **kwargs)
        return self._wrap(env) if self._wrap is not None else env

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """The model's action for an observation of its env (normalized as in training)."""
        return normalized_predict(self.model, self.normalizer, observation, state, episode_start, deterministic)


def load_sb3_zip(
    path: str | Path, env_id: str, env_kwargs: Mapping[str, Any] | None = None, name: str | None = None
) -> SB3Policy:
    """A bare SB3 zip acting in ``env_id`` (with ``vecnormalize.pkl`` beside it, if present).

    A model whose action box is [-1, 1] while the env's is not acts through
    Gymnasium's ``RescaleAction`` (the zoo files' convention).
    """
    path = Path(path)
    data = path.read_bytes()
    model = fixed_order(algorithm_class(zip_algorithm(data, str(path))).load(io.BytesIO(data), device="cpu"))
    wrap = _rescale_if_unit(model, env_id, dict(env_kwargs or {}))
    return SB3Policy(
        model, env_id, dict(env_kwargs or {}), wrap, _normalizer(path.parent / VECNORMALIZE), name or path.stem
    )


def _rescale_if_unit(model: Any, env_id: str, env_kwargs: dict[str, Any]) -> Callable[[gym.Env], gym.Env] | None:
    space = model.action_space
    probe = gym.make(env_id, **env_kwargs)
    try:
        env_space: Any = probe.action_space
        unit = np.all(space.low == -1.0) and np.all(space.high == 1.0)
        same = np.array_equal(space.low, env_space.low) and np.array_equal(space.high, env_space.high)
    finally:
        probe.close()
    if unit and not same:
        return lambda env: gym.wrappers.RescaleAction(env, np.float32(-1.0), np.float32(1.0))
    return None


def _yaml_config(path: Path) -> dict[str, Any]:
    """A zoo ``config.yml`` / ``args.yml``: an OrderedDict dumped as YAML, read without executing any tag."""
    import yaml

    class Loader(yaml.SafeLoader):
        pass

    def ordered(loader: yaml.Loader, node: yaml.Node) -> dict[str, Any]:
        pairs = loader.construct_sequence(node.value[0], deep=True)  # type: ignore[index]
        return {str(k): v for k, v in pairs}

    def as_tuple(loader: yaml.Loader, node: yaml.Node) -> tuple[Any, ...]:
        return tuple(loader.construct_sequence(node, deep=True))  # type: ignore[arg-type]

    Loader.add_constructor("tag:yaml.org,2002:python/object/apply:collections.OrderedDict", ordered)
    Loader.add_constructor("tag:yaml.org,2002:python/tuple", as_tuple)
    try:
        raw = yaml.load(path.read_text(), Loader=Loader)
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not a zoo config this loader reads as data ({exc})") from exc
    if not isinstance(raw, dict):
        raise ValueError(f"{path}: not a zoo config (a mapping), got {type(raw).__name__}")
    return raw


def load_zoo_run(folder: str | Path, name: str | None = None) -> SB3Policy:
    """An rl-baselines3-zoo run folder: its model, env id, env kwargs, wrappers and normalization.

    Raises:
        ValueError: If the folder is not a zoo run or names an algorithm outside :data:`ALGORITHMS`.
    """
    folder = Path(folder)
    files = _zoo_files(folder)
    if files is None:
        raise ValueError(f"{folder}: not an rl-baselines3-zoo run folder (needs <env>/config.yml, args.yml, a zip)")
    zip_path, env_dir = files
    config, args = _yaml_config(env_dir / "config.yml"), _yaml_config(env_dir / "args.yml")
    env_id = str(args.get("env", env_dir.name))
    env_kwargs = dict(config.get("env_kwargs") or {})
    env_kwargs.update(args.get("env_kwargs") or {})
    for key in ("observation_extras", "preview_steps"):
        if key in env_kwargs:
            env_kwargs[key] = tuple(env_kwargs[key])
    wrappers = [
        w for w in _wrapper_entries(config.get("env_wrapper")) if _wrapper_name(w) not in TRAINING_ONLY_WRAPPERS
    ]
    wrap = None
    if wrappers:
        from rl_zoo3.utils import get_wrapper_class

        wrap = get_wrapper_class({"env_wrapper": wrappers})
    data = zip_path.read_bytes()
    algo = str(args.get("algo", "")) or zip_algorithm(data, str(zip_path))
    if algo not in ALGORITHMS:
        raise ValueError(f"{folder}: algorithm {algo!r}; loadable algorithms are {ALGORITHMS}")
    model = fixed_order(algorithm_class(algo).load(io.BytesIO(data), device="cpu"))
    label = name or f"{folder.parent.name}-{folder.name}"
    return SB3Policy(model, env_id, env_kwargs, wrap, _normalizer(env_dir / VECNORMALIZE), label)


def _wrapper_entries(raw: Any) -> list[Any]:
    if raw is None:
        return []
    return list(raw) if isinstance(raw, list) else [raw]


def _wrapper_name(entry: Any) -> str:
    return next(iter(entry)) if isinstance(entry, dict) else str(entry)

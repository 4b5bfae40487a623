"""Scenario files, manifests and model zips are untrusted: parsed as data, never executed, refused clearly."""

from __future__ import annotations

import json
import pickle
import shutil
from pathlib import Path

import pytest

from baselines.learning.learned import load_policy
from baselines.learning.manifest import read_manifest
from baselines.learning.stack import ENV_ARGUMENTS, PolicyStack
from puma_envs.scenario import ScenarioError, resolve_scenario

MODELS = Path(__file__).resolve().parents[1] / "models"


class _Payload:
    """Unpickling this touches a marker file: proof that something was executed."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[object, tuple[object, ...]]:
        return (Path.touch, (self.marker,))


def _a_model() -> Path:
    return sorted(p.parent for p in MODELS.glob("*/manifest.json"))[0]


def test_a_pickled_scenario_file_is_refused_as_json_without_running(tmp_path: Path) -> None:
    """A .json scenario file holding a pickle is refused as invalid JSON; the pickle's payload never runs."""
    marker = tmp_path / "ran"
    path = tmp_path / "evil.json"
    path.write_bytes(pickle.dumps(_Payload(marker)))
    with pytest.raises(ScenarioError, match="JSON"):
        resolve_scenario(path)
    assert not marker.exists()


def test_code_looking_strings_in_a_scenario_stay_strings(tmp_path: Path) -> None:
    """YAML tags and Python expressions inside a scenario are plain text: kept as a description or refused as values."""
    marker = tmp_path / "ran"
    code = f"!!python/object/apply:pathlib.Path.touch ['{marker}']"
    raw = {"name": "code-strings", "description": code, "duration": 0.5, "reference": {"kind": "point_to_point"}}
    path = tmp_path / "s.json"
    path.write_text(json.dumps(raw))
    try:
        scenario = resolve_scenario(path)
    except ScenarioError:
        pass  # refused for its content is fine too; what matters is that nothing ran
    else:
        assert scenario.description == code
    raw["duration"] = f"__import__('pathlib').Path('{marker}').touch()"
    path.write_text(json.dumps(raw))
    with pytest.raises(ScenarioError, match="duration"):
        resolve_scenario(path)
    assert not marker.exists()


def test_a_pickled_manifest_is_refused_without_running(tmp_path: Path) -> None:
    """A manifest.json holding a pickle is not a readable manifest; its payload never runs."""
    marker = tmp_path / "ran"
    (tmp_path / "manifest.json").write_bytes(pickle.dumps(_Payload(marker)))
    with pytest.raises(ValueError, match="not a readable model manifest"):
        read_manifest(tmp_path)
    assert not marker.exists()


def test_an_unknown_algorithm_is_refused_before_the_zip_is_unpickled(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A manifest naming an algorithm outside sac/td3/ppo is refused, and SB3 never loads the zip."""
    import stable_baselines3.common.base_class as base_class

    target = tmp_path / "model"
    shutil.copytree(_a_model(), target)
    manifest = json.loads((target / "manifest.json").read_text())
    manifest["algorithm"] = "os.system"
    (target / "manifest.json").write_text(json.dumps(manifest))

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("the zip was unpickled")

    monkeypatch.setattr(base_class.BaseAlgorithm, "load", classmethod(refuse))
    with pytest.raises(ValueError, match=r"unknown algorithm 'os.system'; choose one of"):
        load_policy(target)


def test_a_stack_passes_only_the_envs_own_arguments() -> None:
    """A manifest's env_kwargs outside the env's signature are refused with the allowed names, before gym.make."""
    with pytest.raises(ValueError, match="unknown env_kwargs") as excinfo:
        PolicyStack.from_json({"env_id": "PumaTracking-v0", "env_kwargs": {"__class__": "os.system"}})
    assert all(name in str(excinfo.value) for name in ENV_ARGUMENTS)
    with pytest.raises(ValueError, match="unknown env id"):
        PolicyStack.from_json({"env_id": "os:system"})

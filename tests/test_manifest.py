"""The manifest: one typed value, its trainer named, not guessed, outside its own module."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from baselines.learning.manifest import (
    IMITATION_TRAINER,
    MANIFEST_FORMAT,
    RL_TRAINER,
    Manifest,
    content_sha256,
    read_manifest,
    sealed,
)

ROOT = Path(__file__).resolve().parent.parent
FIELDS = {"algorithm": "sac", "stack": {"env_id": "PumaTrackingOuterLoop-v0"}, "sha256": "0" * 64}


@pytest.mark.parametrize(("directory", "trainer"), [("dagger-ctc-s0", IMITATION_TRAINER), ("ppo-torque", RL_TRAINER)])
def test_a_format_one_manifest_reads_with_the_trainer_that_wrote_it(directory: str, trainer: str) -> None:
    """A shipped format-1 manifest (no trainer field) is read as written by the trainer that wrote it."""
    manifest = read_manifest(ROOT / "models" / directory)
    assert manifest.get("format", 1) == 1 and "trainer" not in manifest
    assert manifest.trainer == trainer
    assert manifest.is_student == (trainer == IMITATION_TRAINER)
    assert bool(manifest.imitation) == manifest.is_student and bool(manifest.config) != manifest.is_student


@pytest.mark.parametrize("trainer", [RL_TRAINER, IMITATION_TRAINER])
def test_a_sealed_manifest_names_its_trainer_and_its_content(trainer: str) -> None:
    """sealed() writes the format, the trainer and the content hash; reading the JSON back gives the same trainer."""
    manifest = sealed(trainer, FIELDS)
    assert (manifest["format"], manifest["trainer"]) == (MANIFEST_FORMAT, trainer)
    assert manifest["content_sha256"] == content_sha256(FIELDS)
    assert Manifest.from_json(dict(manifest.data)).trainer == trainer


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({**FIELDS, "format": 2}, r"trainer must be one of \('puma-train', 'puma-train imitate'\), got None"),
        ({**FIELDS, "format": 2, "trainer": "me"}, r"trainer must be one of .* got 'me'"),
        ({**FIELDS, "format": 7}, r"manifest format 7; this version reads 1 and 2"),
        ({"algorithm": "sac", "stack": {}}, r"manifest lacks 'sha256'"),
        ([], r"a model manifest is a JSON object, got list"),
    ],
)
def test_a_malformed_manifest_is_refused_by_name(data: object, message: str) -> None:
    """A manifest without a known trainer (format 2), of an unknown format or lacking a key is refused, saying why."""
    with pytest.raises(ValueError, match=message):
        Manifest.from_json(data, "x/manifest.json")


def _asks_for_the_imitation_key(node: ast.AST) -> bool:
    """``"imitation" in x``, ``"imitation" not in x`` or ``x.get("imitation")``."""
    if isinstance(node, ast.Compare) and any(isinstance(op, (ast.In, ast.NotIn)) for op in node.ops):
        return isinstance(node.left, ast.Constant) and node.left.value == "imitation"
    if isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "get" and node.args:
        return isinstance(node.args[0], ast.Constant) and node.args[0].value == "imitation"
    return False


def test_no_reader_outside_the_manifest_module_tests_a_key_for_the_trainer() -> None:
    """Only baselines/learning/manifest.py looks at whether a manifest has an "imitation" section."""
    offenders = [
        f"{path.relative_to(ROOT)}:{node.lineno}"
        for path in sorted((ROOT / "baselines").rglob("*.py")) + sorted((ROOT / "scripts").glob("*.py"))
        if path.name != "manifest.py"
        for node in ast.walk(ast.parse(path.read_text()))
        if _asks_for_the_imitation_key(node)
    ]
    assert offenders == []

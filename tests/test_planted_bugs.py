"""The planted-bug list (scripts/planted_bugs.py) stays applicable to the current source."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _planted() -> ModuleType:
    spec = importlib.util.spec_from_file_location("planted_bugs", ROOT / "scripts" / "planted_bugs.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["planted_bugs"] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def test_every_planted_bug_changes_one_line_of_the_current_source() -> None:
    """Each bug's line occurs exactly once in its file and the bug changes it: none has rotted into a no-op."""
    module = _planted()
    assert module.check_applies(ROOT) == []
    assert len({b.name for b in module.BUGS}) == len(module.BUGS)


def test_check_applies_names_a_bug_whose_line_is_gone(tmp_path: Path) -> None:
    """A source file without a bug's line makes check_applies name that bug (the check can fail)."""
    module = _planted()
    bug = module.BUGS[0]
    for b in module.BUGS:
        target = tmp_path / b.path
        target.parent.mkdir(parents=True, exist_ok=True)
        if not target.exists():
            target.write_text((ROOT / b.path).read_text())
    (tmp_path / bug.path).write_text((ROOT / bug.path).read_text().replace(bug.old, bug.new))
    assert bug.name in module.check_applies(tmp_path)


def test_planting_a_bug_twice_is_refused(tmp_path: Path) -> None:
    """A line that occurs twice cannot be planted unambiguously: the error names the bug and the count."""
    module = _planted()
    bug = module.BUGS[0]
    target = tmp_path / bug.path
    target.parent.mkdir(parents=True)
    target.write_text(f"{bug.old}\n{bug.old}\n")
    with pytest.raises(ValueError, match="2 times"):
        module._apply(tmp_path, bug)


def test_the_published_results_cover_the_current_list() -> None:
    """docs/mutation/planted.json holds one record per planted bug, with the same lines."""
    module = _planted()
    records = json.loads((ROOT / "docs" / "mutation" / "planted.json").read_text())
    assert [(r["name"], r["old"], r["new"]) for r in records] == [(b.name, b.old, b.new) for b in module.BUGS]

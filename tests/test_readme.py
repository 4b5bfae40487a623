"""The README's comparison section is the one `puma-bench compare` generated."""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_readme_comparison_is_the_generated_one() -> None:
    """README.md between the compare markers equals scripts/update_readme.py's block from docs/compare."""
    spec = importlib.util.spec_from_file_location("update_readme", ROOT / "scripts" / "update_readme.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    text = (ROOT / "README.md").read_text()
    inside = text.split(module.BEGIN, 1)[1].split(module.END, 1)[0]
    assert inside.strip() == module.generated_block(ROOT).strip()

"""The README's results sections are the ones the project's commands generated."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]


def _update_readme() -> ModuleType:
    spec = importlib.util.spec_from_file_location("update_readme", ROOT / "scripts" / "update_readme.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _between(begin: str, end: str) -> str:
    return (ROOT / "README.md").read_text().split(begin, 1)[1].split(end, 1)[0].strip()


def test_readme_comparison_is_the_generated_one() -> None:
    """README.md between the compare markers equals scripts/update_readme.py's block from docs/compare."""
    module = _update_readme()
    assert _between(module.BEGIN, module.END) == module.generated_block(ROOT).strip()


def test_readme_speed_tables_are_the_generated_ones() -> None:
    """README.md between the perf markers equals docs/perf/perf.md, the output of puma-bench perf."""
    module = _update_readme()
    assert _between(module.PERF_BEGIN, module.PERF_END) == module.perf_block(ROOT).strip()


def test_readme_throughput_table_is_the_generated_one() -> None:
    """README.md between the throughput markers equals docs/throughput/throughput.md (puma-bench throughput)."""
    module = _update_readme()
    assert _between(module.THROUGHPUT_BEGIN, module.THROUGHPUT_END) == module.throughput_block(ROOT).strip()


def test_readme_mutation_counts_are_the_generated_ones() -> None:
    """README.md between the mutation markers equals the count tables of docs/mutation (mutation_summary.py)."""
    module = _update_readme()
    assert _between(module.MUTATION_BEGIN, module.MUTATION_END) == module.mutation_block(ROOT).strip()

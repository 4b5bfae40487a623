"""The README's results sections are the ones the project's commands generated."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _update_readme() -> ModuleType:
    spec = importlib.util.spec_from_file_location("update_readme", ROOT / "scripts" / "update_readme.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(
    ("begin", "end", "block"),
    [
        ("BEGIN", "END", "generated_block"),  # docs/compare (puma-bench compare) and the shipped models
        ("PERF_BEGIN", "PERF_END", "perf_block"),  # docs/perf/perf.md (puma-bench perf)
        ("THROUGHPUT_BEGIN", "THROUGHPUT_END", "throughput_block"),  # docs/throughput (puma-bench throughput)
        ("MUTATION_BEGIN", "MUTATION_END", "mutation_block"),  # docs/mutation (scripts/mutation_summary.py)
        ("CPU_BEGIN", "CPU_END", "cpu_block"),  # docs/cpu (scripts/cpu_configurations.py)
        ("VERDICT_BEGIN", "VERDICT_END", "verdict_block"),  # the headline: docs/compare's verdict sections
        ("SPEED_BEGIN", "SPEED_END", "speed_block"),  # the README's speed table: docs/perf/perf.json
        ("TARGETS_BEGIN", "TARGETS_END", "vector_targets_block"),  # docs/performance.md: the vector env's targets
        ("BUDGETS_BEGIN", "BUDGETS_END", "controller_budgets_block"),  # docs/performance.md: the laws' step budgets
        ("OBSERVATION_BEGIN", "OBSERVATION_END", "observation_block"),  # docs/environment.md: puma_envs.observation
        ("PAPER_FINDINGS_BEGIN", "PAPER_FINDINGS_END", "paper_findings_block"),  # docs/results.md: docs/paper's csv
    ],
    ids=[
        "compare",
        "perf",
        "throughput",
        "mutation",
        "cpu",
        "verdict",
        "speed",
        "vector-targets",
        "budgets",
        "observation",
        "paper-findings",
    ],
)
def test_readme_section_is_the_generated_one(begin: str, end: str, block: str) -> None:
    """README.md between each pair of markers equals scripts/update_readme.py's block from the generated docs."""
    module = _update_readme()
    document, wanted = module.expected(getattr(module, begin), getattr(module, block)(ROOT), ROOT)
    inside = document.read_text().split(getattr(module, begin), 1)[1].split(getattr(module, end), 1)[0]
    assert inside.strip() == wanted.strip()


@pytest.mark.parametrize("slug", list(_update_readme().PAPER_SECTIONS))
def test_readme_paper_tables_are_the_generated_ones(slug: str) -> None:
    """Each paper table in README.md equals its section of docs/paper/paper.md (puma-bench paper)."""
    module = _update_readme()
    begin, end = module.paper_markers(slug)
    document, wanted = module.expected(begin, module.paper_block(slug, ROOT), ROOT)
    inside = document.read_text().split(begin, 1)[1].split(end, 1)[0]
    assert inside.strip() == wanted.strip()


def test_the_comparison_page_is_what_its_records_render() -> None:
    """docs/compare/compare.md equals the pages rendered from docs/compare/records.jsonl, in the job order
    puma-bench compare lists (so no hand edit and no stale page survives; the blocks above copy this page)."""
    from baselines.bench.compare import comparison_jobs, shipped_models
    from baselines.bench.pages import render
    from baselines.bench.records import RecordSet
    from baselines.results import read_records

    found, _ = read_records(ROOT / "docs" / "compare" / "records.jsonl")
    by_job = {(r.policy, r.scenario, r.seed, tuple(sorted(r.job["env_kwargs"].items()))): r for r in found.values()}
    jobs = comparison_jobs(shipped_models(ROOT / "models"))
    ordered = [by_job[(j.policy.label, j.scenario, j.seed, j.env_kwargs)] for j in jobs]
    assert len(ordered) == len(found)
    assert render(RecordSet(ordered)) == (ROOT / "docs" / "compare" / "compare.md").read_text()

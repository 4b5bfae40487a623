"""The docs say what the code does: tables equal the code's names and numbers, links resolve, the README is short."""

from __future__ import annotations

import inspect
import re
from pathlib import Path

import numpy as np

import puma_envs
from controllers.registry import CONTROLLER_NAMES
from puma_envs.constants import PEAK_TORQUES
from puma_envs.env import DEFAULT_ACCEL_LIMIT, OBSERVATION_EXTRAS, PumaTrackingEnv

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def _section(path: Path, heading: str) -> str:
    text = path.read_text()
    start = text.index(heading) + len(heading)
    level = heading.split()[0]
    end = text.find(f"\n{level} ", start)
    return text[start : end if end >= 0 else len(text)]


def _first_column(table: str) -> set[str]:
    names = set()
    for line in table.splitlines():
        if line.startswith("| `"):
            names.update(re.findall(r"`([a-z_]+)`", line.split("|")[1]))
    return names


def test_the_observation_table_lists_the_env_layout() -> None:
    """docs/environment.md's observation table names exactly the blocks of obs_slices (all extras on)."""
    env = PumaTrackingEnv(observation_extras=OBSERVATION_EXTRAS)
    documented = _first_column(_section(ROOT / "docs" / "environment.md", "### Observation"))
    assert documented == set(env.obs_slices)
    env.close()


def test_the_action_table_gives_the_code_bounds() -> None:
    """The documented peak torques and outer-loop bound are the constants the env uses."""
    actions = _section(ROOT / "docs" / "environment.md", "### Actions")
    listed = re.search(r"`PEAK_TORQUES` = \[([^\]]+)\]", actions)
    assert listed is not None
    np.testing.assert_array_equal([float(x) for x in listed.group(1).split(",")], PEAK_TORQUES)
    assert f"default {DEFAULT_ACCEL_LIMIT:.0e}".replace("+0", "") in actions


def test_the_arguments_table_lists_the_constructor() -> None:
    """Every PumaTrackingEnv argument, and nothing else, has a row in the arguments table."""
    documented = _first_column(_section(ROOT / "docs" / "environment.md", "### Arguments"))
    params = [p for p in inspect.signature(PumaTrackingEnv.__init__).parameters if p != "self"]
    assert documented == set(params)


def test_the_scenario_page_names_every_scenario() -> None:
    """docs/scenarios.md mentions every registered scenario by name."""
    text = (ROOT / "docs" / "scenarios.md").read_text()
    sweep_points = {s.name for family in puma_envs.SWEEPS.values() for s in family.values()}
    missing = [name for name in puma_envs.SCENARIOS if f"`{name}`" not in text and name not in sweep_points]
    assert not missing


def test_the_baselines_page_names_every_controller() -> None:
    """docs/baselines.md mentions every registered controller (controllers.registry.CONTROLLER_NAMES)."""
    text = (ROOT / "docs" / "baselines.md").read_text()
    assert [name for name in CONTROLLER_NAMES if f"`{name}`" not in text] == []


def test_relative_links_resolve() -> None:
    """Every relative link in the README and docs/ points at a file that exists."""
    broken = []
    for doc in DOCS:
        for target in re.findall(r"\]\(([^)\s]+)\)", doc.read_text()):
            if target.startswith(("http:", "https:", "#", "mailto:")):
                continue
            if not (doc.parent / target.split("#")[0]).exists():
                broken.append(f"{doc.name}: {target}")
    assert broken == []


def test_the_readme_is_short_and_speaks_to_users() -> None:
    """The README stays under 250 lines, and no user-facing page uses issue language."""
    assert len((ROOT / "README.md").read_text().splitlines()) <= 250
    for doc in DOCS:
        text = doc.read_text().lower()
        assert "issue asked" not in text and "the speed issue" not in text, doc.name


def test_the_readme_examples_run() -> None:
    """Every Python block in the README runs as written."""
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.S)
    assert blocks
    for block in blocks:
        exec(compile(block, "README.md", "exec"), {})


GENERATED = re.compile(r"<!-- ([\w:-]+):begin.*?-->.*?<!-- \1:end -->", re.S)
"""A block between a pair of scripts/update_readme.py's markers: made from the records, checked elsewhere."""

NUMBER = re.compile(r"(?<![\w.])(\d+\.\d+(?:e-?\d+)?|\d+(?:\.\d+)?e-?\d+)(?=\s?rad(?!/))")
"""A number given in rad (not rad/s): how a page would quote an error."""


def _significant(token: str) -> int:
    return len(token.split("e")[0].replace(".", "").lstrip("0"))


def _quotable_values() -> dict[str, set[float]]:
    """Per policy label and configuration name: every median, truncated median, IQM and paper-episode error
    (rad) the comparison's records give it, as a page could quote them."""
    from baselines.bench.records import RecordSet
    from baselines.results import read_records
    from baselines.stats import iqm

    found, _ = read_records(ROOT / "docs" / "compare" / "records.jsonl")
    records = RecordSet(list(found.values()))
    values: dict[str, set[float]] = {}
    for config in records.configurations.values():
        mine: set[float] = set()
        for suite in puma_envs.EVALUATION_SUITES:
            rows = records.on(suite)
            if all(label in rows for label in config.labels):
                mine.add(records.median(config, suite))
                mine.add(float(np.median([r.overall_rms_error for label in config.labels for r in rows[label]])))
                mine.add(iqm(records.scores(config.labels, suite)))
        for r in records.records:
            if r.policy in config.labels and r.scenario.startswith("paper"):
                mine |= {r.overall_rms_error, r.overall_max_error}
        for name in (config.name, *config.labels):
            values.setdefault(name, set()).update(v for v in mine if np.isfinite(v) and v > 0)
    return values


def quoted_results(text: str, values: dict[str, set[float]]) -> list[tuple[str, str]]:
    """(policy, number) for each error in rad outside the generated blocks that equals, to its own
    significant digits (two or more), a value of a policy named in the same paragraph."""
    hits = []
    for paragraph in re.split(r"\n\s*\n", GENERATED.sub("", text)):
        names = [n for n in values if re.search(rf"(?<![\w-]){re.escape(n)}(?![\w-])", paragraph, flags=re.I)]
        for token in NUMBER.findall(paragraph) if names else []:
            digits, x = _significant(token), float(token)
            if digits < 2:
                continue
            hits += [(n, token) for n in names if any(float(f"{v:.{digits}g}") == x for v in values[n])]
    return hits


def test_no_page_quotes_a_comparison_result_it_did_not_generate() -> None:
    """Outside the generated blocks, no page of README.md and docs/ quotes a policy's median, IQM or paper error."""
    values = _quotable_values()
    quoted = {str(path.relative_to(ROOT)): quoted_results(path.read_text(), values) for path in DOCS}
    assert {path: hits for path, hits in quoted.items() if hits} == {}


def test_the_quote_check_finds_a_quoted_median() -> None:
    """A sentence giving dob-ctc's robustness median is caught, inside a generated block it is not."""
    values = _quotable_values()
    from baselines.bench.records import RecordSet
    from baselines.results import read_records

    found, _ = read_records(ROOT / "docs" / "compare" / "records.jsonl")
    records = RecordSet(list(found.values()))
    median = records.median(records.law("dob-ctc"), "robustness")
    sentence = f"On robustness `dob-ctc` reaches {median:.2g} rad."
    assert quoted_results(sentence, values) == [("dob-ctc", f"{median:.2g}")]
    block = f"<!-- compare:begin (scripts/update_readme.py) -->\n{sentence}\n<!-- compare:end -->"
    assert quoted_results(block, values) == []


def test_the_ablation_page_is_what_its_runs_render() -> None:
    """docs/ablation.md is scripts/ablation.py's rendering of docs/ablation/*.json, one row per sweep run."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("ablation", ROOT / "scripts" / "ablation.py")
    assert spec is not None and spec.loader is not None
    ablation = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ablation)
    sweep = Path("sweeps/ars-ablation.toml")
    entries = ablation.load(ROOT / "docs" / "ablation", ROOT / sweep)
    assert (ROOT / "docs" / "ablation.md").read_text() == ablation.render(entries, sweep)
    assert entries[0]["changed"] == {} and all(e["changed"] for e in entries[1:])


def test_the_configurations_table_counts_the_shipped_seeds() -> None:
    """Each row of learning.md's configurations table gives as many seeds as models/ holds for its names."""
    text = (ROOT / "docs" / "learning.md").read_text()
    table = text.split("#### Configurations in the tables", 1)[1].split("\n\n", 2)[1]
    rows = [line.split("|")[1:3] for line in table.splitlines()[2:]]
    assert len(rows) >= 10
    models = [p.name for p in (ROOT / "models").iterdir() if p.is_dir()]
    for names, seeds in rows:
        listed = [n for n in re.findall(r"`([^`]+)`", names) if not n.startswith("-")]
        counts = seeds.replace("each", "").split(",")
        counts = counts * len(listed) if len(counts) == 1 else counts
        for name, count in zip(listed, counts, strict=True):
            shipped = sum(re.fullmatch(rf"{re.escape(name)}(-s\d+)?", m) is not None for m in models)
            assert shipped == int(count), f"{name}: the table says {count.strip()} seeds, models/ holds {shipped}"

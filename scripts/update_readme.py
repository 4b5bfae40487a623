"""Copy generated results into README.md and the docs/ pages, between their markers.

- the comparison, ``docs/compare/compare.md`` (``puma-bench compare --out docs/compare``);
- the speed tables, ``docs/perf/perf.md`` and the README's speed table from ``docs/perf/perf.json``
  (``puma-bench perf --out docs/perf``);
- the paper reproduction's tables, ``docs/paper/paper.md`` (``puma-bench paper --out docs/paper``);
- the kept tuning study's trials, ``tuning/studies/ppo-scratch.db`` (``puma-train tune tuning/ppo-scratch.toml``,
  its ``study.db`` copied there);
- the parallel throughput, ``docs/throughput/throughput.md`` (``puma-bench throughput --out docs/throughput``);
- the benchmark on other CPUs' code paths, ``docs/cpu/cpu.md``
  (``python scripts/cpu_configurations.py --out results/cpu --write docs/cpu/cpu.md``);
- the mutation counts, ``docs/mutation/*.md`` (``mutmut run`` and ``scripts/mutation_summary.py``)
  and the planted bugs caught (``scripts/planted_bugs.py``).

Run after either command:  python scripts/update_readme.py
Each block goes wherever its markers are (README.md or a page under docs/), with its
links made relative to that file; the sections are then exactly what the commands
produced (tests/test_readme.py checks that they agree).
"""

from __future__ import annotations

import json
import re
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BEGIN, END = "<!-- compare:begin (scripts/update_readme.py) -->", "<!-- compare:end -->"
PERF_BEGIN, PERF_END = "<!-- perf:begin (scripts/update_readme.py) -->", "<!-- perf:end -->"
THROUGHPUT_BEGIN, THROUGHPUT_END = "<!-- throughput:begin (scripts/update_readme.py) -->", "<!-- throughput:end -->"
MUTATION_BEGIN, MUTATION_END = "<!-- mutation:begin (scripts/update_readme.py) -->", "<!-- mutation:end -->"
CPU_BEGIN, CPU_END = "<!-- cpu:begin (scripts/update_readme.py) -->", "<!-- cpu:end -->"
VERDICT_BEGIN, VERDICT_END = "<!-- verdict:begin (scripts/update_readme.py) -->", "<!-- verdict:end -->"
SPEED_BEGIN, SPEED_END = "<!-- speed:begin (scripts/update_readme.py) -->", "<!-- speed:end -->"
TARGETS_BEGIN = "<!-- vector-targets:begin (scripts/update_readme.py) -->"
TARGETS_END = "<!-- vector-targets:end -->"
OBSERVATION_BEGIN = "<!-- observation:begin (scripts/update_readme.py) -->"
OBSERVATION_END = "<!-- observation:end -->"
TUNING_BEGIN = "<!-- tuning:begin (scripts/update_readme.py) -->"
TUNING_END = "<!-- tuning:end -->"
TUNING_STUDY = ("tuning/studies/ppo-scratch.db", "ppo-scratch")
"""The tuning study docs/learning.md shows: its database in the repository and its name."""
BUDGETS_BEGIN = "<!-- controller-budgets:begin (scripts/update_readme.py) -->"
BUDGETS_END = "<!-- controller-budgets:end -->"
CONTROLLER_BUDGETS_US = {
    "ctc-paper": 10.0,
    "ctc": 10.0,
    "pfc": 15.0,
    "pfc-robust": 20.0,
    "adaptive-ctc": 50.0,
    "dob-ctc": 50.0,
}
"""Each law's budget of ``predict`` time per control step (µs), against perf's median."""
SPEED_ARMS = (16, 64)
"""The native vector env sizes of the README's speed table."""


def generated_block(root: Path = ROOT) -> str:
    """The README block: compare.md without its title, headings demoted one level, plus the training curves."""
    text = (root / "docs" / "compare" / "compare.md").read_text()
    lines = text.splitlines()[1:]  # drop "# Classical vs learned policies"
    body = "\n".join(("#" + line) if line.startswith("## ") else line for line in lines).strip()
    curves = sorted((root / "models").glob("*/training_curve.png"))
    models = ["### Shipped models", "", models_table(root), ""]
    figures = [
        "![robustness curves](docs/compare/robustness_curves.png)",
        "",
        "![learning curves of RL from scratch](docs/compare/learning_curves.png)",
        "",
        "![tracking error](docs/compare/tracking_error.png)",
    ]
    training = ["### Training curves", ""] + [f"![{p.parent.name}]({p.relative_to(root).as_posix()})" for p in curves]
    return "\n".join([body, "", *figures, "", *models, *training])


def verdict_block(root: Path = ROOT) -> str:
    """The README's headline: the best-per-suite table and the learning verdict of docs/compare/compare.md."""
    lines = (root / "docs" / "compare" / "compare.md").read_text().splitlines()

    def section(title: str) -> list[str]:
        start = lines.index(f"## {title}") + 1
        end = next((i for i in range(start, len(lines)) if lines[i].startswith("## ")), len(lines))
        return lines[start:end]

    body = [
        "### Best per suite",
        *section("Best per suite"),
        "### Learned configurations",
        *section("Learning verdict"),
    ]
    return "\n".join(body).strip()


def perf_block(root: Path = ROOT) -> str:
    """The README block: perf.md without its title."""
    lines = (root / "docs" / "perf" / "perf.md").read_text().splitlines()[1:]
    return "\n".join(lines).strip()


def _median_ratio(a: list[float], b: list[float]) -> float:
    """The median of a[i] / b[i]: ratios of runs made in the same repetition."""
    return statistics.median(x / y for x, y in zip(a, b, strict=True))


def speed_block(root: Path = ROOT) -> str:
    """The README's speed table, from docs/perf/perf.json: single env, native vector env, Reacher-v5, bare loop."""
    data = json.loads((root / "docs" / "perf" / "perf.json").read_text())
    rates, vector = data["step_rates"], data["vector"]

    reacher = rates.get("Reacher-v5", {}).get("samples")
    rows = ["| loop, one core | arm-periods/s | × single env | × Reacher-v5 |", "|---|---|---|---|"]
    for mode, single in (("torque", "torque, nominal"), ("outer loop", "outer loop, nominal")):
        samples = rates[single]["samples"]
        versus = f"{_median_ratio(samples, reacher):.2f}" if reacher else "–"
        rows.append(f"| single env, {mode} (`gym.make`) | {rates[single]['median']:.0f} | 1 | {versus} |")
        for n in SPEED_ARMS:
            row = vector[f"{mode}, N={n}"]
            versus = f"{row['reacher']['median']:.2f}" if "reacher" in row else "–"
            rows.append(
                f"| native vector env, {mode}, N = {n} | {row['rate']['median']:.0f} | {row['single']['median']:.2f}"
                f" | {versus} |"
            )
    if reacher:
        rows.append(f"| Reacher-v5 (MuJoCo) | {rates['Reacher-v5']['median']:.0f} | | 1 |")
    bare = "bare PyBullet loop, arm held"
    rows.append(f"| bare PyBullet loop (the plant's 3 calls, nothing else) | {rates[bare]['median']:.0f} | | |")
    ppo = data["ppo"]
    ratio = f"{_median_ratio(ppo['native']['learn']['samples'], ppo['dummy']['learn']['samples']):.2f}"
    rollout = f"{_median_ratio(ppo['native']['rollout']['samples'], ppo['dummy']['rollout']['samples']):.2f}"
    note = (
        f"`puma-train`'s PPO on {data['ppo_envs']} envs: {ppo['native']['learn']['median']:.0f} env-steps/s through"
        f" the native env, {ratio}× `DummyVecEnv` ({rollout}× in rollout collection alone). Memory:"
        f" {data['vector_rss_mb_per_arm']:.0f} MB per arm, about what as many single envs take."
    )
    return "\n".join([*rows, "", note])


VECTOR_TARGETS = (
    ("torque, N=16 vs the single env", "torque, N=16", "single", 2.0),
    ("torque, N=16 vs Reacher-v5", "torque, N=16", "reacher", 1.8),
    ("outer loop, N=16 vs the single env", "outer loop, N=16", "single", 1.8),
    ("stretch: torque, N=16 vs the bare PyBullet loop, per arm", "torque, N=16", "bare", 0.75),
)
"""(target, vector row, ratio key, required ratio) of the native vector env's targets."""

PPO_TARGET = 1.5
"""PPO env-steps/s through NativeVecEnv over DummyVecEnv, required."""


def vector_targets_block(root: Path = ROOT) -> str:
    """docs/performance.md's target table, from docs/perf/perf.json: each ratio, its target, met or not."""
    data = json.loads((root / "docs" / "perf" / "perf.json").read_text())
    rows = ["| target | measured (median) | required | status |", "|---|---|---|---|"]

    def row(label: str, value: float, required: float) -> str:
        return f"| {label} | {value:.2f}× | ≥ {required:.2f}× | {'met' if value >= required else '**not met**'} |"

    for label, key, ratio, required in VECTOR_TARGETS:
        summary = data["vector"][key].get(ratio)
        if summary is not None:
            rows.append(row(label, summary["median"], required))
    ppo = data["ppo"]
    value = _median_ratio(ppo["native"]["learn"]["samples"], ppo["dummy"]["learn"]["samples"])
    rows.append(row(f"PPO env-steps/s, {data['ppo_envs']} envs, NativeVecEnv vs DummyVecEnv", value, PPO_TARGET))
    return "\n".join(rows)


def observation_block(root: Path = ROOT) -> str:
    """docs/environment.md's observation table: the blocks as puma_envs.observation declares them."""
    from puma_envs.observation import table

    return table()


def controller_budgets_block(root: Path = ROOT) -> str:
    """docs/performance.md's table of each law's median ``predict`` time against its budget, from perf.json."""
    data = json.loads((root / "docs" / "perf" / "perf.json").read_text())["controller_us"]
    rows = ["| controller | median µs per step | budget µs | status |", "|---|---|---|---|"]
    for name, budget in CONTROLLER_BUDGETS_US.items():
        if name in data:
            median = data[name]["median_us"]
            rows.append(f"| {name} | {median:.3g} | ≤ {budget:g} | {'met' if median <= budget else '**not met**'} |")
    return "\n".join(rows)


def tuning_block(root: Path = ROOT) -> str:
    """The kept tuning study's trials (``baselines.learning.tune.trials_table``), read from its database."""
    from baselines.learning.tune import load_study, trials_table

    database, name = TUNING_STUDY
    return trials_table(load_study(root / database, name))


def throughput_block(root: Path = ROOT) -> str:
    """The README block: throughput.md as ``puma-bench throughput`` wrote it."""
    return (root / "docs" / "throughput" / "throughput.md").read_text().strip()


def cpu_block(root: Path = ROOT) -> str:
    """The reliability page's block: the benchmark on other CPUs' code paths (scripts/cpu_configurations.py)."""
    text = (root / "docs" / "cpu" / "cpu.md").read_text().strip()
    return text.split("\n", 1)[1].strip()  # without the page's own title


def mutation_block(root: Path = ROOT) -> str:
    """The README block: the count tables of docs/mutation/before.md and summary.md, and the planted bugs caught."""

    def counts(name: str) -> str:
        text = (root / "docs" / "mutation" / name).read_text()
        return "\n".join(line for line in text.splitlines() if line.startswith("|"))

    planted = json.loads((root / "docs" / "mutation" / "planted.json").read_text())
    caught = sum(bool(r["caught"]) for r in planted)
    return "\n".join(
        [
            "First run, before the new tests:",
            "",
            counts("before.md"),
            "",
            "Now:",
            "",
            counts("summary.md"),
            "",
            f"Planted bugs ([`docs/mutation/planted.md`](docs/mutation/planted.md)):"
            f" **{caught} of {len(planted)} caught**.",
        ]
    )


PAPER_SECTIONS = {
    "ideal": "Summary, ideal",
    "peak-torques": "Summary, peak-torques",
    "realistic": "Paper model vs realistic arm (peak torques)",
    "smoothing": "PFC smoothing sensitivity (ideal arm)",
    "error-fit": "PFC error extrapolation (ideal arm)",
    "robustness": "Robustness suite (peak torques)",
    "compute": "Compute time per control step",
}
"""README slug -> the section of docs/paper/paper.md whose table the README shows."""


def paper_markers(slug: str) -> tuple[str, str]:
    """The README markers around the paper table ``slug``."""
    return f"<!-- paper:{slug}:begin (scripts/update_readme.py) -->", f"<!-- paper:{slug}:end -->"


def paper_block(slug: str, root: Path = ROOT) -> str:
    """The table (and any lines up to the next heading) of one section of docs/paper/paper.md."""
    lines = (root / "docs" / "paper" / "paper.md").read_text().splitlines()
    start = lines.index(f"## {PAPER_SECTIONS[slug]}") + 1
    end = next((i for i in range(start, len(lines)) if lines[i].startswith("## ")), len(lines))
    return "\n".join(lines[start:end]).strip()


PAPER_FINDINGS_BEGIN = "<!-- paper-findings:begin (scripts/update_readme.py) -->"
PAPER_FINDINGS_END = "<!-- paper-findings:end -->"


def _paper_episodes(root: Path) -> dict[tuple[str, str, str], list[dict[str, float]]]:
    """docs/paper/paper.csv per (setting, scenario, controller): one dict per episode, each column's worst
    joint (NaN where a joint has no value, as a recovery that never came) and ``diverged`` 0 or 1."""
    import csv
    import math

    joints: dict[tuple[str, str, str, str], list[dict[str, str]]] = {}
    with open(root / "docs" / "paper" / "paper.csv", newline="") as f:
        for row in csv.DictReader(f):
            joints.setdefault((row["setting"], row["scenario"], row["controller"], row["seed"]), []).append(row)
    out: dict[tuple[str, str, str], list[dict[str, float]]] = {}
    for (setting, scenario, law, _), rows in joints.items():
        episode = {}
        for column in ("rms_error", "max_error", "peak_torque", "saturation", "recovery_time", "diverged"):
            values = [float(r[column]) if r[column] != "" else math.nan for r in rows]
            episode[column] = math.nan if any(v != v for v in values) else max(values)
        out.setdefault((setting, scenario, law), []).append(episode)
    return out


def paper_findings_block(root: Path = ROOT) -> str:
    """The paper reproduction's comparisons as sentences, every number computed from docs/paper/paper.csv."""
    episodes = _paper_episodes(root)

    def one(setting: str, scenario: str, law: str) -> dict[str, float]:
        return episodes[(setting, scenario, law)][0]

    def fate(setting: str, scenario: str, law: str) -> str:
        return "diverges" if one(setting, scenario, law)["diverged"] else "does not diverge"

    def recovery(setting: str, law: str) -> str:
        ms = one(setting, "paper-output-disturbance", law)["recovery_time"] * 1e3
        return "never" if ms != ms else f"after {ms:.0f} ms"

    pfc, paper = one("ideal", "paper-tracking", "pfc"), one("ideal", "paper-tracking", "ctc-paper")
    step = {law: one("ideal", "paper-output-disturbance", law) for law in ("pfc", "ctc-paper")}
    limited = one("peak-torques", "paper-output-disturbance", "ctc-paper")
    model = {law: one("ideal", "paper-model-error", law)["max_error"] for law in ("pfc-robust", "ctc-paper", "ctc")}
    real = [one("realistic-arm", "realistic-arm", law)["max_error"] for law in ("pfc-robust", "ctc", "ctc-paper")]
    suite = {law: episodes[("robustness", "robustness", law)] for law in ("pfc", "pfc-robust", "ctc-paper")}
    worst = {law: max(e["max_error"] for e in suite[law]) for law in ("pfc-robust", "ctc-paper")}
    lines = [
        f"- Tracking on the exact arm (`paper-tracking`, ideal): peak error {pfc['max_error']:.2g} rad for `pfc`"
        f" against {paper['max_error']:.2g} rad for `ctc-paper` ({paper['max_error'] / pfc['max_error']:.3g}x"
        f" smaller); peak torque {pfc['peak_torque']:.1f} against {paper['peak_torque']:.1f} N m.",
        f"- After the +0.2 rad output step (ideal): peak torque {step['pfc']['peak_torque']:.2g} N m for `pfc`"
        f" against {step['ctc-paper']['peak_torque']:.2g} N m for `ctc-paper`; back within 0.01 rad on every"
        f" joint {recovery('ideal', 'pfc')} and {recovery('ideal', 'ctc-paper')}.",
        f"- The same step with the PUMA peak torques: `ctc-paper` saturates up to {limited['saturation']:.0%} of"
        f" the time and swings to {limited['max_error']:.2g} rad; the paper's `pfc`"
        f" {fate('peak-torques', 'paper-output-disturbance', 'pfc')}; `pfc-robust` recovers"
        f" {recovery('peak-torques', 'pfc-robust')}, `ctc` {recovery('peak-torques', 'ctc')}.",
        f"- `paper-model-error` (ideal): peak error {model['pfc-robust']:.2g} rad for `pfc-robust`,"
        f" {model['ctc-paper']:.2g} rad for `ctc-paper` and {model['ctc']:.2g} rad for `ctc`; the paper's `pfc`"
        f" {fate('ideal', 'paper-model-error', 'pfc')} and peaks at"
        f" {one('ideal', 'paper-model-error', 'pfc')['max_error']:.2g} rad.",
        f"- `realistic-arm` (paper model, realistic plant): peak errors {min(real):.2g}–{max(real):.2g} rad for"
        f" `pfc-robust`, `ctc` and `ctc-paper`,"
        f" {one('realistic-arm', 'realistic-arm', 'dob-ctc')['max_error']:.2g} rad for `dob-ctc`; the paper's"
        f" `pfc` {fate('realistic-arm', 'realistic-arm', 'pfc')}.",
        f"- `robustness` (20 seeds, peak torques): the paper's `pfc` diverges in"
        f" {sum(int(e['diverged']) for e in suite['pfc'])} of {len(suite['pfc'])} episodes; the worst episode of"
        f" `pfc-robust` peaks at {worst['pfc-robust']:.2g} rad, that of `ctc-paper` at {worst['ctc-paper']:.2g} rad.",
    ]
    return "\n".join(lines)


def models_table(root: Path = ROOT) -> str:
    """One row per shipped model, read from its manifest."""
    from baselines.learning.manifest import read_manifest, training_budget

    rows = [
        "| model | training | env | residual on | period (ms) | trained steps | shipped checkpoint"
        " | validation mean return |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for path in sorted((root / "models").glob("*/manifest.json")):
        m = read_manifest(path.parent)
        stack, budget = m["stack"], training_budget(m)
        mean = sum(m["validation"]["returns"]) / len(m["validation"]["returns"])
        selected = m.get("selected_at_timesteps", m["total_timesteps"])
        rows.append(
            f"| `{path.parent.name}` | {budget['method']} | `{stack['env_id']}` | {stack['residual_on'] or '–'}"
            f" | {budget['period_ms']:g} | {int(budget['env_steps']):,} | {selected:,} | {mean:.4g} |"
        )
    return "\n".join(rows)


DOCUMENTS = ("README.md", "docs/*.md")
"""Where markers may be: the README and the pages under docs/."""


def documents(root: Path = ROOT) -> list[Path]:
    """The files markers may be in."""
    return [root / "README.md", *sorted((root / "docs").glob("*.md"))]


def holder(begin: str, root: Path = ROOT) -> Path:
    """The one document that holds a marker.

    Raises:
        ValueError: If none or several do.
    """
    found = [path for path in documents(root) if begin in path.read_text()]
    if len(found) != 1:
        raise ValueError(f"marker {begin} is in {len(found)} documents ({[str(p) for p in found]}); it must be in one")
    return found[0]


def relinked(block: str, document: Path, root: Path = ROOT) -> str:
    """A block's root-relative links and images made relative to ``document``'s directory."""
    if document.parent == root:
        return block

    def fix(match: re.Match[str]) -> str:
        target = match.group(1)
        if target.startswith("docs/"):
            return f"]({target[len('docs/') :]})"
        return f"](../{target})"

    return re.sub(r"\]\((?!https?:|#|\.\./)([^)]+)\)", fix, block)


def expected(begin: str, block: str, root: Path = ROOT) -> tuple[Path, str]:
    """(the document holding ``begin``, the text that belongs between its markers)."""
    document = holder(begin, root)
    return document, relinked(block, document, root)


def _replace(text: str, begin: str, end: str, block: str) -> str:
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    return f"{head}{begin}\n{block}\n{end}{tail}"


def sections() -> list[tuple[str, str, str]]:
    """(begin marker, end marker, generated text) of every block."""
    out = [
        (BEGIN, END, generated_block()),
        (PERF_BEGIN, PERF_END, perf_block()),
        (THROUGHPUT_BEGIN, THROUGHPUT_END, throughput_block()),
        (MUTATION_BEGIN, MUTATION_END, mutation_block()),
        (CPU_BEGIN, CPU_END, cpu_block()),
        (VERDICT_BEGIN, VERDICT_END, verdict_block()),
        (SPEED_BEGIN, SPEED_END, speed_block()),
        (TARGETS_BEGIN, TARGETS_END, vector_targets_block()),
        (BUDGETS_BEGIN, BUDGETS_END, controller_budgets_block()),
        (OBSERVATION_BEGIN, OBSERVATION_END, observation_block()),
        (TUNING_BEGIN, TUNING_END, tuning_block()),
        (PAPER_FINDINGS_BEGIN, PAPER_FINDINGS_END, paper_findings_block()),
    ]
    out += [(*paper_markers(slug), paper_block(slug)) for slug in PAPER_SECTIONS]
    return out


def main() -> int:
    texts = {path: path.read_text() for path in documents()}
    for begin, end, block in sections():
        try:
            document, text = expected(begin, block)
        except ValueError as exc:
            print(exc, file=sys.stderr)
            return 1
        if end not in texts[document]:
            print(f"{document} lacks the end marker {end}", file=sys.stderr)
            return 1
        texts[document] = _replace(texts[document], begin, end, text)
    for path, text in texts.items():
        if path.read_text() != text:
            path.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

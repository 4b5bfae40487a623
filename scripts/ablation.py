"""The ablation of the headline RL-from-scratch configuration: each run of a sweep file on the held-out suites.

    puma-train sweep sweeps/ars-ablation.toml --executor process --workers 2
    python scripts/ablation.py                   # evaluate each run, write docs/ablation/*.json and docs/ablation.md
    python scripts/ablation.py --render-only     # rewrite docs/ablation.md from the JSON files

The sweep's first configuration is the reference; every other one changes some of its options (the
table lists which, read from the configs, not typed). Each model directory is evaluated with
``puma-bench evaluate``'s :func:`~baselines.bench.benchmark.evaluate_policy` on ``robustness`` and
``generalization`` (records under ``results/ablation/``), and its summary, the changed options and its
budget go to ``docs/ablation/<run>.json``; ``docs/ablation.md`` is rendered from those files alone
(``tests/test_docs.py`` checks the page is what they render).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
SUITES = ("robustness", "generalization")
DEFAULT_SWEEP = Path("sweeps/ars-ablation.toml")
DEFAULT_JSON = Path("docs/ablation")
DEFAULT_PAGE = Path("docs/ablation.md")


def evaluate(sweep: Path, out: Path, results: Path, workers: int) -> list[dict[str, Any]]:
    """Evaluate every run of ``sweep`` and write its JSON into ``out``; returns them, the reference first."""
    from baselines.bench.benchmark import evaluate_policy
    from baselines.learning.config import settings_differ
    from baselines.learning.manifest import read_manifest, training_budget
    from baselines.learning.sweep import load_sweep

    runs = load_sweep(sweep)
    if len(runs) < 2:
        raise SystemExit(f"{sweep}: an ablation needs a reference run and at least one other")
    reference = runs[0].train_config()
    mine = reference.to_json()
    out.mkdir(parents=True, exist_ok=True)
    entries = []
    for run in runs:
        directory = Path(run.out)
        if not (directory / "manifest.json").is_file():
            raise SystemExit(f"{directory}: no finished model (train it first: puma-train sweep {sweep})")
        manifest = read_manifest(directory)
        executor = "process" if workers > 1 else "serial"
        summary = evaluate_policy(
            str(directory),
            results / directory.name,
            SUITES,
            directory.name,
            baseline=None,
            executor=executor,
            workers=workers,
        )
        config = run.train_config()
        entry = {
            "run": directory.name,
            "changed": {k: [mine[k], config.to_json()[k]] for k in settings_differ(reference, config.to_json())},
            "budget": training_budget(manifest),
            "selected_at_timesteps": manifest["selected_at_timesteps"],
            "suites": summary["suites"],
        }
        (out / f"{directory.name}.json").write_text(json.dumps(entry, indent=2, sort_keys=True) + "\n")
        entries.append(entry)
    return entries


def load(out: Path, sweep: Path) -> list[dict[str, Any]]:
    """The JSON files of a sweep's runs, in the sweep's order (the reference first)."""
    from baselines.learning.sweep import load_sweep

    return [json.loads((out / f"{Path(run.out).name}.json").read_text()) for run in load_sweep(sweep)]


def _value(value: Any) -> str:
    return ",".join(map(str, value)) if isinstance(value, list) else str(value)


def render(entries: list[dict[str, Any]], sweep: Path) -> str:
    """docs/ablation.md: one row per run, its changes from the reference and its held-out numbers."""
    reference = entries[0]
    lines = [
        "# Ablation of RL from scratch",
        "",
        f"Made by `python scripts/ablation.py` from the models of `{sweep.as_posix()}` (one seed each).",
        f"The reference, `{reference['run']}`, is the headline configuration at this budget; every other run",
        "removes one of its choices. Each model is scored on the held-out suites as in the comparison: the",
        "median over episodes of the RMS error (rad), a diverged episode scoring pi.",
        "",
        "| run | changed from the reference | policy steps (selected at) | robustness median (rad) |"
        " x reference | diverged | generalization median (rad) | x reference | diverged |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    base = {s: reference["suites"][s]["median_rms_error"] for s in SUITES}
    for entry in entries:
        changed = "; ".join(f"`{k}` {_value(a)} -> {_value(b)}" for k, (a, b) in sorted(entry["changed"].items()))
        cells = [f"`{entry['run']}`", changed or "none (reference)"]
        cells.append(f"{entry['budget']['env_steps']:,.0f} ({entry['selected_at_timesteps']:,})")
        for suite in SUITES:
            numbers = entry["suites"][suite]
            median = numbers["median_rms_error"]
            cells += [f"{median:.3g}", f"{median / base[suite]:.3g}x", f"{numbers['diverged']} / {numbers['episodes']}"]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "What each removal did, relative to the reference:", ""]
    for entry in entries[1:]:
        parts = []
        for suite in SUITES:
            numbers, ref = entry["suites"][suite], reference["suites"][suite]
            ratio = numbers["median_rms_error"] / base[suite]
            direction = "raised" if ratio > 1 else "lowered"
            parts.append(
                f"{direction} the {suite} median to {ratio:.3g}x the reference's ({ref['median_rms_error']:.3g} -> "
                f"{numbers['median_rms_error']:.3g} rad; diverged {ref['diverged']} -> {numbers['diverged']})"
            )
        lines.append(f"- `{entry['run']}`: " + "; ".join(parts) + ".")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sweep", type=Path, default=DEFAULT_SWEEP)
    parser.add_argument("--json", type=Path, default=DEFAULT_JSON, help="where the runs' JSON summaries go")
    parser.add_argument("--write", type=Path, default=DEFAULT_PAGE, help="the page rendered from them")
    parser.add_argument("--results", type=Path, default=Path("results/ablation"), help="the episode records")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--render-only", action="store_true", help="render the page from the JSON files alone")
    args = parser.parse_args(argv)
    if args.render_only:
        entries = load(args.json, args.sweep)
    else:
        entries = evaluate(args.sweep, args.json, args.results, args.workers)
    args.write.write_text(render(entries, args.sweep))
    print(f"ablation: wrote {args.write} ({len(entries)} runs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

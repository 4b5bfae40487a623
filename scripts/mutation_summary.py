"""Count mutmut's results per file and status, and list the survivors, as Markdown.

Run after ``mutmut run`` (configured in pyproject.toml, ``[tool.mutmut]``):

    .venv/bin/python scripts/mutation_summary.py --out docs/mutation/summary.md

The counts come from ``mutmut results --all true``; each surviving mutant is
listed with its diff (``mutmut show``), so a reader can judge whether it
changes physics or documented behaviour.
"""

from __future__ import annotations

import argparse
import collections
import json
import re
import subprocess
import sys
from pathlib import Path

STATUSES = ("killed", "survived", "timeout", "suspicious", "no tests", "skipped", "not checked")


def _mutmut(*args: str) -> str:
    exe = Path(sys.executable).with_name("mutmut")
    return subprocess.run([str(exe), *args], check=True, capture_output=True, text=True).stdout


def results() -> dict[str, str]:
    """Mutant name -> status, for every mutant."""
    out: dict[str, str] = {}
    for line in _mutmut("results", "--all", "true").splitlines():
        match = re.match(r"\s*(\S+): (.+)$", line)
        if match:
            out[match.group(1)] = match.group(2).strip()
    return out


def _file_of(mutant: str) -> str:
    module = mutant.split(".x")[0]
    return module.replace(".", "/") + ".py"


def summary(statuses: dict[str, str], with_diffs: bool = True) -> str:
    """The Markdown: a count table per file and status, then each survivor's diff."""
    counts: dict[str, collections.Counter[str]] = collections.defaultdict(collections.Counter)
    for mutant, status in statuses.items():
        counts[_file_of(mutant)][status] += 1
    seen = [s for s in STATUSES if any(c[s] for c in counts.values())]
    seen += sorted({s for c in counts.values() for s in c} - set(seen))
    lines = ["| file | mutants | " + " | ".join(seen) + " |", "|---|---|" + "---|" * len(seen)]
    total: collections.Counter[str] = collections.Counter()
    for path in sorted(counts):
        total.update(counts[path])
        cells = " | ".join(str(counts[path][s]) for s in seen)
        lines.append(f"| `{path}` | {sum(counts[path].values())} | {cells} |")
    lines.append(f"| **all** | {sum(total.values())} | " + " | ".join(str(total[s]) for s in seen) + " |")
    survivors = sorted(m for m, s in statuses.items() if s == "survived")
    body = ["", f"## Survivors ({len(survivors)})", ""]
    for mutant in survivors:
        body.append(f"### `{mutant}`")
        if with_diffs:
            diff = [
                ln for ln in _mutmut("show", mutant).splitlines() if ln[:1] in "+-" and ln[:3] not in ("+++", "---")
            ]
            body += ["", "```diff", *diff, "```", ""]
    return "\n".join(lines + body)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("results/mutation/summary.md"))
    parser.add_argument("--title", default="Mutation testing")
    parser.add_argument(
        "--base",
        type=Path,
        default=None,
        help="statuses JSON of an earlier full run: mutants this run did not check keep their status there"
        " (rerun every mutant of a function whose code or coverage changed since)",
    )
    args = parser.parse_args()
    statuses = results()
    note = ""
    if args.base is not None:
        base = json.loads(args.base.read_text())
        # Only mutants this run knows: a function whose code or coverage changed is renumbered,
        # and its earlier names may denote other mutations (such functions must be run again).
        kept = {m: s for m, s in base.items() if statuses.get(m) == "not checked"}
        statuses.update(kept)
        note = f" The {len(kept)} mutants this run did not check keep their status from `{args.base}` (earlier runs)."
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps(statuses, indent=1, sort_keys=True) + "\n")
    text = (
        f"# {args.title}\n\nMade by `mutmut run` and `python scripts/mutation_summary.py --out {args.out}`.{note}\n\n"
    )
    text += summary(statuses) + "\n"
    args.out.write_text(text)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

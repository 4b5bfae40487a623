"""``puma-bench``: the project's command line.

puma-bench paper --out results/paper   reproduce the paper (tables, figures)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="puma-bench", description="puma-envs benchmarks")
    commands = parser.add_subparsers(dest="command", required=True)
    paper = commands.add_parser("paper", help="CTC and PFC on the paper's tests: CSV, Markdown, PNG")
    paper.add_argument("--out", type=Path, default=Path("results/paper"), help="output directory")
    paper.add_argument("--robustness-seeds", type=int, default=20, help="episodes of the robustness suite (1-20)")
    args = parser.parse_args(argv)
    if args.command == "paper":
        if not 1 <= args.robustness_seeds <= 20:
            parser.error("--robustness-seeds must be in [1, 20]")
        from baselines.paper import run

        run(args.out, args.robustness_seeds, progress=lambda line: print(line, flush=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())

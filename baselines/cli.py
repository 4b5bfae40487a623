"""``puma-bench``: the project's command line.

puma-bench paper --out results/paper       reproduce the paper (tables, figures)
puma-bench compare --out results/compare   classical and learned policies on the same episodes
puma-bench throughput                      episodes/s at 1 and 2 worker processes
puma-bench perf --out results/perf         step, reset and controller cost against a bare PyBullet loop
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from baselines.compare import SUITES as COMPARE_SUITES


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="puma-bench", description="puma-envs benchmarks")
    commands = parser.add_subparsers(dest="command", required=True)
    paper = commands.add_parser("paper", help="CTC and PFC on the paper's tests: CSV, Markdown, PNG")
    paper.add_argument("--out", type=Path, default=Path("results/paper"), help="output directory")
    paper.add_argument("--robustness-seeds", type=int, default=20, help="episodes of the robustness suite (1-20)")
    paper.add_argument("--executor", choices=("serial", "process", "ray"), default="serial")
    paper.add_argument("--workers", type=int, default=1, help="worker processes (process executor)")
    compare = commands.add_parser("compare", help="classical and shipped learned policies on paper + held-out suites")
    compare.add_argument("--out", type=Path, default=Path("results/compare"), help="output directory (rerun resumes)")
    compare.add_argument(
        "--models",
        type=Path,
        nargs="*",
        default=None,
        help="model directories (default: every models/*/ with a manifest)",
    )
    compare.add_argument(
        "--executor",
        choices=("serial", "process", "ray"),
        default="process",
        help="ray: a local cluster, or the one RAY_ADDRESS names",
    )
    compare.add_argument("--workers", type=int, default=2, help="worker processes (process executor)")
    compare.add_argument(
        "--suites",
        nargs="+",
        default=list(COMPARE_SUITES),
        help="evaluation suites (puma_envs.EVALUATION_SUITES)",
    )
    compare.add_argument("--no-progress", action="store_true")
    throughput = commands.add_parser("throughput", help="episodes/s of the comparison jobs at 1 and N workers")
    throughput.add_argument("--out", type=Path, default=Path("results/throughput"))
    throughput.add_argument("--suite", default="robustness")
    throughput.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    throughput.add_argument("--rounds", type=int, default=3, help="interleaved rounds of every worker count")
    perf = commands.add_parser("perf", help="step rates vs a bare PyBullet loop, reset and controller cost, memory")
    perf.add_argument("--out", type=Path, default=Path("results/perf"))
    perf.add_argument("--repeats", type=int, default=5, help="interleaved repetitions of every step-rate loop")
    perf.add_argument("--steps", type=int, default=5000, help="control periods per step-rate loop")
    perf.add_argument("--resets", type=int, default=30, help="resets per scenario")
    perf.add_argument("--rss-cycles", type=int, default=1000, help="make/reset/close cycles for the memory check")
    gains = commands.add_parser("gains", help="dob-ctc's tracking-gain / observer-gain sweep on training seeds")
    gains.add_argument("--out", type=Path, default=Path("results/gains"))
    gains.add_argument("--seeds", type=int, default=10, help="robustness training seeds 0..N-1 (1-999)")
    gains.add_argument("--workers", type=int, default=2, help="worker processes")
    args = parser.parse_args(argv)
    if args.command == "gains":
        if not 1 <= args.seeds <= 999:
            parser.error("--seeds must be in [1, 999]: evaluation seeds start at 1000")
        if args.workers < 1:
            parser.error("--workers must be >= 1")
        from baselines.gains import run as run_gains

        print(run_gains(args.out, seeds=tuple(range(args.seeds)), workers=args.workers))
    if args.command == "perf":
        from baselines.perf import run as run_perf

        for name in ("repeats", "steps", "resets"):
            if getattr(args, name) < 1:
                parser.error(f"--{name} must be >= 1")
        if args.rss_cycles < 10:
            parser.error("--rss-cycles must be >= 10 (memory is compared with the 10th cycle)")
        print(run_perf(args.out, args.repeats, args.steps, args.resets, args.rss_cycles))
    if args.command == "throughput":
        from baselines.throughput import run as run_throughput

        if any(n < 1 for n in args.workers):
            parser.error("--workers must be positive")
        if args.rounds < 1:
            parser.error("--rounds must be >= 1")
        try:
            print(run_throughput(args.out, args.suite, args.workers, args.rounds))
        except ValueError as exc:
            parser.error(str(exc))
    if args.command == "compare":
        from baselines.compare import run as run_compare
        from baselines.compare import shipped_models

        if args.workers < 1:
            parser.error("--workers must be >= 1")
        models = shipped_models() if args.models is None else args.models
        try:
            run_compare(args.out, models, args.executor, args.workers, args.suites, not args.no_progress)
        except ValueError as exc:
            parser.error(str(exc))
        print(f"compare: wrote {args.out / 'compare.md'}")
    if args.command == "paper":
        if not 1 <= args.robustness_seeds <= 20:
            parser.error("--robustness-seeds must be in [1, 20]")
        if args.workers < 1:
            parser.error("--workers must be >= 1")
        from baselines.paper import run

        run(args.out, args.robustness_seeds, lambda line: print(line, flush=True), args.executor, args.workers)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``puma-bench``: the project's command line.

puma-bench paper --out results/paper       reproduce the paper (tables, figures)
puma-bench compare --out results/compare   classical and learned policies on the same episodes
puma-bench evaluate --policy SPEC --out D  any policy on the same episodes, beside the shipped rows
puma-bench throughput                      episodes/s at 1 and 2 worker processes
puma-bench perf --out results/perf         step, reset and controller cost against a bare PyBullet loop
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from baselines.bench.benchmark import DEFAULT_BASELINE
from baselines.bench.compare import SUITES as COMPARE_SUITES

RUNTIME_ERRORS: tuple[type[BaseException], ...] = (ValueError, OSError, RuntimeError)
"""Failures while a command runs (a corrupt results file, a hash mismatch, a failing policy):
reported on stderr with exit status 1. Bad arguments are usage errors, exit status 2."""


def _failed(command: str, exc: BaseException) -> int:
    print(f"puma-bench {command}: error: {exc}", file=sys.stderr)
    return 1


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
    evaluate = commands.add_parser("evaluate", help="any policy on the compare suites, beside the shipped rows")
    evaluate.add_argument(
        "--policy", required=True, help="package.module:factory, a model dir, an SB3 zip or a zoo run"
    )
    evaluate.add_argument("--out", type=Path, required=True, help="output directory (rerun resumes)")
    evaluate.add_argument("--suites", nargs="+", default=list(COMPARE_SUITES), help="puma_envs.EVALUATION_SUITES")
    evaluate.add_argument("--label", default="", help="the policy's name in the tables")
    evaluate.add_argument("--env-id", default=None, help="the env a factory or bare SB3 zip acts in")
    evaluate.add_argument("--env-kwargs", default="{}", help="its gym.make keyword arguments, as JSON")
    evaluate.add_argument(
        "--baseline", default=str(DEFAULT_BASELINE), help="records shown beside it ('none': no others)"
    )
    evaluate.add_argument("--executor", choices=("serial", "process", "ray"), default="serial")
    evaluate.add_argument("--workers", type=int, default=1, help="workers (process, ray)")
    evaluate.add_argument("--no-progress", action="store_true")
    video = commands.add_parser("video", help="an episode as MP4 or GIF; two policies side by side")
    video.add_argument("--policy", required=True, nargs="+", help="one or two: controller names or policy specs")
    video.add_argument("--scenario", required=True, help="scenario name")
    video.add_argument("--seed", type=int, default=0)
    video.add_argument("--out", type=Path, required=True, help="a .mp4 or .gif file")
    video.add_argument("--fps", type=int, default=25, help="frames per second of simulated time (1-100)")
    video.add_argument("--no-ghost", action="store_true", help="do not draw the reference ghost")
    video.add_argument(
        "--env-kwargs", default="{}", help="gym.make keyword arguments for controllers, as JSON (e.g. torque_limits)"
    )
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
        from baselines.bench.gains import run as run_gains

        print(run_gains(args.out, seeds=tuple(range(args.seeds)), workers=args.workers))
    if args.command == "perf":
        from baselines.bench.perf import run as run_perf

        for name in ("repeats", "steps", "resets"):
            if getattr(args, name) < 1:
                parser.error(f"--{name} must be >= 1")
        if args.rss_cycles < 10:
            parser.error("--rss-cycles must be >= 10 (memory is compared with the 10th cycle)")
        print(run_perf(args.out, args.repeats, args.steps, args.resets, args.rss_cycles))
    if args.command == "throughput":
        from baselines.bench.throughput import run as run_throughput

        if any(n < 1 for n in args.workers):
            parser.error("--workers must be positive")
        if args.rounds < 1:
            parser.error("--rounds must be >= 1")
        try:
            print(run_throughput(args.out, args.suite, args.workers, args.rounds))
        except ValueError as exc:
            parser.error(str(exc))
    if args.command == "compare":
        from baselines.bench.compare import run as run_compare
        from baselines.bench.compare import shipped_models

        if args.workers < 1:
            parser.error("--workers must be >= 1")
        from baselines.bench.compare import comparison_jobs

        models = shipped_models() if args.models is None else args.models
        try:
            comparison_jobs(models, args.suites)
        except ValueError as exc:
            parser.error(str(exc))
        try:
            run_compare(args.out, models, args.executor, args.workers, args.suites, not args.no_progress)
        except RUNTIME_ERRORS as exc:
            return _failed("compare", exc)
        print(f"compare: wrote {args.out / 'compare.md'}")
    if args.command == "evaluate":
        return _evaluate(parser, args)
    if args.command == "video":
        return _video(parser, args)
    if args.command == "paper":
        if not 1 <= args.robustness_seeds <= 20:
            parser.error("--robustness-seeds must be in [1, 20]")
        if args.workers < 1:
            parser.error("--workers must be >= 1")
        from baselines.bench.paper import run

        run(args.out, args.robustness_seeds, lambda line: print(line, flush=True), args.executor, args.workers)
    return 0


def _json_object(parser: argparse.ArgumentParser, option: str, text: str) -> dict[str, Any]:
    import json

    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        parser.error(f"{option} must be a JSON object: {exc}")
    if not isinstance(value, dict):
        parser.error(f"{option} must be a JSON object, got {text!r}")
    return value


def _video(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    import puma_envs
    from baselines.bench.video import VIDEO_FORMATS, episode_frames, write_video

    if len(args.policy) > 2:
        parser.error("--policy takes one policy, or two to compare side by side")
    if args.scenario not in puma_envs.SCENARIOS:
        parser.error(f"unknown scenario {args.scenario!r}; choose from {sorted(puma_envs.SCENARIOS)}")
    if args.out.suffix not in VIDEO_FORMATS:
        parser.error(f"--out must end in one of {VIDEO_FORMATS}")
    if not 1 <= args.fps <= 100:
        parser.error("--fps must be in [1, 100]")
    env_kwargs = _json_object(parser, "--env-kwargs", args.env_kwargs)
    from baselines.sources import spec_kind
    from controllers.registry import CONTROLLER_NAMES

    for spec in args.policy:
        try:
            spec_kind(spec)  # what the spec is; loading it is the run's business (exit 1 if it fails)
        except ValueError as exc:
            parser.error(f"{exc}; or a controller name, one of {list(CONTROLLER_NAMES)}")
    try:
        ghost = not args.no_ghost
        frames = episode_frames(args.policy, args.scenario, args.seed, args.fps, ghost, env_kwargs)
        path = write_video(frames, args.out, args.fps)
    except RUNTIME_ERRORS as exc:
        return _failed("video", exc)
    print(f"video: wrote {path} ({len(frames)} frames)")
    return 0


def _evaluate(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:

    from baselines.bench.benchmark import evaluate_policy, evaluation_jobs
    from baselines.bench.compare import ENV_ID
    from baselines.jobs import PolicySpec

    if args.workers < 1:
        parser.error("--workers must be >= 1")
    env_kwargs = _json_object(parser, "--env-kwargs", args.env_kwargs)
    env_id = args.env_id or ENV_ID
    try:
        evaluation_jobs(PolicySpec.external(args.policy, args.label), args.suites, env_id, env_kwargs)
    except ValueError as exc:
        parser.error(str(exc))
    baseline = None if args.baseline == "none" else Path(args.baseline)
    if baseline is not None and not baseline.is_file():
        # Outside a checkout there is no docs/compare: say so rather than show a table without the shipped rows.
        print(
            f"puma-bench evaluate: note: no baseline records at {baseline}; the tables hold this policy alone"
            " (run puma-bench compare and pass its records.jsonl with --baseline)",
            file=sys.stderr,
        )
    try:
        summary = evaluate_policy(
            args.policy,
            args.out,
            args.suites,
            args.label,
            env_id,
            env_kwargs,
            baseline,
            args.executor,
            args.workers,
            not args.no_progress,
        )
    except RUNTIME_ERRORS as exc:
        return _failed("evaluate", exc)
    for suite, numbers in summary["suites"].items():
        if numbers.get("episodes"):
            print(
                f"{suite}: median RMS {numbers['median_rms_error']:.3g} rad,"
                f" {numbers['diverged']} of {numbers['episodes']} diverged"
            )
    print(f"evaluate: wrote {Path(args.out) / 'compare.md'} and {Path(args.out) / 'summary.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

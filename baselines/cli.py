"""``puma-bench``: the project's command line, one :class:`Subcommand` per entry of :data:`SUBCOMMANDS`.

``puma-bench --help`` lists them; ``puma-bench COMMAND --help`` their options.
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


def _at_least(low: int) -> Any:
    """An argparse type: an integer >= ``low`` (argparse names the option in its error)."""

    def parse(text: str) -> int:
        value = int(text)
        if value < low:
            raise argparse.ArgumentTypeError(f"must be an integer >= {low}, got {value}")
        return value

    parse.__name__ = f"integer >= {low}"
    return parse


def _add_executor(parser: argparse.ArgumentParser, executor: str, workers: int, what: str = "") -> None:
    """--executor (one of :data:`baselines.executors.EXECUTORS`) and --workers, as every benchmark takes them."""
    from baselines.executors import EXECUTORS

    parser.add_argument("--executor", choices=EXECUTORS, default=executor, help=what or None)
    parser.add_argument("--workers", type=_at_least(1), default=workers, help="worker processes (process, ray)")


class Subcommand:
    """One ``puma-bench`` subcommand: its options and what it runs (exit status 0, 1 on a runtime failure)."""

    name: str = ""
    help: str = ""

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        raise NotImplementedError

    def run(self, parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
        raise NotImplementedError


class Paper(Subcommand):
    name, help = "paper", "CTC and PFC on the paper's tests: CSV, Markdown, PNG"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--out", type=Path, default=Path("results/paper"), help="output directory")
        parser.add_argument("--robustness-seeds", type=int, default=20, help="episodes of the robustness suite (1-20)")
        _add_executor(parser, "serial", 1)

    def run(self, parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
        if not 1 <= args.robustness_seeds <= 20:
            parser.error("--robustness-seeds must be in [1, 20]")
        from baselines.bench.paper import run

        run(args.out, args.robustness_seeds, lambda line: print(line, flush=True), args.executor, args.workers)
        return 0


class Compare(Subcommand):
    name, help = "compare", "classical and shipped learned policies on paper + held-out suites"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument(
            "--out", type=Path, default=Path("results/compare"), help="output directory (rerun resumes)"
        )
        parser.add_argument(
            "--models",
            type=Path,
            nargs="*",
            default=None,
            help="model directories (default: every models/*/ with a manifest)",
        )
        _add_executor(parser, "process", 2, "ray: a local cluster, or the one RAY_ADDRESS names")
        parser.add_argument(
            "--suites", nargs="+", default=list(COMPARE_SUITES), help="evaluation suites (puma_envs.EVALUATION_SUITES)"
        )
        parser.add_argument("--no-progress", action="store_true")

    def run(self, parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
        from baselines.bench.compare import comparison_jobs, shipped_models
        from baselines.bench.compare import run as run_compare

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
        return 0


class Evaluate(Subcommand):
    name, help = "evaluate", "any policy on the compare suites, beside the shipped rows"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument(
            "--policy", required=True, help="package.module:factory, a model dir, an SB3 zip or a zoo run"
        )
        parser.add_argument("--out", type=Path, required=True, help="output directory (rerun resumes)")
        parser.add_argument("--suites", nargs="+", default=list(COMPARE_SUITES), help="puma_envs.EVALUATION_SUITES")
        parser.add_argument("--label", default="", help="the policy's name in the tables")
        parser.add_argument("--env-id", default=None, help="the env a factory or bare SB3 zip acts in")
        parser.add_argument("--env-kwargs", default="{}", help="its gym.make keyword arguments, as JSON")
        parser.add_argument(
            "--baseline", default=str(DEFAULT_BASELINE), help="records shown beside it ('none': no others)"
        )
        _add_executor(parser, "serial", 1)
        parser.add_argument("--no-progress", action="store_true")

    def run(self, parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
        return _evaluate(parser, args)


class Video(Subcommand):
    name, help = "video", "an episode as MP4 or GIF; two policies side by side"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--policy", required=True, nargs="+", help="one or two: controller names or policy specs")
        parser.add_argument("--scenario", required=True, help="scenario name")
        parser.add_argument("--seed", type=int, default=0)
        parser.add_argument("--out", type=Path, required=True, help="a .mp4 or .gif file")
        parser.add_argument("--fps", type=int, default=25, help="frames per second of simulated time (1-100)")
        parser.add_argument("--no-ghost", action="store_true", help="do not draw the reference ghost")
        parser.add_argument(
            "--env-kwargs",
            default="{}",
            help="gym.make keyword arguments for controllers, as JSON (e.g. torque_limits)",
        )

    def run(self, parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
        return _video(parser, args)


class Throughput(Subcommand):
    name, help = "throughput", "episodes/s of the comparison jobs at 1 and N workers"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--out", type=Path, default=Path("results/throughput"))
        parser.add_argument("--suite", default="robustness")
        parser.add_argument("--workers", type=_at_least(1), nargs="+", default=[1, 2])
        parser.add_argument("--rounds", type=_at_least(1), default=3, help="interleaved rounds of every worker count")

    def run(self, parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
        from baselines.bench.throughput import run as run_throughput

        try:
            print(run_throughput(args.out, args.suite, args.workers, args.rounds))
        except ValueError as exc:
            parser.error(str(exc))
        return 0


class Perf(Subcommand):
    name, help = "perf", "step rates vs a bare PyBullet loop, reset and controller cost, memory"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--out", type=Path, default=Path("results/perf"))
        from baselines.bench.perf import REPEATS, RESETS, RSS_CYCLES, STEPS

        parser.add_argument(
            "--repeats", type=_at_least(1), default=REPEATS, help="interleaved repetitions of every step-rate loop"
        )
        parser.add_argument("--steps", type=_at_least(1), default=STEPS, help="control periods per step-rate loop")
        parser.add_argument("--resets", type=_at_least(1), default=RESETS, help="resets per scenario")
        # Memory is compared with the 10th cycle.
        parser.add_argument(
            "--rss-cycles", type=_at_least(10), default=RSS_CYCLES, help="make/reset/close cycles for the memory check"
        )
        parser.add_argument(
            "--against",
            type=Path,
            default=None,
            help="another checkout (e.g. from git worktree add) whose step rates are timed beside this one's",
        )
        parser.add_argument(
            "--against-only",
            action="store_true",
            help="time only the step rates against --against (out/against.md), not the whole benchmark",
        )

    def run(self, parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
        from baselines.bench.perf import checkout, run_against
        from baselines.bench.perf import run as run_perf

        if args.against_only and args.against is None:
            parser.error("--against-only needs --against DIR, the checkout to time beside this one")
        try:
            against = None if args.against is None else checkout(args.against)
        except ValueError as exc:
            parser.error(str(exc))
        if args.against_only:
            print(run_against(args.out, against, args.repeats, args.steps))  # type: ignore[arg-type]
            return 0
        print(run_perf(args.out, args.repeats, args.steps, args.resets, args.rss_cycles, against=against))
        return 0


class Gains(Subcommand):
    name, help = "gains", "dob-ctc's tracking-gain / observer-gain sweep on training seeds"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--out", type=Path, default=Path("results/gains"))
        parser.add_argument("--seeds", type=int, default=10, help="robustness training seeds 0..N-1 (1-999)")
        parser.add_argument("--workers", type=_at_least(1), default=2, help="worker processes")

    def run(self, parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
        if not 1 <= args.seeds <= 999:
            parser.error("--seeds must be in [1, 999]: evaluation seeds start at 1000")
        from baselines.bench.gains import run as run_gains

        print(run_gains(args.out, seeds=tuple(range(args.seeds)), workers=args.workers))
        return 0


class Record(Subcommand):
    name, help = "record", "a policy's episodes as a Minari dataset (offline RL, imitation)"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--policy", required=True, help="a controller name, a model dir or a policy spec")
        parser.add_argument("--scenario", required=True, help="scenario name")
        parser.add_argument("--episodes", type=_at_least(1), default=10, help="episodes, seeds --seed, --seed + 1, ...")
        parser.add_argument("--seed", type=int, default=0, help="first reset seed")
        parser.add_argument("--out", type=Path, required=True, help="the dataset directory to write")
        parser.add_argument("--env-kwargs", default="{}", help="gym.make keyword arguments for a law, as JSON")

    def run(self, parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
        from baselines.bench.record import record

        env_kwargs = _json_object(parser, "--env-kwargs", args.env_kwargs)
        seeds = list(range(args.seed, args.seed + args.episodes))
        try:
            summary = record(args.policy, args.scenario, seeds, args.out, env_kwargs)
        except RUNTIME_ERRORS as exc:
            return _failed("record", exc)
        print(
            f"record: {summary['dataset_id']}: {summary['episodes']} episodes, {summary['steps']} steps in {args.out}"
        )
        return 0


SUBCOMMANDS: tuple[Subcommand, ...] = (
    Paper(),
    Compare(),
    Evaluate(),
    Video(),
    Record(),
    Throughput(),
    Perf(),
    Gains(),
)
"""``puma-bench``'s subcommands, in ``--help`` order."""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="puma-bench", description="puma-envs benchmarks")
    commands = parser.add_subparsers(dest="command", required=True)
    parsers = {}
    for command in SUBCOMMANDS:
        parsers[command.name] = commands.add_parser(command.name, help=command.help)
        command.add_arguments(parsers[command.name])
    args = parser.parse_args(argv)
    chosen = next(command for command in SUBCOMMANDS if command.name == args.command)
    return chosen.run(parsers[chosen.name], args)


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

"""Where a step's microseconds go: a py-spy sampling profile of ``env.step``, native calls included.

Run:  .venv/bin/python scripts/profile_step.py --out docs/perf/profile.md

py-spy (``pip install py-spy``, part of the ``perf`` extra) samples the
running loop from outside, so the profile is not slowed by instrumentation the
way cProfile's is. Each row is the share of the loop's samples spent inside a
function (inclusive) and, for the hot lines, the line itself (exclusive). The
loop is ``baselines.bench.step_probe.env_step_rate`` (``vector_rate`` for the native
vector env): the arms held still, resets not timed.
"""

from __future__ import annotations

import argparse
import collections
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from puma_envs import ENV_ID_OF_MODE

LOOP = """
import sys, gymnasium as gym, puma_envs
from baselines.bench.step_probe import env_step_rate, vector_rate
arms = int(sys.argv[3])
if arms:
    env = gym.make_vec(sys.argv[1], num_envs=arms, scenario="paper-tracking").unwrapped
    for _ in range(int(sys.argv[2])):
        vector_rate(env, 20000 * arms)
else:
    env = gym.make(sys.argv[1], scenario="paper-tracking")
    for _ in range(int(sys.argv[2])):
        env_step_rate(env, 20000)
"""

CASES = tuple((ENV_ID_OF_MODE[mode], arms) for arms in (0, 16) for mode in ("torque", "outer_loop"))
"""(env id, arms): a single env (0), or the native vector env with that many arms."""


def profile(env_id: str, repeats: int, rate: int, arms: int = 0) -> Path:
    """Record a raw py-spy profile of the loop; returns the file."""
    exe = shutil.which("py-spy") or str(Path(sys.executable).with_name("py-spy"))
    tmp = Path(tempfile.mkdtemp())
    script, out = tmp / "loop.py", tmp / "profile.txt"
    script.write_text(LOOP)
    subprocess.run(
        [
            exe,
            "record",
            "-f",
            "raw",
            "-r",
            str(rate),
            "-o",
            str(out),
            "--",
            sys.executable,
            str(script),
            env_id,
            str(repeats),
            str(arms),
        ],
        check=True,
        capture_output=True,
    )
    return out


def _with_source(frame: str) -> str:
    """``function (path:line)`` as ``function: <the source line>`` (short path), so the row says what runs."""
    match = re.match(r"(.*) \((.*):(\d+)\)$", frame)
    if match is None:
        return frame
    name, path, number = match.group(1), Path(match.group(2)), int(match.group(3))
    try:
        code = path.read_text().splitlines()[number - 1].strip()
    except (OSError, IndexError):
        code = "?"
    short = re.sub(r".*/(puma_envs|gymnasium|baselines|controllers)/", r"\1/", str(path))
    return f"{name} ({short}:{number}): {code}"


def summarize(
    raw: Path, top: int = 18, loop: str = "env_step_rate"
) -> tuple[int, list[tuple[str, float]], list[tuple[str, float]]]:
    """(samples, inclusive share per function, exclusive share per line) of the step loop's samples."""
    total, inclusive, lines = 0, collections.Counter(), collections.Counter()
    for line in raw.read_text().splitlines():
        stack, count = line.rsplit(" ", 1)
        frames = stack.split(";")
        if not any(loop in f for f in frames) or any("reset" in f for f in frames):
            continue
        n = int(count)
        total += n
        lines[_with_source(frames[-1])] += n
        for name in {re.sub(r" \(.*?\)", "", f) for f in frames}:
            inclusive[name] += n
    share = lambda c: [(k, 100.0 * v / total) for k, v in c.most_common(top)]  # noqa: E731
    return total, share(inclusive), share(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("results/perf/profile.md"))
    parser.add_argument("--repeats", type=int, default=6, help="20 000-step loops per action mode")
    parser.add_argument("--rate", type=int, default=2000, help="py-spy samples per second")
    args = parser.parse_args()
    sections = ["# Where a step's time goes", "", f"Made by `python scripts/profile_step.py --out {args.out}`.", ""]
    for env_id, arms in CASES:
        loop = "vector_rate" if arms else "env_step_rate"
        total, functions, hot = summarize(profile(env_id, args.repeats, args.rate, arms), loop=loop)
        title = f"{env_id}, native vector env, {arms} arms" if arms else env_id
        sections += [f"## {title} ({total} samples)", "", "| function (inclusive) | % of step loop |", "|---|---|"]
        sections += [f"| `{name}` | {pct:.1f} |" for name, pct in functions]
        sections += ["", "| line (exclusive) | % of step loop |", "|---|---|"]
        sections += [f"| `{name}` | {pct:.1f} |" for name, pct in hot]
        sections.append("")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(sections))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Rerun the benchmark on other CPUs' code paths and count what differs from the published results.

Usage: python scripts/cpu_configurations.py --out results/cpu [--configs NAME ...] [--write docs/cpu/cpu.md]

For each configuration of ``puma_envs.numerics.CPU_CONFIGURATIONS`` (environment
settings that move OpenBLAS, numpy's SIMD dispatch and torch's MKL onto another
x86-64 CPU's code paths on this machine) this runs what ``make bench`` runs,
``puma-bench paper`` and ``puma-bench compare``, in a fresh process with those
settings, into ``OUT/<name>/``, and compares every record with ``docs/compare``
(by job key, byte for byte as JSON) and the generated tables with
``docs/compare`` and ``docs/paper``. The summary is printed as Markdown and,
with ``--write``, written to a file.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from baselines.results import read_records
from puma_envs.numerics import CPU_CONFIGURATIONS, numeric_setup

ROOT = Path(__file__).resolve().parents[1]
TABLES = {"compare": ("compare.md", "compare.csv"), "paper": ("paper.md", "paper.csv")}


TIMING_SECTION = "## Compute time per control step"
"""The paper page's section of measured predict times: wall-clock, so it differs between any two runs."""


def _untimed(path: Path) -> str:
    """A generated table without its wall-clock timings (paper.csv's step_time_us column, paper.md's timing section)."""
    text = path.read_text()
    if path.suffix == ".csv" and "step_time_us" in text.splitlines()[0]:
        return "\n".join(line.rsplit(",", 1)[0] for line in text.splitlines())
    if TIMING_SECTION in text:
        head, rest = text.split(TIMING_SECTION, 1)
        after = rest.split("\n## ", 1)
        return head + ("\n## " + after[1] if len(after) > 1 else "")
    return text


def _canonical(record: dict) -> str:
    return json.dumps(record, sort_keys=True, separators=(",", ":"))


def _run(name: str, out: Path, workers: int) -> dict:
    env = {**os.environ, **CPU_CONFIGURATIONS[name]} if name != "none" else dict(os.environ)
    python = [sys.executable, "-m", "baselines.cli"]
    parallel = ["--executor", "process", "--workers", str(workers)]
    started = time.perf_counter()
    for command in ("paper", "compare"):
        extra = ["--no-progress"] if command == "compare" else []
        done = subprocess.run(
            [*python, command, "--out", str(out / command), *parallel, *extra], env=env, cwd=ROOT, capture_output=True
        )
        if done.returncode != 0:
            raise SystemExit(f"{name}: puma-bench {command} failed:\n{done.stderr.decode()[-3000:]}")
    setup = subprocess.run(
        [
            sys.executable,
            "-c",
            "import json; from puma_envs.numerics import numeric_setup as s; print(json.dumps(s()))",
        ],
        env=env,
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    )
    return {"seconds": time.perf_counter() - started, "setup": json.loads(setup.stdout)}


def _compare(out: Path) -> dict:
    reference, _ = read_records(ROOT / "docs" / "compare" / "records.jsonl")
    records, _ = read_records(out / "compare" / "records.jsonl")
    counts = {"classical": [0, 0], "learned": [0, 0]}  # [identical, different]
    flips, missing = 0, sorted(set(reference) - set(records))
    for key, expected in reference.items():
        if key not in records:
            continue
        kind = "learned" if expected.spec.get("sha256") else "classical"
        same = records[key] == expected
        counts[kind][0 if same else 1] += 1
        flips += records[key].diverged != expected.diverged
    tables = {
        f"{group}/{table}": _untimed(out / group / table) == _untimed(ROOT / "docs" / group / table)
        for group, names in TABLES.items()
        for table in names
    }
    return {"records": counts, "divergence_flips": flips, "missing": len(missing), "tables": tables}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--configs", nargs="+", default=["none", *CPU_CONFIGURATIONS], metavar="NAME")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--write", type=Path, help="also write the Markdown summary here")
    args = parser.parse_args(argv)
    unknown = [c for c in args.configs if c != "none" and c not in CPU_CONFIGURATIONS]
    if unknown:
        parser.error(f"unknown configuration(s) {unknown}; choose from {['none', *CPU_CONFIGURATIONS]}")
    rows = []
    for name in args.configs:
        result = {**_run(name, args.out / name, args.workers), **_compare(args.out / name)}
        (args.out / name / "summary.json").write_text(json.dumps(result, indent=2) + "\n")
        rows.append((name, result))
        print(f"{name}: {result['records']}, {result['divergence_flips']} flips", file=sys.stderr, flush=True)
    host = numeric_setup()
    lines = [
        "# The benchmark on other CPUs' code paths",
        "",
        f"Made by `python scripts/cpu_configurations.py --out {args.out}"
        + (f" --write {args.write}`" if args.write else "`")
        + f", on one machine ({host['cpu']}; {host['blas']}; numpy {host['numpy']}; {host['libc']}).",
        "Each row reruns `puma-bench paper` and `puma-bench compare` (what `make bench` runs) in a fresh process"
        " with the row's settings and compares every record with `docs/compare/records.jsonl`, byte for byte.",
        "",
        "| settings | BLAS kernel | numpy SIMD | classical records identical | learned records identical"
        " | divergence flips | compare.md, compare.csv, paper.md, paper.csv identical (timings left out) | minutes |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, result in rows:
        settings = " ".join(f"`{k}={v}`" for k, v in CPU_CONFIGURATIONS.get(name, {}).items()) or "none"
        if name == "numpy-no-avx512" or name == "all-three":
            settings = settings.replace(CPU_CONFIGURATIONS[name]["NPY_DISABLE_CPU_FEATURES"], "(AVX-512 off)")
        (c_same, c_diff), (l_same, l_diff) = result["records"]["classical"], result["records"]["learned"]
        tables = "yes" if all(result["tables"].values()) else ", ".join(k for k, v in result["tables"].items() if not v)
        lines.append(
            f"| {settings} | {result['setup']['blas'].rsplit('(', 1)[-1].rstrip(')')} | {result['setup']['numpy_simd']}"
            f" | {c_same} / {c_same + c_diff} | {l_same} / {l_same + l_diff} | {result['divergence_flips']}"
            f" | {tables} | {result['seconds'] / 60:.1f} |"
        )
    text = "\n".join(lines) + "\n"
    print(text)
    if args.write:
        args.write.parent.mkdir(parents=True, exist_ok=True)
        args.write.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

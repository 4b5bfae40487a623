"""Plant hand-written, plausible one-line bugs one at a time and check that the suite catches each.

Mutation tools change operators and constants at random; a maintainer's
mistakes look different: a sign, a swapped argument, an off-by-one index, the
true state where the measured one belongs. Each entry of :data:`BUGS` is such a
mistake in the physics, the env or the controllers. For each, the script copies
the repository to a scratch directory, applies the one-line change, runs the
fast property tests (the selection and options of ``[tool.mutmut]``) and records
whether some test failed (caught) or all passed (missed).

    .venv/bin/python scripts/planted_bugs.py --out docs/mutation/planted.md

``tests/test_planted_bugs.py`` checks that every bug still applies to the
current source (each ``old`` line occurs exactly once), so the list cannot rot
into no-ops.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def pytest_selection(root: Path = ROOT) -> list[str]:
    """The pytest arguments ``[tool.mutmut]`` runs mutants with: its options, then its tests, golden traces last."""
    import tomllib  # Python 3.11+, as the dev install; imported here so the bug list loads anywhere

    config = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["mutmut"]
    selection = config["pytest_add_cli_args_test_selection"]
    # The golden traces catch nearly any change to a trajectory; run last, the first
    # failure then names a property test whenever one catches the bug.
    golden = [t for t in selection if t.startswith("tests/test_golden.py")]
    return [*config["pytest_add_cli_args"], *(t for t in selection if t not in golden), *golden]


@dataclass(frozen=True)
class Bug:
    """One planted bug: replace the single line ``old`` of ``path`` by ``new``."""

    name: str
    path: str
    old: str
    new: str
    why: str


BUGS: tuple[Bug, ...] = (
    Bug(
        "gravity points up",
        "puma_envs/model.py",
        "self._model.gravity.linear = np.array([0.0, 0.0, -gravity])",
        "self._model.gravity.linear = np.array([0.0, 0.0, gravity])",
        "sign of gravity in the nominal model and the plant's mirror",
    ),
    Bug(
        "mass matrix doubles its diagonal",
        "puma_envs/model.py",
        "return np.triu(upper) + np.triu(upper, 1).T",
        "return np.triu(upper) + np.triu(upper).T",
        "symmetrizing crba's upper triangle without the offset",
    ),
    Bug(
        "Coulomb friction directions swapped",
        "puma_envs/model.py",
        "c, c_v0 = positive if v >= 0.0 else negative",
        "c, c_v0 = negative if v >= 0.0 else positive",
        "asymmetric friction uses the other direction's magnitude",
    ),
    Bug(
        "payload below the wrist",
        "puma_envs/model.py",
        "links = (*self.links[:-1], add_point_mass(self.links[-1], mass, (0.0, 0.0, offset)))",
        "links = (*self.links[:-1], add_point_mass(self.links[-1], mass, (0.0, 0.0, -offset)))",
        "the payload offset's sign along z6",
    ),
    Bug(
        "rotor inertia added instead of taken",
        "puma_envs/plant.py",
        "return (tau - self._rotor_inertia * qdd).tolist()",
        "return (tau + self._rotor_inertia * qdd).tolist()",
        "sign of the plant's rotor-inertia correction",
    ),
    Bug(
        "substeps ignored in the physics step",
        "puma_envs/plant.py",
        "self._physics_dt = self.control_dt / self.substeps",
        "self._physics_dt = self.control_dt",
        "each substep integrates a whole control period",
    ),
    Bug(
        "linearize with the true state",
        "puma_envs/period.py",
        "actuation = drive(actuator, clipped, m[:N_JOINTS], m[N_JOINTS:], nominal)",
        "actuation = drive(actuator, clipped, self.state[:N_JOINTS], self.state[N_JOINTS:], nominal)",
        "the outer loop sees through sensor noise and offsets",
    ),
    Bug(
        "reward tracks the true angle, not the output",
        "puma_envs/period.py",
        "error = y - ref",
        "error = q - ref",
        "output disturbances stop costing anything",
    ),
    Bug(
        "preview one period early",
        "puma_envs/tables.py",
        "preview = [q[steps + k] for k in preview_steps]",
        "preview = [q[steps + k - 1] for k in preview_steps]",
        "off-by-one in the reference preview",
    ),
    Bug(
        "divergence charge one period short",
        "puma_envs/stages.py",
        "return (periods_left + 1.0) * config.control_dt * bound",
        "return periods_left * config.control_dt * bound",
        "dying on the last period would pay",
    ),
    Bug(
        "a diverged episode goes on",
        "puma_envs/env.py",
        "self._done = diverged or truncated",
        "self._done = truncated",
        "step() after a divergence keeps simulating instead of asking for reset()",
    ),
    Bug(
        "measurement offset one period late",
        "puma_envs/period.py",
        "measurement = state + row[layout.measurement] if self.has_measurement_offset else state",
        "measurement = state + self.table[k - 1, layout.measurement] if self.has_measurement_offset else state",
        "sensor noise and output steps start one period late",
    ),
    Bug(
        "clipped flags inverted",
        "puma_envs/actuation.py",
        "return command, command != action",
        "return command, command == action",
        "info['clipped'] reports the joints that were not clipped",
    ),
    Bug(
        "critically damped Kv = omega",
        "controllers/ctc.py",
        "return cls(tuple((w**2).tolist()), tuple((2.0 * w).tolist()), feedforward=True)",
        "return cls(tuple((w**2).tolist()), tuple(w.tolist()), feedforward=True)",
        "textbook CTC underdamped (zeta = 0.5)",
    ),
    Bug(
        "CTC velocity error sign",
        "controllers/ctc.py",
        'return parts["qdd_ref"] + self._kv * (parts["qd_ref"] - qd) + self._kp * (q_ref - q)',
        'return parts["qdd_ref"] + self._kv * (qd - parts["qd_ref"]) + self._kp * (q_ref - q)',
        "negative damping in the textbook law",
    ),
    Bug(
        "PFC reference trajectory without the 3",
        "controllers/pfc.py",
        "alpha = math.exp(-3.0 / design.cltr_steps)",
        "alpha = math.exp(-1.0 / design.cltr_steps)",
        "the paper's eq. 14 as printed (63 % instead of 95 % in CLTR)",
    ),
    Bug(
        "PFC anchors the error fit at the oldest sample",
        "controllers/pfc.py",
        "de = matvec(gains.error_map, errors - e)  # predicted error growth at each h_j",
        "de = matvec(gains.error_map, errors - errors[0])  # predicted error growth at each h_j",
        "eq. 16's extrapolation anchored at the wrong sample",
    ),
    Bug(
        "effort normalized by the peak torque, not its square",
        "puma_envs/config.py",
        "effort_scale = 1.0 / np.asarray(PEAK_TORQUES) ** 2 / N_JOINTS",
        "effort_scale = 1.0 / np.asarray(PEAK_TORQUES) / N_JOINTS",
        "the effort term's units change with the joint",
    ),
    Bug(
        "error integral of the true angle",
        "puma_envs/period.py",
        "measured_q = measurement[:N_JOINTS]",
        "measured_q = self.state[:N_JOINTS]",
        "the error_integral observation leaks the hidden true state",
    ),
    Bug(
        "PFC re-drives its model the wrong way",
        "controllers/pfc.py",
        "self._buffer[: self._n_state] += np.outer(self._state_per_v, u - self._driven)",
        "self._buffer[: self._n_state] += np.outer(self._state_per_v, self._driven - u)",
        "anti-windup and residuals push the internal model away from what was applied",
    ),
    Bug(
        "residual law driven with the law's own action",
        "controllers/residual.py",
        "u = applied_acceleration(self._actuator, total, q, qd, self._model)",
        "u = applied_acceleration(self._actuator, law_action, q, qd, self._model)",
        "a residual on PFC enters its internal model as model error",
    ),
    Bug(
        "AR(1) noise without the square",
        "puma_envs/disturbance.py",
        "driven = math.sqrt(1.0 - a * a) * white",
        "driven = math.sqrt(1.0 - a) * white",
        "coloured torque noise loses unit variance",
    ),
    Bug(
        "sine disturbance in rad/s instead of Hz",
        "puma_envs/disturbance.py",
        "wave = numerics.sin(2.0 * np.pi * frequency * (schedule.times(window) - start) + phase)",
        "wave = numerics.sin(frequency * (schedule.times(window) - start) + phase)",
        "a unit slip in the torque sine",
    ),
    Bug(
        "impulse not spread over its period",
        "puma_envs/disturbance.py",
        "schedule.input_torque[window] += amplitude / schedule.control_dt",
        "schedule.input_torque[window] += amplitude",
        "an impulse (N m s) applied as a torque (N m)",
    ),
)


def _apply(root: Path, bug: Bug) -> None:
    path = root / bug.path
    text = path.read_text()
    count = text.count(bug.old)
    if count != 1:
        raise ValueError(f"bug {bug.name!r}: {bug.path} holds its line {count} times, expected exactly once")
    path.write_text(text.replace(bug.old, bug.new))


def check_applies(root: Path = ROOT) -> list[str]:
    """Names of the bugs whose ``old`` line is not in the source exactly once (empty when all apply)."""
    bad = []
    for bug in BUGS:
        text = (root / bug.path).read_text()
        if text.count(bug.old) != 1 or bug.old == bug.new:
            bad.append(bug.name)
    return bad


def _copy(root: Path, dest: Path) -> None:
    for name in ("puma_envs", "controllers", "baselines", "tests", "models", "hyperparams", "pyproject.toml"):
        src = root / name
        if src.is_dir():
            shutil.copytree(src, dest / name, ignore=shutil.ignore_patterns("__pycache__"))
        elif src.exists():
            shutil.copy2(src, dest / name)


def run_tests(bug: Bug | None, python: str, timeout: float) -> tuple[int, str | None, float]:
    """Plant ``bug`` in a scratch copy (None: the control, nothing planted) and run the tests there.

    Returns:
        (pytest's exit code, or -1 on timeout; the first failing test or None; seconds).
    """
    with tempfile.TemporaryDirectory() as tmp:
        dest = Path(tmp)
        _copy(ROOT, dest)
        if bug is not None:
            _apply(dest, bug)
        cmd = [python, "-m", "pytest", *pytest_selection(dest)]
        start = time.perf_counter()
        # PYTHONPATH puts the scratch copy's packages before the editable install.
        env = {"PYTHONPATH": str(dest), "PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "1", "HOME": tmp}
        try:
            proc = subprocess.run(cmd, cwd=dest, capture_output=True, text=True, timeout=timeout, env=env)
            returncode, stdout = proc.returncode, proc.stdout
        except subprocess.TimeoutExpired:
            # A bug that makes the suite hang is caught too (CI would fail on its timeout).
            returncode, stdout = -1, ""
        seconds = time.perf_counter() - start
    failed = [ln.split(" ")[1] for ln in stdout.splitlines() if ln.startswith(("FAILED ", "ERROR "))]
    return returncode, (failed[0] if failed else None), round(seconds, 1)


def run_bug(bug: Bug, python: str, timeout: float) -> dict[str, object]:
    """Plant ``bug`` alone and run the tests; returns its record."""
    returncode, first_failure, seconds = run_tests(bug, python, timeout)
    return {
        "name": bug.name,
        "path": bug.path,
        "old": bug.old,
        "new": bug.new,
        "why": bug.why,
        "caught": returncode != 0,
        "returncode": returncode,
        "first_failure": first_failure,
        "seconds": seconds,
    }


def report(records: list[dict[str, object]], control_seconds: float) -> str:
    """The Markdown table of the planted bugs and what caught each."""
    caught = sum(bool(r["caught"]) for r in records)
    lines = [
        "# Planted bugs",
        "",
        "Made by `.venv/bin/python scripts/planted_bugs.py --out docs/mutation/planted.md`: each bug is planted"
        " alone in a scratch copy and the property tests run against it.",
        "",
        f"**{caught} of {len(records)} caught.** The unchanged copy passes the same tests ({control_seconds} s).",
        "",
        "| bug | file | caught by | seconds |",
        "|---|---|---|---|",
    ]
    for r in records:
        by = f"`{r['first_failure']}`" if r["first_failure"] else ("yes" if r["caught"] else "**missed**")
        lines.append(f"| {r['name']} ({r['why']}) | `{r['path']}` | {by} | {r['seconds']} |")
    lines += ["", "## The changes", ""]
    for r in records:
        lines += [f"### {r['name']}", "", "```diff", f"-{r['old']}", f"+{r['new']}", "```", ""]
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("results/mutation/planted.md"))
    parser.add_argument("--only", nargs="*", default=None, help="names of the bugs to plant (default: all)")
    parser.add_argument("--timeout", type=float, default=900.0, help="seconds per bug before it counts as caught")
    args = parser.parse_args()
    bad = check_applies()
    if bad:
        print(f"these bugs no longer apply to the source: {bad}", file=sys.stderr)
        return 2
    names = {b.name for b in BUGS}
    unknown = set(args.only or ()) - names
    if unknown:
        print(f"unknown bugs {sorted(unknown)}; allowed: {sorted(names)}", file=sys.stderr)
        return 2
    returncode, first_failure, control_seconds = run_tests(None, sys.executable, args.timeout)
    if returncode != 0:
        # Otherwise every "caught" below could be the copy failing, not the bug being found.
        print(f"the unchanged copy fails its tests ({first_failure}); nothing planted", file=sys.stderr)
        return 1
    print(f"control: the unchanged copy passes ({control_seconds} s)", flush=True)
    records = []
    for bug in BUGS:
        if args.only and bug.name not in args.only:
            continue
        record = run_bug(bug, sys.executable, args.timeout)
        print(f"{'caught' if record['caught'] else 'MISSED'}: {bug.name} ({record['seconds']} s)", flush=True)
        records.append(record)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps(records, indent=1) + "\n")
    args.out.write_text(report(records, control_seconds) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

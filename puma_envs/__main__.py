"""``python -m puma_envs``: list, inspect and validate scenarios.

python -m puma_envs list                       registered scenarios with their hashes
python -m puma_envs show NAME_OR_FILE --seed 3 the realized schedule of one episode (JSON)
python -m puma_envs validate FILE.json         check a hand-written scenario file
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from puma_envs.constants import CONTROL_DT
from puma_envs.scenario import SCENARIOS, Scenario, list_scenarios, resolve_scenario
from puma_envs.spec import ScenarioError


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m puma_envs", description="Inspect puma-envs scenarios.")
    commands = parser.add_subparsers(dest="command", required=True)
    commands.add_parser("list", help="registered scenarios")
    show = commands.add_parser("show", help="print the realized schedule of (scenario, seed)")
    show.add_argument("scenario", help="registered name or path to a .json file")
    show.add_argument("--seed", type=int, default=0)
    show.add_argument("--control-dt", type=float, default=CONTROL_DT)
    validate = commands.add_parser("validate", help="validate a scenario file")
    validate.add_argument("path")
    args = parser.parse_args(argv)

    try:
        if args.command == "list":
            for name in list_scenarios():
                s = SCENARIOS[name]
                print(f"{name:26s} {s.hash}  {s.description}")
        elif args.command == "show":
            scenario = resolve_scenario(args.scenario)
            episode = scenario.sample(np.random.default_rng(args.seed), args.control_dt)
            print(json.dumps({"seed": args.seed, **episode.summary()}, indent=2))
        else:
            scenario = Scenario.from_file(args.path)
            print(f"{args.path}: valid scenario {scenario.name!r}, hash {scenario.hash}")
    except (ScenarioError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())

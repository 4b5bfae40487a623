"""``puma-train``: one configuration's training, or a subcommand from :data:`SUBCOMMANDS`.

puma-train --algo sac --timesteps 300000 --out runs/sac     train one configuration (resumable)
puma-train imitate --expert ctc --out runs/student           BC or DAgger from a law or a model
puma-train sweep sweeps/ars-nominal-pd.toml                   configurations x seeds
puma-train tune tuning/ppo-scratch.toml                       an Optuna study
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence

SUBCOMMANDS: dict[str, str] = {
    "imitate": "baselines.learning.imitation",
    "sweep": "baselines.learning.sweep",
    "tune": "baselines.learning.tune",
}
"""Each subcommand and the module whose ``main(argv)`` runs it; any other first argument is an option of
training one configuration (:func:`baselines.learning.train.main`)."""


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``puma-train`` with ``argv`` (default: the command line)."""
    args = list(sys.argv[1:] if argv is None else argv)
    module = SUBCOMMANDS.get(args[0]) if args else None
    if module is not None:
        return int(importlib.import_module(module).main(args[1:]))
    from baselines.learning.train import main as train

    return train(args)


if __name__ == "__main__":
    sys.exit(main())

"""Re-run a model directory's validation episodes with today's evaluation and record the results.

Usage: python scripts/revalidate_models.py models/*/

The validation returns in a manifest are what ``tests/test_shipped_models.py``
replays exactly. When the evaluation's arithmetic changes on purpose (the
fixed-order float64 forward pass of ``baselines.learning.exported``, the
fixed-order env and classical laws of ``puma_envs.numerics``), this script
replays each manifest's validation pairs through ``load_policy`` and
``baselines.learning.train.validate``, keeps the old block as
``training_validation`` (once: the first re-validation's original is never
overwritten) and writes the new block and the numeric setup it ran on
(``versions.numerics``). The zip and the manifest's content hash are checked
first and left unchanged.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from baselines.learning.exported import evaluation_setup
from baselines.learning.learned import load_policy
from baselines.learning.manifest import MANIFEST, read_manifest
from baselines.learning.validation import validate


def revalidate(directory: Path) -> str:
    """Re-validate one model directory; returns a line saying what changed."""
    manifest = dict(read_manifest(directory).data)
    policy = load_policy(directory)  # checks the zip's and the content's hashes
    old = manifest["validation"]
    # At the difficulty it was validated at (a curriculum's), so the comparison is like for like.
    new = validate(policy, [(str(s), int(seed)) for s, seed in old["pairs"]], old.get("difficulty"))
    manifest.setdefault("training_validation", old)
    manifest["validation"] = new
    manifest.setdefault("versions", {})["numerics"] = evaluation_setup()
    (directory / MANIFEST).write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    before = manifest["training_validation"]["returns"]
    changes = ", ".join(f"{a:.10g} -> {b:.10g}" for a, b in zip(before, new["returns"], strict=True))
    return f"{directory.name}: {changes}; diverged {sum(new['diverged'])}/{len(new['diverged'])}"


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("directories", nargs="+", type=Path, help="model directories (manifest.json, model.zip)")
    for directory in parser.parse_args().directories:
        print(revalidate(directory), flush=True)

"""Add ``content_sha256`` to model manifests written before it existed.

Usage: python scripts/seal_manifest.py models/*/

For each directory the zip's bytes are checked against the manifest's
``sha256`` first; only then is the content hash (zip, stack, normalization;
``baselines.learning.learned.content_sha256``) written. A manifest that already has a
different content hash is left alone and reported.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

from baselines.learning.manifest import MANIFEST, MODEL_ZIP, content_sha256, read_manifest


def seal(directory: Path) -> str:
    """Seal one model directory; returns what was done."""
    manifest = dict(read_manifest(directory).data)
    actual = hashlib.sha256((directory / MODEL_ZIP).read_bytes()).hexdigest()
    if actual != manifest["sha256"]:
        raise ValueError(f"{directory / MODEL_ZIP}: sha256 {actual} differs from the manifest's; not sealing")
    expected = content_sha256(manifest)
    if manifest.get("content_sha256") == expected:
        return f"{directory}: already sealed"
    if manifest.get("content_sha256"):
        raise ValueError(f"{directory / MANIFEST}: content_sha256 differs from its content; not overwriting")
    manifest["content_sha256"] = expected
    (directory / MANIFEST).write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    return f"{directory}: sealed"


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__, file=sys.stderr)
        return 2
    for name in argv:
        print(seal(Path(name)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

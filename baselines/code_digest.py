"""The digest of the code that computes a benchmark record, derived from the imports evaluation follows.

A job's key (:meth:`baselines.jobs.Job.key`) covers this digest, so a record is
recomputed whenever a file that evaluating it runs has changed, and reused
when only other files changed (puma-train's command line, the report pages).

Which files those are is read off the code, not kept by hand: starting at
:data:`EVALUATION_ENTRY` (the module every executor calls ``run_job`` from),
every ``import`` and ``from ... import`` statement of this repository's
packages is followed, at module level and inside functions alike, together
with each module's parent packages. :mod:`baselines.sources` imports every
kind's loader at module level (the model directory's, the SB3 zip's, the zoo
run's, the factory's), so the closure is the same for every kind of policy
source; ``tests/test_code_digest.py`` runs an episode of each kind in a fresh
interpreter and checks that every module of ours it imported is in the
closure. The URDF the plant loads is hashed with the code.
"""

from __future__ import annotations

import ast
import functools
import hashlib
from pathlib import Path

PACKAGES = ("puma_envs", "controllers", "baselines")
"""This repository's code packages (``models/`` holds data: a model's bytes enter the key by its hash)."""

EVALUATION_ENTRY = "baselines.jobs"
"""Where evaluating a job starts: ``run_job`` builds the policy from its source and runs the episode."""

DATA_SUFFIXES = (".urdf",)
"""Files other than Python that evaluation reads from the packages (the arm's URDF)."""


def module_file(root: Path, module: str) -> Path | None:
    """The file of one of our modules under ``root`` (a package's ``__init__.py``), or None if it is not ours."""
    top, *rest = module.split(".")
    if top not in PACKAGES:
        return None
    path = root.joinpath(top, *rest)
    if (path / "__init__.py").is_file():
        return path / "__init__.py"
    if path.with_suffix(".py").is_file():
        return path.with_suffix(".py")
    return None


def _imported_names(tree: ast.AST, package: str) -> list[str]:
    """Every module an ``import`` statement anywhere in ``tree`` may load (``from a import b`` may be ``a.b``)."""
    names: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1] + ([base] if base else []))
            names.append(base)
            names += [f"{base}.{alias.name}" for alias in node.names]
    return names


def import_closure(root: Path, entries: tuple[str, ...] = (EVALUATION_ENTRY,)) -> dict[str, Path]:
    """Our modules that importing ``entries`` may load, by name, with their files; sorted by name.

    Raises:
        ValueError: If an entry is not one of our modules under ``root``.
    """
    missing = [entry for entry in entries if module_file(root, entry) is None]
    if missing:
        raise ValueError(f"{missing} are not modules of {list(PACKAGES)} under {root}")
    found: dict[str, Path] = {}
    todo = list(entries)
    while todo:
        module = todo.pop()
        path = None if module in found else module_file(root, module)
        if path is None:
            continue
        found[module] = path
        parts = module.split(".")
        todo += [".".join(parts[:i]) for i in range(1, len(parts))]
        package = module if path.name == "__init__.py" else ".".join(parts[:-1])
        todo += _imported_names(ast.parse(path.read_bytes(), filename=str(path)), package)
    return dict(sorted(found.items()))


def evaluation_files(root: Path) -> list[Path]:
    """The files whose bytes a record depends on: the import closure and the packages' data files, sorted."""
    modules = import_closure(root)
    tops = sorted({name.split(".")[0] for name in modules})
    data = [
        path
        for top in tops
        for path in sorted((root / top).rglob("*"))
        if path.suffix in DATA_SUFFIXES and "__pycache__" not in path.parts
    ]
    return sorted({*modules.values(), *data})


def source_digest(root: Path) -> str:
    """SHA-256 (16 hex digits) of :func:`evaluation_files` under ``root``, by relative path and content.

    A copy of the same tree elsewhere gives the same digest; a changed byte in
    any of those files, or a file added to or dropped from the closure, gives another.
    """
    digest = hashlib.sha256()
    for path in evaluation_files(root):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0")
        digest.update(hashlib.sha256(path.read_bytes()).digest())
    return digest.hexdigest()[:16]


def installed_root() -> Path:
    """The directory that holds this installation's packages (the checkout, for an editable install)."""
    return Path(__file__).resolve().parent.parent


@functools.lru_cache(maxsize=1)
def record_code_digest() -> str:
    """:func:`source_digest` of this installation (computed once per process)."""
    return source_digest(installed_root())

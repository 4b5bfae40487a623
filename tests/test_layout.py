"""The structure the imports draw: no cycle among our modules, and every arrow pointing down the layers."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("puma_envs", "controllers", "baselines")
LAYERS: tuple[tuple[str, ...], ...] = (
    ("puma_envs",),
    ("controllers",),
    # What evaluation, learning and the benchmarks all stand on.
    (
        "baselines.results",
        "baselines.metrics",
        "baselines.stats",
        "baselines.evaluate",
        "baselines.executors",
        "baselines.lock",
        "baselines.datasets",
        "baselines.report",
        "baselines.code_digest",
    ),
    ("baselines.learning",),
    ("baselines.sources", "baselines.jobs"),
    ("baselines.bench",),
    ("baselines.cli", "baselines"),
)
"""Bottom to top: a module imports only from its own layer or below."""


def _modules() -> dict[str, Path]:
    found = {}
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
            found[name] = path
    return found


def _imports(path: Path, modules: dict[str, Path]) -> set[str]:
    """Our modules that ``path`` imports, at module level or inside functions (``from pkg import sub`` is sub)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            subs = [f"{node.module}.{alias.name}" for alias in node.names]
            named = [s for s in subs if s in modules]
            out.update(named or ([node.module] if node.module in modules else []))
        elif isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names if alias.name in modules)
    return out


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _imports(path, modules) - {name} for name, path in modules.items()}


def test_no_module_of_ours_imports_itself_back() -> None:
    """The import graph of puma_envs, controllers and baselines has no cycle (a package's own __init__ aside)."""
    graph = _graph()
    cycles, state, stack = [], {}, []

    def visit(node: str) -> None:
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if nxt in PACKAGES or node in PACKAGES:
                continue  # the package roots re-export their modules
            if state.get(nxt) == "open":
                cycles.append(" -> ".join([*stack[stack.index(nxt) :], nxt]))
            elif nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node)
    assert cycles == []


def _layer(name: str) -> int:
    """The layer of a module: the last (most specific) prefix it falls under."""
    matches = [
        (len(prefix), i)
        for i, group in enumerate(LAYERS)
        for prefix in group
        if name == prefix or name.startswith(prefix + ".")
    ]
    return max(matches)[1]


def test_no_import_points_up_the_layers() -> None:
    """puma_envs imports nothing of ours above it, controllers no baselines, learning no jobs, sources or bench."""
    upward = [
        f"{name} -> {target}"
        for name, targets in _graph().items()
        for target in targets
        if target not in PACKAGES and _layer(target) > _layer(name)
    ]
    assert upward == []

"""The package's layers, read from the source: the core imports nothing above it, no import circles,
no CLI subcommand imports another, and the core stays grouped by subject."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "mvpose_ros"


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in PACKAGE.rglob("*.py")}


def imports_of(path: Path, known: dict[str, Path]) -> set[str]:
    """Every project module a file imports, at module level or inside functions (lazy imports count)."""
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            # `from pkg import sub` names the submodule where one exists
            targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in known else base for alias in node.names]
        else:
            continue
        found.update(t for t in targets if t in known and t != name)
    return found


def graph() -> dict[str, set[str]]:
    known = modules()
    return {name: imports_of(path, known) for name, path in known.items()}


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative enough for this size)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return found


def test_core_imports_nothing_above_it():
    upward = ("mvpose_ros.io", "mvpose_ros.ros", "mvpose_ros.cli", "mvpose_ros.training", "mvpose_ros.stages")
    bad = {m: sorted(t for t in targets if t.startswith(upward))
           for m, targets in graph().items() if m.startswith("mvpose_ros.core")}
    assert not {m: t for m, t in bad.items() if t}


def test_io_and_training_import_no_graph_code():
    above = ("mvpose_ros.ros", "mvpose_ros.cli", "mvpose_ros.stages")
    bad = {m: sorted(t for t in targets if t.startswith(above))
           for m, targets in graph().items() if m.startswith(("mvpose_ros.io", "mvpose_ros.training"))}
    assert not {m: t for m, t in bad.items() if t}


def test_no_import_circles():
    assert cycles(graph()) == []


def test_cycle_finder_finds_a_circle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_cli_subcommand_imports_another():
    commands = {m for m in modules() if m.startswith("mvpose_ros.cli.") and not m.split(".")[-1].startswith("_")}
    bad = {m: sorted(t & commands) for m, t in graph().items() if m in commands and t & commands}
    assert not bad


def test_core_is_grouped_by_subject():
    core = PACKAGE / "core"
    subpackages = [p for p in core.iterdir() if (p / "__init__.py").is_file()]
    loose = [p for p in core.glob("*.py") if p.name != "__init__.py"]
    assert len(subpackages) >= 5, subpackages
    assert len(loose) <= 8, loose

"""Imports flow one way, between the project's packages and inside ``encounters/``.

Read with ``ast`` (nothing is imported), so a violation fails here whatever the import's
position: at module level, under ``if TYPE_CHECKING:`` or deferred inside a function. The
allowed directions are the README's (Layout) and DESIGN.md section 2's.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PROJECT = ("aircraft", "renderer", "sitl", "visafe", "encounters")

# top-level package -> the project packages it may import (besides itself)
PACKAGES = {
    "aircraft": set(),
    "visafe": set(),
    "sitl": {"aircraft"},
    "renderer": {"aircraft"},
    "encounters": {"aircraft", "renderer", "sitl", "visafe"},
}
# encounters' rooms -> the rooms they may import (besides themselves)
ROOMS = {
    "core": set(),
    "campaign": {"core"},
    "flighttest": {"core", "campaign"},
    "training": {"core"},
    "cli": {"core", "campaign", "flighttest", "training"},
}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            if "__pycache__" not in path.parts:
                out[_module_name(path)] = path
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> list[tuple[int, str]]:
    """(line, imported project module) of every import statement in the file."""
    is_pkg = path.name == "__init__.py"
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            # ``from pkg import module`` imports the module pkg.module
            targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in MODULES else mod
                       for a in node.names]
        else:
            continue
        for t in targets:
            if t.split(".")[0] in PROJECT:
                # the longest prefix that is a module of the project
                parts = t.split(".")
                while len(parts) > 1 and ".".join(parts) not in MODULES:
                    parts.pop()
                out.append((node.lineno, ".".join(parts)))
    return out


GRAPH = {m: _imports(m, p) for m, p in MODULES.items()}


def _room(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if parts[0] == "encounters" and len(parts) > 1 else None


def test_every_encounters_module_sits_in_a_room():
    loose = sorted(p.name for p in (ROOT / "encounters").glob("*.py") if p.name != "__init__.py")
    assert not loose, f"modules directly in encounters/ (put each in one of {sorted(ROOMS)}): {loose}"
    rooms = sorted(p.name for p in (ROOT / "encounters").iterdir()
                   if p.is_dir() and (p / "__init__.py").exists())
    assert rooms == sorted(ROOMS)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_follow_the_allowed_directions(module):
    top, room = module.split(".")[0], _room(module)
    wrong = []
    for line, target in GRAPH[module]:
        t_top, t_room = target.split(".")[0], _room(target)
        if t_top != top and t_top not in PACKAGES[top]:
            wrong.append(f"line {line}: {target} ({top} may import {sorted(PACKAGES[top]) or 'none'})")
        elif top == t_top == "encounters":
            if room is None and target != "encounters":
                wrong.append(f"line {line}: {target} (encounters/__init__.py imports nothing)")
            elif room and t_room and t_room != room and t_room not in ROOMS.get(room, set()):
                wrong.append(f"line {line}: {target} (encounters.{room} may import "
                             f"{sorted(ROOMS.get(room, set())) or 'no other room'})")
    assert not wrong, f"{MODULES[module].relative_to(ROOT)}:\n  " + "\n  ".join(wrong)


def test_no_import_cycle():
    """No cycle among the project's modules, counting deferred and TYPE_CHECKING imports."""
    graph = {m: {t for _, t in edges if t in MODULES and t != m} for m, edges in GRAPH.items()}
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for t in sorted(graph[m]):
            if state.get(t) == 1:
                cycles.append(stack[stack.index(t):] + [t])
            elif t not in state:
                visit(t)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)
    assert not cycles, "import cycles:\n  " + "\n  ".join(" -> ".join(c) for c in cycles)

"""The package's floors run one way (docs/extending.md): layouts and engine, then teammates at play
time, learners, the zoo's builders, streams, runs, evaluation, report, sweeps, the human study and
the CLI on top.  Every import, at module level or inside a function, goes to the same floor or a
lower one, and no two packages import each other, directly or through others."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import concordctl

PACKAGE = Path(concordctl.__file__).parent

# lowest first; a module's floor is its subpackage's (or, at the top level, its own name's)
FLOORS = [
    {"__init__", "errors", "fileio", "locks", "compact", "cluster", "threads"},
    {"envs"},
    {"teammates"},
    {"learners"},
    {"zoo"},
    {"streams"},
    {"runs"},
    {"evaluation"},
    {"report"},
    {"sweep"},
    {"play"},
    {"quickstart"},
    {"cli"},
]
FLOOR_OF = {name: i for i, names in enumerate(FLOORS) for name in names}


def _module(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _room(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _imports(path: Path, module: str) -> set[str]:
    """The concordctl modules ``path`` imports, resolved to modules that exist (``from a import b``
    names the submodule a.b where there is one)."""
    out = set()
    is_pkg = path.name == "__init__.py"
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.split(".")[0] == "concordctl")
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative
                base = module.split(".")[: len(module.split(".")) - node.level + (1 if is_pkg else 0)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "concordctl":
                continue
            for a in node.names:
                sub = f"{target}.{a.name}"
                out.add(sub if sub in MODULES else target)
    return {m for m in out if m in MODULES}


MODULES = {_module(p): p for p in PACKAGE.rglob("*.py")}


def test_every_module_has_a_floor():
    assert {_room(m) for m in MODULES} <= set(FLOOR_OF), sorted({_room(m) for m in MODULES} - set(FLOOR_OF))


def test_no_module_imports_a_later_floor():
    wrong = []
    for module, path in sorted(MODULES.items()):
        for target in sorted(_imports(path, module)):
            if FLOOR_OF[_room(target)] > FLOOR_OF[_room(module)]:
                wrong.append(f"{module} imports {target} ({_room(target)} is above {_room(module)})")
    assert not wrong, "\n".join(wrong)


def test_no_import_cycle_between_packages():
    """The packages' graph has no cycle (the floors forbid one between floors; this also covers the
    utilities, which share the lowest floor).  Modules of one package may import one another."""
    graph: dict[str, set[str]] = {}
    for module, path in MODULES.items():
        graph.setdefault(_room(module), set()).update(_room(t) for t in _imports(path, module))
    graph = {room: targets - {room} for room, targets in graph.items()}
    state: dict[str, int] = {}

    def visit(room: str, stack: list[str]) -> None:
        state[room] = 1
        for t in sorted(graph.get(room, ())):
            if state.get(t) == 1:
                pytest.fail("import cycle: " + " -> ".join(stack[stack.index(t):] + [room, t]))
            if t not in state:
                visit(t, stack + [room])
        state[room] = 2

    for room in sorted(graph):
        if room not in state:
            visit(room, [])


def test_the_check_sees_a_violation(tmp_path):
    """The walker finds an import inside a function, so a lazy import cannot hide a wrong floor."""
    src = tmp_path / "x.py"
    src.write_text("def f():\n    from concordctl.cli.main import app\n")
    assert "concordctl.cli.main" in _imports(src, "concordctl.envs.x")

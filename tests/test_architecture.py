"""The floors (docs/architecture.md): core < analysis < workflows < studies < roof. Every
selfprop import points down or sideways, sits at module top (a deferred import only in the
roof, to keep ``import selfprop`` and ``selfprop --help`` light, and never one that would
close a cycle), the import graph has no cycle, and the picture in docs/architecture.md
lists every module on its floor."""

from __future__ import annotations

import ast
import re
import tomllib
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: floors from the ground up, and how a module's dotted name says which it is on
FLOORS = ("core", "analysis", "workflows", "studies", "roof")


def floor_of(module: str) -> str:
    if module in ("selfprop", "selfprop.api") or module.startswith("selfprop.cli"):
        return "roof"
    if module.startswith(("selfprop.workflows.studies", "selfprop.workflows.bench")):
        return "studies"
    if module.startswith("selfprop.workflows"):
        return "workflows"
    if module.startswith("selfprop.analysis"):
        return "analysis"
    return "core"


def modules() -> dict[str, Path]:
    """Every module of the installed package, by dotted name (pyproject's package-dir)."""
    dirs = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
    found: dict[str, Path] = {}
    for pkg, folder in dirs.items():
        for f in sorted((ROOT / folder).glob("*.py")):
            found[pkg if f.stem == "__init__" else f"{pkg}.{f.stem}"] = f
    for f in sorted((ROOT / "selfprop" / "cli").glob("*.py")):
        found["selfprop.cli" if f.stem == "__init__" else f"selfprop.cli.{f.stem}"] = f
    return found


MODULES = modules()


def _target(module: str, name: str | None) -> str:
    """The selfprop module an import names: ``from pkg import sub`` names the submodule."""
    if name is not None and f"{module}.{name}" in MODULES:
        return f"{module}.{name}"
    return module


def imports(path: Path) -> Iterator[tuple[str, int, str]]:
    """(target module, line, kind) of every selfprop import: kind is 'top', 'typing'
    (under ``if TYPE_CHECKING:``) or 'deferred' (inside a function)."""
    tree = ast.parse(path.read_text())

    def walk(node: ast.AST, kind: str) -> Iterator[tuple[str, int, str]]:
        for child in ast.iter_child_nodes(node):
            k = kind
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda):
                k = "deferred"
            elif isinstance(child, ast.If) and isinstance(child.test, ast.Name) \
                    and child.test.id.endswith("TYPE_CHECKING") and kind == "top":
                k = "typing"
            if isinstance(child, ast.Import):
                for a in child.names:
                    if a.name.startswith("selfprop"):
                        yield _target(a.name, None), child.lineno, k
            elif isinstance(child, ast.ImportFrom) and child.module and child.level == 0 \
                    and child.module.startswith("selfprop"):
                for a in child.names:
                    yield _target(child.module, a.name), child.lineno, k
            yield from walk(child, k)

    yield from walk(tree, "top")


GRAPH = {m: list(imports(p)) for m, p in MODULES.items()}
TOP = {m: {t for t, _, k in edges if k == "top" and t in MODULES and t != m} for m, edges in GRAPH.items()}


def reaches(start: str, goal: str) -> bool:
    seen, todo = set(), [start]
    while todo:
        m = todo.pop()
        if m == goal:
            return True
        if m not in seen:
            seen.add(m)
            todo.extend(TOP.get(m, ()))
    return False


def test_every_import_points_down_or_sideways() -> None:
    up = [f"{MODULES[m].relative_to(ROOT)}:{line}: {m} ({floor_of(m)}) imports {t} ({floor_of(t)})"
          for m, edges in GRAPH.items() for t, line, _ in edges
          if FLOORS.index(floor_of(t)) > FLOORS.index(floor_of(m))]
    assert not up, "\n".join(up)


def test_imports_sit_at_module_top_below_the_roof() -> None:
    deferred = [f"{MODULES[m].relative_to(ROOT)}:{line}: {m} imports {t} inside a function"
                for m, edges in GRAPH.items() for t, line, k in edges if k == "deferred" and floor_of(m) != "roof"]
    assert not deferred, "\n".join(deferred)


def test_no_deferred_import_breaks_a_cycle() -> None:
    """The roof defers imports for speed only: moved to the top, none would close a loop."""
    loops = [f"{MODULES[m].relative_to(ROOT)}:{line}: {m} -> {t}, and {t} imports {m} back"
             for m, edges in GRAPH.items() for t, line, k in edges if k != "top" and t != m and reaches(t, m)]
    assert not loops, "\n".join(loops)


def test_the_import_graph_has_no_cycle() -> None:
    state: dict[str, int] = {}
    cycles: list[str] = []

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for t in sorted(TOP[m]):
            if state.get(t) == 1:
                cycles.append(" -> ".join([*path[path.index(t):], t]))
            elif t not in state:
                visit(t, [*path, t])
        state[m] = 2

    for m in sorted(MODULES):
        if m not in state:
            visit(m, [m])
    assert not cycles, "\n".join(cycles)


def picture() -> dict[str, list[str]]:
    """The floors as docs/architecture.md draws them: the fenced block after its 'The
    floors' heading, one floor per line 'FLOOR | module module ...' (continued on indented
    lines), the top floor first."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    block = re.search(r"## The floors\n.*?```text\n(.*?)```", text, re.S)
    assert block, "docs/architecture.md has no picture of the floors"
    floors: dict[str, list[str]] = {}
    current = None
    for line in block.group(1).splitlines():
        if not line.strip() or set(line.strip()) <= set("-=+|^ "):
            continue
        head, _, rest = line.partition("|")
        if head.strip():
            current = head.strip().split()[0]
            floors[current] = []
        assert current is not None, line
        floors[current] += rest.split()
    return floors


def test_the_picture_of_the_floors_is_true() -> None:
    drawn = picture()
    assert list(drawn) == list(reversed(FLOORS))
    where = {name: floor for floor, names in drawn.items() for name in names}
    for m in MODULES:
        short = m.removeprefix("selfprop.") if m != "selfprop" else "selfprop"
        assert short in where, f"{m} is not in docs/architecture.md's picture"
        assert where[short] == floor_of(m), f"{m} is drawn on {where[short]}, but it is {floor_of(m)}"
    extra = set(where) - {m.removeprefix("selfprop.") if m != "selfprop" else m for m in MODULES}
    assert not extra, f"docs/architecture.md draws modules that do not exist: {sorted(extra)}"

"""The layout's rules (docs/design.md, "Layout"), read from the code itself.

- which of our packages each package may import (a robot installs `robot_agent`, `site_model`
  and `fleet_tasks`, and nothing of the broker);
- `broker/core/` imports only the standard library, numpy and the site model;
- no module of the product over 400 lines;
- no import circle between our modules (imports inside functions count too; those under
  ``if TYPE_CHECKING:`` do not).
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OURS = (
    "broker",
    "elevator_adapters",
    "robot_agent",
    "site_model",
    "fleet_tasks",
    "migrations",
    "web",
)
# our packages each package may import, besides itself
ALLOWED = {
    "site_model": set(),
    "fleet_tasks": set(),
    "elevator_adapters": {"site_model", "fleet_tasks"},
    "robot_agent": {"site_model", "fleet_tasks"},
    # the broker runs its migrations (it finds their folder through the package)
    # and the dashboard's static files (`web.ROOT`)
    "broker": {
        "site_model",
        "fleet_tasks",
        "elevator_adapters",
        "robot_agent",
        "migrations",
        "web",
    },
    "web": set(),
    "migrations": {"broker"},
}
CORE_THIRD_PARTY = {"numpy"}
MAX_LINES = 400


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _sources() -> dict[str, Path]:
    return {
        _module_name(path): path
        for package in OURS
        for path in sorted((ROOT / package).rglob("*.py"))
    }


def _type_checking_only(node: ast.AST) -> set[int]:
    """Line numbers of statements under ``if TYPE_CHECKING:``."""
    lines: set[int] = set()
    for n in ast.walk(node):
        if isinstance(n, ast.If) and getattr(n.test, "id", None) == "TYPE_CHECKING":
            for stmt in n.body:
                lines.update(range(stmt.lineno, (stmt.end_lineno or stmt.lineno) + 1))
    return lines


def _imports(module: str, path: Path) -> set[str]:
    """The absolute names of the modules `module` imports."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    skip = _type_checking_only(tree)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    names: set[str] = set()
    for node in ast.walk(tree):
        if getattr(node, "lineno", None) in skip:
            continue
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                prefix = ".".join(base)
                target = f"{prefix}.{node.module}" if node.module else prefix
            else:
                target = node.module or ""
            names.add(target)
            names.update(f"{target}.{alias.name}" for alias in node.names)
    return names


SOURCES = _sources()
IMPORTS = {module: _imports(module, path) for module, path in SOURCES.items()}


def _ours(name: str) -> str | None:
    top = name.split(".")[0]
    return top if top in OURS else None


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_each_package_imports_only_what_it_may(package: str) -> None:
    wrong = sorted(
        f"{module} imports {name}"
        for module, names in IMPORTS.items()
        if module.split(".")[0] == package
        for name in names
        if (top := _ours(name)) is not None and top != package and top not in ALLOWED[package]
    )
    assert not wrong, "\n".join(wrong)


def test_the_broker_core_imports_only_the_standard_library_numpy_and_the_site_model() -> None:
    wrong = sorted(
        f"{module} imports {name}"
        for module, names in IMPORTS.items()
        if module.startswith("broker.core")
        for name in names
        if not (
            name.split(".")[0] in sys.stdlib_module_names
            or name.split(".")[0] in CORE_THIRD_PARTY | {"site_model", "__future__"}
            or name.startswith("broker.core")
        )
    )
    assert not wrong, "\n".join(wrong)


def test_no_module_is_over_400_lines() -> None:
    long = {
        module: n
        for module, path in SOURCES.items()
        if module.split(".")[0] != "migrations"
        and (n := len(path.read_text(encoding="utf-8").splitlines())) > MAX_LINES
    }
    assert not long, long


def test_no_import_circle() -> None:
    graph = {
        module: {
            target
            for name in names
            if _ours(name)
            for target in (name, name.rpartition(".")[0])
            if target in SOURCES and target != module
        }
        for module, names in IMPORTS.items()
    }
    # a package's __init__ re-exporting its modules is not a circle with them
    for module, targets in graph.items():
        graph[module] = {t for t in targets if not module.startswith(f"{t}.")}
    cycles = _cycles(graph)
    assert not cycles, "\n".join(" -> ".join(c) for c in cycles)


def test_the_circle_check_finds_a_circle() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _cycles(graph) == [["a", "b", "c"]]


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = 0

    def visit(v: str) -> None:
        nonlocal counter
        index[v] = low[v] = counter
        counter += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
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

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found

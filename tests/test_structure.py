"""The package's structure rules (docs/equations.md's layout stays navigable): no import cycle
(every import statement counts, also inside functions; not those under ``if TYPE_CHECKING:``),
no module over 400 lines, no private name imported across modules (private modules such as
``_io`` excepted), and no submodule shadowed by a name of ``petal/__init__.py``."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "design" / "petal"
MAX_LINES = 400


def modules(root: Path = PACKAGE) -> dict[str, Path]:
    out = {}
    for path in root.rglob("*.py"):
        parts = list(path.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


class _Imports(ast.NodeVisitor):
    """Every import statement of a module, those under ``if TYPE_CHECKING:`` left out."""

    def __init__(self) -> None:
        self.found: list[ast.Import | ast.ImportFrom] = []

    def visit_If(self, node: ast.If) -> None:
        test = node.test
        if (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
                isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"):
            for child in node.orelse:
                self.visit(child)
            return
        self.generic_visit(node)

    def visit_Import(self, node: ast.Import) -> None:
        self.found.append(node)

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        self.found.append(node)


def import_graph(mods: dict[str, Path]) -> tuple[dict[str, set[str]], list[str]]:
    """Module -> the package modules it imports; and the private cross-module imports."""
    graph, private = {}, []
    for mod, path in mods.items():
        visitor = _Imports()
        visitor.visit(ast.parse(path.read_text()))
        deps = set()
        for node in visitor.found:
            if isinstance(node, ast.Import):
                targets = [(a.name, None) for a in node.names]
            else:
                base = mod.split(".")
                if node.level:
                    keep = len(base) - node.level + (1 if path.name == "__init__.py" else 0)
                    target = ".".join(base[:keep] + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                targets = [(target, a.name) for a in node.names]
            for target, name in targets:
                if not target.startswith("petal"):
                    continue
                if name and f"{target}.{name}" in mods:
                    deps.add(f"{target}.{name}")
                elif target in mods:
                    deps.add(target)
                    private_name = name and name.startswith("_") and not name.startswith("__")
                    if private_name and not target.rsplit(".", 1)[-1].startswith("_"):
                        private.append(f"{mod} imports {name} from {target}")
        deps.discard(mod)
        graph[mod] = deps
    return graph, private


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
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

    for v in graph:
        if v not in index:
            visit(v)
    return found


MODULES = modules()


def test_no_import_cycle():
    assert cycles(import_graph(MODULES)[0]) == []


def test_no_private_import_across_modules():
    assert import_graph(MODULES)[1] == []


@pytest.mark.parametrize("mod", sorted(MODULES))
def test_module_size(mod):
    lines = len(MODULES[mod].read_text().splitlines())
    assert lines <= MAX_LINES, f"{mod}: {lines} lines"


def test_no_submodule_shadowed_by_the_package_namespace():
    """``petal.x`` is the submodule ``x`` wherever one exists (``mock.patch("petal.x.f")``
    then patches what it says)."""
    import types

    import petal

    for name, value in vars(petal).items():
        if f"petal.{name}" in MODULES:
            assert isinstance(value, types.ModuleType) and value.__name__ == f"petal.{name}", name


def test_the_checks_catch_what_they_forbid(tmp_path):
    """Seeded faults: a cycle through an in-function import and a private import are found;
    one under TYPE_CHECKING is not an edge."""
    pkg = tmp_path / "petal"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from .b import _helper\n")
    (pkg / "b.py").write_text("def _helper():\n    from . import a\n")
    (pkg / "c.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                              "    from .a import x\n")
    graph, private = import_graph(modules(pkg))
    assert cycles(graph) == [["petal.a", "petal.b"]]
    assert private == ["petal.a imports _helper from petal.b"]
    assert graph["petal.c"] == set()

"""The package's structure rules (README, "Layout"; docs/equations.md stays navigable):

* the layers, lowest first (:data:`LAYERS`): every module belongs to one, and no import goes
  upward (a module imports its own layer and those below);
* no import cycle, counting every import statement (also inside functions; not those under
  ``if TYPE_CHECKING:``) and the package ``__init__`` that an import from outside a package
  runs first (importing ``petal.design.spec`` from ``petal.verification`` runs
  ``petal/design/__init__.py``, and whatever that imports);
* no module over 400 lines, at most 12 modules directly in the package root;
* no private name imported across modules (private modules such as ``_io`` excepted), and no
  submodule shadowed by a name of ``petal/__init__.py``;
* every dotted name ``petal.<module>`` that a docstring, a comment, the C runtime, a template, the
  Markdown or a notebook names resolves (to a module, and its attributes).
* every repository path (``tests/...``, ``design/petal/...``, ``scripts/...``) that the
  Markdown names exists.

The checks run on any package folder, so that each is shown failing on a small package built
in a temporary folder (the last tests)."""

from __future__ import annotations

import ast
import io
import json
import re
import tokenize
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "design" / "petal"
MAX_LINES = 400
MAX_ROOT_MODULES = 12

#: Lowest first: (layer, the top-level modules and sub-packages of ``petal`` in it). The root
#: package ``petal`` itself (its ``__init__``, the public API) is on top.
LAYERS = (
    ("foundations", ("_version", "errors", "limits", "_escape", "_io", "expr", "progress",
                     "cache")),
    ("model", ("model",)),
    ("law", ("law",)),
    ("design", ("design", "requirements")),
    ("native", ("native",)),
    ("codegen", ("codegen",)),
    ("simulation", ("simulation", "engine")),
    ("verification", ("verification", "certificates")),
    ("tools", ("target", "sweeps", "falsification")),
    ("apps", ("apps", "crosscheck", "clients", "")),
)

# -- the import graph ------------------------------------------------------------------------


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


def imported_module(mod: str, path: Path, node: ast.ImportFrom) -> str:
    """The absolute name of the module a ``from ... import`` in ``mod`` (at ``path``) reads."""
    if not node.level:
        return node.module or ""
    base = mod.split(".")
    keep = len(base) - node.level + (1 if path.name == "__init__.py" else 0)
    return ".".join(base[:keep] + ([node.module] if node.module else []))


def _ancestors(mod: str) -> list[str]:
    parts = mod.split(".")
    return [".".join(parts[:k]) for k in range(1, len(parts))]


def import_graph(mods: dict[str, Path]) -> tuple[dict[str, set[str]], list[str]]:
    """Module -> the package modules it imports, with the package ``__init__`` modules an
    import from outside the package runs first; and the private cross-module imports."""
    graph, private = {}, []
    top = min(mods, key=len)   # the root package
    for mod, path in mods.items():
        visitor = _Imports()
        visitor.visit(ast.parse(path.read_text()))
        deps = set()
        for node in visitor.found:
            if isinstance(node, ast.Import):
                targets = [(a.name, None) for a in node.names]
            else:
                target = imported_module(mod, path, node)
                targets = [(target, a.name) for a in node.names]
            for target, name in targets:
                if target != top and not target.startswith(top + "."):
                    continue
                if name and f"{target}.{name}" in mods:
                    found = f"{target}.{name}"
                elif target in mods:
                    found = target
                    private_name = name and name.startswith("_") and not name.startswith("__")
                    if private_name and not target.rsplit(".", 1)[-1].startswith("_"):
                        private.append(f"{mod} imports {name} from {target}")
                else:
                    continue
                deps.add(found)
                # entering a package from outside runs its __init__ first
                inside = set(_ancestors(mod)) | {mod}
                deps.update(a for a in _ancestors(found) if a not in inside and a in mods)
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


def layer_of(mod: str, layers=LAYERS) -> int | None:
    """The index of ``mod``'s layer: that of its top-level module or sub-package ("" is the
    root package itself); None when no layer lists it."""
    parts = mod.split(".")
    key = parts[1] if len(parts) > 1 else ""
    for k, (_, members) in enumerate(layers):
        if key in members:
            return k
    return None


def upward_imports(graph: dict[str, set[str]], layers=LAYERS) -> list[str]:
    """Every import of a module from a higher layer, as ``"importer (layer) -> imported
    (layer)"``."""
    out = []
    for mod, deps in sorted(graph.items()):
        here = layer_of(mod, layers)
        for dep in sorted(deps):
            there = layer_of(dep, layers)
            if here is not None and there is not None and there > here:
                out.append(f"{mod} ({layers[here][0]}) -> {dep} ({layers[there][0]})")
    return out


# -- stale dotted names ----------------------------------------------------------------------

DOTTED = re.compile(r"(?<![\w./-])(petal(?:\.[A-Za-z_][A-Za-z0-9_]*)+)")
#: Trailing parts that make a dotted ``petal`` name a file name, not a module path (petal.h, ...).
FILE_SUFFIXES = {"h", "c", "py", "md", "toml", "json", "so", "a", "o", "in", "txt", "ld",
                 "ipynb", "xml", "png", "npz", "parquet", "elf", "map", "log", "whl"}
#: Names the emitted code of generated/ holds and a test pins byte for byte: the generated
#: model descriptor's comment names the module of the fused stage by its old name.
PINNED = {"petal.stage": "the comment of every generated <prefix>_model.c"}


class Names:
    """What each module of a package folder defines, read from its source (nothing is
    imported): top-level names (and where an import binds them from) and class members."""

    def __init__(self, mods: dict[str, Path]):
        self.mods = mods
        self.bindings: dict[str, dict[str, tuple]] = {}
        self.members: dict[tuple[str, str], set[str]] = {}
        for mod, path in mods.items():
            self.bindings[mod] = self._read(mod, path)

    def _read(self, mod: str, path: Path) -> dict[str, tuple]:
        tree, found = ast.parse(path.read_text()), {}
        for node in tree.body:
            for child in ([node] if not isinstance(node, ast.If) else [*node.body,
                                                                       *node.orelse]):
                self._bind(mod, path, child, found)
        return found

    def _bind(self, mod: str, path: Path, node: ast.stmt, found: dict) -> None:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            found[node.name] = ("value",)
        elif isinstance(node, ast.ClassDef):
            found[node.name] = ("class",)
            names = set()
            for item in node.body:
                if isinstance(item, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                    names.add(item.name)
                elif isinstance(item, ast.Assign):
                    names.update(t.id for t in item.targets if isinstance(t, ast.Name))
                elif isinstance(item, ast.AnnAssign) and isinstance(item.target, ast.Name):
                    names.add(item.target.id)
            self.members[(mod, node.name)] = names
        elif isinstance(node, ast.Assign):
            for t in node.targets:
                for name in ast.walk(t):
                    if isinstance(name, ast.Name):
                        found[name.id] = ("value",)
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            found[node.target.id] = ("value",)
        elif isinstance(node, ast.Import):
            for a in node.names:
                found[a.asname or a.name.split(".")[0]] = ("module", a.name if a.asname
                                                           else a.name.split(".")[0])
        elif isinstance(node, ast.ImportFrom):
            target = imported_module(mod, path, node)
            for a in node.names:
                found[a.asname or a.name] = ("from", target, a.name)

    def resolves(self, dotted: str) -> bool:
        """Whether ``dotted`` names a module of the package, or something one defines."""
        parts = dotted.split(".")
        for cut in range(len(parts), 0, -1):
            head = ".".join(parts[:cut])
            if head in self.mods:
                return self._attributes(head, parts[cut:], 0)
        return False

    def _attributes(self, mod: str, attrs: list[str], depth: int) -> bool:
        if not attrs:
            return True
        if depth > 20:
            return False
        first, rest = attrs[0], attrs[1:]
        if f"{mod}.{first}" in self.mods:
            return self._attributes(f"{mod}.{first}", rest, depth + 1)
        binding = self.bindings[mod].get(first)
        if binding is None:
            return False
        if binding[0] == "module":
            return binding[1] in self.mods and self._attributes(binding[1], rest, depth + 1)
        if binding[0] == "from":
            target, name = binding[1], binding[2]
            if f"{target}.{name}" in self.mods:
                return self._attributes(f"{target}.{name}", rest, depth + 1)
            return target in self.mods and self._attributes(target, [name, *rest], depth + 1)
        if binding[0] == "class":
            return not rest or rest[0] in self.members[(mod, first)]
        return not rest   # a value's own attributes are not followed


def _python_text(path: Path) -> str:
    """The docstrings (every string statement) and the comments of a Python file."""
    source = path.read_text()
    out = [node.value.value for node in ast.walk(ast.parse(source))
           if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant)
           and isinstance(node.value.value, str)]
    out += [tok.string for tok in tokenize.generate_tokens(io.StringIO(source).readline)
            if tok.type == tokenize.COMMENT]
    return "\n".join(out)


def _notebook_text(path: Path) -> str:
    return "\n".join("".join(cell["source"]) for cell in json.loads(path.read_text())["cells"])


def named_texts(root: Path) -> dict[Path, str]:
    """Every text of the repository at ``root`` that names the package: Python docstrings and
    comments (package, tests, scripts), Markdown, the C runtime, the templates, notebooks."""
    out = {}
    for folder in ("design", "tests", "scripts"):
        for path in (root / folder).rglob("*.py"):
            out[path] = _python_text(path)
    for pattern in ("*.md", "docs/*.md", "runtime/**/*.[ch]", "design/**/templates/*.in"):
        for path in root.glob(pattern):
            out[path] = path.read_text()
    for path in root.glob("notebooks/*.ipynb"):
        out[path] = _notebook_text(path)
    return out


def stale_names(root: Path, package: Path, pinned: dict[str, str] | None = None
                ) -> list[str]:
    """``"file: name"`` for every dotted name of the package that does not resolve."""
    names, pinned = Names(modules(package)), PINNED if pinned is None else pinned
    out = []
    for path, text in named_texts(root).items():
        for dotted in sorted(set(DOTTED.findall(text))):
            if dotted.rsplit(".", 1)[-1] in FILE_SUFFIXES or dotted in pinned:
                continue
            if not names.resolves(dotted):
                out.append(f"{path.relative_to(root)}: {dotted}")
    return sorted(out)


# -- the rules on Petal ----------------------------------------------------------------------

MODULES = modules()


def test_every_module_has_a_layer():
    assert [m for m in MODULES if layer_of(m) is None] == []


def test_no_import_goes_upward():
    assert upward_imports(import_graph(MODULES)[0]) == []


def test_no_import_cycle():
    assert cycles(import_graph(MODULES)[0]) == []


def test_no_private_import_across_modules():
    assert import_graph(MODULES)[1] == []


@pytest.mark.parametrize("mod", sorted(MODULES))
def test_module_size(mod):
    lines = len(MODULES[mod].read_text().splitlines())
    assert lines <= MAX_LINES, f"{mod}: {lines} lines"


def test_the_package_root_holds_at_most_twelve_modules():
    root = sorted(p.name for p in PACKAGE.glob("*.py"))
    assert len(root) <= MAX_ROOT_MODULES, root


def test_no_submodule_shadowed_by_the_package_namespace():
    """``petal.<name>`` is the submodule ``<name>`` wherever one exists (``mock.patch`` of a
    name in it then patches what it says)."""
    import types

    import petal

    for name, value in vars(petal).items():
        if f"petal.{name}" in MODULES:
            assert isinstance(value, types.ModuleType) and value.__name__ == f"petal.{name}", name


def test_every_dotted_name_resolves():
    assert stale_names(ROOT, PACKAGE) == []


REPO_PATH = re.compile(
    r"(?<![\w/.-])((?:tests|scripts|design/petal|runtime|docs|notebooks|petal)/[\w./-]*\w)")
"""A path into the repository that Markdown names (``petal/...`` is the wheel's view of
``design/petal/...``; ``petal/runtime`` is ``runtime/``, which the wheel ships there)."""


def stale_paths(root: Path) -> list[str]:
    """``"file: path"`` for every repository path a Markdown file names that does not exist."""
    out = []
    for doc in [*root.glob("*.md"), *root.glob("docs/*.md")]:
        for named in sorted(set(REPO_PATH.findall(doc.read_text()))):
            path = named
            if path.startswith("petal/runtime"):
                path = path[len("petal/"):]
            elif path.startswith("petal/"):
                path = "design/" + path
            if not (root / path).exists() and not any(root.glob(path)):
                out.append(f"{doc.relative_to(root)}: {named}")
    return out


def test_every_path_the_docs_name_exists():
    assert stale_paths(ROOT) == []


def test_a_seeded_stale_path_is_found(tmp_path):
    (tmp_path / "tests" / "law").mkdir(parents=True)
    (tmp_path / "tests" / "law" / "test_analysis.py").write_text("")
    (tmp_path / "README.md").write_text(
        "see tests/law/test_analysis.py and tests/test_analysis.py, petal/law/derive.py\n")
    assert stale_paths(tmp_path) == ["README.md: petal/law/derive.py",
                                     "README.md: tests/test_analysis.py"]


def test_the_pinned_names_are_in_generated():
    """A name kept stale on purpose is one that generated/ (byte-identical) still holds."""
    generated = "\n".join(p.read_text() for p in (ROOT / "generated").rglob("*_model.c"))
    for name in PINNED:
        assert name in generated, name


def test_the_names_resolve_to_what_they_say():
    names = Names(MODULES)
    for good in ("petal.design.Design.level_gains", "petal.verify", "petal.__version__",
                 "petal.codegen.generate", "petal.verification.reaching.ReachingLaw.bound",
                 "petal.model.robot.RobotParams.traction_scales"):
        assert names.resolves(good), good
    for bad in ("petal.design.Design.no_such_method", "petal.host", "petal.model.nothing"):
        assert not names.resolves(bad), bad


# -- the checks catch what they forbid --------------------------------------------------------

def _package(tmp_path: Path, files: dict[str, str]) -> Path:
    pkg = tmp_path / "design" / "petal"
    for name, text in files.items():
        path = pkg / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return pkg


def test_the_checks_catch_what_they_forbid(tmp_path):
    """Seeded faults: a cycle through an in-function import and a private import are found;
    one under TYPE_CHECKING is not an edge."""
    pkg = _package(tmp_path, {
        "__init__.py": "", "a.py": "from .b import _helper\n",
        "b.py": "def _helper():\n    from . import a\n",
        "c.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .a import x\n"})
    graph, private = import_graph(modules(pkg))
    assert cycles(graph) == [["petal.a", "petal.b"]]
    assert private == ["petal.a imports _helper from petal.b"]
    assert graph["petal.c"] == set()


SMALL_LAYERS = (("low", ("low",)), ("high", ("high",)), ("top", ("",)))


def test_a_seeded_upward_import_is_found(tmp_path):
    pkg = _package(tmp_path, {
        "__init__.py": "", "low/__init__.py": "", "high/__init__.py": "",
        "high/user.py": "from ..low.base import thing\n",
        "low/base.py": "thing = 1\n\ndef lazy():\n    from ..high import user\n"})
    graph, _ = import_graph(modules(pkg))
    assert upward_imports(graph, SMALL_LAYERS) == [
        "petal.low.base (low) -> petal.high (high)",
        "petal.low.base (low) -> petal.high.user (high)"]


def test_a_seeded_cycle_through_a_package_init_is_found(tmp_path):
    """a.x imports b.y, whose package b runs b/__init__, which imports b.z, which imports
    a.x: no two modules import each other, the cycle goes through b/__init__ (the one
    the design ↔ safety cycle hid behind)."""
    pkg = _package(tmp_path, {
        "__init__.py": "", "a/__init__.py": "", "a/x.py": "from ..b.y import value\n",
        "b/__init__.py": "from .z import other\n", "b/y.py": "value = 1\n",
        "b/z.py": "from ..a.x import value as other\n"})
    graph, _ = import_graph(modules(pkg))
    assert cycles(graph) == [["petal.a.x", "petal.b", "petal.b.z"]]
    graph["petal.a.x"].discard("petal.b")   # without the parent edge the test saw none
    assert cycles(graph) == []


def test_a_seeded_stale_name_is_found(tmp_path):
    pkg = _package(tmp_path, {
        "__init__.py": "", "model/__init__.py": "",
        "model/robot.py": '"""The robot; the plant is :mod:`petal.model.plant` (moved)."""\n\n'
                          "class Robot:\n    mass = 1.0\n",
        "model/plant.py": "# see petal.model.robot.Robot.mass and petal.model.robot.Robot.size\n"})
    (tmp_path / "README.md").write_text("`petal.model.robot` and `petal.robot.Robot`, petal.h\n")
    assert stale_names(tmp_path, pkg, pinned={}) == [
        "README.md: petal.robot.Robot",
        "design/petal/model/plant.py: petal.model.robot.Robot.size"]
    (pkg / "model" / "plant.py").unlink()
    assert "design/petal/model/robot.py: petal.model.plant" in stale_names(tmp_path, pkg, {})

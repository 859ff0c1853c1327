"""Packaging: the wheel's package list and package data cover the tree, and the runtime is
found. The wheel itself is built, installed and run by `.ci/wheel-check` (too slow here)."""

import tomllib
from pathlib import Path

from petal.native.runtime_files import CHECKOUT_RUNTIME, RUNTIME_SOURCES, runtime_dir

ROOT = Path(__file__).resolve().parents[1]
CONFIG = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]


def test_every_package_is_listed():
    found = {".".join(p.parent.relative_to(ROOT / "design").parts)
             for p in (ROOT / "design" / "petal").rglob("__init__.py")}
    listed = set(CONFIG["packages"])
    assert found | {"petal.runtime"} == listed


def test_package_data_covers_every_runtime_and_template_file():
    """A file the globs miss would be absent from the wheel: every source of runtime/ (and of
    the C templates, the presets) matches a package-data pattern."""
    for package, folder in (("petal.runtime", ROOT / "runtime"),
                            ("petal", ROOT / "design" / "petal" / "presets"),
                            ("petal.codegen", ROOT / "design" / "petal" / "codegen" / "templates")):
        base = ROOT / CONFIG["package-dir"].get(package, "design/" + package.replace(".", "/"))
        files = {p for p in folder.rglob("*") if p.is_file() and "__pycache__" not in p.parts}
        shipped = {p for pattern in CONFIG["package-data"][package] for p in base.glob(pattern)}
        assert files and not files - shipped, sorted(files - shipped)


def test_runtime_is_found_in_the_checkout():
    assert runtime_dir() == CHECKOUT_RUNTIME
    for name in RUNTIME_SOURCES:
        assert (runtime_dir() / name).is_file()


def test_every_package_data_pattern_ships_something():
    """A pattern that matches nothing names files that are gone (the deleted sweeps/*.c)."""
    for package, patterns in CONFIG["package-data"].items():
        base = ROOT / CONFIG["package-dir"].get(package, "design/" + package.replace(".", "/"))
        for pattern in patterns:
            assert list(base.glob(pattern)), f"{package}: {pattern!r} matches no file"

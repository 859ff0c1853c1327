"""docs/equations.md maps every paper equation and erratum to code: each name it gives exists."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

TABLE = Path(__file__).resolve().parents[1] / "docs" / "equations.md"
NAMES = sorted(set(re.findall(r"`(petal(?:\.\w+)+)`", TABLE.read_text())))


def resolve(dotted: str) -> object:
    """The object a dotted name denotes: the longest importable module, then attributes."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for attr in parts[cut:]:
            obj = getattr(obj, attr)
        return obj
    raise ModuleNotFoundError(dotted)


def test_the_table_names_functions():
    assert len(NAMES) >= 25


@pytest.mark.parametrize("dotted", NAMES)
def test_every_named_function_exists(dotted):
    assert resolve(dotted) is not None


def test_every_paper_equation_has_a_row():
    text = TABLE.read_text()
    numbers = set()
    for cell in re.findall(r"^\| ([^|]*\(\d+\)[^|]*) \|", text, flags=re.M):
        for a, b in re.findall(r"\((\d+)\)(?:–\((\d+)\))?", cell):
            numbers.update(range(int(a), int(b or a) + 1))
    assert numbers >= set(range(1, 37))


def test_a_missing_name_fails():
    with pytest.raises(AttributeError):
        resolve("petal.law.derive.no_such_function")


SOURCES = [p.read_text() for folder in ("design/petal", "tests")
           for p in (TABLE.parents[1] / folder).rglob("*.py")]


@pytest.mark.parametrize("dotted", NAMES)
def test_every_named_function_is_used(dotted):
    """A name the table gives is called by the package or checked by a test, not dead code
    left beside the function that really implements the equation."""
    name = dotted.rsplit(".", 1)[1]
    uses = sum(len(re.findall(rf"\b{name}\b", text)) for text in SOURCES)
    definitions = sum(len(re.findall(rf"^\s*(?:def|class) {name}\b|^{name}\s*[:=]", text,
                                     flags=re.M)) for text in SOURCES)
    assert uses > definitions, f"{dotted} is defined but nothing calls it"

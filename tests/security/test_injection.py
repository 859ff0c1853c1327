"""Finding 1: no string from a design file can add a token to generated C, and the C prefix is
a valid, non-reserved identifier outside the runtime's namespace."""

from __future__ import annotations

import re
import subprocess

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import petal
from petal._escape import build_name_problem, c_comment, check_c_prefix, default_c_prefix
from petal.codegen import CodegenOptions, generate
from petal.codegen.host import build
from petal.errors import DesignError

BASE = petal.new_design("base", [2, 2], [[0, 0], [1, 0], [5, 0], [6, 0]], ("0.5*t", "0"),
                        gains={"epsilon": [0.2, 0.2]})
_COMMENT = re.compile(r"/\*.*?\*/", re.S)


def tokens(c_text: str) -> list[str]:
    """The C text with comments removed, split into whitespace-separated words."""
    return _COMMENT.sub(" ", c_text).split()


def renamed(name: str, description: str = "") -> petal.Design:
    source = dict(BASE.source, name=name, description=description)
    return petal.design.from_dict(source)


def code_tokens(design: petal.Design, prefix: str) -> dict[str, list[str]]:
    code = generate(design, CodegenOptions(prefix=prefix))
    return {name.replace(prefix, "P"): tokens(text) for name, text in code.files.items()}


REFERENCE = code_tokens(BASE, "p")
_printable = st.text(st.characters(blacklist_categories=("Cc", "Cs")), max_size=60)
_hostile = st.lists(st.sampled_from(["*/", "/*", "\\", "??/", "\n", "#include", "'", '"',
                                     "__attribute__((constructor))", "é", "\u202e"]),
                    max_size=6).map("".join)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(name=st.one_of(_printable, _hostile, st.text(max_size=40)),
       description=st.one_of(_printable, _hostile))
def test_no_design_text_adds_a_token(name, description):
    """Any name and description either is refused with a DesignError or yields C whose tokens
    outside comments equal those of a plain design (same prefix)."""
    try:
        design = renamed(name, description)
    except DesignError:
        return
    assert code_tokens(design, "p") == REFERENCE


@given(st.text(max_size=80))
def test_c_comment_is_inert(text):
    out = c_comment(text)
    assert "*/" not in out and "/*" not in out and "\\" not in out and "??" not in out
    assert all(" " <= ch <= "~" for ch in out)


def test_constructor_in_the_name_does_not_run(tmp_path):
    """The round-1 attack: a name closing the banner comment and adding a constructor."""
    marker = tmp_path / "pwned"
    name = (f"x */ __attribute__((constructor)) static void pwn(void) "
            f"{{ system(\"touch {marker}\"); }} /*")
    design = renamed(name)
    code = generate(design)
    text = " ".join(tokens(code.files[f"{code.prefix}.c"]))
    assert "__attribute__((" not in text and "system(" not in text
    lib = build(design)   # compiles and dlopens the library
    assert np.all(np.isfinite(lib.control(0.0, np.zeros(8) + np.arange(8), np.zeros(8),
                                          np.zeros(4), np.zeros(4))))
    assert not marker.exists()


@pytest.mark.parametrize("name", ["petal", "petal_x", "PETAL", "int", "main", "_x", "__x",
                                  "1abc", "a-b", "a b", "é", "a" * 64, ""])
def test_bad_explicit_prefixes_are_refused(name):
    with pytest.raises(DesignError, match="--prefix"):
        check_c_prefix(name, "--prefix")


@given(st.text(max_size=100))
def test_default_prefix_is_always_valid(name):
    prefix = default_c_prefix(name)
    if build_name_problem(prefix) is None:   # else the loader refuses the name (test_io.py)
        assert check_c_prefix(prefix, "x") == prefix


def test_design_named_petal_builds(cli, tmp_path):
    """A design named ``petal`` used to collide with the runtime's petal.h and petal_model."""
    path = tmp_path / "petal.toml"
    path.write_text(BASE.to_toml().replace('name = "base"', 'name = "petal"'))
    code, out, err = cli("build", str(path), "-o", str(tmp_path / "lib"))
    assert code == 0, err
    assert (tmp_path / "lib" / "libd_petal.so").exists()


def test_prefix_option_is_validated(cli, tmp_path):
    code, _, err = cli("generate", "sarkar-kar-3x3", "-o", str(tmp_path / "g"),
                       "--prefix", "petal_model")
    assert code == 2 and "--prefix" in err and not (tmp_path / "g").exists()


def test_generated_c_compiles_with_a_hostile_name(tmp_path):
    design = renamed("a */ b /* c \\ d ??/ e")
    code = generate(design)
    code.write(tmp_path)
    proc = subprocess.run(["cc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic",
                           "-Wcomment", "-Wtrigraphs", "-c", str(tmp_path / f"{code.prefix}.c"),
                           "-o", str(tmp_path / "x.o")], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr

"""petal._io: atomic writes, strict JSON, escaping per sink, C prefixes, owned output folders."""

from __future__ import annotations

import dataclasses
import errno
import html
import json
import os
import re
import shutil
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from petal import _io
from petal._escape import (
    build_name_problem,
    c_comment,
    check_c_prefix,
    check_design_name,
    default_c_prefix,
    html_text,
    safe_file_stem,
    xml_attr,
    xml_text,
)
from petal._io import (
    MARKER,
    atomic_path,
    atomic_write_bytes,
    atomic_write_text,
    dumps_json,
    jsonable,
    prepare_output_folder,
    publish_files,
    read_output_marker,
)
from petal.errors import DesignError

# any code point (lone surrogates included), mixed with the pieces that matter to a sink
PIECES = ["*/", "/*", "??", "??/", "\\", "\n", "\r\n", "\t", "\x00", "\x7f", "\ufffe", "\ud800",
          "é", "<", ">", "&", '"', "'", "_", "-", ".", "..", " ", "petal", "PETAL_", "int", "nul",
          "3"]
ANY_TEXT = st.lists(st.sampled_from(PIECES) | st.characters(exclude_categories=()),
                    max_size=40).map("".join)
HTML_BAD = re.compile(r"[\x00-\x08\x0b\x0e-\x1f\x7f-\x9f\ud800-\udfff\ufffe\uffff]")
XML_OK = re.compile(r"[\t\n\r\x20-\uD7FF\uE000-\uFFFD\U00010000-\U0010FFFF]*")


@pytest.fixture
def umask_022():
    old = os.umask(0o022)
    yield
    os.umask(old)


# Atomic writes

def test_atomic_write_creates_parents_normal_mode_and_leaves_no_temp(tmp_path, umask_022):
    target = tmp_path / "a" / "b" / "out.json"
    assert atomic_write_text(target, "é\n") == target
    assert target.read_bytes() == "é\n".encode()
    assert target.stat().st_mode & 0o777 == 0o644
    assert os.listdir(target.parent) == ["out.json"]
    atomic_write_bytes(target, b"second")
    assert target.read_bytes() == b"second"
    assert os.listdir(target.parent) == ["out.json"]


def test_atomic_write_replaces_a_symlink_instead_of_following_it(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    link = tmp_path / "shared" / "report.json"
    link.parent.mkdir()
    link.symlink_to(victim)
    # the old fixed temp name, planted as a link, must be neither followed nor removed
    (tmp_path / "shared" / "report.json.partial").symlink_to(victim)
    atomic_write_text(link, "{}")
    assert victim.read_text() == "precious"
    assert not link.is_symlink() and link.read_text() == "{}"
    assert (tmp_path / "shared" / "report.json.partial").is_symlink()


@pytest.mark.parametrize("exc", [OSError(errno.ENOSPC, "No space left on device"),
                                 KeyboardInterrupt()])
def test_atomic_write_error_keeps_old_file_and_removes_temp(tmp_path, monkeypatch, exc):
    target = tmp_path / "out.txt"
    target.write_text("old")

    def fail(fd):
        raise exc

    monkeypatch.setattr(os, "fsync", fail)
    with pytest.raises(type(exc)):
        atomic_write_text(target, "new")
    assert target.read_text() == "old"
    assert os.listdir(tmp_path) == ["out.txt"]


def test_atomic_write_onto_a_folder_is_refused(tmp_path):
    with pytest.raises(IsADirectoryError, match="is a folder"):
        atomic_write_text(tmp_path, "x")
    assert os.listdir(tmp_path) == []


def test_atomic_path_numpy_and_matplotlib(tmp_path, umask_022):
    from matplotlib.figure import Figure

    npz = tmp_path / "run.npz"
    with atomic_path(npz) as tmp:
        assert tmp.parent == tmp_path and tmp.suffix == ".npz" and tmp != npz
        np.savez(tmp, x=np.arange(3))
    assert np.load(npz)["x"].tolist() == [0, 1, 2]
    png = tmp_path / "plot.png"
    with atomic_path(png) as tmp:
        Figure(figsize=(1, 1)).savefig(tmp)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.stat().st_mode & 0o777 == 0o644
    assert sorted(os.listdir(tmp_path)) == ["plot.png", "run.npz"]


def test_atomic_path_failure_keeps_old_file_and_removes_temp(tmp_path):
    target = tmp_path / "run.npz"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_bytes(b"half")
        raise RuntimeError("writer failed")
    assert target.read_bytes() == b"old"
    assert os.listdir(tmp_path) == ["run.npz"]


def test_atomic_path_refuses_a_temp_swapped_for_a_link(tmp_path):
    victim = tmp_path / "victim"
    victim.write_text("precious")
    target = tmp_path / "out.png"
    with pytest.raises(OSError, match="replaced"), atomic_path(target) as tmp:
        tmp.unlink()
        tmp.symlink_to(victim)
    assert not target.exists() and victim.read_text() == "precious"
    assert tmp.is_symlink()  # not ours: left alone


# JSON

@dataclasses.dataclass(frozen=True)
class Inner:
    x: float
    where: Path


@dataclasses.dataclass(frozen=True)
class Outer:
    inner: Inner
    items: tuple
    table: dict


def test_jsonable_is_recursive_and_strict():
    obj = Outer(Inner(float("nan"), Path("/a/b")),
                (np.float32(1.5), np.int64(3), np.bool_(True), np.array([1.0, np.inf])),
                {"k": [Inner(-np.inf, Path("c"))], 2: np.array([[1, 2]])})
    expected = {"inner": {"x": None, "where": "/a/b"},
                "items": [1.5, 3, True, [1.0, None]],
                "table": {"k": [{"x": None, "where": "c"}], 2: [[1, 2]]}}
    assert jsonable(obj) == expected
    assert type(jsonable(np.float64(2.0))) is float
    text = dumps_json(obj)
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text)["table"]["2"] == [[1, 2]]
    assert dumps_json({"name": "é"}) == '{\n  "name": "é"\n}'
    with pytest.raises(TypeError):
        jsonable(object())


# C comments

ADVERSARIAL = ["*/ int evil(void){return 1;} /*", "a\n#include <stdlib.h>", "??/\n", "\x00",
               "é*/", "/", "*", "a\\", "??=??(??)", "/*/*", "\t\r\f\v\x7f", "\ud800\U0001F600",
               "*/*/", "?" * 5]


@settings(max_examples=300, deadline=None)
@given(ANY_TEXT)
def test_c_comment_property(s):
    out = c_comment(s)
    assert all(" " <= ch <= "~" for ch in out)
    assert "*/" not in out and "/*" not in out and "??" not in out and "\\" not in out


def test_c_comment_keeps_plain_text():
    assert c_comment("design 'sarkar-kar-3x3' (3 x 3) a*b/c") == \
        "design 'sarkar-kar-3x3' (3 x 3) a*b/c"
    assert c_comment("é") == "<U+00E9>" and c_comment("*/") == "*<U+002F>"


def _gcc(source: str, *flags: str) -> subprocess.CompletedProcess:
    return subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic",
                           *flags, "-x", "c", "-"], input=source.encode(),
                          capture_output=True, timeout=60)


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")
def test_c_comment_compiles_cleanly_and_adds_no_token():
    probe = "int petal_probe(void);\n"
    baseline = _gcc(probe, "-E", "-P").stdout.split()
    for s in ADVERSARIAL:
        for source in ("/* " + c_comment(s) + " */\n" + probe,
                       "/*" + c_comment(s) + "*/\n" + probe):
            checked = _gcc(source, "-fsyntax-only")
            assert checked.returncode == 0 and not checked.stderr, (s, checked.stderr)
            assert _gcc(source, "-E", "-P").stdout.split() == baseline, s


# XML and HTML

@settings(max_examples=300, deadline=None)
@given(ANY_TEXT)
def test_xml_round_trip_property(s):
    element = ET.fromstring(f"<a b={xml_attr(s)}>{xml_text(s)}</a>")
    if XML_OK.fullmatch(s):
        assert element.get("b") == s
        assert (element.text or "") == s


def test_xml_illegal_characters_are_visible():
    assert xml_text("a\x07b\ufffe") == "a&lt;U+0007&gt;b&lt;U+FFFE&gt;"
    assert xml_attr("\"'<&>") == '"&quot;&apos;&lt;&amp;&gt;"'
    attr = xml_attr("x\ud800")
    assert ET.fromstring(f"<a b={attr}/>").get("b") == "x<U+D800>"


@settings(max_examples=300, deadline=None)
@given(ANY_TEXT)
def test_html_text_property(s):
    out = html_text(s)
    assert not any(ch in out for ch in "<>\"'")
    assert not re.search(r"&(?![a-z]+;|#x?[0-9a-f]+;)", out)
    assert not HTML_BAD.search(out)
    if not HTML_BAD.search(s):
        assert html.unescape(out) == s


# C prefixes and file stems

@pytest.mark.parametrize("prefix", ["a", "sarkar_kar_3x3", "Flower_", "a" * 63, "Int", "mainx",
                                    "petalx", "xpetal_"])
def test_check_c_prefix_accepts(prefix):
    assert check_c_prefix(prefix, "codegen.prefix") == prefix


@pytest.mark.parametrize("prefix", ["", "1abc", "_x", "_X", "__x", "a-b", "a" * 64, "é", "a\n",
                                    "int", "_Bool", "main", "sin", "NULL", "errno", "petal",
                                    "PETAL", "petal_x", "PETAL_X", "Petal_runtime", None])
def test_check_c_prefix_refuses_with_one_line(prefix):
    with pytest.raises(DesignError) as info:
        check_c_prefix(prefix, "codegen.prefix")
    message = str(info.value)
    assert message.startswith("codegen.prefix: ") and repr(prefix) in message
    assert "\n" not in message


@settings(max_examples=300, deadline=None)
@given(ANY_TEXT)
def test_default_c_prefix_is_always_accepted(s):
    prefix = default_c_prefix(s)
    if build_name_problem(prefix) is not None:   # such a design name the loader refuses
        with pytest.raises(DesignError, match=r"^name: .*rename the design$"):
            check_design_name(s)
        return
    assert check_c_prefix(prefix, "name") == prefix
    assert check_design_name(s) == s


@pytest.mark.parametrize(("name", "prefix"), [
    ("sarkar-kar-3x3", "sarkar_kar_3x3"), ("3x3", "d_3x3"), ("_x", "d__x"), ("", "design"),
    ("int", "int_design"), ("petal", "d_petal"), ("petal-flower", "d_petal_flower"),
    ("a" * 70, "a" * 63)])
def test_default_c_prefix_examples(name, prefix):
    assert default_c_prefix(name) == prefix


@settings(max_examples=300, deadline=None)
@given(ANY_TEXT)
def test_safe_file_stem_property(s):
    stem = safe_file_stem(s)
    assert re.fullmatch(r"[A-Za-z0-9_][A-Za-z0-9._-]{0,79}", stem)
    assert stem not in (".", "..") and not stem.endswith(".")


@pytest.mark.parametrize(("name", "stem"), [
    ("sarkar-kar-3x3", "sarkar-kar-3x3"), ("../../etc/passwd", "_.._etc_passwd"),
    ("...", "design"), ("-rf", "rf"), ("fleur é", "fleur_"), ("nul", "_nul")])
def test_safe_file_stem_examples(name, stem):
    assert safe_file_stem(name) == stem


# Output folders

def test_new_and_empty_folders_are_accepted(tmp_path):
    assert prepare_output_folder(tmp_path / "new" / "fw", "firmware") == tmp_path / "new" / "fw"
    assert (tmp_path / "new" / "fw").is_dir()
    assert prepare_output_folder(tmp_path / "new" / "fw", "firmware").is_dir()


def test_user_folder_is_refused_without_force_and_kept_with_it(tmp_path):
    (tmp_path / "keep.txt").write_text("mine")
    with pytest.raises(DesignError, match=r"^-o fw: folder is not empty and is not a previous "
                       r"Petal firmware output \(use --force to write into it anyway\)$"):
        prepare_output_folder(tmp_path, "firmware", label="-o fw")
    prepare_output_folder(tmp_path, "firmware", force=True)
    publish_files(tmp_path, "firmware", {"firmware.elf": b"\x7fELF"}, "0.1.0")
    assert (tmp_path / "keep.txt").read_text() == "mine"
    assert read_output_marker(tmp_path)["files"] == ["firmware.elf"]


def test_current_folder_with_user_files_is_refused(tmp_path, monkeypatch):
    (tmp_path / "design.toml").write_text("name = 'x'")
    (tmp_path / "src").mkdir()
    monkeypatch.chdir(tmp_path)
    with pytest.raises(DesignError, match="^-o .: folder is not empty"):
        prepare_output_folder(Path("."), "firmware", label="-o .")
    assert sorted(os.listdir(tmp_path)) == ["design.toml", "src"]


def test_republish_replaces_ours_removes_stale_ours_keeps_user_files(tmp_path):
    out = prepare_output_folder(tmp_path / "fw", "firmware")
    src = tmp_path / "built.elf"
    src.write_bytes(b"elf v1")
    publish_files(out, "firmware", {"firmware.elf": src, "firmware.map": "map v1",
                                    "old.txt": b"stale", "edited.txt": b"v1"}, "0.1.0")
    assert (out / "firmware.elf").read_bytes() == b"elf v1"
    (out / "notes.txt").write_text("user notes")        # added by the user since
    (out / "edited.txt").write_text("user edit")         # Petal's file, changed by the user
    assert prepare_output_folder(out, "firmware") == out
    publish_files(out, "firmware", {"firmware.elf": b"elf v2"}, "0.2.0")
    assert (out / "firmware.elf").read_bytes() == b"elf v2"
    assert not (out / "firmware.map").exists() and not (out / "old.txt").exists()
    assert (out / "notes.txt").read_text() == "user notes"
    assert (out / "edited.txt").read_text() == "user edit"
    marker = json.loads((out / MARKER).read_text())
    assert marker["kind"] == "firmware" and marker["files"] == ["firmware.elf"]
    assert marker["petal"] == "0.2.0"
    assert sorted(os.listdir(out)) == sorted([MARKER, "firmware.elf", "notes.txt", "edited.txt"])


def test_other_kind_and_forged_markers_are_not_trusted(tmp_path):
    out = tmp_path / "out"
    publish_files(prepare_output_folder(out, "codegen"), "codegen", {"a.c": "int a;"}, "0")
    with pytest.raises(DesignError, match="previous Petal codegen output, not firmware"):
        prepare_output_folder(out, "firmware")
    out = tmp_path / "planted"          # a marker that arrived with a clone or an archive
    out.mkdir()
    (out / MARKER).write_text(json.dumps({"kind": "firmware", "files": [], "petal": "0"}))
    with pytest.raises(DesignError, match="not a previous Petal firmware output of yours"):
        prepare_output_folder(out, "firmware")
    outside = tmp_path / "outside.txt"
    outside.write_text("precious")
    forged = {"kind": "firmware", "files": ["../outside.txt"], "sha256": {}, "petal": "0"}
    (out / MARKER).write_text(json.dumps(forged))
    assert read_output_marker(out) is None
    with pytest.raises(DesignError):
        prepare_output_folder(out, "firmware")
    with pytest.raises(DesignError, match="plain file name"):
        publish_files(out, "firmware", {"../x": b""}, "0")
    with pytest.raises(DesignError, match=r"/\.petal-output\.json: exists and was not written "
                                          r"by Petal \(it is not in this user's record"):
        publish_files(out, "firmware", {"a": b""}, "0")
    assert outside.read_text() == "precious" and not (out / "a").exists()


def test_file_in_place_of_folder_is_refused(tmp_path):
    (tmp_path / "fw").write_text("x")
    with pytest.raises(DesignError, match="not a folder"):
        prepare_output_folder(tmp_path / "fw", "firmware")


def test_umask_is_read_without_changing_it(umask_022):
    assert _io._umask() == 0o022
    assert os.umask(0o022) == 0o022

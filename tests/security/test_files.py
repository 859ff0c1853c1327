"""Findings 2-4: Petal never deletes or overwrites what it did not write, writes through
exclusive temp files (no planted link is followed), and loads only checked cache entries."""

from __future__ import annotations

import os

import pytest

from petal._io import MARKER

from .conftest import one_error_line


def _user_files(folder):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "notes.txt").write_text("mine")
    (folder / "sarkar_kar_3x3.c").write_text("my own C file")
    return {p.name: p.read_text() for p in folder.iterdir()}


@pytest.mark.parametrize("command", [["generate", "sarkar-kar-3x3"], ["build", "sarkar-kar-3x3"]])
def test_a_user_folder_is_refused_and_untouched(cli, tmp_path, command):
    before = _user_files(tmp_path / "project")
    code, _, err = cli(*command, "-o", str(tmp_path / "project"))
    assert code == 2 and "--force" in one_error_line(err)
    assert {p.name: p.read_text() for p in (tmp_path / "project").iterdir()} == before


def test_output_dot_is_refused(cli, tmp_path, monkeypatch):
    """`-o .` in a project folder wiped the project in round 1."""
    before = _user_files(tmp_path)
    monkeypatch.chdir(tmp_path)
    code, _, err = cli("build", "sarkar-kar-3x3", "-o", ".")
    assert code == 2
    assert {p.name: p.read_text() for p in tmp_path.iterdir()} == before


def test_force_writes_only_petals_files(cli, tmp_path):
    (tmp_path / "g").mkdir()
    (tmp_path / "g" / "notes.txt").write_text("mine")
    code, _, _ = cli("generate", "sarkar-kar-3x3", "-o", str(tmp_path / "g"), "--force")
    assert code == 0 and (tmp_path / "g" / "notes.txt").read_text() == "mine"
    assert (tmp_path / "g" / MARKER).exists()
    # a second run into its own output needs no --force, and keeps the user's file
    assert cli("generate", "sarkar-kar-3x3", "-o", str(tmp_path / "g"))[0] == 0
    assert (tmp_path / "g" / "notes.txt").read_text() == "mine"


def test_a_previous_output_of_another_kind_is_refused(cli, tmp_path):
    assert cli("generate", "sarkar-kar-3x3", "-o", str(tmp_path / "o"))[0] == 0
    code, _, err = cli("build", "sarkar-kar-3x3", "-o", str(tmp_path / "o"))
    assert code == 2 and "generated-c" in err


def test_a_failed_build_leaves_nothing(cli, tmp_path, monkeypatch):
    import sys

    build_module = sys.modules["petal.native.compiler"]
    monkeypatch.setattr(build_module, "HOST_FLAGS", [*build_module.HOST_FLAGS, "-fno-such-flag"])
    code, _, err = cli("build", "sarkar-kar-3x3", "-o", str(tmp_path / "b"))
    assert code == 2 and "C build failed" in one_error_line(err)
    assert not (tmp_path / "b").exists()


@pytest.mark.embedded
def test_firmware_output_never_deletes_a_user_folder(cli, tmp_path):
    before = _user_files(tmp_path / "fw")
    code, _, err = cli("build", "sarkar-kar-3x3", "--target", "cortex-m4", "-o",
                       str(tmp_path / "fw"))
    assert code == 2 and "--force" in err
    assert {p.name: p.read_text() for p in (tmp_path / "fw").iterdir()} == before
    code, _, _ = cli("build", "sarkar-kar-3x3", "--target", "cortex-m4", "-o",
                     str(tmp_path / "fw"), "--force")
    assert code == 0 and (tmp_path / "fw" / "libsarkar_kar_3x3.a").exists()
    assert (tmp_path / "fw" / "notes.txt").read_text() == "mine"


def test_planted_links_are_not_followed(cli, tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    out = tmp_path / "shared"
    out.mkdir()
    for name in ("r.json.partial", "r.json.tmp"):
        os.symlink(victim, out / name)
    os.symlink(victim, out / "link.json")
    code, _, _ = cli("simulate", "sarkar-kar-3x3", "--t-final", "0.01", "--quiet",
                     "--json", str(out / "r.json"))
    assert code == 0
    code, _, _ = cli("simulate", "sarkar-kar-3x3", "--t-final", "0.01", "--quiet",
                     "--json", str(out / "link.json"))
    assert code == 0
    assert victim.read_text() == "precious"
    assert not (out / "link.json").is_symlink()          # the link was replaced, not followed
    leftovers = [p.name for p in out.iterdir() if p.name not in
                 ("r.json", "link.json", "r.json.partial", "r.json.tmp")]
    assert leftovers == []


def test_json_into_a_folder_leaves_no_partial(cli, tmp_path):
    code, _, err = cli("simulate", "sarkar-kar-3x3", "--t-final", "0.01", "--quiet",
                       "--json", str(tmp_path))
    assert code == 2 and err.count("\n") == 1
    assert list(tmp_path.iterdir()) == []


def test_shared_cache_is_refused(cli, tmp_path, monkeypatch):
    shared = tmp_path / "shared-cache"
    shared.mkdir(mode=0o777)
    os.chmod(shared, 0o777)
    monkeypatch.setenv("PETAL_CACHE", str(shared))
    code, _, err = cli("simulate", "sarkar-kar-3x3", "--backend", "c", "--t-final", "0.01",
                       "--quiet")
    assert code == 2 and "writable" in one_error_line(err)


def test_poisoned_cache_entry_is_not_loaded(cli, tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    monkeypatch.setenv("PETAL_CACHE", str(cache))
    args = ("simulate", "sarkar-kar-3x3", "--backend", "c", "--t-final", "0.01", "--quiet")
    assert cli(*args)[0] == 0
    assert oct(cache.stat().st_mode & 0o777) == "0o700"
    # the library's entry by content and its entry by design key (petal.codegen.build_key),
    # both replaced as another writer would (a new file; a loaded mapping stays valid)
    libs = sorted(cache.glob("*/*.so"))
    assert len(libs) == 2
    for lib in libs:
        poisoned = lib.with_name("poisoned")
        poisoned.write_bytes(b"\x7fELF not the library that was built")
        os.replace(poisoned, lib)
    # the design key's entry is detected and moved aside, so is the content entry behind it,
    # and the library is rebuilt under both keys
    assert cli(*args)[0] == 0
    for lib in libs:
        assert lib.read_bytes()[:4] == b"\x7fELF" and lib.stat().st_size > 10_000

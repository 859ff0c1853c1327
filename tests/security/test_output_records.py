"""Issue 25 A: a forged `.petal-output.json` deletes and overwrites nothing. Petal knows what it
wrote from this user's own record (in the private build cache), never from a marker found in
the folder; a file it did not write is never overwritten, even with --force; a publish cut
short is recognised and finished by the next run."""

from __future__ import annotations

import errno
import hashlib
import json
import os
import shutil

import pytest

from petal import _io
from petal._io import MARKER

from .conftest import one_error_line

SMALL = "sarkar-kar-3x3"
KINDS = {"generate": "generated-c", "build": "host-build", "cortex-m4": "cortex-m4-library",
         "target-check": "firmware"}


def _command(which: str, folder, *extra: str) -> list[str]:
    if which == "generate":
        return ["generate", SMALL, "-o", str(folder), *extra]
    if which == "build":
        return ["build", SMALL, "-o", str(folder), *extra]
    if which == "cortex-m4":
        return ["build", SMALL, "--target", "cortex-m4", "-o", str(folder), *extra]
    return ["target-check", SMALL, "--trajectory-states", "2", "--random-states", "2",
            "--quiet", "--keep", str(folder), *extra]


def _sha256(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _snapshot(folder) -> dict:
    """Every entry of ``folder``: content and inode (a rewrite with the same bytes shows)."""
    return {p.name: (p.read_bytes(), p.stat().st_ino) for p in sorted(folder.iterdir())}


def _planted(folder, kind: str) -> dict:
    """A user's folder with files of Petal's names and a marker of the right kind listing them
    with their true sha256, as a cloned repository or an archive brings it."""
    folder.mkdir(parents=True, exist_ok=True)
    files = {"notes.txt": "my notes", "README.md": "# my project", "CMakeLists.txt": "# mine",
             "petal.h": "/* my header */", "firmware.map": "my map"}
    for name, text in files.items():
        (folder / name).write_text(text)
    marker = {"kind": kind, "files": sorted(files),
              "sha256": {name: _sha256(folder / name) for name in files}, "petal": "0.1.0"}
    (folder / MARKER).write_text(json.dumps(marker))
    return _snapshot(folder)


COMMANDS = ["generate", "build",
            pytest.param("cortex-m4", marks=pytest.mark.embedded),
            pytest.param("target-check", marks=pytest.mark.embedded)]


@pytest.mark.parametrize("which", COMMANDS)
def test_a_planted_marker_is_not_trusted_with_or_without_force(cli, tmp_path, which, request):
    if which in ("cortex-m4", "target-check"):
        request.getfixturevalue("toolchain")
    folder = tmp_path / "project"
    before = _planted(folder, KINDS[which])
    code, _, err = cli(*_command(which, folder))
    assert code == 2
    assert "not a previous Petal" in one_error_line(err) and "of yours" in err
    assert _snapshot(folder) == before
    code, _, err = cli(*_command(which, folder, "--force"))
    assert code == 2
    assert "exists and was not written by Petal" in one_error_line(err)
    assert "even with --force" in err
    assert _snapshot(folder) == before          # nothing deleted, nothing written


def test_a_marker_listing_a_users_file_deletes_nothing(cli, tmp_path):
    """Petal's own output, its marker then edited to list a file of the user's as stale."""
    out = tmp_path / "g"
    assert cli(*_command("generate", out))[0] == 0
    (out / "notes.txt").write_text("mine")
    marker = json.loads((out / MARKER).read_text())
    marker["files"].append("notes.txt")
    marker["sha256"]["notes.txt"] = _sha256(out / "notes.txt")
    (out / MARKER).write_text(json.dumps(marker))
    code, _, err = cli(*_command("generate", out))
    assert code == 2 and "is not a previous Petal generated-c output of yours" in err
    code, _, err = cli(*_command("generate", out, "--force"))
    assert code == 2 and "was changed since Petal wrote it" in one_error_line(err)
    assert (out / "notes.txt").read_text() == "mine"
    (out / MARKER).unlink()                     # the user removes the forged marker
    assert cli(*_command("generate", out, "--force"))[0] == 0
    assert (out / "notes.txt").read_text() == "mine"
    assert cli(*_command("generate", out))[0] == 0       # its own output again


def test_a_file_put_in_place_of_petals_is_never_overwritten(cli, tmp_path):
    out = tmp_path / "g"
    assert cli(*_command("generate", out))[0] == 0
    (out / "README.md").unlink()
    (out / "README.md").write_text("my own readme")      # same name, not Petal's any more
    for extra in ((), ("--force",)):
        code, _, err = cli(*_command("generate", out, *extra))
        assert code == 2 and "README.md: exists and was changed since Petal wrote it" in err
        assert (out / "README.md").read_text() == "my own readme"


def test_a_copied_output_is_adopted_only_where_its_bytes_are_petals(cli, tmp_path):
    """A generated folder copied from elsewhere (another machine, a clone): no record of it
    here. With --force its files are taken over only where they hold exactly what Petal would
    write; one edited file refuses the whole publish."""
    assert cli(*_command("generate", tmp_path / "g"))[0] == 0
    shutil.copytree(tmp_path / "g", tmp_path / "clone")
    clone = tmp_path / "clone"
    assert cli(*_command("generate", clone))[0] == 2     # not ours without --force
    with open(clone / "sarkar_kar_3x3.c", "a") as f:
        f.write("/* my fix */\n")
    before = _snapshot(clone)
    code, _, err = cli(*_command("generate", clone, "--force"))
    assert code == 2 and "sarkar_kar_3x3.c: exists and was not written" in err
    assert _snapshot(clone) == before
    shutil.copy(tmp_path / "g" / "sarkar_kar_3x3.c", clone / "sarkar_kar_3x3.c")
    assert cli(*_command("generate", clone, "--force"))[0] == 0
    assert cli(*_command("generate", clone))[0] == 0     # now a previous output of ours


def test_stale_files_go_only_while_they_are_what_petal_wrote(tmp_path):
    out = _io.prepare_output_folder(tmp_path / "o", "fw")
    _io.publish_files(out, "fw", {"a": b"1", "b": b"2", "c": b"3"}, "0")
    (out / "b").write_text("edited by the user")
    _io.publish_files(out, "fw", {"a": b"1"}, "0")
    assert not (out / "c").exists()                      # Petal's, written no more: removed
    assert (out / "b").read_text() == "edited by the user"
    # a file of another kind of output forced into the folder is Petal's, but not this kind's
    _io.publish_files(_io.prepare_output_folder(out, "lib", force=True), "lib", {"z": b"9"}, "0")
    _io.publish_files(out, "fw", {"a": b"1"}, "0")
    assert (out / "z").read_bytes() == b"9"


def test_a_publish_cut_short_is_finished_by_the_next_run(cli, tmp_path, monkeypatch):
    """A full disk (or a kill) after some files: exit 2 with one line, and the next run
    recognises the files already written as Petal's and completes the folder."""
    out = tmp_path / "g"
    real = _io.atomic_write_bytes
    calls = []

    def full_disk(path, data):
        calls.append(path) if path.parent == out else None
        if len(calls) == 4 and path.parent == out:
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        return real(path, data)

    monkeypatch.setattr(_io, "atomic_write_bytes", full_disk)
    code, _, err = cli(*_command("generate", out, "--prefix", "paper"))
    assert code == 2 and "No space left on device" in one_error_line(err)
    assert 3 <= len(list(out.iterdir())) < 9 and not (out / MARKER).exists()
    monkeypatch.setattr(_io, "atomic_write_bytes", real)
    assert cli(*_command("generate", out, "--prefix", "paper"))[0] == 0
    marker = json.loads((out / MARKER).read_text())
    assert sorted(p.name for p in out.iterdir()) == sorted([*marker["files"], MARKER])
    # and the same after a change of design: the interrupted files were Petal's
    (out / "paper.c").unlink()
    calls.clear()
    monkeypatch.setattr(_io, "atomic_write_bytes", full_disk)
    assert cli(*_command("generate", out, "--prefix", "paper", "--precision", "float"))[0] == 2
    monkeypatch.setattr(_io, "atomic_write_bytes", real)
    assert cli(*_command("generate", out, "--prefix", "paper", "--precision", "float"))[0] == 0
    assert "float" in (out / "petal_config.h").read_text()


def test_the_record_is_kept_where_a_folder_cannot_forge_it(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    monkeypatch.setenv("PETAL_CACHE", str(cache))
    out = _io.prepare_output_folder(tmp_path / "o", "fw")
    _io.publish_files(out, "fw", {"a": b"1"}, "0")
    records = list((cache / _io.RECORDS).iterdir())
    assert len(records) == 1 and oct((cache / _io.RECORDS).stat().st_mode & 0o777) == "0o700"
    record = json.loads(records[0].read_text())
    assert record["folder"] == os.path.realpath(out)
    assert set(record["files"]["a"]) >= {"uid", "dev", "ino", "size", "mtime_ns", "sha256"}
    # the folder removed and made again at the same path is not the recorded one
    shutil.rmtree(out)
    out.mkdir()
    (out / "a").write_bytes(b"user's")
    with pytest.raises(_io.DesignError, match="is not a previous Petal fw output"):
        _io.prepare_output_folder(out, "fw")
    # the records of folders that are gone are forgotten
    shutil.rmtree(out)
    _io.publish_files(_io.prepare_output_folder(tmp_path / "p", "fw"), "fw", {"a": b"1"}, "0")
    assert len(list((cache / _io.RECORDS).iterdir())) == 1


@pytest.mark.parametrize("planted", ["link", "folder", "fifo"])
def test_a_link_folder_or_fifo_at_petals_name_is_refused(cli, tmp_path, planted):
    victim = tmp_path / "victim"
    victim.write_text("precious")
    out = tmp_path / "o"
    out.mkdir()
    target = out / "README.md"
    if planted == "link":
        target.symlink_to(victim)
    elif planted == "folder":
        target.mkdir()
    else:
        os.mkfifo(target)                    # opening it to read would wait for ever
    code, _, err = cli(*_command("generate", out, "--force"))
    assert code == 2 and "README.md: exists and was not written by Petal" in one_error_line(err)
    assert sorted(p.name for p in out.iterdir()) == ["README.md"]
    assert victim.read_text() == "precious"


def test_without_a_private_cache_for_the_record_nothing_is_written(cli, tmp_path, monkeypatch):
    shared = tmp_path / "shared-cache"
    shared.mkdir()
    os.chmod(shared, 0o777)
    monkeypatch.setenv("PETAL_CACHE", str(shared))
    code, _, err = cli(*_command("generate", tmp_path / "g"))
    assert code == 2 and "refusing to keep its record of output folders" in one_error_line(err)
    assert not (tmp_path / "g").exists()

"""petal.cache: a private, verified cache of compiled libraries."""

from __future__ import annotations

import errno
import json
import os
import stat
from pathlib import Path

import pytest

from petal.cache import MANIFEST, cache_root, cached_build, library_sha256
from petal.errors import BuildError

KEY = "0123456789abcdef0123"


@pytest.fixture
def root(tmp_path, monkeypatch):
    path = tmp_path / "cache" / "petal"
    monkeypatch.setenv("PETAL_CACHE", str(path))
    return path


class Builder:
    """A stand-in compiler: writes ``libx.so`` from the source files, counting its calls."""

    def __init__(self, fail: bool = False):
        self.calls = 0
        self.fail = fail
        self.folders: list[Path] = []

    def __call__(self, folder: Path) -> Path:
        self.calls += 1
        self.folders.append(folder)
        if self.fail:
            raise BuildError("compiler failed")
        lib = folder / "libx.so"
        lib.write_bytes(b"ELF:" + (folder / "x.c").read_bytes())
        return lib


def mode(path: Path) -> int:
    return stat.S_IMODE(os.lstat(path).st_mode)


def test_root_is_created_private(root):
    assert cache_root() == root
    assert root.is_dir() and mode(root) == 0o700


def test_default_root_is_under_home(tmp_path, monkeypatch):
    monkeypatch.delenv("PETAL_CACHE", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    assert cache_root() == tmp_path / ".cache" / "petal"


def test_existing_0755_root_is_fine(root):
    root.mkdir(parents=True)
    root.chmod(0o755)
    assert cache_root() == root and mode(root) == 0o755


def test_world_writable_root_is_refused(root):
    root.mkdir(parents=True)
    root.chmod(0o777)
    with pytest.raises(BuildError, match=r"build cache .*petal: is writable by group or others"):
        cache_root()
    with pytest.raises(BuildError):
        cached_build(KEY, {"x.c": b"int x;"}, Builder())


def test_symlinked_root_is_refused(root, tmp_path):
    real = tmp_path / "real"
    real.mkdir(mode=0o700)
    root.parent.mkdir()
    root.symlink_to(real)
    with pytest.raises(BuildError, match="is a symbolic link"):
        cache_root()


def test_root_of_another_user_is_refused(root, monkeypatch):
    cache_root()
    monkeypatch.setattr(os, "getuid", lambda: os.geteuid() + 4242)
    with pytest.raises(BuildError, match=r"is owned by uid \d+, not by you"):
        cache_root()


def test_second_call_uses_the_cache(root):
    build = Builder()
    lib = cached_build(KEY, {"x.c": b"int x;"}, build)
    assert lib == root / KEY / "libx.so" and lib.read_bytes() == b"ELF:int x;"
    assert cached_build(KEY, {"x.c": b"int x;"}, build) == lib
    assert build.calls == 1
    manifest = json.loads((root / KEY / MANIFEST).read_text())
    assert manifest == {"library": "libx.so", "sha256": library_sha256(lib)}
    assert mode(root / KEY) == 0o700
    assert sorted(os.listdir(root)) == [KEY]  # no temp folder left


def test_tampered_library_is_detected_and_rebuilt(root):
    build = Builder()
    lib = cached_build(KEY, {"x.c": b"int x;"}, build)
    lib.write_bytes(b"poisoned")
    assert cached_build(KEY, {"x.c": b"int x;"}, build) == lib
    assert build.calls == 2 and lib.read_bytes() == b"ELF:int x;"
    assert sorted(os.listdir(root)) == [KEY]  # the bad entry was moved aside and removed


def test_missing_or_corrupt_manifest_triggers_a_rebuild(root):
    build = Builder()
    cached_build(KEY, {"x.c": b"int x;"}, build)
    (root / KEY / MANIFEST).unlink()
    cached_build(KEY, {"x.c": b"int x;"}, build)
    assert build.calls == 2
    (root / KEY / MANIFEST).write_text('{"library": "../../evil.so", "sha256": "00"}')
    cached_build(KEY, {"x.c": b"int x;"}, build)
    assert build.calls == 3


def test_library_replaced_by_a_symlink_is_rebuilt(root, tmp_path):
    build = Builder()
    lib = cached_build(KEY, {"x.c": b"int x;"}, build)
    other = tmp_path / "other.so"
    other.write_bytes(lib.read_bytes())  # same bytes, but not the cache's file
    lib.unlink()
    lib.symlink_to(other)
    assert cached_build(KEY, {"x.c": b"int x;"}, build) == lib
    assert build.calls == 2 and not lib.is_symlink()


def test_group_writable_entry_is_refused(root):
    build = Builder()
    cached_build(KEY, {"x.c": b"int x;"}, build)
    (root / KEY).chmod(0o770)
    with pytest.raises(BuildError, match="build cache entry .* is writable by group or others"):
        cached_build(KEY, {"x.c": b"int x;"}, build)
    assert build.calls == 1 and (root / KEY / "libx.so").exists()


def test_failed_build_leaves_no_temp_folder(root):
    build = Builder(fail=True)
    with pytest.raises(BuildError, match="compiler failed"):
        cached_build(KEY, {"x.c": b"int x;"}, build)
    assert build.folders[0].parent == root and not build.folders[0].exists()
    assert os.listdir(root) == []


def test_lost_race_uses_the_winners_entry(root):
    winner = Builder()

    def slow_build(folder: Path) -> Path:  # another process publishes while we compile
        cached_build(KEY, {"x.c": b"int x;"}, winner)
        return Builder()(folder)

    lib = cached_build(KEY, {"x.c": b"int x;"}, slow_build)
    assert lib == root / KEY / "libx.so" and winner.calls == 1
    assert sorted(os.listdir(root)) == [KEY]


@pytest.mark.parametrize("key", ["", "abc", "0123456789ABCDEF", "../0123456789abcdef",
                                 "0123456789abcdef\n", "g" * 20, "a" * 65])
def test_bad_keys_are_refused(root, key):
    with pytest.raises(BuildError, match="key"):
        cached_build(key, {}, Builder())


def test_build_must_return_a_file_in_its_folder(root, tmp_path):
    outside = tmp_path / "lib.so"
    outside.write_bytes(b"x")
    with pytest.raises(BuildError, match="not a file in"):
        cached_build(KEY, {"x.c": b""}, lambda folder: outside)
    assert os.listdir(root) == []


def test_disk_full_is_a_build_error_and_leaves_nothing(root, monkeypatch):
    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)  # the manifest write fails
    with pytest.raises(BuildError, match="cannot build entry .*: No space left on device"):
        cached_build(KEY, {"x.c": b"int x;"}, Builder())
    assert os.listdir(root) == []


def test_runtime_objects_are_compiled_once_for_every_design(root):
    """Two designs' libraries link the same cached runtime objects (they read no generated
    header); other flags compile another object, and a library still runs."""
    import petal
    from petal.native.compiler import HOST_FLAGS, WARNINGS, runtime_object

    flags = [*WARNINGS, *HOST_FLAGS, "-DPETAL_REAL=double"]
    first = runtime_object("petal_stepper.c", flags)
    assert runtime_object("petal_stepper.c", flags) == first
    assert runtime_object("petal_stepper.c", [*flags, "-DPETAL_EXTRA=1"]) != first
    for name in ("sarkar-kar-3x3", "swap-pairs"):
        petal.build(petal.load(name))
    objects = [p for p in root.rglob("*.o")]
    assert len(objects) == 2 and first in objects   # two flag sets, not one object per design
    design = petal.load("swap-pairs")
    n = design.n_robots
    U = petal.build(design).control(0.0, [1.0] * 2 * n, [0.0] * 2 * n, [0.0] * n, [0.0] * n)
    assert len(U) == 2 * n


def _dead_pid() -> int:
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_what_a_killed_build_left_is_removed_by_the_next_build(root):
    """Issue 25 H: a build folder of a process that died (kill -9 mid-compile) stays in the
    cache no longer than STALE_AFTER; only Petal's own leftovers of this host go."""
    from petal import cache

    cache_root()
    host, old = cache._HOST, 1e9
    dead = _dead_pid()
    leftovers = {f"{KEY}.tmp-{host}-{dead}-abc_12": True,             # ours, dead: removed
                 f"{KEY}.bad-0123456789ab": True,                       # half-discarded entry
                 f"{KEY}.tmp-{host}-{os.getpid()}-abc": False,          # a build still running
                 f"{KEY}.tmp-otherhost-{dead}-abc": False,              # another machine's
                 f"{KEY}.tmp-{host}-{dead}-young": False,               # too recent to judge
                 "notes-of-mine": False}                                # not Petal's name
    for name in leftovers:
        (root / name).mkdir()
        (root / name / "half.o").write_bytes(b"x")
        if not name.endswith("young"):
            os.utime(root / name, (old, old))
    (root / f"{KEY}.tmp-{host}-{dead}-file").write_bytes(b"a file, not a build folder")
    os.utime(root / f"{KEY}.tmp-{host}-{dead}-file", (old, old))
    b = Builder()
    cached_build(KEY, {"x.c": "int x;"}, b)
    for name, removed in leftovers.items():
        assert (root / name).exists() != removed, name
    assert (root / f"{KEY}.tmp-{host}-{dead}-file").is_file()
    assert b.folders[0].name.startswith(f"{KEY}.tmp-{host}-{os.getpid()}-")


def test_a_build_killed_mid_compile_leaves_a_folder_the_next_build_removes(root, monkeypatch):
    import subprocess
    import sys

    from petal import cache

    script = ("import os, signal\nfrom petal.cache import cached_build\n"
              "def build(folder):\n    os.kill(os.getpid(), signal.SIGKILL)\n"
              f"cached_build({KEY!r}, {{}}, build)\n")
    proc = subprocess.run([sys.executable, "-c", script], env=os.environ.copy())
    assert proc.returncode == -9
    left = [p for p in root.iterdir() if p.name.startswith(KEY + ".tmp-")]
    assert len(left) == 1
    monkeypatch.setattr(cache, "STALE_AFTER", 0.0)
    cached_build("f" * 20, {"x.c": "int x;"}, Builder())
    assert not left[0].exists()


def _slow_counted_build(folder: Path) -> Path:
    import time

    with open(folder.parent / "builds.log", "a") as log:   # one line per compile
        log.write(f"{os.getpid()}\n")
    time.sleep(0.5)
    (folder / "libx.so").write_bytes(b"built")
    return folder / "libx.so"


def _build_in_a_process(root_dir: str) -> str:
    os.environ["PETAL_CACHE"] = root_dir
    return str(cached_build(KEY, {"x.c": b"int x;"}, _slow_counted_build))


def test_two_processes_missing_one_entry_compile_it_once(root):
    """The second waits on the entry's lock and finds the first one's entry (the test
    workers and a sweep's processes miss the same library at once)."""
    import multiprocessing

    with multiprocessing.get_context("fork").Pool(2) as pool:
        libs = pool.map(_build_in_a_process, [str(root)] * 2)
    assert libs == [str(root / KEY / "libx.so")] * 2
    assert len((root / "builds.log").read_text().split()) == 1
    assert sorted(os.listdir(root)) == sorted([KEY, "builds.log"])   # no lock file left

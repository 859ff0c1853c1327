"""The build cache of compiled shared libraries (``$PETAL_CACHE`` or ``~/.cache/petal``).

Threat model. Loading a shared library runs its code, so a library from the cache must be one
this user built. The cache root and every entry must therefore be real folders (not symbolic
links) owned by the current user and not writable by group or others; a cache that fails
this is refused with a :class:`~petal.errors.BuildError` (e.g. ``PETAL_CACHE`` pointing at a
shared folder), never silently used. Each entry ``root/<key>`` holds a ``manifest.json``
recording the library's file name and sha256; the library is re-hashed on every lookup, so a
library changed after its build (a poisoned or truncated file, a half-copied cache) is
detected, moved aside and rebuilt. Entries are built in a private temp folder inside the root
and renamed into place in one step, so a reader never sees half an entry; when two processes
race, the loser verifies and uses the winner's entry. A build folder is named with its host and
process id, so what a killed build leaves is recognised and removed by a later build
(:func:`remove_stale_temporaries`).

Remaining window. Between the hash check here and the caller's ``dlopen`` the file could be
swapped (time of check to time of use). Only someone able to write inside the user-owned,
0700 cache can do that, that is the user themselves or root, who could equally change the
code Petal runs; the ownership and mode checks are what close the window against others. The
folders above the cache root (the home folder) are trusted as they are.
"""

from __future__ import annotations

import errno
import hashlib
import hmac
import json
import os
import re
import secrets
import shutil
import socket
import stat
import tempfile
import threading
from collections.abc import Callable, Mapping
from contextlib import contextmanager, suppress
from pathlib import Path

from ._escape import is_plain_name, one_line
from .errors import BuildError

MANIFEST = "manifest.json"
"""File in each cache entry recording ``{"library": <file name>, "sha256": <hex>}``."""

_KEY = re.compile(r"[0-9a-f]{16,64}")
_SHA256 = re.compile(r"[0-9a-f]{64}")


STALE_AFTER = 3600.0
"""Seconds after which a build folder of a dead process, or an entry left half-discarded, is
removed from the cache (:func:`remove_stale_temporaries`)."""
_HOST = re.sub(r"[^A-Za-z0-9.-]", "_", socket.gethostname())[:64] or "host"
_TEMPORARY = re.compile(r"(?P<key>[0-9a-f]{16,64})\.(?:tmp-(?P<host>[A-Za-z0-9._-]+)-"
                        r"(?P<pid>[0-9]{1,10})-[a-z0-9_]+|bad-[0-9a-f]{12})")


class _Untrusted(Exception):
    """An entry whose manifest or library does not verify (it is rebuilt)."""


def _check_private_folder(path: Path, what: str, hint: str,
                          use: str = "load libraries from it") -> os.stat_result:
    """Refuse ``path`` unless it is a real folder owned by this user, not group/other-writable."""
    st = os.lstat(path)
    if stat.S_ISLNK(st.st_mode):
        reason = "is a symbolic link"
    elif not stat.S_ISDIR(st.st_mode):
        reason = "is not a folder"
    elif st.st_uid != os.getuid():
        reason = f"is owned by uid {st.st_uid}, not by you (uid {os.getuid()})"
    elif st.st_mode & 0o022:
        reason = (f"is writable by group or others (mode {stat.S_IMODE(st.st_mode):04o}; "
                  "chmod go-w it)")
    else:
        return st
    raise BuildError(f"{what} {one_line(str(path))}: {reason}; refusing to {use} ({hint})")


def cache_root(use: str = "load libraries from it") -> Path:
    """The checked cache root: ``$PETAL_CACHE`` or ``~/.cache/petal``, created 0700 if missing.

    Raises :class:`BuildError` (saying Petal refuses to ``use`` it) if it is a symbolic link,
    not a folder, owned by another user, or writable by group or others. An existing folder of
    this user with mode 0755 is fine.
    """
    root = Path(os.path.expanduser(os.environ.get("PETAL_CACHE") or "~/.cache/petal"))
    root = root.absolute()
    try:
        os.lstat(root)
    except FileNotFoundError:
        root.parent.mkdir(parents=True, exist_ok=True)
        with suppress(FileExistsError):
            os.mkdir(root, 0o700)
            os.chmod(root, 0o700)  # whatever the umask
    _check_private_folder(root, "build cache", "set PETAL_CACHE to a private folder", use)
    return root


def private_folder(name: str, use: str) -> Path:
    """``cache_root()/name``, a private folder (created 0700, checked like the root) for what
    Petal keeps apart from the files it writes elsewhere (:data:`petal._io.RECORDS`)."""
    root = cache_root(use)
    folder = root / name
    with suppress(FileExistsError):
        os.mkdir(folder, 0o700)
    _check_private_folder(folder, "build cache folder", "remove it", use)
    return folder


def library_sha256(path: str | Path) -> str:
    """sha256 (hex) of ``path``; raises :class:`BuildError` unless it is a regular file (not a
    symbolic link) owned by the current user."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    except OSError as exc:
        raise BuildError(f"build cache: cannot read library {one_line(str(path))}: "
                         f"{exc.strerror}") from exc
    with os.fdopen(fd, "rb") as f:
        st = os.fstat(f.fileno())
        if not stat.S_ISREG(st.st_mode) or st.st_uid != os.getuid():
            raise BuildError(f"build cache: {one_line(str(path))} is not a regular file of yours")
        return hashlib.file_digest(f, "sha256").hexdigest()


def _verified(entry: Path) -> Path:
    """The library of ``entry`` after checking its manifest and hash; raises :class:`_Untrusted`
    (rebuild) or :class:`BuildError` (the entry folder itself cannot be trusted)."""
    _check_private_folder(entry, "build cache entry", "remove it to rebuild")
    try:
        fd = os.open(entry / MANIFEST, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
        with os.fdopen(fd, "rb") as f:
            if not stat.S_ISREG(os.fstat(f.fileno()).st_mode):
                raise _Untrusted("manifest is not a regular file")
            manifest = json.loads(f.read(1 << 16).decode("utf-8"))
        name, digest = manifest["library"], manifest["sha256"]
    except (OSError, ValueError, TypeError, KeyError) as exc:
        raise _Untrusted(f"manifest unreadable: {exc}") from exc
    if not (is_plain_name(name) and name != MANIFEST and isinstance(digest, str)
            and _SHA256.fullmatch(digest)):
        raise _Untrusted("manifest malformed")
    library = entry / name
    try:
        actual = library_sha256(library)
    except BuildError as exc:
        raise _Untrusted(str(exc)) from exc
    if not hmac.compare_digest(actual, digest):
        raise _Untrusted("library hash does not match its manifest")
    return library


def _discard(root: Path, key: str, entry: Path, inode: int) -> None:
    """Move a bad entry aside (``key.bad-<random>``) and remove it: it lives in our own 0700
    cache. If another process replaced it meanwhile (other inode), put that one back."""
    aside = root / f"{key}.bad-{secrets.token_hex(6)}"
    try:
        os.rename(entry, aside)
    except FileNotFoundError:
        return  # another process moved it first
    if os.lstat(aside).st_ino != inode:
        with suppress(OSError):
            os.rename(aside, entry)
        return
    shutil.rmtree(aside, ignore_errors=True)


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except (ProcessLookupError, OverflowError):   # no such process; a pid out of range
        return False
    except PermissionError:   # another user's process
        return True
    return True


def remove_stale_temporaries(root: Path, now: float | None = None) -> list[str]:
    """Remove what killed builds left in the cache ``root`` and return the names removed.

    Only Petal's own leftovers go: a build folder ``<key>.tmp-<host>-<pid>-<random>`` made on
    this host by a process that is no longer alive, or an entry moved aside to be discarded
    (``<key>.bad-<random>``), each a real folder of this user not changed for
    :data:`STALE_AFTER` seconds (a cache shared by several machines or containers keeps
    the folders their builds are using). Errors are ignored: the next build tries again.
    """
    import time

    now = time.time() if now is None else now
    removed = []
    try:
        names = os.listdir(root)
    except OSError:
        return removed
    for name in names:
        match = _TEMPORARY.fullmatch(name)
        if match is None:
            continue
        if match["pid"] is not None and (match["host"] != _HOST
                                         or _process_alive(int(match["pid"]))):
            continue
        try:
            st = os.lstat(root / name)
        except OSError:
            continue
        if (stat.S_ISDIR(st.st_mode) and st.st_uid == os.getuid()
                and now - st.st_mtime >= STALE_AFTER):
            shutil.rmtree(root / name, ignore_errors=True)
            removed.append(name)
    return removed


def _lookup(root: Path, key: str) -> Path | None:
    """The verified library of entry ``key``; ``None`` if absent or discarded as bad."""
    entry = root / key
    try:
        inode = os.lstat(entry).st_ino
    except FileNotFoundError:
        return None
    try:
        return _verified(entry)
    except _Untrusted:
        _discard(root, key, entry, inode)
        return None


def _checked_key(key: str) -> str:
    if not isinstance(key, str) or not _KEY.fullmatch(key):
        raise BuildError(f"build cache: key {key!r} is not 16 to 64 lowercase hex digits")
    return key


def cached_entry(key: str) -> Path | None:
    """The verified library of cache entry ``key`` when it is present, else None: nothing is
    built. The entry is checked as :func:`cached_build` checks it (a bad one is moved aside
    and None returned; an entry folder of another user raises :class:`BuildError`)."""
    return _lookup(cache_root(), _checked_key(key))


def cached_build(key: str, files: Mapping[str, bytes | str],
                 build: Callable[[Path], Path]) -> Path:
    """The verified library of cache entry ``key``, building it first if needed.

    Parameters
    ----------
    key : hex content hash of everything the build depends on (16 to 64 of ``[0-9a-f]``).
    files : plain file name -> content (bytes, or text written as UTF-8), written into the
        build folder before ``build`` runs.
    build : called with the private build folder; compiles there and returns the library's
        path, a file directly inside that folder.

    A present entry is checked (owner, mode, manifest, sha256 of the library); a bad one is
    moved aside and rebuilt, an entry folder of another user or writable by others raises
    :class:`BuildError`, as does an I/O error (a full disk). The build folder is removed if
    anything fails.
    """
    _checked_key(key)
    bad = [name for name in files if not is_plain_name(name) or name == MANIFEST]
    if bad:
        raise BuildError(f"build cache: {bad[0]!r} is not a plain file name")
    root = cache_root()
    found = _lookup(root, key)
    if found is not None:
        return found
    with _building(root, key):
        found = _lookup(root, key)   # another process built it while this one waited
        if found is not None:
            return found
        return _build_entry(root, key, files, build)


@contextmanager
def _building(root: Path, key: str):
    """Hold ``<key>.lock`` in ``root`` while entry ``key`` is built, so that two processes
    missing the same entry at once (the test workers, a sweep's) compile it once; the lock
    file goes when the build ends (a process that opened it before then may build again,
    which the publishing rename tolerates)."""
    import fcntl

    held = _HELD.keys
    path = root / f"{key}.lock"
    if (root, key) in held:   # a build of this entry inside its own build: no second lock
        yield
        return
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o600)
    except OSError:   # a read-only cache or a planted link: build without the lock
        yield
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        held.add((root, key))
        yield
    finally:
        held.discard((root, key))
        with suppress(OSError):
            os.unlink(path)
        os.close(fd)


class _Held(threading.local):
    """The entries this thread is building, under their lock."""

    def __init__(self) -> None:
        self.keys: set[tuple[Path, str]] = set()


_HELD = _Held()


def _build_entry(root: Path, key: str, files: Mapping[str, bytes | str],
                 build: Callable[[Path], Path]) -> Path:
    remove_stale_temporaries(root)
    tmp = Path(tempfile.mkdtemp(dir=root, prefix=f"{key}.tmp-{_HOST}-{os.getpid()}-"))  # 0700
    try:
        for name, data in files.items():
            with open(tmp / name, "xb") as f:
                f.write(data.encode("utf-8") if isinstance(data, str) else data)
        built = Path(build(tmp))
        if built.parent.resolve() != tmp.resolve() or built.name == MANIFEST:
            raise BuildError(f"build cache: the build returned {one_line(str(built))}, not a "
                             f"file in {one_line(str(tmp))}")
        library = tmp / built.name
        with open(tmp / MANIFEST, "x", encoding="utf-8") as f:   # the rename below publishes
            json.dump({"library": library.name, "sha256": library_sha256(library)}, f)
            f.flush()
            os.fsync(f.fileno())
        for _ in range(2):
            try:
                os.rename(tmp, root / key)
                return root / key / library.name
            except OSError as exc:
                if exc.errno not in (errno.EEXIST, errno.ENOTEMPTY):
                    raise
            found = _lookup(root, key)  # another process won the race: use its entry
            if found is not None:
                return found
        raise BuildError(f"build cache: could not publish entry {one_line(str(root / key))}")
    except OSError as exc:  # a full disk, a read-only cache, ...
        raise BuildError(f"build cache: cannot build entry {one_line(str(root / key))}: "
                         f"{exc.strerror or exc}") from exc
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)

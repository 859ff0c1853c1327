"""Every file Petal writes and every output folder it owns (the escaping of strings for each
sink is :mod:`petal._escape`).

Writing: a file is written whole to a uniquely named temp file in the target's folder, created
exclusively (a link planted in a shared folder is never followed), fsynced, given the mode a new
file gets (``0o666 & ~umask``) and ``os.replace``-d onto the target, so readers see the old or
the new file and a symbolic link at the target is replaced, not followed. On any error,
:class:`KeyboardInterrupt` included, the temp file is removed.

Output folders: Petal never deletes or overwrites what it did not write
(:func:`prepare_output_folder`, :func:`publish_files`): what it wrote is known from this user's
own record (:data:`RECORDS`), never from the marker file :data:`MARKER` found in the folder.
"""

from __future__ import annotations

import dataclasses
import enum
import errno
import hashlib
import json
import math
import os
import stat
import tempfile
from collections.abc import Iterator, Mapping
from contextlib import contextmanager, suppress
from pathlib import Path, PurePath
from typing import Any

import numpy as np

from ._escape import is_plain_name, one_line
from .errors import DesignError

READ_FLAGS = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
"""Opening a file found in a folder: a link is not followed, a fifo is not waited on."""
MARKER = ".petal-output.json"
"""Name of the marker file recording which files of an output folder Petal wrote."""


# Atomic writes
def _umask() -> int:
    """The process umask, read without changing it where Linux allows (``/proc``)."""
    with suppress(OSError, ValueError), open("/proc/self/status", encoding="ascii") as f:
        for line in f:
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _new_temp(path: Path, suffix: str) -> tuple[int, Path]:
    """Create the parent folder and an exclusive, uniquely named temp file next to ``path``."""
    if path.is_dir() and not path.is_symlink():
        raise IsADirectoryError(errno.EISDIR, "is a folder; cannot write a file over it",
                                str(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    # O_CREAT | O_EXCL | O_NOFOLLOW, mode 0600; the name stays below NAME_MAX (255 bytes)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix="." + path.name[:40] + ".",
                                suffix=suffix)
    return fd, Path(name)


def _fsync_folder(folder: Path) -> None:
    with suppress(OSError):
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
        with suppress(OSError):
            os.fsync(fd)
        os.close(fd)


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (module docstring); returns ``path``. Raises
    :class:`IsADirectoryError` if ``path`` is a folder; after an error the old file is intact."""
    path = Path(path)
    fd, tmp = _new_temp(path, ".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fchmod(f.fileno(), 0o666 & ~_umask())
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with suppress(OSError):
            os.unlink(tmp)
        raise
    _fsync_folder(path.parent)
    return path


def atomic_write_text(path: str | Path, text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically, encoded with ``encoding``; returns ``path``."""
    return atomic_write_bytes(path, text.encode(encoding))


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a fresh temp file name next to ``path`` for writers that want a name.

    The temp name ends with ``path``'s suffix, so ``np.savez`` appends none and ``savefig``
    infers the format. On a normal exit the file, still a regular file owned by this user, is
    fsynced and replaces ``path``; on an error it is removed. (The writer opens the name: in a
    folder others may write without a sticky bit they could race it, as they could the output.)
    """
    path = Path(path)
    fd, tmp = _new_temp(path, ".tmp" + (path.suffix if len(path.suffix) <= 16 else ""))
    os.close(fd)
    ours = True
    try:
        yield tmp
        st = os.lstat(tmp)
        if not stat.S_ISREG(st.st_mode) or st.st_uid != os.getuid():
            ours = False
            raise OSError(errno.EPERM, "temp file was replaced by someone else; not publishing "
                          "it", str(tmp))
        fd = os.open(tmp, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
        try:
            os.fchmod(fd, 0o666 & ~_umask())
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        if ours:
            with suppress(OSError):
                os.unlink(tmp)
        raise
    _fsync_folder(path.parent)


# JSON
def jsonable(obj: Any) -> Any:
    """``obj`` as JSON-ready Python: dataclasses (recursively, like ``dataclasses.asdict``),
    mappings, lists, tuples, sets, numpy scalars and arrays, paths, enums; NaN and ±inf become
    ``None`` (strict JSON has no NaN). Raises :class:`TypeError` for anything else."""
    if isinstance(obj, np.ndarray | np.generic):
        return jsonable(obj.tolist())
    if isinstance(obj, str | bool | int | type(None)):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        return {_json_key(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, set | frozenset):
        return [jsonable(v) for v in sorted(obj, key=repr)]
    if isinstance(obj, PurePath):
        return str(obj)
    if isinstance(obj, enum.Enum):
        return jsonable(obj.value)
    raise TypeError(f"cannot write a {type(obj).__name__} as JSON")


def _json_key(key: Any) -> str | int | bool | None:
    key = jsonable(key)
    return key if isinstance(key, str | int | bool | type(None)) else str(key)


def dumps_json(obj: Any, indent: int | None = 2) -> str:
    """Strict JSON text (no NaN, UTF-8 characters kept) of :func:`jsonable` ``(obj)``."""
    return json.dumps(jsonable(obj), indent=indent, allow_nan=False, ensure_ascii=False)


def read_output_marker(folder: str | Path) -> dict | None:
    """The marker of a previous Petal output in ``folder`` (``kind``, ``files``, ``sha256``,
    ``petal``), or ``None`` if there is none or it is not a regular, well-formed file.

    The marker tells a reader what the folder is; it is never trusted (any cloned repository
    or archive can carry one): what Petal wrote is known from its own record (:data:`RECORDS`).
    """
    try:
        fd = os.open(Path(folder) / MARKER, READ_FLAGS)
        with os.fdopen(fd, "rb") as f:
            if not stat.S_ISREG(os.fstat(f.fileno()).st_mode):
                return None
            data = json.loads(f.read(1 << 20).decode("utf-8"))
    except (OSError, ValueError):
        return None
    ok = (isinstance(data, dict) and isinstance(data.get("kind"), str)
          and isinstance(data.get("files"), list)
          and all(is_plain_name(n) and n != MARKER for n in data["files"])
          and isinstance(data.get("sha256", {}), dict))
    return data if ok else None


# This user's record of what Petal wrote
RECORDS = "outputs"
"""Folder of the build cache (:func:`petal.cache.private_folder`, private to this user) holding
one record per output folder, keyed by the folder's real path: the folder's device and inode,
its kind, and for every file Petal wrote there its owner, device, inode, size, mtime and
sha256. A file is Petal's only if it still matches its record, so neither a planted marker nor
a file put in place of Petal's is ever overwritten or deleted."""
_FACTS = ("uid", "dev", "ino", "size", "mtime_ns", "sha256")


def _record_path(folder: Path) -> Path:
    from .cache import private_folder

    real = os.path.realpath(folder).encode("utf-8", "surrogateescape")
    return (private_folder(RECORDS, "keep its record of output folders in it")
            / (hashlib.sha256(real).hexdigest()[:32] + ".json"))


def _read_json(path: Path, limit: int = 1 << 24) -> Any:
    """JSON from a regular file (a link is not followed); None when missing or unreadable."""
    try:
        fd = os.open(path, READ_FLAGS)
        with os.fdopen(fd, "rb") as f:
            if not stat.S_ISREG(os.fstat(f.fileno()).st_mode):
                return None
            return json.loads(f.read(limit).decode("utf-8"))
    except (OSError, ValueError):
        return None


def _read_record(folder: Path) -> dict | None:
    """This user's record of ``folder`` (None without one, or when the folder at that path is
    not the one recorded, e.g. removed and made again)."""
    record = _read_json(_record_path(folder))
    try:
        st = os.stat(folder)
    except OSError:
        return None
    if not (isinstance(record, dict) and record.get("folder") == os.path.realpath(folder)
            and record.get("folder_id") == [st.st_dev, st.st_ino]
            and isinstance(record.get("kind"), str) and isinstance(record.get("files"), dict)
            and isinstance(record.get("pending"), dict)):
        return None
    return record


def _write_record(folder: Path, record: dict) -> None:
    atomic_write_text(_record_path(folder), dumps_json(record, indent=None))


def _forget_vanished_folders() -> None:
    """Remove the records of output folders that no longer exist."""
    from .cache import private_folder

    records = private_folder(RECORDS, "keep its record of output folders in it")
    with suppress(OSError):
        for entry in os.scandir(records):
            if entry.name.endswith(".json") and entry.is_file(follow_symlinks=False):
                record = _read_json(Path(entry.path))
                folder = record.get("folder") if isinstance(record, dict) else None
                if not isinstance(folder, str) or not os.path.isdir(folder):
                    with suppress(OSError):
                        os.unlink(entry.path)


def _file_facts(path: Path) -> dict | None:
    """Owner, device, inode, size, mtime and sha256 of a regular file (``None`` if it is
    missing, a link or not a regular file)."""
    try:
        fd = os.open(path, READ_FLAGS)
    except OSError:
        return None
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):   # a folder, a fifo: no file of Petal's
        os.close(fd)
        return None
    with os.fdopen(fd, "rb") as f:
        return {"uid": st.st_uid, "dev": st.st_dev, "ino": st.st_ino, "size": st.st_size,
                "mtime_ns": st.st_mtime_ns,
                "sha256": hashlib.file_digest(f, "sha256").hexdigest()}


def _written_by_petal(facts: dict | None, name: str, record: dict | None) -> bool:
    """Whether the file ``name`` (its ``facts``) is one this user's Petal wrote: it matches its
    entry in the record, or the content a publish that was cut short was writing."""
    if facts is None or record is None or facts["uid"] != os.getuid():
        return False
    entry = record["files"].get(name)
    if isinstance(entry, dict) and all(entry.get(k) == facts[k] for k in _FACTS):
        return True
    return record["pending"].get(name) == facts["sha256"]


# Output folders
def prepare_output_folder(path: str | Path, kind: str, *, force: bool = False,
                          label: str | None = None, option: str = "--force") -> Path:
    """Make ``path`` ready for a Petal output of ``kind`` (nothing in it is changed).

    A missing folder is created (with parents); an empty one, or one that this user's record
    says holds a previous Petal output of the same ``kind`` (with the marker Petal wrote there,
    or a publish cut short), is accepted; any other only with
    ``force`` (and even then :func:`publish_files` writes no file Petal did not write), else
    :class:`DesignError` starting with ``label`` (e.g. ``"-o fw"``; default the path) and naming
    ``option``."""
    path = Path(path)
    where = one_line(label if label is not None else str(path))
    _record_path(path)   # the private record is usable (else BuildError), before any mkdir
    with suppress(FileExistsError):
        path.mkdir(parents=True)
        return path
    if not path.is_dir():
        raise DesignError(f"{where}: exists and is not a folder")
    if force or not any(os.scandir(path)):
        return path
    record = _read_record(path)
    if record is not None and not record["pending"] and not _written_by_petal(
            _file_facts(path / MARKER), MARKER, record):
        record = None   # not the folder Petal published (made again, or its marker replaced)
    if record is not None and record["kind"] == kind:
        return path
    if record is not None:
        what = f"is a previous Petal {one_line(record['kind'])} output, not {one_line(kind)}"
    elif os.path.lexists(path / MARKER):
        what = (f"is not a previous Petal {one_line(kind)} output of yours (its {MARKER} is "
                "not in this user's record of what Petal wrote)")
    else:
        what = f"is not a previous Petal {one_line(kind)} output"
    raise DesignError(f"{where}: folder is not empty and {what} "
                      f"(use {option} to write into it anyway)")


def _foreign_files(folder: Path, targets: Mapping[str, bytes], record: dict | None) -> list[str]:
    """The names of ``targets`` where a file (or a link, a folder) is that Petal did not write,
    unless it is a file of this user's already holding exactly the bytes to be written."""
    foreign = []
    for name, data in sorted(targets.items()):
        if not os.path.lexists(folder / name):
            continue
        facts = _file_facts(folder / name)
        same = (facts is not None and facts["uid"] == os.getuid()
                and facts["sha256"] == hashlib.sha256(data).hexdigest())
        if not same and not _written_by_petal(facts, name, record):
            foreign.append(name)
    return foreign


def publish_files(folder: str | Path, kind: str, files: Mapping[str, bytes | str | Path],
                  petal_version: str) -> list[Path]:
    """Write ``files`` (plain name -> bytes, UTF-8 text, or a file to copy) into ``folder``.

    Call :func:`prepare_output_folder` first. Nothing is written if a file of the same name is
    there that this user's Petal did not write (or that was changed since): one
    :class:`DesignError` names it. Then each file is written atomically, the files this kind of
    output wrote before and does not write now are removed if they are still what Petal wrote,
    and the marker is written last; nothing else is touched. The record is updated before the
    first file is written, so that a publish cut short (a full disk, a kill) leaves files the
    next publish recognises as Petal's.
    """
    folder = Path(folder)
    bad = [n for n in files if not is_plain_name(n) or n == MARKER]
    if bad:
        raise DesignError(f"{one_line(str(folder))}: {bad[0]!r} is not a plain file name")
    contents = {name: (Path(value).read_bytes() if isinstance(value, PurePath) else
                       value.encode("utf-8") if isinstance(value, str) else bytes(value))
                for name, value in files.items()}
    digests = {name: hashlib.sha256(data).hexdigest() for name, data in contents.items()}
    marker = dumps_json({"kind": kind, "files": sorted(contents), "sha256": digests,
                         "petal": petal_version}).encode("utf-8")
    targets = {**contents, MARKER: marker}
    record = _read_record(folder)
    foreign = _foreign_files(folder, targets, record)
    if foreign:
        changed = record is not None and foreign[0] in record["files"]
        why = ("was changed since Petal wrote it" if changed else
               "was not written by Petal (it is not in this user's record of the folder)")
        more = (f" (and {len(foreign) - 1} more: {', '.join(map(one_line, foreign[1:4]))}"
                f"{', …' if len(foreign) > 4 else ''})" if len(foreign) > 1 else "")
        raise DesignError(f"{one_line(str(folder / foreign[0]))}: exists and {why}{more}; "
                          "move it away first (Petal never overwrites a file it did not write, "
                          "even with --force)")
    st = os.stat(folder)
    state = {"folder": os.path.realpath(folder), "folder_id": [st.st_dev, st.st_ino],
             "kind": kind, "petal": petal_version,
             "files": dict(record["files"]) if record else {},
             "pending": {name: hashlib.sha256(data).hexdigest()
                         for name, data in targets.items()}}
    _write_record(folder, state)
    written = []
    for name, data in contents.items():
        written.append(atomic_write_bytes(folder / name, data))
    for name, entry in list(state["files"].items()):
        if name in targets:
            continue
        if not _written_by_petal(_file_facts(folder / name), name, record):
            del state["files"][name]       # changed or removed since: no longer Petal's
        elif isinstance(entry, dict) and entry.get("kind") == kind:
            os.unlink(folder / name)       # this output's own file, written no more
            del state["files"][name]
    atomic_write_bytes(folder / MARKER, marker)
    for name in targets:
        state["files"][name] = {**(_file_facts(folder / name) or {}), "kind": kind}
    state["pending"] = {}
    _write_record(folder, state)
    _forget_vanished_folders()
    return written

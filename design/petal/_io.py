"""Every file Petal writes and every output folder it owns (the escaping of strings for each
sink is :mod:`petal._escape`).

Writing: a file is written whole to a uniquely named temp file in the target's folder, created
exclusively (a link planted in a shared folder is never followed), fsynced, given the mode a new
file gets (``0o666 & ~umask``) and ``os.replace``-d onto the target, so readers see the old or
the new file and a symbolic link at the target is replaced, not followed. On any error,
:class:`KeyboardInterrupt` included, the temp file is removed.

Output folders: Petal never
deletes or overwrites what it did not write (:func:`prepare_output_folder`,
:func:`publish_files` and the marker file :data:`MARKER`).
"""

from __future__ import annotations

import dataclasses
import enum
import errno
import hashlib
import json
import math
import os
import shutil
import stat
import tempfile
from collections.abc import Iterator, Mapping
from contextlib import contextmanager, suppress
from pathlib import Path, PurePath
from typing import Any

import numpy as np

from ._escape import is_plain_name, one_line
from .errors import DesignError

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
    ``petal``), or ``None`` if there is none or it is not a regular, well-formed file."""
    try:
        fd = os.open(Path(folder) / MARKER, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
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


def prepare_output_folder(path: str | Path, kind: str, *, force: bool = False,
                          label: str | None = None, option: str = "--force") -> Path:
    """Make ``path`` ready for a Petal output of ``kind`` (nothing in it is changed).

    A missing folder is created (with parents); an empty one or a previous Petal output of the
    same ``kind`` is accepted; any other only with ``force``, else :class:`DesignError` starting
    with ``label`` (e.g. ``"-o fw"``; default the path) and naming ``option``."""
    path = Path(path)
    where = one_line(label if label is not None else str(path))
    with suppress(FileExistsError):
        path.mkdir(parents=True)
        return path
    if not path.is_dir():
        raise DesignError(f"{where}: exists and is not a folder")
    if force or not any(os.scandir(path)):
        return path
    marker = read_output_marker(path)
    if marker is not None and marker["kind"] == kind:
        return path
    what = (f"is a previous Petal {one_line(marker['kind'])} output, not {one_line(kind)}"
            if marker else f"is not a previous Petal {one_line(kind)} output")
    raise DesignError(f"{where}: folder is not empty and {what} "
                      f"(use {option} to write into it anyway)")


def _file_sha256(path: Path) -> str | None:
    """sha256 of a regular file (``None`` if it is missing, a link or not a regular file)."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    except OSError:
        return None
    with os.fdopen(fd, "rb") as f:
        if not stat.S_ISREG(os.fstat(f.fileno()).st_mode):
            return None
        return hashlib.file_digest(f, "sha256").hexdigest()


def publish_files(folder: str | Path, kind: str, files: Mapping[str, bytes | str | Path],
                  petal_version: str) -> list[Path]:
    """Write ``files`` (plain name -> bytes, UTF-8 text, or a file to copy) into ``folder``.

    Call :func:`prepare_output_folder` first. Each file is written atomically; files listed
    by the previous marker of this ``kind`` and absent now are removed if their content is
    still what Petal wrote; nothing else is touched. The marker is written last.
    """
    folder = Path(folder)
    bad = [n for n in files if not is_plain_name(n) or n == MARKER]
    if bad:
        raise DesignError(f"{one_line(str(folder))}: {bad[0]!r} is not a plain file name")
    previous = read_output_marker(folder)
    written, digests = [], {}
    for name, value in files.items():
        target = folder / name
        if isinstance(value, PurePath):
            with atomic_path(target) as tmp:
                shutil.copyfile(value, tmp)
        elif isinstance(value, str):
            atomic_write_text(target, value)
        else:
            atomic_write_bytes(target, bytes(value))
        written.append(target)
        digests[name] = _file_sha256(target)
    if previous is not None and previous["kind"] == kind:
        for name in set(previous["files"]) - set(files):
            recorded = previous.get("sha256", {}).get(name)
            if recorded is not None and _file_sha256(folder / name) == recorded:
                os.unlink(folder / name)
    atomic_write_text(folder / MARKER, dumps_json(
        {"kind": kind, "files": sorted(files), "sha256": digests, "petal": petal_version}))
    return written

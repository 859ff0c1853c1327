"""Every file Petal writes, every string it escapes, every output folder it owns.

Writing: a file is written whole to a uniquely named temp file in the target's folder, created
exclusively (a link planted in a shared folder is never followed), fsynced, given the mode a new
file gets (``0o666 & ~umask``) and ``os.replace``-d onto the target, so readers see the old or
the new file and a symbolic link at the target is replaced, not followed. On any error,
:class:`KeyboardInterrupt` included, the temp file is removed.

Escaping: one function per sink, each saying what it guarantees. Output folders: Petal never
deletes or overwrites what it did not write (:func:`prepare_output_folder`,
:func:`publish_files` and the marker file :data:`MARKER`).
"""

from __future__ import annotations

import dataclasses
import enum
import errno
import hashlib
import html
import json
import math
import os
import re
import shutil
import stat
import tempfile
from collections.abc import Iterator, Mapping
from contextlib import contextmanager, suppress
from pathlib import Path, PurePath
from typing import Any

import numpy as np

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


# Escaping, one function per sink
def _visible(ch: str) -> str:
    """A character written with plain printable ASCII: ``<U+00E9>``."""
    return f"<U+{ord(ch):04X}>"


def c_comment(text: str) -> str:
    """``text`` made safe inside a one-line C ``/* ... */`` comment, for any input.

    Guarantees: the result is printable ASCII only, with no backslash, no ``*/``, no ``/*``
    and no ``??`` (so no trigraph, no line splice, no nested-comment warning under
    ``-std=c99 -Wall -Wextra -Werror -pedantic``). Every other character, and the second
    character of such a pair, is written as ``<U+XXXX>``; plain ASCII text is unchanged.
    """
    out: list[str] = []
    prev = ""
    for ch in text:
        keep = " " <= ch <= "~" and ch != "\\" and prev + ch not in ("*/", "/*", "??")
        piece = ch if keep else _visible(ch)
        out.append(piece)
        prev = piece[-1]
    return "".join(out)


_XML_ILLEGAL = re.compile(r"[^\t\n\r\x20-\uD7FF\uE000-\uFFFD\U00010000-\U0010FFFF]")
_HTML_ILLEGAL = re.compile(r"[^\t\n\f\r\x20-\x7E\xA0-\uD7FF\uE000-\uFFFD\U00010000-\U0010FFFF]")
_XML_TEXT = {"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&apos;", "\r": "&#13;"}
_XML_ATTR = {**_XML_TEXT, "\t": "&#9;", "\n": "&#10;"}


def _xml_escape(text: str, table: dict[str, str]) -> str:
    text = _XML_ILLEGAL.sub(lambda m: _visible(m.group()), text)
    return "".join(table.get(ch, ch) for ch in text)


def xml_text(text: str) -> str:
    """``text`` as XML 1.0 character data: ``& < > " '`` as entities, CR as ``&#13;`` (kept
    through end-of-line normalisation), characters XML 1.0 forbids (controls but tab, LF, CR;
    lone surrogates; U+FFFE, U+FFFF) as ``<U+XXXX>``. Parsers read back ``text`` exactly when it
    has no forbidden character."""
    return _xml_escape(text, _XML_TEXT)


def xml_attr(text: str) -> str:
    """``text`` as a double-quoted XML attribute value, quotes included (like
    ``xml.sax.saxutils.quoteattr``): :func:`xml_text` plus tab and LF as character references,
    so attribute-value normalisation leaves them intact."""
    return '"' + _xml_escape(text, _XML_ATTR) + '"'


def html_text(text: str) -> str:
    """``text`` as HTML text or a quoted attribute value: ``html.escape(quote=True)``, with
    control characters (other than tab, LF, FF, CR), DEL, C1 controls, lone surrogates and
    U+FFFE/U+FFFF written visibly as ``<U+XXXX>``."""
    return html.escape(_HTML_ILLEGAL.sub(lambda m: _visible(m.group()), text), quote=True)


def short_repr(value: Any, limit: int = 60) -> str:
    """``repr(value)`` for a one-line message, cut to about ``limit`` characters. An integer
    beyond 10³⁰ is named, not printed (Python refuses to print one of over 4300 digits)."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**30:
        return "a huge integer"
    text = one_line(repr(value))
    return text if len(text) <= limit else f"{text[:limit - 5]}...{text[-3:]}"


def one_line(text: str) -> str:
    """``text`` for a one-line message: unprintable characters (newlines too) as ``<U+XXXX>``."""
    return "".join(ch if ch.isprintable() else _visible(ch) for ch in text)


# C identifiers and file names

C_RESERVED = frozenset("""
    auto break case char const continue default do double else enum extern float for goto if
    inline int long register restrict return short signed sizeof static struct switch typedef
    union unsigned void volatile while _Bool _Complex _Imaginary
    bool true false complex imaginary main errno assert NULL EOF NAN INFINITY HUGE_VAL I
    size_t int32_t uint32_t int64_t uint64_t float_t double_t stdin stdout stderr
    abs exit abort malloc calloc realloc free memcpy memset printf
    sin cos tan asin acos atan atan2 sinh cosh tanh asinh acosh atanh exp exp2 expm1 log log2
    log10 log1p sqrt cbrt pow hypot fabs fmin fmax fmod floor ceil round trunc copysign
""".split())
"""C99 keywords, standard macros, types and library functions a generated prefix must not be."""

_C_PREFIX = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,62}")


def _collides(prefix: str) -> bool:
    return prefix.lower() == "petal" or prefix.lower().startswith("petal_")


def check_c_prefix(prefix: str, where: str) -> str:
    """``prefix`` if it is safe as the prefix of generated C names and file names.

    Raises :class:`DesignError` (one line naming ``where`` and the value) unless ``prefix``
    matches ``[A-Za-z][A-Za-z0-9_]{0,62}`` (so no leading underscore, which the C standard
    reserves before an uppercase letter or another underscore), is not in :data:`C_RESERVED`,
    and is neither ``petal`` nor starts with ``petal_`` in any case.
    """
    if not isinstance(prefix, str) or not _C_PREFIX.fullmatch(prefix):
        problem = "is not a C prefix (a letter, then up to 62 letters, digits or underscores)"
    elif prefix in C_RESERVED:
        problem = "is a reserved C keyword or standard library name"
    elif _collides(prefix):
        problem = "collides with the Petal runtime's own symbols (petal_*, PETAL_*)"
    else:
        return prefix
    raise DesignError(f"{one_line(where)}: {prefix!r} {problem}")


def default_c_prefix(name: str) -> str:
    """A valid C prefix derived from a design name: non-identifier characters become ``_``,
    a leading digit or underscore gets ``d_``, at most 63 characters; a reserved result gets
    ``_design`` appended and a collision with the runtime (``petal``, ``petal_*``) gets ``d_``
    prepended. :func:`check_c_prefix` accepts the result for any input."""
    prefix = re.sub(r"[^A-Za-z0-9_]", "_", name) or "design"
    if not prefix[0].isalpha():
        prefix = "d_" + prefix
    prefix = prefix[:63]
    if prefix in C_RESERVED:
        prefix = prefix[:56] + "_design"
    if _collides(prefix):
        prefix = ("d_" + prefix)[:63]
    return prefix


_DEVICES = {"CON", "PRN", "AUX", "NUL", *(f"{d}{i}" for d in ("COM", "LPT") for i in range(10))}


def safe_file_stem(text: str) -> str:
    """A file-name stem from a design name: only ``[A-Za-z0-9._-]``, no leading ``.`` or
    ``-`` (no hidden file, no option look-alike), no trailing ``.``, at most 80 characters,
    never empty, ``.``, ``..`` or a Windows device name."""
    stem = re.sub(r"[^A-Za-z0-9._-]+", "_", text).lstrip(".-")[:80].rstrip(".")
    if not stem:
        return "design"
    if stem.split(".")[0].upper() in _DEVICES:
        stem = ("_" + stem)[:80].rstrip(".")
    return stem


def is_plain_name(name: str) -> bool:
    """Whether ``name`` is a plain file name inside a folder: not empty, ``.`` or ``..``, no
    path separator, no NUL."""
    return (isinstance(name, str) and name not in ("", ".", "..")
            and not any(c in name for c in "/\\\0"))


# Output folders Petal owns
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

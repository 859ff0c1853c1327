"""Stand-ins for modules the rest of Petal is growing concurrently (``petal._io``,
``petal._version``, ``petal.spec``, ``petal.loader``).

Each helper imports the real thing first and falls back to a local equivalent only when it is
missing, so the sweeps package and its tests run on either tree. Once the real modules exist the
fallbacks can go; nothing outside this module refers to them.
"""

from __future__ import annotations

import functools
import os
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

_XML_FORBIDDEN = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\ufffe\uffff]")


def xml_text(text: str) -> str:
    """``text`` escaped for XML character data."""
    try:
        from .._io import xml_text as real
    except ImportError:
        from xml.sax.saxutils import escape

        return escape(_XML_FORBIDDEN.sub("\ufffd", str(text)))
    return real(text)


def xml_attr(text: str) -> str:
    """``text`` as a double-quoted XML attribute value, quotes included (like
    ``xml.sax.saxutils.quoteattr``)."""
    try:
        from .._io import xml_attr as real
    except ImportError:
        from xml.sax.saxutils import escape

        clean = _XML_FORBIDDEN.sub("\ufffd", str(text))
        return '"' + escape(clean, {'"': "&quot;", "'": "&apos;", "\n": "&#10;", "\r": "&#13;",
                                    "\t": "&#9;"}) + '"'
    return real(text)


def one_line(text: str) -> str:
    """``text`` for a one-line terminal message: unprintable characters as ``<U+XXXX>``."""
    try:
        from .._io import one_line as real
    except ImportError:
        return "".join(ch if ch.isprintable() else f"<U+{ord(ch):04X}>" for ch in str(text))
    return real(text)


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` whole or not at all: a unique temp file in the target folder,
    opened exclusively, then ``os.replace``."""
    try:
        from .._io import atomic_write_bytes as real
    except ImportError:
        real = None
    if real is not None:
        return real(path, data)
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    """:func:`atomic_write_bytes` for UTF-8 text."""
    try:
        from .._io import atomic_write_text as real
    except ImportError:
        return atomic_write_bytes(path, text.encode("utf-8"))
    return real(path, text)


def petal_version() -> str:
    """The installed Petal version."""
    try:
        from .._version import __version__
    except ImportError:
        from importlib.metadata import PackageNotFoundError, version

        try:
            return version("petal")
        except PackageNotFoundError:
            return "unknown"
    return __version__


@dataclass(frozen=True)
class _InitialState:
    positions: np.ndarray
    headings: np.ndarray
    speeds: np.ndarray
    turn_rates: np.ndarray


@functools.cache
def _initial_state_class() -> type:
    try:
        from ..spec import InitialState
    except ImportError:
        return _InitialState
    return InitialState


def initial_state(positions: np.ndarray, headings: np.ndarray, speeds: np.ndarray,
                  turn_rates: np.ndarray) -> Any:
    """A ``petal.spec.InitialState`` (p(0), θ(0), v(0), θ̇(0) per robot)."""
    return _initial_state_class()(positions, headings, speeds, turn_rates)


def load_design(name_or_path: str) -> Any:
    """A design from a preset name or a TOML file (the loader's ``load``)."""
    try:
        from ..loader import load
    except ImportError:
        from ..design import load
    return load(name_or_path)


def design_from_source(source: dict) -> Any:
    """A design from design-file data (the loader's ``from_dict``)."""
    try:
        from ..loader import from_dict
    except ImportError:
        from ..design import from_dict
    return from_dict(source)

"""The design key of a host library: found in the build cache before anything is derived.

A host library (:func:`petal.codegen.host.build`, the measuring library of
:mod:`petal.codegen.measuring`, the onboard team's) has two build-cache keys. Its *content key*
(:func:`petal.native.compiler.cached_library`) is the sha256 of the generated C, known only once
the law has been derived with CasADi and printed; its *design key*, :func:`design_key`, is the
sha256 of everything that generated C is made from, known before any of it:

* the design: every field of the validated, frozen :class:`~petal.design.Design` (gains, law,
  robots, potential, topology, simulation, ...; a copy made by ``replace`` is keyed by what it
  holds, not by the file it came from) and its fingerprint (the sha256 of its canonical source);
* the build's own inputs: the kind of library (host, measuring, onboard), the precision, the
  simulated robots and integrated state, the measuring library's lanes and lifted plant, ...;
* Petal itself: its version and the sha256 of its own source files (the package's modules and
  templates, the C runtime), hashed once per process, so that an edited checkout never meets a
  library built by the code before the edit (the version alone would not tell);
* what derives and prints the code: the versions of CasADi, NumPy and SymPy and of Python;
* the compiler: its name, ``cc --version``, the flags, and for a build tuned to this CPU the
  CPU's identity (:func:`petal.native.compiler.native_flags`).

On a hit the library is loaded without deriving the law or generating any C; on a miss it is
derived, generated, found or compiled by its content key (so designs whose code is the same
still share one compile) and recorded under its design key too
(:func:`petal.native.compiler.keyed_library`). A value the key does not know how to write
(:class:`Unkeyable`) leaves the design key out: the build then goes by its content key alone,
as before, never by a key that could miss a difference.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import json
import subprocess
import sys
from functools import cache
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np

from .._version import __version__
from ..design import Design
from ..native import compiler
from ..native.runtime_files import runtime_dir

PACKAGE = Path(__file__).resolve().parents[1]
"""The ``petal`` package folder whose files :func:`petal_sources` hashes."""
_SKIPPED_FIELDS = frozenset({"source", "rebuild"})   # a Design's: the fingerprint; the loader
KEYED = True
"""False: every build goes by its content key alone. The key knows Petal's files, not what a
process changes in memory; the test suite turns it off for a test that patches Petal (a
seeded fault, tests/conftest.py), which must not load the library its unpatched code built."""


class Unkeyable(TypeError):
    """A value :func:`canonical` cannot write exactly (the build then goes by content)."""


def canonical(value: Any) -> Any:
    """``value`` as JSON data that two values share only if they are equal: a dataclass as its
    class name and fields, an array as its dtype, shape and the sha256 of its bytes, floats
    exactly (JSON's shortest round-trip form). Raises :class:`Unkeyable` for anything else."""
    if value is None or isinstance(value, bool | int | str):
        return value
    if isinstance(value, float):
        return ["float", repr(float(value))]   # also nan, inf and -0.0, exactly
    if isinstance(value, enum.Enum):
        return ["enum", type(value).__qualname__, value.name]
    if isinstance(value, np.generic):
        return canonical(value.item())
    if isinstance(value, np.ndarray):
        if value.dtype == object:
            return ["array", list(value.shape), [canonical(v) for v in value.ravel()]]
        data = np.ascontiguousarray(value)
        return ["ndarray", data.dtype.str, list(data.shape),
                hashlib.sha256(data.tobytes()).hexdigest()]
    if isinstance(value, list | tuple):
        return [type(value).__name__, [canonical(v) for v in value]]
    if isinstance(value, dict):
        items = [(json.dumps(canonical(k), sort_keys=True), canonical(v))
                 for k, v in value.items()]
        return ["dict", [list(item) for item in sorted(items, key=lambda item: item[0])]]
    if isinstance(value, frozenset | set):
        return ["set", sorted(json.dumps(canonical(v), sort_keys=True) for v in value)]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return [type(value).__module__ + "." + type(value).__qualname__,
                {f.name: canonical(getattr(value, f.name)) for f in dataclasses.fields(value)
                 if not (isinstance(value, Design) and f.name in _SKIPPED_FIELDS)}]
    raise Unkeyable(f"build key: cannot key a {type(value).__qualname__}")


@cache
def petal_sources() -> str:
    """sha256 of Petal's own files: every file of the ``petal`` package (modules, templates,
    presets; not ``__pycache__``) and of the C runtime, with their paths (once per process)."""
    h = hashlib.sha256(__version__.encode() + b"\0")
    for label, root in (("petal", PACKAGE), ("runtime", runtime_dir())):
        for path in sorted(root.rglob("*")):
            if path.is_file() and "__pycache__" not in path.parts and path.suffix != ".pyc":
                h.update(f"{label}/{path.relative_to(root).as_posix()}\0".encode())
                h.update(hashlib.sha256(path.read_bytes()).digest())
    return h.hexdigest()


def _version(name: str) -> str:
    try:
        return version(name)
    except PackageNotFoundError:
        return ""


@cache
def toolchain(cc: str) -> tuple[str, ...]:
    """What derives, prints and compiles the code, beyond Petal: the versions of CasADi,
    NumPy, SymPy and Python, and the compiler's name and ``--version`` (once per process;
    empty when it cannot be run: the build then fails on its own)."""
    import casadi

    try:
        proc = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30)
        compiler = proc.stdout if proc.returncode == 0 else ""
    except (OSError, subprocess.SubprocessError):
        compiler = ""
    return (casadi.__version__, np.__version__, _version("sympy"), sys.version, cc,
            hashlib.sha256(compiler.encode()).hexdigest())


def design_key(kind: str, design: Design, *, tuned: bool = False, **inputs: Any) -> str | None:
    """The design key (module docstring) of the library of ``kind`` built from ``design`` with
    the build's ``inputs`` (precision, robots, state, extra flags, ...; any value
    :func:`canonical` writes); ``tuned``: compiled for this CPU (its identity enters the key).
    None when some value cannot be keyed (:class:`Unkeyable`) or :data:`KEYED` is off: the
    caller builds by content alone."""
    if not KEYED:
        return None
    flags = [compiler.COMPILER, *compiler.WARNINGS, *compiler.HOST_FLAGS]
    try:
        content = json.dumps(
            ["petal-design-key", kind, petal_sources(), toolchain(compiler.COMPILER), flags,
             list(compiler.native_flags()) if tuned else None, design.fingerprint(),
             canonical(design), {name: canonical(v) for name, v in sorted(inputs.items())}],
            sort_keys=True, separators=(",", ":"))
    except Unkeyable:
        return None
    return hashlib.sha256(content.encode()).hexdigest()[:32]

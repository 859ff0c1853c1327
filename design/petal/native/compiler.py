"""Compiling C and publishing what was built: the one helper of every build Petal makes.

* :func:`compile_shared` compiles sources with the runtime into a host shared library (the
  runtime's objects from the build cache, :func:`runtime_object`), and :func:`cached_library`
  finds such a library in the build cache by the sha256 of everything that goes into it
  (the sources without their banners, the runtime files, the compiler and its flags), compiling
  it on a miss (:func:`petal.cache.cached_build` checks the cache's owner and mode and the
  library's sha256 before anything is loaded); :func:`keyed_library` finds it first by its
  design key (:mod:`petal.codegen.build_key`), before the law is derived or any C generated;
* :func:`build_and_publish` builds into a private temporary folder and publishes the result into
  an output folder only when the build succeeded: a failed build leaves nothing, not even an
  empty folder, and a non-empty folder Petal does not own is refused before anything is
  compiled (:func:`petal._io.prepare_output_folder`). The host build's ``-o``
  (:func:`petal.codegen.host.build`), the Cortex-M4F library and the QEMU test image
  (:mod:`petal.target`) publish through it.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from collections.abc import Callable, Mapping, Sequence
from functools import cache
from pathlib import Path

from .._escape import one_line
from .._io import prepare_output_folder, publish_files
from .._version import __version__
from ..cache import cached_build, cached_entry
from ..errors import BuildError, ToolchainError
from .runtime_files import RUNTIME_SOURCES, runtime_dir

WARNINGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wdouble-promotion"]
HOST_FLAGS = ["-O2", "-fPIC", "-ffp-contract=off", "-fno-fast-math"]
COMPILER = "cc"
"""The C compiler of host builds (:mod:`petal.simulation.backend` looks for it on PATH)."""


@cache
def native_flags(cc: str = COMPILER) -> tuple[tuple[str, ...], str]:
    """(flags, identity) that tune a build to this machine's CPU: ``-O3 -march=native`` and
    the compiler's account of what native means here (``cc -march=native -Q --help=target``),
    which goes into the build-cache key so that a cache shared by different machines (a
    cluster's home folder) never hands one CPU's library to another. ``((), "")`` when the
    compiler cannot report it (no ``-march=native``, or not GCC's ``--help=target``).
    Contraction stays off (``-ffp-contract=off``), so the results are the same bits as the
    ``-O2`` build's (tests/sweeps/test_tuned_build.py)."""
    try:
        proc = subprocess.run([cc, "-march=native", "-Q", "--help=target"],
                              capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return (), ""
    if proc.returncode != 0 or not proc.stdout:
        return (), ""
    return ("-O3", "-march=native"), hashlib.sha256(proc.stdout.encode()).hexdigest()


def run_compiler(cmd: list[str], cc: str = COMPILER) -> None:
    """Run a host compiler command; a missing compiler is a :class:`ToolchainError`, a failed
    compile a :class:`BuildError` naming its first error line."""
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True)
    except FileNotFoundError:
        raise ToolchainError(f"{cc}: C compiler not found (install gcc or clang)") from None
    except OSError as exc:   # a full disk, a compiler that cannot be run
        raise BuildError(f"C build: cannot run {cc!r}: {exc.strerror or exc}") from None
    if proc.returncode != 0:
        lines = proc.stderr.strip().splitlines() or [""]
        first = next((ln for ln in lines if "error" in ln), lines[-1])
        raise BuildError(f"C build failed ({cc} exit {proc.returncode}): {one_line(first)}")


def runtime_object(name: str, flags: list[str], cc: str = COMPILER) -> Path:
    """The object of runtime source ``name`` compiled with ``flags`` (which define
    ``PETAL_REAL``), from the build cache: it reads only the runtime's own headers, so every
    design's library links the same object, compiled once."""
    rt = runtime_dir()
    h = hashlib.sha256(b"petal-runtime-object\0" + name.encode() + b"\0")
    for path in [rt / name, *sorted(rt.glob("*.h"))]:
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    h.update(" ".join([cc, *flags]).encode())
    obj = Path(name).with_suffix(".o").name

    def compile_object(folder: Path) -> Path:
        run_compiler([cc, *flags, f"-I{rt}", "-c", str(rt / name), "-o", str(folder / obj)], cc)
        return folder / obj

    return cached_build(h.hexdigest()[:32], {}, compile_object)


def compile_shared(files: Mapping[str, bytes | str], sources: Sequence[str], library: str,
                   precision: str, out_dir: Path, extra_flags: Sequence[str] = (),
                   cc: str = COMPILER,
                   runtime_sources: tuple[str, ...] = ("petal_stepper.c",)) -> Path:
    """Write ``files`` (name -> content) into ``out_dir`` and compile the ``sources`` among
    them with the runtime's ``runtime_sources`` (their objects from the build cache) into
    ``out_dir/<library>``, a shared library of real type ``precision``."""
    for name, data in files.items():
        (out_dir / name).write_bytes(data.encode() if isinstance(data, str) else data)
    flags = [*WARNINGS, *HOST_FLAGS, *extra_flags, f"-DPETAL_REAL={precision}"]
    objects = [runtime_object(name, flags, cc) for name in runtime_sources]
    lib = out_dir / library
    run_compiler([cc, *flags, f"-I{runtime_dir()}", f"-I{out_dir}", "-shared", "-o", str(lib),
                  *(str(out_dir / name) for name in sources), *map(str, objects), "-lm"], cc)
    return lib


def without_banner(text: str) -> str:
    """Generated text without its leading comment (it names the design and its hash, and no
    compiled byte depends on it): the build-cache key is the code, so a design change that
    leaves the code alone (``--set simulation.record_every=10``) reuses the build."""
    return text.split("*/\n", 1)[1] if text.startswith("/*") and "*/\n" in text else text


def cached_library(generated: Mapping[str, str], extra: Mapping[str, str], sources: Sequence[str],
                   library: str, precision: str,
                   runtime_files: tuple[str, ...] = RUNTIME_SOURCES, salt: bytes = b"",
                   tuned: bool = False, flags: tuple[str, ...] = ()) -> Path:
    """The library of the ``generated`` files and the ``extra`` sources (compiling
    ``sources`` among them) with the ``runtime_files`` (headers and the ``.c`` files compiled
    in), from the build cache, compiled on a miss with ``flags`` added. The key is the sha256
    of everything that goes in: the generated files without their banners, the extra sources,
    the runtime files, the compiler flags (``tuned``: :func:`native_flags` and the CPU they
    describe) and ``salt``."""
    native, cpu = native_flags() if tuned else ((), "")
    flags = (*native, *flags)
    h = hashlib.sha256(salt)
    for name in sorted(generated):
        h.update(name.encode() + b"\0" + without_banner(generated[name]).encode() + b"\0")
    for name, text in extra.items():
        h.update(name.encode() + b"\0" + text.encode() + b"\0")
    for name in runtime_files:
        h.update((runtime_dir() / name).read_bytes())
    h.update(" ".join([*WARNINGS, *HOST_FLAGS, *flags, *([cpu] if cpu else []),
                       precision]).encode())
    return cached_build(h.hexdigest()[:32], {}, lambda folder: compile_shared(
        {**generated, **extra}, sources, library, precision, folder, extra_flags=flags,
        runtime_sources=tuple(name for name in runtime_files if name.endswith(".c"))))


def keyed_library(key: str | None, build: Callable[[], Path]) -> Path:
    """The library of build-cache entry ``key``, a design key (:mod:`petal.codegen.build_key`),
    found without deriving or generating anything; on a miss ``build()`` derives, generates
    and finds or compiles it by its content (:func:`cached_library`), and the library is
    recorded under ``key`` too: hard-linked (else copied) into the new entry, whose manifest
    records its own sha256 and is checked on every lookup as any entry's. ``key`` None (a
    design the key cannot write): ``build()`` alone."""
    if key is None:
        return build()
    found = cached_entry(key)
    if found is not None:
        return found
    library = build()

    def record(folder: Path) -> Path:
        target = folder / library.name
        try:
            os.link(library, target, follow_symlinks=False)
        except OSError:   # another file system, or no hard links: a copy
            shutil.copyfile(library, target, follow_symlinks=False)
        return target

    return cached_build(key, {}, record)


def build_and_publish(out_dir: str | Path, kind: str,
                      build: Callable[[Path], Mapping[str, Path] | None], *,
                      force: bool = False, label: str | None = None) -> Path:
    """Run ``build(folder)`` in a private temporary folder and publish what it built into
    ``out_dir`` (an output of ``kind``, :func:`petal._io.publish_files`): the files it returns
    (name -> path), or every file it left in the folder when it returns None. ``out_dir`` is
    checked before the build (a non-empty folder that is not a previous output of ``kind`` is
    refused unless ``force``) and created only after it succeeded, so a failed build leaves no
    folder behind. Returns the output folder."""
    label = f"-o {out_dir}" if label is None else label
    if Path(out_dir).exists():
        prepare_output_folder(out_dir, kind, force=force, label=label)
    tmp = Path(tempfile.mkdtemp(prefix=f"petal-{kind}-"))
    try:
        built = build(tmp)
        folder = prepare_output_folder(out_dir, kind, force=force, label=label)
        files = built if built is not None else {p.name: p for p in sorted(tmp.iterdir())
                                                  if p.is_file()}
        publish_files(folder, kind, files, __version__)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)   # our own temporary folder
    return Path(folder)

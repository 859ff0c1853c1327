"""The firmware product: the float controller, its plant model and the runtime's stepper
compiled for the Cortex-M4F into a static library with its headers.

This is what a firmware project links (``lib<prefix>.a`` with ``<prefix>.h``,
``<prefix>_model.h``, ``petal.h`` and ``petal_config.h``): no start-up, no harness, no test
vectors, so building it needs no simulation. The test image that ``petal target-check`` runs
on QEMU is :mod:`.firmware`.
"""

from __future__ import annotations

import re
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

from .._io import prepare_output_folder, publish_files
from .._version import __version__
from ..codegen import CodegenOptions, generate
from ..design import Design
from ..errors import BuildError
from ..host import runtime_dir
from .toolchain import Toolchain, compile_float_objects, find_toolchain, run_tool

LIBRARY_KIND = "cortex-m4-library"
"""The kind recorded in a library output folder's marker (see :mod:`petal._io`)."""
HEAP_ROUTINES = re.compile(r"\b_?(malloc|calloc|realloc|free|sbrk)(_r)?\b")


@dataclass(frozen=True)
class FirmwareLibrary:
    """A built library: the archive, its headers and the symbols it defines."""

    archive: Path
    headers: tuple[Path, ...]
    prefix: str
    defined: frozenset[str]


def build_library(design: Design, folder: str | Path, toolchain: Toolchain | None = None, *,
                  force: bool = False, label: str | None = None) -> FirmwareLibrary:
    """Compile the float controller, model and stepper for the M4F into ``folder``.

    Built in a private temporary folder, then published file by file (Petal writes only its
    own files and refuses a non-empty folder that is not a previous library output unless
    ``force``). A library that would call a heap routine is refused (:class:`BuildError`).
    """
    tc = toolchain or find_toolchain()
    folder = Path(folder).resolve()
    prepare_output_folder(folder, LIBRARY_KIND, force=force,
                          label=label if label is not None else f"-o {folder}")
    code = generate(design, CodegenOptions(precision="float"))
    prefix = code.prefix
    rt = runtime_dir()
    tmp = Path(tempfile.mkdtemp(prefix="petal-library-"))
    try:
        code.write(tmp)
        objects = compile_float_objects(
            tc, (tmp / f"{prefix}.c", tmp / f"{prefix}_model.c", rt / "petal_stepper.c"),
            (rt, tmp), tmp)
        archive = tmp / f"lib{prefix}.a"
        run_tool([tc.ar, "rcs", str(archive), *map(str, objects)], cwd=tmp)
        symbols = run_tool([tc.nm, "--defined-only", str(archive)])
        undefined = run_tool([tc.nm, "--undefined-only", str(archive)])
        heap = sorted(set(m.group(0) for m in HEAP_ROUTINES.finditer(undefined)))
        if heap:
            raise BuildError(f"cortex-m4 library: calls heap routines {', '.join(heap)}")
        shutil.copy(rt / "petal.h", tmp / "petal.h")
        headers = sorted(p.name for p in tmp.iterdir() if p.suffix == ".h")
        publish_files(folder, LIBRARY_KIND, {name: tmp / name for name in
                                             [archive.name, *headers]}, __version__)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)   # our own temporary folder
    defined = frozenset(line.split()[-1] for line in symbols.splitlines()
                        if len(line.split()) == 3)
    return FirmwareLibrary(folder / archive.name, tuple(folder / h for h in headers), prefix,
                           defined)

"""The firmware product: the float controller, its plant model and the runtime's stepper
compiled for the Cortex-M4F into a static library with its headers.

This is what a firmware project links (``lib<prefix>.a`` with ``<prefix>.h``,
``<prefix>_model.h``, ``petal.h`` and ``petal_config.h``): no start-up, no harness, no test
vectors, so building it needs no simulation. Beside it, a ``CMakeLists.txt`` imports the archive
as the target ``<prefix>`` for a firmware's CMake project, and a ``README.md`` states the ABI,
the flags and what the caller must honour (:mod:`petal.codegen.c_contract`). The runtime is the
generated folder's copy, compiled with its ``petal_config.h``: its functions carry the prefix
(``<prefix>_petal_rk4_step``), so two such libraries link into one firmware. The test image
that ``petal target-check`` runs on QEMU is :mod:`.firmware`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from ..codegen import CodegenOptions, generate
from ..codegen.c_contract import readme_section
from ..codegen.c_folder import (
    CMAKE_MINIMUM,
    CONFIG_HEADER,
    CodeInfo,
    abi_section,
    banner_section,
    runtime_names_text,
)
from ..codegen.templating import render
from ..design import Design
from ..errors import BuildError
from ..native.compiler import build_and_publish
from .toolchain import (
    ARCH_FLAGS,
    CFLAGS,
    Toolchain,
    compile_float_objects,
    find_toolchain,
    run_tool,
)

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
                  force: bool = False, label: str | None = None,
                  onboard: bool = False, form: str = "straight") -> FirmwareLibrary:
    """Compile the float controller, model and stepper for the M4F into ``folder``; with
    ``onboard`` also the per-robot step ``<prefix>_robot.c`` and its header
    (:func:`petal.codegen.onboard_c.generate_onboard`, ``petal build --onboard``).

    Built in a private temporary folder, then published file by file
    (:func:`petal.native.compiler.build_and_publish`: Petal writes only its own files, refuses
    a non-empty folder that is not a previous library output unless ``force``, and creates no
    folder when the build fails). A library that would call a heap routine is refused
    (:class:`BuildError`). ``form``: the controller's C (``CodegenOptions.form``: the
    straight line, the structured form's tables and kernels, or auto); a design the structured
    form does not carry is refused in one line before anything is built.
    """
    from .firmware import check_form

    check_form(design, form)
    options = CodegenOptions(precision="float", form=form)
    tc = toolchain or find_toolchain()
    if onboard:
        from ..codegen.onboard_c import generate_onboard

        network = getattr(design, "network", None)
        code = generate_onboard(design, options,
                                age=None if network is None else network.max_age)
    else:
        code = generate(design, options)
    prefix = code.prefix
    sources = [f"{prefix}.c", f"{prefix}_model.c", "petal_stepper.c"]
    if onboard:
        sources.append(f"{prefix}_robot.c")
    archive = f"lib{prefix}.a"
    defined: set[str] = set()

    def compile_into(tmp: Path) -> dict[str, Path]:
        code.write(tmp)   # the generated folder: its runtime copy and petal_config.h
        objects = compile_float_objects(tc, tuple(tmp / name for name in sources), (tmp,), tmp,
                                        defines=())
        run_tool([tc.ar, "rcs", str(tmp / archive), *map(str, objects)], cwd=tmp)
        symbols = run_tool([tc.nm, "--defined-only", str(tmp / archive)])
        undefined = run_tool([tc.nm, "--undefined-only", str(tmp / archive)])
        heap = sorted(set(m.group(0) for m in HEAP_ROUTINES.finditer(undefined)))
        if heap:
            raise BuildError(f"cortex-m4 library: calls heap routines {', '.join(heap)}")
        defined.update(line.split()[-1] for line in symbols.splitlines()
                       if len(line.split()) == 3)
        (tmp / "CMakeLists.txt").write_text(library_cmake(prefix, code.info))
        (tmp / "README.md").write_text(library_readme(prefix, code.info))
        headers.extend(sorted(p.name for p in tmp.iterdir() if p.suffix == ".h"))
        return {name: tmp / name for name in [archive, *headers, "CMakeLists.txt",
                                               "README.md"]}

    headers: list[str] = []
    folder = build_and_publish(Path(folder).resolve(), LIBRARY_KIND, compile_into, force=force,
                               label=label)
    return FirmwareLibrary(folder / archive, tuple(folder / h for h in headers), prefix,
                           frozenset(defined))


def library_cmake(prefix: str, info: CodeInfo) -> str:
    """The library folder's CMakeLists.txt: ``lib<prefix>.a`` imported as the target
    ``<prefix>`` (headers and libm with it) for a firmware project's ``add_subdirectory``."""
    return render("library_CMakeLists.txt.in", {
        "version": info.petal_version, "sha16": info.design_sha256[:16], "prefix": prefix,
        "arch_flags": " ".join(ARCH_FLAGS), "cmake_minimum": CMAKE_MINIMUM})


def library_readme(prefix: str, info: CodeInfo) -> str:
    """The library folder's README.md: the files, how to link, the flags, the ABI and what the
    caller must honour."""
    return render("library_README.md.in", {
        "banner_section": banner_section(prefix, info, "petal build --target cortex-m4"),
        "prefix": prefix, "P": prefix.upper(), "config_header": CONFIG_HEADER,
        "compile_flags": " ".join([*ARCH_FLAGS, *CFLAGS]), "arch_flags": " ".join(ARCH_FLAGS),
        "abi_section": abi_section(prefix, info),
        "contract_section": readme_section(info.contract),
        "runtime_names": runtime_names_text(prefix)})

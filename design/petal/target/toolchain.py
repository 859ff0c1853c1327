"""The ARM cross toolchain and QEMU: found on PATH, run with one-line errors."""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from ..errors import ToolchainError
from ..native.compiler import WARNINGS

ARCH_FLAGS = ["-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16"]


CFLAGS = [*WARNINGS, "-O2", "-g", "-ffp-contract=off", "-fno-fast-math", "-ffunction-sections",
          "-fdata-sections", "-fstack-usage", "-fno-common"]


QEMU_MACHINE = ["-machine", "mps2-an386", "-cpu", "cortex-m4", "-nographic", "-monitor", "none",
                "-serial", "none", "-semihosting-config", "enable=on,target=native",
                "-icount", "shift=0"]


@dataclass(frozen=True)
class Toolchain:
    """Paths of the tools: the cross compiler and binutils, and QEMU."""

    gcc: str
    nm: str
    objdump: str
    size: str
    qemu: str
    ar: str = "arm-none-eabi-ar"


def find_toolchain() -> Toolchain:
    """The ARM cross tools and QEMU on PATH, or a :class:`ToolchainError` naming what is
    missing (install: ``apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi
    qemu-system-arm``)."""
    names = {"gcc": "arm-none-eabi-gcc", "nm": "arm-none-eabi-nm",
             "objdump": "arm-none-eabi-objdump", "size": "arm-none-eabi-size",
             "qemu": "qemu-system-arm", "ar": "arm-none-eabi-ar"}
    found = {k: shutil.which(v) for k, v in names.items()}
    missing = [names[k] for k, v in found.items() if v is None]
    if missing:
        raise ToolchainError(f"cortex-m4 target: {', '.join(missing)} not found (apt-get install "
                             "gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm)")
    return Toolchain(**found)


def compile_float_objects(tc: Toolchain, sources: Sequence[Path], include_dirs: Sequence[Path],
                          folder: Path, defines: Sequence[str] = ("PETAL_REAL=float",)
                          ) -> list[Path]:
    """Compile each C source for the M4F (float build, :data:`ARCH_FLAGS`, :data:`CFLAGS`,
    ``-D`` of each of ``defines``; none: a generated folder's ``petal_config.h`` gives the real
    type and the runtime's prefixed names) into ``folder``; the object files, in the order of
    ``sources``."""
    objects = []
    for src in sources:
        obj = folder / (src.stem + ".o")
        run_tool([tc.gcc, *ARCH_FLAGS, *CFLAGS, *(f"-D{d}" for d in defines),
                  *(f"-I{d}" for d in include_dirs), "-c", str(src), "-o", str(obj)],
                 cwd=folder)
        objects.append(obj)
    return objects


def run_tool(cmd: list[str], cwd: Path | None = None, timeout: float = 600) -> str:
    """Run one tool; its first line of error output becomes a one-line ToolchainError."""
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, timeout=timeout)
    if proc.returncode != 0:
        first = (proc.stderr or proc.stdout).strip().splitlines()
        raise ToolchainError(f"{Path(cmd[0]).name} failed: "
                             f"{first[0] if first else 'exit ' + str(proc.returncode)}")
    return proc.stdout

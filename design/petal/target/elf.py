"""Static analysis of a built firmware ELF (the central test image's or the per-robot
step's): sizes, stack frames, call graph, heap use."""

from __future__ import annotations

import re
from typing import TYPE_CHECKING

from .toolchain import run_tool

if TYPE_CHECKING:
    from .firmware import Firmware
    from .onboard import RobotFirmware


FORBIDDEN = ("__aeabi_dadd", "__aeabi_dsub", "__aeabi_drsub", "__aeabi_dmul", "__aeabi_ddiv",
             "__aeabi_f2d", "__aeabi_d2f", "sin", "cos", "exp", "tanh", "sqrt", "pow", "fabs")


def reachable_functions(fw: Firmware | RobotFirmware, root: str) -> set[str]:
    """Functions reachable from ``root`` by direct calls and tail branches (objdump -d)."""
    text = run_tool([fw.toolchain.objdump, "-d", "--no-show-raw-insn", str(fw.elf)])
    calls: dict[str, set[str]] = {}
    current = None
    head = re.compile(r"^[0-9a-f]+ <([^>]+)>:$")
    branch = re.compile(r"\s(?:bl|blx|b|b\.w|b\.n|beq\.w|bne\.w)\s+[0-9a-f]+ <([^>+]+)>")
    for line in text.splitlines():
        m = head.match(line)
        if m:
            current = m.group(1)
            calls.setdefault(current, set())
            continue
        if current is not None:
            b = branch.search(line)
            if b and b.group(1) != current:
                calls[current].add(b.group(1))
    seen, todo = set(), [root]
    while todo:
        f = todo.pop()
        if f in seen:
            continue
        seen.add(f)
        todo.extend(calls.get(f, ()))
    return seen


def section_sizes(fw: Firmware | RobotFirmware, name: str = "firmware.elf") -> dict[str, int]:
    """text (code + rodata), data, bss of the ELF or of one object file of the build
    (arm-none-eabi-size, Berkeley format)."""
    line = run_tool([fw.toolchain.size, str(fw.folder / name)]).splitlines()[1].split()
    return {"text": int(line[0]), "data": int(line[1]), "bss": int(line[2])}


def static_stack(fw: Firmware | RobotFirmware) -> dict[str, tuple[int, str]]:
    """Per-function frames from the .su files: name -> (bytes, static|dynamic|bounded)."""
    out = {}
    for su in fw.folder.glob("*.su"):
        for line in su.read_text().splitlines():
            where, size, kind = line.rsplit("\t", 2) if line.count("\t") >= 2 else (line, 0, "")
            out[where.rsplit(":", 1)[-1]] = (int(size), kind)
    return out


def heap_symbols(fw: Firmware | RobotFirmware) -> list[str]:
    """Heap routines the link pulled in (none for a heap-free firmware)."""
    text = fw.map_file.read_text()
    syms = run_tool([fw.toolchain.nm, str(fw.elf)])
    found = set(re.findall(r"\b(_?malloc(?:_r)?|_?free(?:_r)?|_?calloc(?:_r)?|_?realloc(?:_r)?|"
                           r"_sbrk(?:_r)?)\b", syms))
    found |= {m for m in re.findall(r"\b(_malloc_r|_sbrk_r|malloc)\b", text)
              if re.search(rf"^\s+0x[0-9a-f]+\s+{m}$", text, re.M)}
    return sorted(found)


def symbol_size(fw: Firmware | RobotFirmware, name: str) -> int:
    """Size in bytes of one symbol of the ELF (0 if absent)."""
    for line in run_tool([fw.toolchain.nm, "-S", str(fw.elf)]).splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[3] == name:
            return int(parts[1], 16)
    return 0

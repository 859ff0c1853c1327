"""Static analysis of a built firmware ELF (the central test image's or the per-robot
step's): sizes, stack frames, call graph, heap use."""

from __future__ import annotations

import re
from dataclasses import dataclass, replace
from pathlib import Path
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


@dataclass(frozen=True)
class InputSection:
    """One input section the link placed in flash, as the link map lists it: its name
    (``.text.<function>``, ``.rodata.<table>``, ``*fill*`` for the linker's alignment
    padding), address, bytes, origin (the object file, ``archive(member)`` for a library's,
    "" for fill) and the global symbols the map shows it defining."""

    name: str
    address: int
    size: int
    origin: str
    symbols: tuple[str, ...] = ()


RAM_ORIGIN = 0x20000000
"""Where the board's RAM starts (runtime/cortex-m4/link.ld); flash is below it."""

_OUTPUT = re.compile(r"^(\.[\w.]+)(?:\s+0x[0-9a-f]+\s+0x[0-9a-f]+.*)?$")
_INPUT = re.compile(r"^ (\*fill\*|[.\w][\w.$-]*)"
                    r"(?:\s+0x([0-9a-f]+)\s+0x([0-9a-f]+)\s*(\S.*)?)?$")
_PLACED = re.compile(r"^\s+0x([0-9a-f]+)\s+0x([0-9a-f]+)\s*(\S.*)?$")
_SYMBOL = re.compile(r"^\s+0x[0-9a-f]+\s+([A-Za-z_][\w.$]*)$")


def flash_input_sections(map_file: Path) -> list[InputSection]:
    """Every input section (and fill) of an image's flash, from its link map's memory map:
    the output sections the link script puts in flash (``.text``, ``.ARM.exidx``, …) and
    ``.data``'s load image; ``.bss`` (NOLOAD) and the debug sections (listed after the
    ``OUTPUT(`` line) are not. A merged string section (the map lists its size before the
    merge) is cut where the next entry starts, so the sizes sum to the ELF's text + data
    (tests/target/test_structured_firmware.py)."""
    lines = map_file.read_text().splitlines()
    start = lines.index("Linker script and memory map")
    sections: list[InputSection] = []
    output, pending = "", None

    def add(name: str, address: str, size: str, origin: str | None) -> None:
        sections.append(InputSection(name, int(address, 16), int(size, 16),
                                     "" if name == "*fill*" else origin or "", ()))

    for line in lines[start + 1:]:
        if line.startswith("OUTPUT("):
            break
        m = _OUTPUT.match(line)
        if m:
            output, pending = m.group(1), None
            continue
        if output in ("", ".bss"):
            continue
        if pending is not None:   # the name alone on its line, the figures on the next
            placed = _PLACED.match(line)
            if placed:
                add(pending, *placed.groups())
            pending = None
            continue
        m = _INPUT.match(line)
        if m:
            if m.group(2) is None:
                pending = m.group(1)
            else:
                add(*m.groups())
            continue
        s = _SYMBOL.match(line)
        if s and sections:
            last = sections[-1]
            sections[-1] = replace(last, symbols=(*last.symbols, s.group(1)))
    return [_cut(s, after) for s, after in zip(sections, sections[1:], strict=False)
            ] + sections[-1:]


def _cut(section: InputSection, after: InputSection) -> InputSection:
    """``section`` ending where ``after`` starts when that is sooner, in the same region
    (flash below 0x20000000, RAM above: .data's sections follow flash's in the map)."""
    same_region = section.address // RAM_ORIGIN == after.address // RAM_ORIGIN
    if not same_region or after.address < section.address:
        return section
    return replace(section, size=min(section.size, after.address - section.address))

"""Resources of a design's firmware: flash, RAM, stack, instructions and CPU load per control
call (``petal resources``)."""

from __future__ import annotations

import re
import sys
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .._escape import one_line
from ..design import Design
from ..law.differentiator import state_size
from ..native.runtime_files import runtime_dir
from .budget import budget_of
from .differentiator import firmware_estimator_rows
from .elf import (
    FORBIDDEN,
    InputSection,
    flash_input_sections,
    heap_symbols,
    reachable_functions,
    section_sizes,
    static_stack,
    symbol_size,
)
from .firmware import Firmware, build_firmware, check_form, integral_size
from .float_bound import sample_states
from .qemu import run_firmware
from .toolchain import find_toolchain


def resources(design: Design, folder: str | Path | None = None, n_states: int = 20,
              progress: bool = False, form: str = "straight") -> dict:
    """Flash, RAM, stack, heap and instruction figures of the design's firmware, on
    ``n_states`` random states and one closed-loop step. Flash excludes the test vectors'
    table (it is the harness's data, not the controller's). A super-twisting design's calls
    also read and write its integral state v (``controller_state_words``, 2n floats the caller
    keeps; its random states carry one, :func:`.float_bound.sample_states`). A design whose
    velocities are estimated reports the estimator beside the controller (``estimator``): the
    words of its state the caller keeps (RAM), and for the differentiator its generated step's
    instructions per call (on one robot's random rows, :mod:`.differentiator`), stack, flash
    (its object's text + data) and whether it reaches a double routine. ``form``: the
    controller's C (``CodegenOptions.form``; ``"form"`` says which one auto built);
    ``flash_split`` the flash in parts (:func:`flash_split`), ``board`` the link script's
    memory and whether the image fits it (:class:`Board`). ``progress``: a line per phase on
    stderr."""
    def say(what: str) -> None:
        if progress:
            print(f"resources {one_line(design.name)}: {what}", file=sys.stderr, flush=True)

    check_form(design, form)
    tc = find_toolchain()
    say(f"{n_states} test states and the controller's operation count")
    vectors = sample_states(design, 0, n_states)
    rows = firmware_estimator_rows(design, vectors, n_states, None, 0)
    operations = design.symbolic.n_operations
    from ..model.plant import build_plant

    plant = build_plant(design.robots, design.simulation.state)
    x0 = np.zeros(plant.n_states)
    with tempfile.TemporaryDirectory(prefix="petal-resources-") as scratch:
        out_dir = Path(folder) if folder else Path(scratch) / "firmware"
        say("generating and compiling the firmware (arm-none-eabi-gcc)")
        fw = build_firmware(design, out_dir, vectors, x0, design.simulation.dt, 1, tc,
                            estimator_rows=rows, form=form)
        say(f"running {n_states} control calls on qemu-system-arm, counting instructions")
        out = run_firmware(fw)
        say("sizes, stack frames and the call graph from the ELF")
        sizes = section_sizes(fw)
        vector_bytes = symbol_size(fw, "petal_target_vectors")
        controller = section_sizes(fw, f"{fw.prefix}.o")
        frames = static_stack(fw)
        reach = reachable_functions(fw, f"{fw.prefix}_control")
        split = flash_split(fw, reach)
        heap = heap_symbols(fw)
        estimator = estimator_resources(design, fw, out, frames)
    forbidden = sorted(f for f in reach if f in FORBIDDEN)
    # the control call's own frames (the evaluation body may be inlined into the wrapper)
    own = [frames[f] for f in (f"{fw.prefix}_control", f"{fw.prefix}_control_eval")
           if f in frames]
    frame = (sum(b for b, _ in own), "+".join(sorted({k for _, k in own})))
    budget = budget_of(design)
    memory = board()
    flash, ram = sizes["text"] + sizes["data"] - vector_bytes, sizes["data"] + sizes["bss"]
    return {"design": design.name, "robots": design.n_robots,
            "controller_operations": operations,
            "flash_bytes": flash, "ram_bytes": ram, "sections": sizes,
            "test_vector_bytes": vector_bytes, "controller_object": controller,
            "form": fw.form, "flash_split": split,
            "board": {**asdict(memory), **memory.fit(flash, ram, out.stack_bytes)},
            "stack_bytes_measured": out.stack_bytes,
            "stack_frame_static": {"bytes": frame[0], "kind": frame[1]},
            "instructions_per_call": out.instructions_per_call,
            "instructions_max": float(out.instructions.max()),
            "heap_symbols": heap, "reachable_from_control": sorted(reach),
            "control_period": design.simulation.control_period,
            "cpu_load": {"clock_hz": budget.clock_hz, "period": budget.period,
                         "load": budget.load(out.instructions_per_call),
                         "max_load": budget.max_load,
                         "budget_instructions": budget.instructions},
            "double_routines_reachable": forbidden,
            "controller_state_words": integral_size(design),
            "switching": design.gains.switching, "estimator": estimator}


@dataclass(frozen=True)
class Board:
    """The emulated board's memory as the firmware's link script gives it
    (runtime/cortex-m4/link.ld): flash, RAM and the stack reserved at RAM's top, in bytes."""

    flash_bytes: int
    ram_bytes: int
    stack_bytes: int

    def fit(self, flash: int, ram: int, stack: int) -> dict:
        """Whether an image of ``flash`` bytes, ``ram`` of data + bss and a call's ``stack``
        fits, and the share of each it takes."""
        return {"flash": flash / self.flash_bytes, "ram": (ram + stack) / self.ram_bytes,
                "stack": stack / self.stack_bytes,
                "fits": flash <= self.flash_bytes and stack <= self.stack_bytes
                and ram <= self.ram_bytes - self.stack_bytes}


def board() -> Board:
    """:class:`Board` from the link script's ``MEMORY`` lengths and ``PETAL_STACK_SIZE``."""
    text = (runtime_dir() / "cortex-m4" / "link.ld").read_text()
    scale = {"": 1, "K": 1 << 10, "M": 1 << 20}

    def size(pattern: str) -> int:
        m = re.search(pattern + r"\s*(\d+)([KM]?)\b", text)
        if m is None:
            raise ValueError(f"link.ld: no {pattern!r}")
        return int(m.group(1)) * scale[m.group(2)]

    return Board(size(r"FLASH\s*\(rx\)\s*:.*?LENGTH\s*="), size(r"RAM\s*\(rwx\)\s*:.*?LENGTH\s*="),
                 size(r"PETAL_STACK_SIZE\s*="))


FLASH_PARTS = ("code", "tables", "plant_and_constants", "library", "harness")
"""The parts of :func:`flash_split`, whose bytes sum to ``flash_bytes``."""


def flash_split(fw: Firmware, reach: set[str]) -> dict[str, int]:
    """The firmware's flash in parts, from the link map's input sections
    (:func:`.elf.flash_input_sections`; each function and table its own section,
    ``-ffunction-sections -fdata-sections``), in bytes: ``code``, the controller's functions
    (the ``.text`` of ``<prefix>.o`` reachable from the control call, ``reach``); ``tables``,
    its ``<prefix>_*`` constant tables (``.rodata``; the structured form's tree and robot
    tables, the only part that grows with the team there); ``plant_and_constants``, the rest
    of ``<prefix>.o`` (the plant model's functions, other constants); ``library``, the libm
    and libgcc members a function of ``reach`` is in (sinf, cosf, their reduction tables);
    ``harness``, everything else but the test vectors (``test_vectors``, not in the
    sum): the harness, the stepper, the surface s, the model's descriptor, the vector table,
    alignment fill. The five parts sum to ``flash_bytes`` (text + data − test vectors)."""
    sections = flash_input_sections(fw.map_file)
    controller = f"{fw.prefix}.o"
    members = {s.origin for s in sections
               if "(" in s.origin and set(s.symbols) & reach}
    tables = re.compile(rf"^\.rodata\.{re.escape(fw.prefix)}_[A-Za-z0-9_]+$")
    vectors = ".rodata.petal_target_vectors"

    def part(s: InputSection) -> str:
        if Path(s.origin).name == controller:
            if s.name.startswith(".text.") and s.name[len(".text."):] in reach:
                return "code"
            return "tables" if tables.match(s.name) else "plant_and_constants"
        if s.origin in members:
            return "library"
        return "test_vectors" if s.name == vectors else "harness"

    split = dict.fromkeys((*FLASH_PARTS, "test_vectors"), 0)
    for s in sections:
        split[part(s)] += s.size
    return split


def estimator_resources(design: Design, fw, out, frames: dict) -> dict | None:
    """The velocity estimator's figures beside the controller's (:func:`resources`), None for
    measured velocities. The difference quotient has no generated step (the caller keeps the
    previous sample and divides): only its state words."""
    sensing = design.simulation.sensing
    if not sensing.estimated:
        return None
    n = design.n_robots
    words = state_size(sensing.velocities, n)
    figures = {"velocities": sensing.velocities, "state_words": words,
               "state_words_per_robot": words // n, "ram_bytes": 4 * words}
    if out.estimator is None:
        return figures
    step = f"{fw.prefix}_differentiator_step"
    obj = section_sizes(fw, f"{fw.prefix}_differentiator.o")
    reach = reachable_functions(fw, step)
    frame = frames.get(step, (0, ""))
    return {**figures, "object": obj, "flash_bytes": obj["text"] + obj["data"],
            "instructions_per_call": out.estimator.instructions_per_call,
            "instructions_max": float(out.estimator.instructions.max()),
            "instructions_per_period": n * float(out.estimator.instructions.max()),
            "stack_bytes_measured": out.estimator.stack_bytes,
            "stack_frame_static": {"bytes": frame[0], "kind": frame[1]},
            "reachable_from_step": sorted(reach),
            "double_routines_reachable": sorted(f for f in reach if f in FORBIDDEN)}

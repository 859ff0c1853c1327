"""The embedded target: the float controller on an emulated Cortex-M4F, checked against the host.

- :mod:`.toolchain` — the ARM cross compiler and QEMU, found and run
- :mod:`.library` — the product: a static library for a firmware project
- :mod:`.firmware` — the test firmware image (controller, model, harness, test vectors)
- :mod:`.qemu` — running it and decoding the harness's report
- :mod:`.elf` — sizes, stack frames, call graph and heap use of the ELF
- :mod:`.float_bound` — the float-vs-double bound the torques are checked against
- :mod:`.check` — :func:`target_check`, the comparison with the host's double reference
- :mod:`.report` — :class:`TargetReport` and the resource table
- :mod:`.resource_use` — :func:`resources`: flash, RAM, stack, instructions, CPU load
- :mod:`.onboard` — the per-robot step's test image and its check (``target-check --onboard``)
- :mod:`.onboard_resources` — one robot's step for teams of 9, 50 and 200 (``resources
  --onboard``)
"""

from .check import compare, firmware_inputs, target_check
from .firmware import FIRMWARE_KIND, Firmware, build_firmware
from .library import LIBRARY_KIND, FirmwareLibrary, build_library
from .qemu import TargetOutput, run_firmware
from .report import TargetReport, cpu_load, markdown_table
from .resource_use import resources
from .toolchain import Toolchain, find_toolchain

__all__ = ["FIRMWARE_KIND", "LIBRARY_KIND", "Firmware", "FirmwareLibrary", "TargetOutput",
           "TargetReport", "Toolchain", "build_firmware", "build_library", "compare",
           "cpu_load", "find_toolchain", "firmware_inputs", "markdown_table", "resources",
           "run_firmware", "target_check"]

"""The folder ``petal generate`` writes: everything a firmware project needs to compile.

Besides the generated C (controller, plant model, model descriptor) the folder holds the
runtime files the model uses, copied byte for byte (``petal.h``, ``petal_stepper.c``), a
``petal_config.h`` naming the real type (so ``gcc -c *.c`` needs no ``-DPETAL_REAL``) and
giving the runtime's functions the folder's prefix (``petal_rk4_step`` is
``<prefix>_petal_rk4_step`` there, so that two folders' runtimes, of either precision, link into
one program), a ``CMakeLists.txt`` with a static library target named after the prefix (the
real type is the folder's, not a definition the target hands to its users), and a
``README.md`` (ABI, sizes, what the caller must honour, design hash, flags). Design text
reaches README.md only through :func:`markdown_code`; CMakeLists.txt carries no design text
at all (only the prefix, a C identifier, and hexadecimal hashes).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from ..native import abi
from ..native.abi import RUNTIME_FUNCTIONS
from ..native.runtime_files import RUNTIME_SOURCES, runtime_source
from .c_contract import CallContract, readme_section
from .templating import render

CONFIG_HEADER = "petal_config.h"
CMAKE_MINIMUM = "3.10"
#: The flags the generated code is tested with (README.md names them).
STRICT_FLAGS = "-std=c99 -Wall -Wextra -Werror -pedantic"
EXACT_FLAGS = "-ffp-contract=off -fno-fast-math"


@dataclass(frozen=True)
class CodeInfo:
    """What the folder's README.md and CMakeLists.txt say about the generated code."""

    petal_version: str
    design_name: str
    design_sha256: str
    precision: str
    n_robots: int
    n_states: int
    plant_state: str
    contract: CallContract
    interface: str = "torque"   # robot.interface: what U holds and the controller's inputs
    stateful: bool = False      # super-twisting: the controller reads and replaces v[]
    onboard: bool = False       # the folder holds <prefix>_robot.c too (petal generate --onboard)
    differentiator: bool = False   # <prefix>_differentiator.c too (velocities estimated)


_PLAIN = re.compile(r"[A-Za-z0-9 ._+-]")


def markdown_code(text: str, limit: int = 80) -> str:
    """``text`` as a Markdown code span that shows, for any input, exactly one line of
    ``[A-Za-z0-9 ._+-]`` and ``<U+XXXX>`` (every other character written that way, so no
    backtick, markup, HTML or line break gets through), cut at ``limit`` characters."""
    shown = "".join(ch if _PLAIN.fullmatch(ch) else f"<U+{ord(ch):04X}>" for ch in text[:limit])
    return f"`{shown}{'…' if len(text) > limit else ''}`"


def folder_files(prefix: str, files: dict[str, str], info: CodeInfo) -> dict[str, bytes]:
    """Every file of a standalone folder, by name: the generated ``files`` plus the runtime
    copies, ``petal_config.h``, ``CMakeLists.txt`` and ``README.md``."""
    out = {name: text.encode() for name, text in files.items()}
    out.update({name: runtime_source(name) for name in RUNTIME_SOURCES})
    out[CONFIG_HEADER] = config_header(prefix, info).encode()
    out["CMakeLists.txt"] = cmake_lists(prefix, info).encode()
    out["README.md"] = readme(prefix, info).encode()
    return out


def config_header(prefix: str, info: CodeInfo) -> str:
    """``petal_config.h``: the runtime's real type when no ``-DPETAL_REAL`` is given, and the
    runtime's functions renamed to this folder's ``<prefix>_petal_*``."""
    renames = "".join(f"#define {name} {prefix}_{name}\n" for name in RUNTIME_FUNCTIONS)
    return render("petal_config.h.in", {"version": info.petal_version,
                                        "precision": info.precision, "renames": renames})


def cmake_lists(prefix: str, info: CodeInfo) -> str:
    """A CMake project with the static library target ``prefix``."""
    return render("CMakeLists.txt.in", {
        "version": info.petal_version, "sha16": info.design_sha256[:16], "prefix": prefix,
        "cmake_minimum": CMAKE_MINIMUM, "precision": info.precision,
        "option": f"{prefix.upper()}_FLOAT",
        "default": "ON" if info.precision == "float" else "OFF",
        "other": "double" if info.precision == "float" else "float",
        "sources": " ".join([f"{prefix}.c", f"{prefix}_model.c", "petal_stepper.c",
                             *([f"{prefix}_robot.c"] if info.onboard else []),
                             *([f"{prefix}_differentiator.c"] if info.differentiator
                               else [])]),
        "exact_flags": EXACT_FLAGS})


def readme(prefix: str, info: CodeInfo) -> str:
    """The folder's README.md: what each file is, the ABI, the sizes, what the caller must
    honour, the hash, the flags."""
    return render("README.md.in", {
        "banner_section": banner_section(prefix, info, "petal generate"), "prefix": prefix,
        "P": prefix.upper(), "config_header": CONFIG_HEADER, "precision": info.precision,
        "abi_section": abi_section(prefix, info),
        "contract_section": readme_section(info.contract),
        "strict_flags": STRICT_FLAGS, "exact_flags": EXACT_FLAGS,
        "runtime_names": runtime_names_text(prefix),
        "law": "torque law" if info.interface == "torque" else f"{info.interface} law",
        "onboard_row": (f"| `{prefix}_robot.h`, `{prefix}_robot.c` | the per-robot step "
                        f"`{prefix}_robot_step` every robot runs from its own measurement and "
                        "its teammates' messages (docs/c-abi.md) |\n" if info.onboard else ""),
        "differentiator_row": (f"| `{prefix}_differentiator.h`, `{prefix}_differentiator.c` | "
                               f"the per-robot velocity estimator `{prefix}_differentiator_step`"
                               " the caller steps once per period on the measured pose "
                               "(docs/c-abi.md) |\n" if info.differentiator else "")})


def runtime_names_text(prefix: str) -> str:
    """The README paragraph on the runtime's prefixed names (no final newline)."""
    return render("readme_runtime_names.md.in", {"config_header": CONFIG_HEADER,
                                                 "prefix": prefix}).rstrip("\n")


def banner_section(prefix: str, info: CodeInfo, command: str) -> str:
    """The README's title and provenance: version, design, precision, hash."""
    return render("readme_banner.md.in", {
        "prefix": prefix, "version": info.petal_version,
        "design_name": markdown_code(info.design_name), "precision": info.precision,
        "sha256": info.design_sha256, "command": command})


def abi_section(prefix: str, info: CodeInfo) -> str:
    """The README's ABI and sizes sections."""
    n, ns = info.n_robots, info.n_states
    return render("readme_abi.md.in", {
        "precision": info.precision, "real": f"{prefix}_real", "prefix": prefix,
        "P": prefix.upper(), "ok": abi.OK, "err_nonfinite": abi.ERR_NONFINITE,
        "err_nonfinite_output": abi.ERR_NONFINITE_OUTPUT, "n": n, "n2": 2 * n, "ns": ns,
        "state": info.plant_state, "work": abi.work_size(n, ns),
        **abi_interface(prefix, info.interface, n, info.stateful)})


def abi_interface(prefix: str, interface: str, n: int,
                  stateful: bool = False) -> dict[str, str]:
    """The README's controller signature and the sizes rows of X, θ and U, which a velocity
    design (``robot.interface`` twist or wheel_speed: (t, X, theta) -> commands) changes, and
    a super-twisting design's (``stateful``) integral state v (docs/c-abi.md)."""
    real = f"{prefix}_real"
    if stateful:
        return {"signature": f"/* v: the law's integral state, the caller's: zeroed before the "
                             f"first call, replaced by each */\nint {prefix}_control({real} t, "
                             f"const {real} X[], const {real} Xdot[],\n    const {real} "
                             f"theta[], const {real} thetadot[], {real} v[], {real} U[]);",
                "x_rows": "`X`, `Xdot` (x, y per robot)", "theta_rows": "`theta`, `thetadot`",
                "u_rows": f"`v` (the integral state, Z order, `{prefix.upper()}_V_LEN`) | "
                          f"2n = {2 * n} |\n| `U` (τ_r, τ_l per robot)", "output": "torque"}
    if interface == "torque":
        return {"signature": f"int {prefix}_control({real} t, const {real} X[], const {real} "
                             f"Xdot[],\n    const {real} theta[], const {real} thetadot[], "
                             f"{real} U[]);",
                "x_rows": "`X`, `Xdot` (x, y per robot)", "theta_rows": "`theta`, `thetadot`",
                "u_rows": "`U` (τ_r, τ_l per robot)", "output": "torque"}
    pair = "(v, ω) per robot" if interface == "twist" else "(ω_r, ω_l) per robot"
    return {"signature": f"int {prefix}_control({real} t, const {real} X[], const {real} "
                         f"theta[], {real} U[]);",
            "x_rows": "`X` (x, y per robot)", "theta_rows": "`theta`",
            "u_rows": f"`U` {pair}", "output": "command"}

"""The per-robot step on the Cortex-M4F (``petal target-check --onboard``, ``petal resources
--onboard``; docs/verification.md, "The onboard step on the target").

:func:`build_robot_firmware` compiles the float ``<prefix>_robot.c`` of
:func:`petal.codegen.onboard_c.generate_onboard` with ``runtime/cortex-m4/robot_harness.c``:
for every test state and every listed robot the firmware starts an empty inbox, receives the
radio packets the host computed of the robot's teammates at that state (:func:`packets`, the
23-byte layout of docs/c-abi.md written by Python's :mod:`struct`, so the layout is checked
across the two sides too), steps on the robot's own measurement and reports U, the return code,
its outgoing packet, the instructions of the step and of the inbox's receives and the stack.

:func:`onboard_compare` checks U against the host's double reference, the central law
(``Derivation.controller_given_switching``, which the per-robot step equals to 1e-9 in double
with an ideal network, tests/codegen/test_onboard_c.py) at the same float-rounded states, robot
by robot, within the central check's bound with ρ of :func:`.float_bound.onboard_rho` (the
longer chain of the tree walk). The step's own s is not reported, so σ is the double one and a
sign law's flips are allowed for: :func:`.float_bound.flip_allowance`.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..codegen import CodegenOptions
from ..codegen.onboard_c import WIRE_BYTES, generate_onboard
from ..design import Design
from ..native.compiler import build_and_publish
from ..native.runtime_files import runtime_dir
from .firmware import CALIBRATION_LOOPS
from .float_bound import (
    FLOOR,
    double_surfaces,
    flip_allowance,
    onboard_rho,
    reference_commands,
    split_vectors,
    switching_of,
    switching_sensitivity,
)
from .qemu import run_qemu, ticks_per_instruction
from .toolchain import ARCH_FLAGS, Toolchain, compile_float_objects, find_toolchain, run_tool

ROBOT_FIRMWARE_KIND = "cortex-m4-robot-firmware"
"""The kind recorded in a robot firmware output folder's marker (see :mod:`petal._io`)."""
ROBOT_SOURCES = ("startup.c", "semihost.c", "harness_io.c", "robot_harness.c")
MESSAGE_LIMIT = 30
"""Bytes: a radio packet of 32 less its header (issue 28's limit on one message)."""
WIRE = struct.Struct("<HBfffff")


@dataclass(frozen=True)
class RobotFirmware:
    """A built robot firmware: the ELF, its link map, its folder and what it steps."""

    elf: Path
    map_file: Path
    folder: Path
    prefix: str
    n_vectors: int
    numbers: tuple[int, ...]
    toolchain: Toolchain


@dataclass(frozen=True)
class RobotOutput:
    """What the robot harness reported, decoded; arrays indexed (vector, stepped robot)."""

    U: np.ndarray                    # (K, R, 2)
    rc: np.ndarray                   # (K, R)
    packets: np.ndarray              # (K, R, WIRE_BYTES) uint8
    step_instructions: np.ndarray    # (K, R)
    inbox_instructions: np.ndarray   # (K, R): the n − 1 receives
    stack_bytes: int
    robot_bytes: int                 # sizeof(<prefix>_robot)
    message_bytes: int               # sizeof(<prefix>_msg)
    inbox_bytes: int                 # its inbox: heard, stamp, p, v of every teammate


def packets(design: Design, vectors: np.ndarray) -> np.ndarray:
    """(K, n, 23) the packet every robot broadcasts at each state row: sender, flags 0, t, its
    point and velocity as binary32 (a velocity design's step reads no teammate velocity at
    age 0; the row's Xdot is sent)."""
    n = design.n_robots
    t, X, Xd, _, _ = split_vectors(vectors, n)
    return np.array([[np.frombuffer(WIRE.pack(j + 1, 0, t[k], X[k, 2 * j], X[k, 2 * j + 1],
                                              Xd[k, 2 * j], Xd[k, 2 * j + 1]), np.uint8)
                      for j in range(n)] for k in range(len(vectors))])


def _words(values) -> str:
    return ", ".join(f"0x{int(b):08x}u"
                     for b in np.asarray(values, np.float32).view(np.uint32).ravel())


def _config_header(design: Design, prefix: str, n_vectors: int, n_stepped: int) -> str:
    P = prefix.upper()
    step = (f"{prefix}_robot_step(r, t, X, th, U, out)" if design.actuation.velocity
            else f"{prefix}_robot_step(r, t, X, Xdot, th, thd, U, out)")
    return "\n".join([
        "/* The robot firmware's configuration (written by petal). */",
        "#ifndef PETAL_ROBOT_TARGET_H", "#define PETAL_ROBOT_TARGET_H", "",
        "#include <stdint.h>", f'#include "{prefix}_robot.h"', "",
        f"#define PETAL_ROBOT_N {design.n_robots}u",
        f"#define PETAL_ROBOT_N_VECTORS {n_vectors}u",
        f"#define PETAL_ROBOT_N_STEPPED {n_stepped}u",
        f"#define PETAL_ROBOT_WIRE {P}_MSG_WIRE_BYTES",
        f"#define PETAL_ROBOT_CALIBRATION {CALIBRATION_LOOPS}u",
        f"#define PETAL_ROBOT_STATE {prefix}_robot", f"#define PETAL_ROBOT_MSG {prefix}_msg",
        f"#define PETAL_ROBOT_INIT {prefix}_robot_init",
        f"#define PETAL_ROBOT_RECEIVE {prefix}_robot_receive",
        f"#define PETAL_ROBOT_PACK {prefix}_msg_pack",
        f"#define PETAL_ROBOT_UNPACK {prefix}_msg_unpack",
        f"#define PETAL_ROBOT_STEP(r, t, X, Xdot, th, thd, U, out) {step}", "",
        f"extern const unsigned char petal_robot_packets[{n_vectors}][{design.n_robots}]"
        f"[{WIRE_BYTES}];",
        f"extern const uint32_t petal_robot_own[{n_vectors}][{n_stepped}][7];",
        f"extern const int petal_robot_numbers[{n_stepped}];", "", "#endif", ""])


def _data_source(design: Design, vectors: np.ndarray, numbers: tuple[int, ...]) -> str:
    n = design.n_robots
    t, X, Xd, th, thd = split_vectors(vectors, n)
    wire = packets(design, vectors)
    rows = ",\n".join("  {" + ", ".join("{" + ", ".join(str(int(b)) for b in p) + "}"
                                        for p in vec) + "}" for vec in wire)
    own = ",\n".join("  {" + ", ".join(
        "{" + _words([t[k], *X[k, 2 * i - 2:2 * i], *Xd[k, 2 * i - 2:2 * i], th[k, i - 1],
                      thd[k, i - 1]]) + "}" for i in numbers) + "}" for k in range(len(t)))
    return "\n".join([
        "/* The host's packets of every robot at every state and the stepped robots' own"
        " measurements (float bits). */", '#include "petal_robot_target.h"', "",
        f"const unsigned char petal_robot_packets[{len(t)}][{n}][{WIRE_BYTES}] = {{\n{rows}\n}};",
        f"const uint32_t petal_robot_own[{len(t)}][{len(numbers)}][7] = {{\n{own}\n}};",
        f"const int petal_robot_numbers[{len(numbers)}] = {{"
        f"{', '.join(str(i) for i in numbers)}}};", ""])


def build_robot_firmware(design: Design, folder: str | Path, vectors: np.ndarray,
                         numbers: tuple[int, ...] | None = None,
                         toolchain: Toolchain | None = None, *, force: bool = False,
                         label: str | None = None, max_age: float | None = None
                         ) -> RobotFirmware:
    """Generate the float onboard folder and compile it with the robot harness into
    ``folder`` (published as :func:`.firmware.build_firmware` does); ``numbers`` the robots
    (1-based) stepped at every state, default all."""
    tc = toolchain or find_toolchain()
    numbers = tuple(range(1, design.n_robots + 1)) if numbers is None else tuple(numbers)
    code = generate_onboard(design, CodegenOptions(precision="float"), age=max_age)
    prefix = code.prefix

    def compile_into(tmp: Path) -> None:
        code.write(tmp)
        (tmp / "petal_robot_target.h").write_text(
            _config_header(design, prefix, len(vectors), len(numbers)))
        (tmp / "petal_robot_data.c").write_text(_data_source(design, vectors, numbers))
        m4 = runtime_dir() / "cortex-m4"
        sources = [tmp / f"{prefix}_robot.c", tmp / "petal_robot_data.c",
                   *(m4 / s for s in ROBOT_SOURCES)]
        objects = compile_float_objects(tc, sources, (m4, tmp), tmp, defines=())
        run_tool([tc.gcc, *ARCH_FLAGS, "-nostartfiles", "-nostdlib", "-Wl,--gc-sections",
                  "-T", str(m4 / "link.ld"), f"-Wl,-Map={tmp / 'firmware.map'}",
                  *map(str, objects), "-Wl,--start-group", "-lm", "-lc", "-lgcc",
                  "-Wl,--end-group", "-o", str(tmp / "firmware.elf")], cwd=tmp)

    folder = build_and_publish(Path(folder).resolve(), ROBOT_FIRMWARE_KIND, compile_into,
                               force=force, label=label)
    return RobotFirmware(folder / "firmware.elf", folder / "firmware.map", folder, prefix,
                         len(vectors), numbers, tc)


def run_robot_firmware(fw: RobotFirmware, timeout: float = 900) -> RobotOutput:
    """Run the robot firmware under QEMU and decode its report."""
    text = run_qemu(fw.elf, fw.toolchain, timeout)
    rows: dict[tuple[int, int], list[str]] = {}
    found: dict[str, list[int]] = {}
    for line in text.splitlines():
        parts = line.split()
        if parts and parts[0] == "R":
            rows[int(parts[1]), int(parts[2])] = parts[3:]
        elif parts and parts[0] in ("CALIB", "SIZE", "STACK"):
            found[parts[0]] = [int(p) for p in parts[1:]]
    K, R = fw.n_vectors, len(fw.numbers)
    if len(rows) != K * R or set(found) != {"CALIB", "SIZE", "STACK"}:
        from ..errors import ToolchainError

        raise ToolchainError(f"firmware {fw.elf}: incomplete report ({len(rows)} of {K * R} "
                             "steps)")
    per = ticks_per_instruction(found["CALIB"])
    grid = [[rows[k, i] for i in fw.numbers] for k in range(K)]
    U = np.array([[[int(w, 16) for w in r[3:5]] for r in row] for row in grid], np.uint32)
    return RobotOutput(
        U.view(np.float32).astype(np.float64), np.array([[int(r[0]) for r in row]
                                                         for row in grid]),
        np.array([[[int(b) for b in r[5:5 + WIRE_BYTES]] for r in row] for row in grid],
                 np.uint8),
        np.array([[int(r[1]) for r in row] for row in grid]) / per,
        np.array([[int(r[2]) for r in row] for row in grid]) / per,
        found["STACK"][0], *found["SIZE"])


def wrong_packets(design: Design, vectors: np.ndarray, sent: np.ndarray,
                  numbers: tuple[int, ...]) -> int:
    """The robots' packets (K, R, 23) that are not the robot's number, flags 0 and its t,
    point and (torque designs; a velocity design sends its command's point velocity) velocity
    rounded to binary32, bit for bit."""
    n = design.n_robots
    t, X, Xd, _, _ = split_vectors(vectors, n)
    wrong = 0
    for k in range(len(vectors)):
        for r, i in enumerate(numbers):
            got = WIRE.unpack(sent[k, r].tobytes())
            want = np.float32([t[k], X[k, 2 * i - 2], X[k, 2 * i - 1], Xd[k, 2 * i - 2],
                               Xd[k, 2 * i - 1]])
            fields = np.float32(got[2:])
            same = got[:2] == (i, 0) and np.array_equal(fields[:3], want[:3]) and (
                bool(np.isfinite(fields[3:]).all()) if design.actuation.velocity
                else np.array_equal(fields[3:], want[3:]))
            wrong += not same
    return wrong


def onboard_compare(design: Design, vectors: np.ndarray, out: RobotOutput,
                    numbers: tuple[int, ...]) -> dict:
    """The onboard checks and figures (module doc): per (state, robot) the error against the
    double reference over its bound; the return codes; the packets the robots sent."""
    n = design.n_robots
    s_double = double_surfaces(design, vectors)
    U_ref, scale = reference_commands(design, vectors, switching_of(design, s_double))
    rho = onboard_rho(design)
    if design.gains.switching == "sign":
        extra = flip_allowance(design, vectors, s_double, rho)
    else:
        extra = np.repeat(switching_sensitivity(design, vectors, rho)[:, None], 2 * n, axis=1)
    rows = np.array([[2 * i - 2, 2 * i - 1] for i in numbers])
    err = np.abs(out.U - U_ref[:, rows]).max(axis=2)
    bound = (rho * scale + FLOOR)[:, None] + extra[:, rows].max(axis=2)
    ratio = float((err / bound).max())
    wrong = wrong_packets(design, vectors, out.packets, numbers)
    checks = [
        {"name": "onboard-commands-within-float-bound", "passed": ratio <= 1.0,
         "value": ratio, "limit": 1.0},
        {"name": "onboard-return-codes", "passed": bool(np.all(out.rc == 0)),
         "value": float(np.count_nonzero(out.rc)), "limit": 0.0},
        {"name": "onboard-messages-sent", "passed": wrong == 0, "value": float(wrong),
         "limit": 0.0, "detail": "packets whose sender, flags, t, p or v is not the robot's"},
        {"name": "onboard-message-bytes", "passed": max(out.message_bytes, WIRE_BYTES)
         <= MESSAGE_LIMIT, "value": float(max(out.message_bytes, WIRE_BYTES)),
         "limit": float(MESSAGE_LIMIT)},
    ]
    return {"checks": checks, "steps": int(err.size), "robots_stepped": len(numbers),
            "rho": rho, "worst_bound_ratio": ratio, "max_error": float(err.max()),
            "max_relative_error": float((err / scale[:, None]).max()),
            "instructions_per_step": float(out.step_instructions.mean()),
            "instructions_max": float(out.step_instructions.max()),
            "inbox_instructions": float(out.inbox_instructions.mean()),
            "stack_bytes": out.stack_bytes, "robot_state_bytes": out.robot_bytes,
            "inbox_bytes": out.inbox_bytes,
            "message_struct_bytes": out.message_bytes, "wire_bytes": WIRE_BYTES,
            "bound": f"‖ΔU_i‖∞ ≤ {rho:.3g}·(‖U_eq‖∞ + ‖U_sw‖∞) + {FLOOR:g} + flips"}

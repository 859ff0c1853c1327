"""Running a firmware under QEMU (instruction counting) and decoding the harness's report."""

from __future__ import annotations

import subprocess
from dataclasses import dataclass

import numpy as np

from ..errors import ToolchainError
from .firmware import Firmware
from .toolchain import QEMU_MACHINE


@dataclass
class TargetOutput:
    """What the harness reported, decoded."""

    U: np.ndarray            # (K, 2n) float32 values as float64
    rc: np.ndarray           # (K,)
    s: np.ndarray            # (K, 2n)
    loop_rc: int
    loop_steps_done: int
    x_final: np.ndarray
    stack_bytes: int
    instructions: np.ndarray  # (K,) instructions of each control call
    ticks_per_instruction: float
    v_next: np.ndarray | None = None   # (K, 2n) v_{j+1} of each call (super-twisting)
    estimator: EstimatorOutput | None = None   # the differentiator's test rows

    @property
    def instructions_per_call(self) -> float:
        return float(self.instructions.mean())


@dataclass
class EstimatorOutput:
    """What the harness reported of the differentiator's test rows (one robot's step each)."""

    next_state: np.ndarray    # (K_e, 6) z0, z1 after the step
    rc: np.ndarray            # (K_e,)
    instructions: np.ndarray  # (K_e,) instructions of each step
    stack_bytes: int          # the step's stack high-water mark

    @property
    def instructions_per_call(self) -> float:
        return float(self.instructions.mean())


def _floats(words: list[str]) -> np.ndarray:
    return np.array([int(w, 16) for w in words], np.uint32).view(np.float32).astype(np.float64)


def run_qemu(elf, toolchain, timeout: float = 900) -> str:
    """Run one firmware ELF under QEMU (instruction-counting mode); its console text, or a
    one-line :class:`ToolchainError` when it faulted, failed or did not write ``END``."""
    cmd = [toolchain.qemu, *QEMU_MACHINE, "-kernel", str(elf)]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise ToolchainError(f"qemu-system-arm: {elf} did not finish in {timeout:g} s") \
            from None
    text = proc.stdout + proc.stderr   # QEMU's semihosting console may be either
    if proc.returncode != 0 or "END" not in text:
        where = "a fault" if "PETAL-FAULT" in text else f"exit code {proc.returncode}"
        raise ToolchainError(f"firmware {elf} stopped with {where}: "
                             f"{(text.strip().splitlines() or [''])[-1]}")
    return text


def ticks_per_instruction(calibration: list[int]) -> float:
    """SysTick ticks per instruction from the harness's ``CALIB loops ticks`` (the calibration
    loop is 2 instructions long)."""
    loops, loop_ticks = calibration
    return loop_ticks / (2 * loops)


def run_firmware(fw: Firmware, timeout: float = 900) -> TargetOutput:
    """Run the firmware under QEMU (instruction-counting mode) and decode its report."""
    text = run_qemu(fw.elf, fw.toolchain, timeout)
    U, rc, s, ticks, v_next, steps = {}, {}, {}, {}, {}, {}
    out: dict = {}
    for line in text.splitlines():
        parts = line.split()
        if not parts:
            continue
        tag = parts[0]
        if tag == "U":
            k = int(parts[1])
            rc[k], ticks[k], U[k] = int(parts[2]), int(parts[3]), _floats(parts[4:])
        elif tag == "S":
            s[int(parts[1])] = _floats(parts[2:])
        elif tag == "V":
            v_next[int(parts[1])] = _floats(parts[2:])
        elif tag == "LOOP":
            out["loop"] = (int(parts[1]), int(parts[2]), _floats(parts[3:]))
        elif tag == "D":
            steps[int(parts[1])] = (int(parts[2]), int(parts[3]), _floats(parts[4:]))
        elif tag in ("STACK", "CALIB", "DSTACK"):
            out[tag] = [int(p) for p in parts[1:]]
    k = fw.n_vectors
    stateful = fw.design.gains.super_twisting
    if (len(U) != k or len(s) != k or "loop" not in out or (stateful and len(v_next) != k)
            or len(steps) != fw.n_estimator or (fw.n_estimator and "DSTACK" not in out)):
        raise ToolchainError(f"firmware {fw.elf}: incomplete report ({len(U)} of {k} vectors, "
                             f"{len(steps)} of {fw.n_estimator} estimator rows)")
    per_instruction = ticks_per_instruction(out["CALIB"])
    estimator = None
    if fw.n_estimator:
        rows = [steps[i] for i in range(fw.n_estimator)]
        estimator = EstimatorOutput(np.array([r[2] for r in rows]), np.array([r[0] for r in rows]),
                                    np.array([r[1] for r in rows]) / per_instruction,
                                    out["DSTACK"][0])
    return TargetOutput(np.array([U[i] for i in range(k)]), np.array([rc[i] for i in range(k)]),
                        np.array([s[i] for i in range(k)]), out["loop"][0], out["loop"][1],
                        out["loop"][2], out["STACK"][0],
                        np.array([ticks[i] for i in range(k)]) / per_instruction, per_instruction,
                        np.array([v_next[i] for i in range(k)]) if stateful else None,
                        estimator)

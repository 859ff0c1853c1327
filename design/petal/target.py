"""Embedded target: the float controller on an emulated Cortex-M4F, checked against the host.

:func:`build_firmware` compiles the float build of a design (controller, plant model, the
surface s for the check), ``runtime/`` (stepper) and ``runtime/cortex-m4/`` (start-up, linker
script, semihosting, harness) into a firmware ELF for QEMU's ``mps2-an386`` board.
:func:`target_check` runs it under ``qemu-system-arm`` and compares, on states from a simulated
trajectory and random states,

* the target's torques with the double reference evaluated *with the target's own switching
  pattern* σ = sw(s_target) (``Derivation.controller_given_switching``): near the sliding
  surface float may see sgn(s) flip, a jump of 2δ/ε by design, not a rounding error. Both
  sides get the same float-rounded inputs. Bound, per state::

      ‖U_target − U_ref‖∞ ≤ ρ (‖U_eq‖∞ + ‖U_ref − U_eq‖∞) + ‖∂U/∂σ‖∞ Δσ + a

  with ρ = 64 u (u = 2⁻²⁴, float's unit roundoff) and a = 1e-6 N m. U_eq (σ = 0, the
  equivalent control) and the switching part U_ref − U_eq are the pieces that cancel on the
  surface, so rounding scales with their size, not with U's; every torque is a sum of products
  along a chain of at most a few dozen float operations (Φ_M and Φ_M⁻¹ rows, B⁻¹, the gains,
  the potential's pair sums), whose forward error is ≤ γ_m = m u/(1 − m u) of the magnitudes
  summed (Higham, ch. 3): m = 64 covers the chain with room. Δσ is 0 for sgn; for sat/tanh the
  controller's own float s may differ from the reported one by ≲ 64 u (λ‖Z‖∞ + ‖Ż‖∞), so
  Δσ = that / φ. The floor a is the float resolution of a torque near zero;
* a short closed-loop run of the target's stepper (float RK4) with the host's double run from
  the same state: ‖x_target − x_host‖∞ ≤ 4 K u max‖x‖∞ for K steps (worst-case linear growth
  of one rounding per step and state). With ``simulation.control_period`` > 0 both run the
  sampled loop (``petal_simulate_sampled``: one control call per period, torque held; the
  design's delay and position quantum, no noise) over whole periods. The run is short
  (0.05 s): in the reaching phase sgn is
  constant and both runs switch alike; a level that already slides chatters within K_k·dt of
  its surface in both runs, a difference of O(K_k dt²) per step, far below the tolerance.

It also measures resources: flash (text + rodata + data image), RAM (data + bss), the stack
high-water mark of a control call (stack painting on the target) and the static frame from
``-fstack-usage``, instructions per control call (QEMU ``-icount shift=0``: virtual time counts
instructions; SysTick ticks are calibrated against a loop of known length), and it checks that
the link map has no ``malloc`` and that no software double routine is reachable from the
control call (call graph from ``objdump``).
"""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from ._io import (
    atomic_write_text,
    c_comment,
    dumps_json,
    html_text,
    jsonable,
    one_line,
    prepare_output_folder,
    publish_files,
)
from ._version import __version__
from .codegen import CodegenOptions, emit_body, generate
from .design import Design
from .errors import DesignError, ToolchainError
from .host import WARNINGS, build, runtime_dir
from .verification.bands import switching_values

ARCH_FLAGS = ["-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16"]
CFLAGS = [*WARNINGS, "-O2", "-g", "-ffp-contract=off", "-fno-fast-math", "-ffunction-sections",
          "-fdata-sections", "-fstack-usage", "-fno-common"]
QEMU_MACHINE = ["-machine", "mps2-an386", "-cpu", "cortex-m4", "-nographic", "-monitor", "none",
                "-serial", "none", "-semihosting-config", "enable=on,target=native",
                "-icount", "shift=0"]
FORBIDDEN = ("__aeabi_dadd", "__aeabi_dsub", "__aeabi_drsub", "__aeabi_dmul", "__aeabi_ddiv",
             "__aeabi_f2d", "__aeabi_d2f", "sin", "cos", "exp", "tanh", "sqrt", "pow", "fabs")
U_FLOAT = 2.0**-24
RHO = 64 * U_FLOAT      # relative bound, see the module docstring
FLOOR = 1e-6            # N m, absolute floor
CALIBRATION_LOOPS = 200000
FIRMWARE_SOURCES = ("startup.c", "semihost.c", "harness.c")
CLOCK_HZ = 168e6        # an STM32F4-class Cortex-M4F, for the CPU-load figure
DEFAULT_LOAD_PERIOD = 1e-3   # s, the period the load is quoted at for a continuous design


def cpu_load(instructions_per_call: float, period: float) -> float:
    """Fraction of a ``CLOCK_HZ`` core one control call per ``period`` takes, counting one cycle
    per instruction (QEMU -icount counts instructions; the M4's single-cycle FPU and ALU ops make
    this a lower bound: divides, flash wait states and loads cost more)."""
    return instructions_per_call / (period * CLOCK_HZ)


@dataclass(frozen=True)
class Toolchain:
    gcc: str
    nm: str
    objdump: str
    size: str
    qemu: str


def find_toolchain() -> Toolchain:
    """The ARM cross tools and QEMU on PATH, or a :class:`ToolchainError` naming what is
    missing (install: ``apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi
    qemu-system-arm``)."""
    names = {"gcc": "arm-none-eabi-gcc", "nm": "arm-none-eabi-nm",
             "objdump": "arm-none-eabi-objdump", "size": "arm-none-eabi-size",
             "qemu": "qemu-system-arm"}
    found = {k: shutil.which(v) for k, v in names.items()}
    missing = [names[k] for k, v in found.items() if v is None]
    if missing:
        raise ToolchainError(f"cortex-m4 target: {', '.join(missing)} not found (apt-get install "
                             "gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm)")
    return Toolchain(**found)


@dataclass(frozen=True)
class Firmware:
    """A built firmware: the ELF, its link map, the object files and their stack-usage files."""

    design: Design
    elf: Path
    map_file: Path
    folder: Path
    prefix: str
    n_vectors: int
    loop_steps: int
    toolchain: Toolchain


# ---------------------------------------------------------------------------------------------
# Building


def _bits(values: np.ndarray) -> list[str]:
    return [f"0x{int(b):08x}u" for b in np.asarray(values, np.float32).view(np.uint32).ravel()]


def _array(name: str, rows: list[list[str]], width: int) -> str:
    body = ",\n".join("  {" + ", ".join(r) + "}" for r in rows)
    return f"const uint32_t {name}[{len(rows)}][{width}] = {{\n{body}\n}};\n"


def surface_source(design: Design, prefix: str) -> str:
    """C (float) of s(t, X, Xdot): the harness reports it so the host can rebuild the target's
    switching pattern."""
    n = design.n_robots
    t, X, Xdot = ca.SX.sym("t"), ca.SX.sym("X", 2 * n), ca.SX.sym("Xdot", 2 * n)
    s = design.symbolic.surfaces(t, X, Xdot)[2]
    f = ca.Function("surface", [t, X, Xdot], [s])
    real = f"{prefix}_real"
    lines = ["#include <math.h>", f'#include "{prefix}.h"', '#include "petal_target.h"', "",
             f"void {prefix}_surface({real} t, const {real} X[], const {real} Xdot[], "
             f"{real} s[]) {{", f"  const {real} t_in[1] = {{t}};"]
    lines += emit_body(f, "float", real, ["t_in", "X", "Xdot"], ["s"])
    return "\n".join(lines + ["}", ""])


FIRMWARE_KIND = "cortex-m4-firmware"
"""The kind recorded in a firmware output folder's marker (see :mod:`petal._io`)."""


def _config_header(design: Design, prefix: str, n_states: int, n_vectors: int,
                   loop_steps: int) -> str:
    n = design.n_robots
    real = f"{prefix}_real"
    return "\n".join([
        f"/* Firmware configuration for design '{c_comment(design.name)}' (written by petal). */",
        "#ifndef PETAL_TARGET_H", "#define PETAL_TARGET_H", "", "#include <stdint.h>", "",
        f'#include "{prefix}.h"', f'#include "{prefix}_model.h"', "",
        f"#define PETAL_TARGET_N {n}", f"#define PETAL_TARGET_NS {n_states}",
        f"#define PETAL_TARGET_N_VECTORS {n_vectors}u",
        f"#define PETAL_TARGET_LOOP_STEPS {loop_steps}L",
        f"#define PETAL_TARGET_CALIBRATION {CALIBRATION_LOOPS}u",
        f"#define PETAL_TARGET_CONTROL {prefix}_control",
        f"#define PETAL_TARGET_SURFACE {prefix}_surface",
        f"#define PETAL_TARGET_MODEL {prefix}_model",
        *_sampling_macros(design, n_states), "",
        f"extern const uint32_t petal_target_vectors[{n_vectors}][{1 + 6 * n}];",
        f"extern const uint32_t petal_target_loop[{1 + n_states}];",
        f"void {prefix}_surface({real} t, const {real} X[], const {real} Xdot[], {real} s[]);",
        "", "#endif", ""])


def _sampling_macros(design: Design, ns: int) -> list[str]:
    """The sampled loop of the firmware's closed-loop check (0 steps per period: continuous)."""
    spec = design.simulation
    n = design.n_robots
    delay = spec.sensing.delay if spec.control_period > 0 else 0
    quantum = float(np.float32(spec.sensing.position_quantum or 0.0))
    return [f"#define PETAL_TARGET_STEPS_PER_PERIOD {spec.steps_per_period}L",
            f"#define PETAL_TARGET_DELAY {delay}L",
            f"#define PETAL_TARGET_QUANTUM {quantum!r}f",
            f"#define PETAL_TARGET_WORK {8 * n + 5 * ns + 6 * n * (delay + 1) + 2 * n}"]


def build_firmware(design: Design, folder: str | Path, vectors: np.ndarray,
                   loop_state: np.ndarray, loop_dt: float, loop_steps: int,
                   toolchain: Toolchain | None = None, *, force: bool = False,
                   label: str | None = None) -> Firmware:
    """Generate and compile the firmware into ``folder``.

    ``vectors``: (K, 1 + 6n) rows [t, X, Xdot, theta, thetadot]; ``loop_state``: the plant
    state the closed-loop run starts from. The firmware is built in a private temporary folder
    and its files are then published into ``folder`` one by one (:func:`petal._io.publish_files`):
    Petal writes only the files it owns there, refuses a non-empty folder that is not a previous
    firmware output (unless ``force``) and never removes a folder it did not create.
    """
    tc = toolchain or find_toolchain()
    folder = Path(folder).resolve()   # the compiler runs inside the build folder
    prepare_output_folder(folder, FIRMWARE_KIND, force=force,
                          label=label if label is not None else f"-o {folder}")
    code = generate(design, CodegenOptions(precision="float"))
    prefix = code.prefix
    n_states = len(loop_state)
    tmp = Path(tempfile.mkdtemp(prefix="petal-firmware-"))
    try:
        code.write(tmp)
        (tmp / f"{prefix}_surface.c").write_text(surface_source(design, prefix))
        (tmp / "petal_target.h").write_text(_config_header(design, prefix, n_states,
                                                           len(vectors), loop_steps))
        rows = [_bits(v) for v in vectors]
        data = ("/* Test vectors (float bit patterns) and the closed-loop start. */\n"
                '#include "petal_target.h"\n\n'
                + _array("petal_target_vectors", rows, 1 + 6 * design.n_robots)
                + f"const uint32_t petal_target_loop[{1 + n_states}] = {{"
                + ", ".join(_bits(np.concatenate([[loop_dt], loop_state]))) + "};\n")
        (tmp / "petal_target_data.c").write_text(data)
        rt = runtime_dir()
        m4 = rt / "cortex-m4"
        sources = [tmp / f"{prefix}.c", tmp / f"{prefix}_model.c", tmp / f"{prefix}_surface.c",
                   tmp / "petal_target_data.c", rt / "petal_stepper.c",
                   *(m4 / s for s in FIRMWARE_SOURCES)]
        objects = []
        for src in sources:
            obj = tmp / (src.stem + ".o")
            _run([tc.gcc, *ARCH_FLAGS, *CFLAGS, "-DPETAL_REAL=float", f"-I{rt}", f"-I{m4}",
                  f"-I{tmp}", "-c", str(src), "-o", str(obj)], cwd=tmp)
            objects.append(obj)
        elf = tmp / "firmware.elf"
        _run([tc.gcc, *ARCH_FLAGS, "-nostartfiles", "-nostdlib", "-Wl,--gc-sections",
              "-T", str(m4 / "link.ld"), f"-Wl,-Map={tmp / 'firmware.map'}",
              *map(str, objects), "-Wl,--start-group", "-lm", "-lc", "-lgcc", "-Wl,--end-group",
              "-o", str(elf)], cwd=tmp)
        publish_files(folder, FIRMWARE_KIND, {p.name: p for p in sorted(tmp.iterdir())
                                              if p.is_file()}, __version__)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)   # our own temporary folder
    return Firmware(design, folder / "firmware.elf", folder / "firmware.map", folder, prefix,
                    len(vectors), loop_steps, tc)


def _run(cmd: list[str], cwd: Path | None = None, timeout: float = 600) -> str:
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, timeout=timeout)
    if proc.returncode != 0:
        first = (proc.stderr or proc.stdout).strip().splitlines()
        raise ToolchainError(f"{Path(cmd[0]).name} failed: "
                             f"{first[0] if first else 'exit ' + str(proc.returncode)}")
    return proc.stdout


# ---------------------------------------------------------------------------------------------
# Running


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

    @property
    def instructions_per_call(self) -> float:
        return float(self.instructions.mean())


def _floats(words: list[str]) -> np.ndarray:
    return np.array([int(w, 16) for w in words], np.uint32).view(np.float32).astype(np.float64)


def run_firmware(fw: Firmware, timeout: float = 900) -> TargetOutput:
    """Run the firmware under QEMU (instruction-counting mode) and decode its report."""
    cmd = [fw.toolchain.qemu, *QEMU_MACHINE, "-kernel", str(fw.elf)]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise ToolchainError(f"qemu-system-arm: {fw.elf} did not finish in {timeout:g} s") \
            from None
    text = proc.stdout + proc.stderr   # QEMU's semihosting console may be either
    if proc.returncode != 0 or "END" not in text:
        where = "a fault" if "PETAL-FAULT" in text else f"exit code {proc.returncode}"
        raise ToolchainError(f"firmware {fw.elf} stopped with {where}: "
                             f"{(text.strip().splitlines() or [''])[-1]}")
    U, rc, s, ticks = {}, {}, {}, {}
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
        elif tag == "LOOP":
            out["loop"] = (int(parts[1]), int(parts[2]), _floats(parts[3:]))
        elif tag in ("STACK", "CALIB"):
            out[tag] = [int(p) for p in parts[1:]]
    k = fw.n_vectors
    if len(U) != k or len(s) != k or "loop" not in out:
        raise ToolchainError(f"firmware {fw.elf}: incomplete report ({len(U)} of {k} vectors)")
    loops, loop_ticks = out["CALIB"]
    per_instruction = loop_ticks / (2 * loops)   # the calibration loop is 2 instructions long
    return TargetOutput(np.array([U[i] for i in range(k)]), np.array([rc[i] for i in range(k)]),
                        np.array([s[i] for i in range(k)]), out["loop"][0], out["loop"][1],
                        out["loop"][2], out["STACK"][0],
                        np.array([ticks[i] for i in range(k)]) / per_instruction, per_instruction)


# ---------------------------------------------------------------------------------------------
# Static analysis of the ELF


def reachable_functions(fw: Firmware, root: str) -> set[str]:
    """Functions reachable from ``root`` by direct calls and tail branches (objdump -d)."""
    text = _run([fw.toolchain.objdump, "-d", "--no-show-raw-insn", str(fw.elf)])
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


def section_sizes(fw: Firmware, name: str = "firmware.elf") -> dict[str, int]:
    """text (code + rodata), data, bss of the ELF or of one object file of the build
    (arm-none-eabi-size, Berkeley format)."""
    line = _run([fw.toolchain.size, str(fw.folder / name)]).splitlines()[1].split()
    return {"text": int(line[0]), "data": int(line[1]), "bss": int(line[2])}


def static_stack(fw: Firmware) -> dict[str, tuple[int, str]]:
    """Per-function frames from the .su files: name -> (bytes, static|dynamic|bounded)."""
    out = {}
    for su in fw.folder.glob("*.su"):
        for line in su.read_text().splitlines():
            where, size, kind = line.rsplit("\t", 2) if line.count("\t") >= 2 else (line, 0, "")
            out[where.rsplit(":", 1)[-1]] = (int(size), kind)
    return out


def heap_symbols(fw: Firmware) -> list[str]:
    """Heap routines the link pulled in (none for a heap-free firmware)."""
    text = fw.map_file.read_text()
    syms = _run([fw.toolchain.nm, str(fw.elf)])
    found = set(re.findall(r"\b(_?malloc(?:_r)?|_?free(?:_r)?|_?calloc(?:_r)?|_?realloc(?:_r)?|"
                           r"_sbrk(?:_r)?)\b", syms))
    found |= {m for m in re.findall(r"\b(_malloc_r|_sbrk_r|malloc)\b", text)
              if re.search(rf"^\s+0x[0-9a-f]+\s+{m}$", text, re.M)}
    return sorted(found)


# ---------------------------------------------------------------------------------------------
# The check


@dataclass
class TargetReport:
    design: str
    passed: bool
    n_vectors: int
    n_trajectory: int
    n_random: int
    worst_bound_ratio: float            # max over states of error / bound
    max_error: float                    # N m
    max_relative_error: float           # error / (‖U_eq‖∞ + ‖U_sw‖∞)
    switching_flips: int                # components where sgn(s) differs target vs double
    states_with_flips: int
    loop_steps: int
    loop_error: float
    loop_tolerance: float
    stack_bytes: int
    instructions_per_call: float
    instructions_max: float
    checks: list = field(default_factory=list)
    bound: str = ""
    error_per_state: list = field(default_factory=list, repr=False)   # ‖ΔU‖∞ per state
    bound_per_state: list = field(default_factory=list, repr=False)
    control_period: float = 0.0          # the closed loop was sampled at T (0: continuous)

    def __repr__(self) -> str:
        return (f"<TargetReport {self.design!r}: {'passed' if self.passed else 'FAILED'}, "
                f"{self.n_vectors} states, worst error/bound {self.worst_bound_ratio:.3g}>")

    def _repr_html_(self) -> str:
        rows = "".join(f"<tr><td>{c['name']}</td><td>{'✔' if c['passed'] else '✘'}</td>"
                       f"<td>{c['value']:.4g}</td><td>{c['limit']:.4g}</td></tr>"
                       for c in self.checks)
        return (f"<b>petal target-check {html_text(self.design)}: "
                f"{'passed' if self.passed else 'FAILED'}</b><br>{self.n_vectors} states; "
                f"max ‖ΔU‖∞ {self.max_error:.3g} N m (worst error/bound "
                f"{self.worst_bound_ratio:.3g}); closed loop ‖Δx‖∞ {self.loop_error:.3g} "
                f"(tolerance {self.loop_tolerance:.3g}); {self.instructions_per_call:.0f} "
                f"instructions and {self.stack_bytes} B of stack per control call"
                "<table><tr><th>check</th><th></th><th>value</th><th>limit</th></tr>"
                f"{rows}</table>")

    def to_dict(self) -> dict:
        return jsonable(asdict(self))

    def write_json(self, path: str | Path) -> None:
        atomic_write_text(path, dumps_json(self.to_dict()))

    def __str__(self) -> str:
        lines = [f"petal target-check {one_line(self.design)}: "
                 f"{'PASSED' if self.passed else 'FAILED'}",
                 f"  {self.n_vectors} states ({self.n_trajectory} from a simulated trajectory, "
                 f"{self.n_random} random), bound {self.bound}",
                 f"  torques: max error {self.max_error:.3g} N m, relative "
                 f"{self.max_relative_error:.3g}, worst error/bound {self.worst_bound_ratio:.3g}",
                 f"  switching: sgn(s) differs in {self.switching_flips} components of "
                 f"{self.states_with_flips} states (compared with the target's own σ)",
                 f"  closed loop: {self.loop_steps} RK4 steps"
                 + (f" (sampled at T = {self.control_period:g} s, torque held)"
                    if self.control_period else "")
                 + ", ‖x_target − x_host‖∞ "
                 f"{self.loop_error:.3g} (tolerance {self.loop_tolerance:.3g})",
                 f"  stack {self.stack_bytes} B per control call, "
                 f"{self.instructions_per_call:.0f} instructions per control call (mean; max "
                 f"{self.instructions_max:.0f})"]
        for c in self.checks:
            lines.append(f"  [{'ok  ' if c['passed'] else 'FAIL'}] {c['name']}: "
                         f"value {c['value']:.4g} limit {c['limit']:.4g}")
        return "\n".join(lines)


def sample_states(design: Design, n_trajectory: int, n_random: int, seed: int = 0) -> np.ndarray:
    """Rows [t, X, Xdot, theta, thetadot], rounded to float: ``n_trajectory`` samples of the
    design's simulated run (host C backend, over t_final: reaching and sliding phases) and
    ``n_random`` random states around the formation."""
    from .simulation import simulate

    n = design.n_robots
    rows = []
    if n_trajectory:
        run = simulate(design, backend="c",
                       record_every=max(1, int(round(design.simulation.t_final
                                                     / design.simulation.dt / 1000))))
        idx = np.unique(np.linspace(0, len(run.t) - 1, n_trajectory).astype(int))
        rows += [np.concatenate([[run.t[k]], run.X[k], run.Xdot[k], run.theta[k],
                                 run.thetadot[k]]) for k in idx]
    rng = np.random.default_rng(seed)
    centre = np.array([float(e.evaluate(0.0, "numpy")) for e in design.trajectory])
    extent = max(float(np.ptp(design.basis, axis=0).max()), 1.0)
    for _ in range(n_random):
        X = (design.basis + centre + rng.normal(size=(n, 2)) * extent / 4).ravel()
        rows.append(np.concatenate([[rng.uniform(0, design.simulation.t_final)], X,
                                    rng.normal(size=2 * n) * 2, rng.uniform(-np.pi, np.pi, n),
                                    rng.normal(size=n)]))
    return np.asarray(np.array(rows, np.float32), np.float64)


def switching_of(design: Design, s: np.ndarray) -> np.ndarray:
    """sw(s) of the design's switching function, elementwise (numpy; s in Z order)."""
    implicit = design.gains.switching == "implicit"
    return switching_values(design, s, implicit_layers(design) if implicit else None)


def implicit_layers(design: Design) -> np.ndarray:
    """K_k T per component of s (Z order), the implicit law's layers."""
    layers = np.zeros(2 * design.n_robots)
    for level, g in zip(design.topology.levels, design.level_gains(), strict=True):
        layers[level.slice()] = g.reaching_rate * design.simulation.control_period
    return layers


def _switching_sensitivity(design: Design, vectors: np.ndarray) -> np.ndarray:
    """‖∂U/∂σ‖∞ Δσ per state for sat/tanh, Δσ = 64 u (λ_max‖Z‖∞ + ‖Ż‖∞)/φ (module doc)."""
    n = design.n_robots
    d = design.symbolic
    args = [ca.SX.sym(nm, sz) for nm, sz in (("t", 1), ("X", 2 * n), ("Xdot", 2 * n),
                                             ("theta", n), ("thetadot", n), ("sigma", 2 * n))]
    jac = ca.Function("dU_dsigma", args, [ca.jacobian(d.controller_given_switching(*args),
                                                      args[-1])])
    lam = max(g.lam for g in design.level_gains())
    out = []
    for v in vectors:
        X, Xd = v[1:1 + 2 * n], v[1 + 2 * n:1 + 4 * n]
        J = np.array(jac(v[0], X, Xd, v[1 + 4 * n:1 + 5 * n], v[1 + 5 * n:], np.zeros(2 * n)))
        ds = RHO * (lam * np.abs(design.cbt.apply(X)).max()
                    + np.abs(design.cbt.apply(Xd)).max())
        phi = (float(implicit_layers(design).min()) if design.gains.switching == "implicit"
               else design.gains.boundary_layer)
        out.append(np.abs(J).sum(axis=1).max() * ds / phi)
    return np.array(out)


def firmware_inputs(design: Design, n_trajectory: int = 150, n_random: int = 100,
                    loop_time: float = 0.05, seed: int = 0) -> tuple[np.ndarray, np.ndarray, int]:
    """Test vectors (:func:`sample_states`), the closed-loop start (the design's initial state,
    rounded to float) and the number of RK4 steps covering ``loop_time``."""
    from .simulation import initial_state

    vectors = sample_states(design, n_trajectory, n_random, seed)
    x0 = np.asarray(np.float32(initial_state(design)), np.float64)
    spec = design.simulation
    if spec.control_period > 0:   # whole control periods
        periods = max(1, int(round(loop_time / spec.control_period)))
        return vectors, x0, periods * spec.steps_per_period
    return vectors, x0, max(1, int(round(loop_time / spec.dt)))


def target_check(design: Design, *, n_trajectory: int = 150, n_random: int = 100,
                 loop_time: float = 0.05, seed: int = 0, folder: str | Path | None = None,
                 force: bool = False,
                 progress: bool = False) -> TargetReport:
    """Build, run on QEMU and compare with the host double reference (module docstring)."""
    import sys

    if n_trajectory < 0 or n_random < 0 or n_trajectory + n_random < 1:
        raise DesignError(f"target-check: state counts must be ≥ 0 and not both 0 "
                          f"(trajectory {n_trajectory}, random {n_random})")
    tc = find_toolchain()
    say = (lambda msg: print(msg, file=sys.stderr, flush=True)) if progress else (lambda m: None)
    say(f"target-check {one_line(design.name)}: host vectors")
    vectors, x0, steps = firmware_inputs(design, n_trajectory, n_random, loop_time, seed)
    spec = design.simulation
    with tempfile.TemporaryDirectory(prefix="petal-target-") as scratch:
        out_dir = Path(folder) if folder else Path(scratch) / "firmware"
        say(f"target-check {one_line(design.name)}: building firmware")
        fw = build_firmware(design, out_dir, vectors, x0, spec.dt, steps, tc, force=force,
                            label=f"--keep {folder}" if folder else None)
        say(f"target-check {one_line(design.name)}: running {len(vectors)} vectors and "
            f"{steps} steps on qemu-system-arm (mps2-an386)")
        out = run_firmware(fw)

    return compare(design, vectors, out, x0, steps, n_random)


def compare(design: Design, vectors: np.ndarray, out: TargetOutput, x0: np.ndarray, steps: int,
            n_random: int = 0) -> TargetReport:
    """The checks of :func:`target_check` on a decoded target report (module docstring)."""
    n = design.n_robots
    spec = design.simulation
    n_traj = len(vectors) - n_random
    t, X, Xd = vectors[:, 0], vectors[:, 1:1 + 2 * n], vectors[:, 1 + 2 * n:1 + 4 * n]
    th, thd = vectors[:, 1 + 4 * n:1 + 5 * n], vectors[:, 1 + 5 * n:]
    K = len(vectors)
    given = design.symbolic.controller_given_switching.map(K)
    args = (t[None, :], X.T, Xd.T, th.T, thd.T)
    sigma = switching_of(design, out.s)
    U_ref = np.array(given(*args, sigma.T)).T
    U_eq = np.array(given(*args, np.zeros((2 * n, K)))).T
    s_double = np.array(design.symbolic.surfaces.map(K)(t[None, :], X.T, Xd.T)[2]).T
    flips = np.sign(s_double) != np.sign(out.s) if design.gains.switching == "sign" else \
        np.zeros_like(out.s, bool)
    scale = np.abs(U_eq).max(axis=1) + np.abs(U_ref - U_eq).max(axis=1)
    err = np.abs(out.U - U_ref).max(axis=1)
    bound = RHO * scale + FLOOR
    if design.gains.switching != "sign":
        bound = bound + _switching_sensitivity(design, vectors)
    ratio = float((err / bound).max())

    if spec.control_period > 0:
        from .simulation.sampled import compiled_final_state

        x_host = compiled_final_state(design, x0, steps // spec.steps_per_period)
    else:
        x_host = build(design).simulate(x0, spec.dt, steps)["x_final"]
    loop_err = float(np.abs(out.x_final - x_host).max())
    loop_tol = 4 * steps * U_FLOAT * max(float(np.abs(x_host).max()), float(np.abs(x0).max()))
    checks = [
        {"name": "torques-within-float-bound", "passed": ratio <= 1.0, "value": ratio,
         "limit": 1.0},
        {"name": "control-return-codes", "passed": bool(np.all(out.rc == 0)),
         "value": float(np.count_nonzero(out.rc)), "limit": 0.0},
        {"name": "closed-loop-final-state", "passed": out.loop_rc == 0 and loop_err <= loop_tol,
         "value": loop_err, "limit": loop_tol},
        {"name": "states-compared", "passed": K >= 200, "value": float(K), "limit": 200.0},
    ]
    return TargetReport(
        design=design.name, passed=all(c["passed"] for c in checks), n_vectors=K,
        n_trajectory=n_traj, n_random=n_random, worst_bound_ratio=ratio,
        max_error=float(err.max()), max_relative_error=float((err / scale).max()),
        switching_flips=int(flips.sum()), states_with_flips=int(flips.any(axis=1).sum()),
        loop_steps=steps, loop_error=loop_err, loop_tolerance=loop_tol,
        stack_bytes=out.stack_bytes, instructions_per_call=out.instructions_per_call,
        instructions_max=float(out.instructions.max()), checks=checks,
        error_per_state=err.tolist(), bound_per_state=bound.tolist(),
        control_period=spec.control_period,
        bound=f"‖ΔU‖∞ ≤ {RHO:.3g}·(‖U_eq‖∞ + ‖U_sw‖∞) + {FLOOR:g} N m")


def symbol_size(fw: Firmware, name: str) -> int:
    """Size in bytes of one symbol of the ELF (0 if absent)."""
    for line in _run([fw.toolchain.nm, "-S", str(fw.elf)]).splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[3] == name:
            return int(parts[1], 16)
    return 0


def resources(design: Design, folder: str | Path | None = None, n_states: int = 20) -> dict:
    """Flash, RAM, stack, heap and instruction figures of the design's firmware, on
    ``n_states`` random states and one closed-loop step. Flash excludes the test vectors'
    table (it is the harness's data, not the controller's)."""
    tc = find_toolchain()
    vectors = sample_states(design, 0, n_states)
    from .plant import build_plant

    plant = build_plant(design.robots, design.simulation.state)
    x0 = np.zeros(plant.n_states)
    with tempfile.TemporaryDirectory(prefix="petal-resources-") as scratch:
        out_dir = Path(folder) if folder else Path(scratch) / "firmware"
        fw = build_firmware(design, out_dir, vectors, x0, design.simulation.dt, 1, tc)
        out = run_firmware(fw)
        sizes = section_sizes(fw)
        vector_bytes = symbol_size(fw, "petal_target_vectors")
        controller = section_sizes(fw, f"{fw.prefix}.o")
        frames = static_stack(fw)
        reach = reachable_functions(fw, f"{fw.prefix}_control")
        heap = heap_symbols(fw)
    forbidden = sorted(f for f in reach if f in FORBIDDEN)
    # the control call's own frames (the evaluation body may be inlined into the wrapper)
    own = [frames[f] for f in (f"{fw.prefix}_control", f"{fw.prefix}_control_eval")
           if f in frames]
    frame = (sum(b for b, _ in own), "+".join(sorted({k for _, k in own})))
    return {"design": design.name, "robots": design.n_robots,
            "controller_operations": design.symbolic.n_operations,
            "flash_bytes": sizes["text"] + sizes["data"] - vector_bytes,
            "ram_bytes": sizes["data"] + sizes["bss"], "sections": sizes,
            "test_vector_bytes": vector_bytes, "controller_object": controller,
            "stack_bytes_measured": out.stack_bytes,
            "stack_frame_static": {"bytes": frame[0], "kind": frame[1]},
            "instructions_per_call": out.instructions_per_call,
            "instructions_max": float(out.instructions.max()),
            "heap_symbols": heap, "reachable_from_control": sorted(reach),
            "control_period": design.simulation.control_period,
            "cpu_load": {"clock_hz": CLOCK_HZ,
                         "period": design.simulation.control_period or DEFAULT_LOAD_PERIOD,
                         "load": cpu_load(out.instructions_per_call,
                                          design.simulation.control_period
                                          or DEFAULT_LOAD_PERIOD)},
            "double_routines_reachable": forbidden}


def markdown_table(rows: list[dict]) -> str:
    """The README's resource table."""
    head = ("| design | robots | flash (text+rodata+data) | RAM (data+bss) | controller object "
            "text | stack per control call (measured / static frame) | instructions per "
            "control call (mean / max) | CPU load at 168 MHz (period) | heap |\n"
            "|---|---|---|---|---|---|---|---|---|")
    body = [f"| `{r['design']}` | {r['robots']} | {r['flash_bytes']:,} B | {r['ram_bytes']:,} B "
            f"| {r['controller_object']['text']:,} B | {r['stack_bytes_measured']:,} B / "
            f"{r['stack_frame_static']['bytes']:,} B ({r['stack_frame_static']['kind']}) | "
            f"{r['instructions_per_call']:,.0f} / {r['instructions_max']:,.0f} | "
            f"{100 * r['cpu_load']['load']:.2g} % ({1e3 * r['cpu_load']['period']:g} ms"
            f"{'' if r['control_period'] else ', if sampled'}) | "
            f"{'none' if not r['heap_symbols'] else ', '.join(r['heap_symbols'])} |"
            for r in rows]
    return "\n".join([head, *body])


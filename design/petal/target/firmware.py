"""The test firmware image: the float controller, its plant model and surface, the runtime's
stepper and the Cortex-M4 harness (``runtime/cortex-m4/``), with test vectors compiled in."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import casadi as ca
import numpy as np

from .._escape import c_comment
from ..codegen import CodegenOptions, generate
from ..codegen.c_printer import CPrinter
from ..codegen.structured_c import check_structured, generate_structured
from ..design import Design
from ..native.abi import sampled_work_size
from ..native.compiler import build_and_publish
from ..native.runtime_files import runtime_dir
from ..simulation.loop import control_loop
from .toolchain import ARCH_FLAGS, Toolchain, compile_float_objects, find_toolchain, run_tool

CALIBRATION_LOOPS = 200000


FIRMWARE_SOURCES = ("startup.c", "semihost.c", "harness_io.c", "harness.c")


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
    n_estimator: int = 0   # the differentiator's test rows (one robot's step each)
    form: str = "straight"   # the controller's C as emitted: straight or structured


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
    lines = ["#include <math.h>", f'#include "{prefix}.h"', '#include "petal_target.h"', ""]
    lines += CPrinter("float").function(
        [f"void {prefix}_surface({real} t, const {real} X[], const {real} Xdot[], {real} s[]) {{"],
        f, real, ["t_in", "X", "Xdot"], ["s"], before=[f"  const {real} t_in[1] = {{t}};"])
    return "\n".join(lines)


FIRMWARE_KIND = "cortex-m4-firmware"


"""The kind recorded in a firmware output folder's marker (see :mod:`petal._io`)."""


def integral_size(design: Design) -> int:
    """Reals of the controller's own state in a test vector and a call: super-twisting's
    integral v (2n, docs/c-abi.md), 0 for the stateless laws."""
    return 2 * design.n_robots if design.gains.super_twisting else 0


ESTIMATORS = {"measured": 0, "differentiator": 1, "difference": 2}
"""PETAL_TARGET_ESTIMATOR of each ``simulation.sensing.velocities``: what the harness's closed
loop feeds the controller as velocities (harness.c)."""


ESTIMATOR_WIDTH = 9
"""Words of one estimator test row: one robot's z0 (3), z1 (3) and measured pose p (3)."""


def vector_width(design: Design) -> int:
    """Words of one test vector: [t, X, Xdot, theta, thetadot] and v when there is one."""
    return 1 + 6 * design.n_robots + integral_size(design)


def _config_header(design: Design, prefix: str, n_states: int, n_vectors: int,
                   loop_steps: int, n_estimator: int) -> str:
    n = design.n_robots
    real = f"{prefix}_real"
    return "\n".join([
        f"/* Firmware configuration for design '{c_comment(design.name)}' (written by petal). */",
        "#ifndef PETAL_TARGET_H", "#define PETAL_TARGET_H", "", "#include <stdint.h>", "",
        f'#include "{prefix}.h"', f'#include "{prefix}_model.h"', "",
        f"#define PETAL_TARGET_N {n}", f"#define PETAL_TARGET_NS {n_states}",
        f"#define PETAL_TARGET_N_VECTORS {n_vectors}u",
        # > 0: the call reads and replaces v, and the closed loop carries it (harness.c)
        f"#define PETAL_TARGET_V_LEN {integral_size(design)}",
        f"#define PETAL_TARGET_LOOP_STEPS {loop_steps}L",
        f"#define PETAL_TARGET_CALIBRATION {CALIBRATION_LOOPS}u",
        # a velocity design's (t, X, theta) law through its petal_control_fn adapter
        f"#define PETAL_TARGET_CONTROL {prefix}_"
        f"{'loop_' if design.actuation.velocity else ''}control",
        f"#define PETAL_TARGET_SURFACE {prefix}_surface",
        f"#define PETAL_TARGET_MODEL {prefix}_model",
        *_sampling_macros(design, n_states), *_estimator_macros(design, prefix, n_estimator),
        "",
        f"extern const uint32_t petal_target_vectors[{n_vectors}][{vector_width(design)}];",
        f"extern const uint32_t petal_target_loop[{1 + n_states}];",
        f"void {prefix}_surface({real} t, const {real} X[], const {real} Xdot[], {real} s[]);",
        "", "#endif", ""])


def _sampling_macros(design: Design, ns: int) -> list[str]:
    """The sampled loop of the firmware's closed-loop check (0 steps per period: continuous)."""
    spec = design.simulation
    n = design.n_robots
    delay = control_loop(design).delay
    quantum = float(np.float32(spec.sensing.position_quantum or 0.0))
    return [f"#define PETAL_TARGET_STEPS_PER_PERIOD {spec.steps_per_period}L",
            f"#define PETAL_TARGET_DELAY {delay}L",
            f"#define PETAL_TARGET_QUANTUM {quantum!r}f",
            f"#define PETAL_TARGET_WORK {sampled_work_size(n, ns, delay)}"]


def _estimator_macros(design: Design, prefix: str, n_rows: int) -> list[str]:
    """The velocity estimator of the closed loop (and of its own test rows): its kind, the
    period T it is stepped at (the float nearest it, as the caller passes it) and, for the
    differentiator, the generated step's names."""
    velocities = design.simulation.sensing.velocities
    lines = [f"#define PETAL_TARGET_ESTIMATOR {ESTIMATORS[velocities]}",
             f"#define PETAL_TARGET_N_ESTIMATOR {n_rows}u",
             f"#define PETAL_TARGET_PERIOD {estimator_period(design)!r}f"]
    if velocities == "differentiator":
        lines += [f'#include "{prefix}_differentiator.h"',
                  f"#define PETAL_TARGET_DIFFERENTIATOR {prefix}_differentiator",
                  f"#define PETAL_TARGET_DIFFERENTIATOR_INIT {prefix}_differentiator_init",
                  f"#define PETAL_TARGET_DIFFERENTIATOR_STEP {prefix}_differentiator_step"]
    if n_rows:
        lines.append(f"extern const uint32_t petal_target_estimator[{n_rows}]"
                     f"[{ESTIMATOR_WIDTH}];")
    return lines


def estimator_period(design: Design) -> float:
    """T as the firmware passes it to the estimator: the float nearest the control period."""
    return float(np.float32(design.simulation.control_period))


def check_form(design: Design, form: str) -> None:
    """Refuse, in one line, a ``form`` that is none, or the structured form of a design it does
    not carry (:func:`petal.codegen.structured_c.check_structured`), before any build."""
    if CodegenOptions(form=form).checked().form == "structured":
        check_structured(design)


def build_firmware(design: Design, folder: str | Path, vectors: np.ndarray,
                   loop_state: np.ndarray, loop_dt: float, loop_steps: int,
                   toolchain: Toolchain | None = None, *, force: bool = False,
                   label: str | None = None,
                   estimator_rows: np.ndarray | None = None,
                   form: str = "straight") -> Firmware:
    """Generate and compile the firmware into ``folder``.

    ``vectors``: (K, 1 + 6n) rows [t, X, Xdot, theta, thetadot] (then v, 2n more, for a
    super-twisting design: :func:`vector_width`); ``estimator_rows``: (K_e, 9) rows [z0, z1, p]
    of one robot's differentiator, each stepped once by the harness (a differentiator design;
    :mod:`.differentiator`); ``loop_state``: the plant
    state the closed-loop run starts from. The firmware is built in a private temporary folder
    and its files are then published into ``folder`` one by one
    (:func:`petal.native.compiler.build_and_publish`): Petal writes only the files it owns
    there, refuses a non-empty folder that is not a previous firmware output (unless
    ``force``), creates no folder when the build fails and never removes a folder it did not
    create. ``form``: the controller's C (``CodegenOptions.form``: straight, structured or
    auto); ``Firmware.form`` says which one auto wrote. A design the structured form does not
    carry is refused (:func:`petal.codegen.structured_c.check_structured`).
    """
    tc = toolchain or find_toolchain()
    check_form(design, form)
    options = CodegenOptions(precision="float", form=form)
    structured = (generate_structured(design, options) if options.form != "straight"
                  else None)
    code = structured or generate(design, replace(options, form="straight"))
    prefix = code.prefix
    n_states = len(loop_state)
    estimator = (np.zeros((0, ESTIMATOR_WIDTH)) if estimator_rows is None
                 else np.asarray(estimator_rows))
    if len(estimator) and design.simulation.sensing.velocities != "differentiator":
        raise ValueError("estimator rows are the differentiator's")

    def compile_into(tmp: Path) -> None:
        code.write(tmp)
        (tmp / f"{prefix}_surface.c").write_text(surface_source(design, prefix))
        (tmp / "petal_target.h").write_text(_config_header(design, prefix, n_states,
                                                           len(vectors), loop_steps,
                                                           len(estimator)))
        rows = [_bits(v) for v in vectors]
        data = ("/* Test vectors (float bit patterns) and the closed-loop start. */\n"
                '#include "petal_target.h"\n\n'
                + _array("petal_target_vectors", rows, vector_width(design))
                + (_array("petal_target_estimator", [_bits(r) for r in estimator],
                          ESTIMATOR_WIDTH) if len(estimator) else "")
                + f"const uint32_t petal_target_loop[{1 + n_states}] = {{"
                + ", ".join(_bits(np.concatenate([[loop_dt], loop_state]))) + "};\n")
        (tmp / "petal_target_data.c").write_text(data)
        rt = runtime_dir()
        m4 = rt / "cortex-m4"
        sources = [tmp / f"{prefix}.c", tmp / f"{prefix}_model.c", tmp / f"{prefix}_surface.c",
                   *(tmp / name for name in sorted(code.files)
                     if name.endswith("_differentiator.c")),
                   tmp / "petal_target_data.c", rt / "petal_stepper.c",
                   *(m4 / s for s in FIRMWARE_SOURCES)]
        objects = compile_float_objects(tc, sources, (rt, m4, tmp), tmp)
        run_tool([tc.gcc, *ARCH_FLAGS, "-nostartfiles", "-nostdlib", "-Wl,--gc-sections",
                  "-T", str(m4 / "link.ld"), f"-Wl,-Map={tmp / 'firmware.map'}",
                  *map(str, objects), "-Wl,--start-group", "-lm", "-lc", "-lgcc",
                  "-Wl,--end-group", "-o", str(tmp / "firmware.elf")], cwd=tmp)

    folder = build_and_publish(Path(folder).resolve(), FIRMWARE_KIND, compile_into,
                               force=force, label=label)
    return Firmware(design, folder / "firmware.elf", folder / "firmware.map", folder, prefix,
                    len(vectors), loop_steps, tc, len(estimator),
                    "straight" if structured is None else "structured")

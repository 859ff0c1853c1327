"""The float controller on an emulated Cortex-M4F (QEMU mps2-an386) against the host."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

import petal
from petal.apps.cli import main
from petal.target import (
    Firmware,
    build_firmware,
    compare,
    firmware_inputs,
    resources,
    run_firmware,
    target_check,
)
from petal.target.elf import FORBIDDEN, reachable_functions

pytestmark = pytest.mark.embedded
QUOTED = json.loads((Path(__file__).resolve().parents[2] / "docs" / "target-check.json")
                    .read_text())
REMEASURE = ("docs/target-check.json is stale: python scripts/figures.py --target-check && "
             "python scripts/docs.py")

# Budgets set from the measured figures (README table) with room for compiler drift:
# flash about 1.4x, stack about 2x the measured high-water mark.
BUDGETS = {"sarkar-kar-3x3": {"flash": 25_000, "stack": 1_024},
           "petal-flower": {"flash": 210_000, "stack": 11_264},  # its potential: 231 pairs
           "sarkar-kar-3x3-avoid": {"flash": 48_000, "stack": 2_304}}


# petal-flower's all-pairs potential in float is sarkar-kar-3x3-avoid's at a larger n (its
# resources and budgets are checked below); the QEMU comparison runs on the smaller presets
@pytest.mark.parametrize("preset", ["sarkar-kar-3x3", "sarkar-kar-3x3-avoid", "crossing-groups"])
def test_target_matches_host(toolchain, preset):
    report = target_check(petal.load(preset))
    assert report.passed, str(report)
    assert report.n_vectors >= 200 and report.n_trajectory >= 100
    assert report.worst_bound_ratio <= 1.0
    assert report.max_error > 0            # it really ran in float
    assert report.loop_error <= report.loop_tolerance
    assert report.instructions_per_call > 1000
    # README's target-check table (docs/target-check.json) holds what this run measures
    quoted = next(e for e in QUOTED["designs"] if e["design"] == preset)
    measured = report.to_dict()
    for key in ("n_vectors", "switching_flips", "states_with_flips", "loop_steps", "passed"):
        assert measured[key] == quoted[key], (key, measured[key], quoted[key], REMEASURE)
    for key in ("max_error", "worst_bound_ratio", "loop_error", "loop_tolerance"):
        assert measured[key] == pytest.approx(quoted[key], rel=1e-9), (key, REMEASURE)


def test_target_with_the_potential_pair_loop(toolchain):
    """potential.cutoff: the float pair loop over the grid runs on the M4F within the float
    bound, heap-free, with no software double routine reachable from the control call."""
    design = petal.load("sarkar-kar-3x3-avoid").replace_source("potential", cutoff=3.0)
    report = target_check(design)
    assert report.passed and report.worst_bound_ratio <= 1.0, str(report)
    r = resources(design)
    assert any(f.endswith("_grid_sift") for f in r["reachable_from_control"])   # the grid
    assert r["double_routines_reachable"] == [] and not r["heap_symbols"]


def test_a_different_controller_fails_the_check(toolchain, tmp_path):
    """The comparison can fail: the firmware of λ = 1 against the reference of λ = 1.001."""
    design = petal.load("sarkar-kar-3x3")
    vectors, x0, steps = firmware_inputs(design, 110, 100, loop_time=0.01)
    fw = build_firmware(design, tmp_path / "fw", vectors, x0, design.simulation.dt, steps)
    out = run_firmware(fw)
    assert compare(design, vectors, out, x0, steps, 100).passed
    other = design.with_gains(**{"lambda": 1.001})
    report = compare(other, vectors, out, x0, steps, 100)
    assert not report.passed
    assert report.worst_bound_ratio > 10


@pytest.fixture(scope="module")
def measured(toolchain):
    return {name: resources(petal.load(name)) for name in BUDGETS}


@pytest.mark.parametrize("preset", list(BUDGETS))
def test_heap_free_and_within_budgets(measured, preset):
    r = measured[preset]
    assert r["heap_symbols"] == []
    assert r["flash_bytes"] <= BUDGETS[preset]["flash"]
    assert 0 < r["stack_bytes_measured"] <= BUDGETS[preset]["stack"]
    # the measured high-water mark covers at least the control call's own frame
    assert r["stack_bytes_measured"] >= r["stack_frame_static"]["bytes"]


@pytest.mark.parametrize("preset", ["sarkar-kar-3x3", "sarkar-kar-3x3-avoid"])
def test_no_software_double_in_the_control_path(measured, toolchain, tmp_path, preset):
    r = measured[preset]
    assert any(f.endswith("_control") for f in r["reachable_from_control"])
    assert r["double_routines_reachable"] == []
    # and nowhere in the firmware at all (nm)
    design = petal.load(preset)
    vectors, x0, steps = firmware_inputs(design, 0, 2, loop_time=1e-4)
    fw = build_firmware(design, tmp_path / "fw", vectors, x0, design.simulation.dt, steps)
    symbols = subprocess.run([toolchain.nm, str(fw.elf)], capture_output=True, text=True,
                             check=True).stdout.split()
    assert not {"__aeabi_dadd", "__aeabi_dmul", "__aeabi_ddiv", "sin", "cos"} & set(symbols)


def test_call_graph_finds_double_routines(toolchain, tmp_path):
    """The reachability check is not vacuous: a float function that slips into double."""
    src = tmp_path / "slip.c"
    src.write_text("#include <math.h>\n"
                   "float leaf(float x) { return (float)(sin((double)x) * 1.5); }\n"
                   "float ctl(float x) { return leaf(x) + 1.0f; }\n"
                   "void _start(void) { volatile float r = ctl(0.5f); (void)r; for (;;) {} }\n")
    elf = tmp_path / "slip.elf"
    subprocess.run([toolchain.gcc, "-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard",
                    "-mfpu=fpv4-sp-d16", "-O1", "-fno-inline", "-nostartfiles", "-nostdlib",
                    str(src), "-Wl,--start-group", "-lm", "-lc", "-lgcc", "-Wl,--end-group",
                    "-o", str(elf)], check=True, capture_output=True)
    fw = Firmware(petal.load("sarkar-kar-3x3"), elf, elf, tmp_path, "x", 0, 0, toolchain)
    reach = reachable_functions(fw, "ctl")
    assert {"leaf", "sin"} <= reach
    assert set(FORBIDDEN) & reach


def test_instruction_counts_are_deterministic(measured):
    again = resources(petal.load("sarkar-kar-3x3"))
    assert again["instructions_per_call"] == measured["sarkar-kar-3x3"]["instructions_per_call"]


def test_cli_target_check_and_build(toolchain, tmp_path, capsys):
    out = tmp_path / "r.json"
    assert main(["target-check", "crossing-groups", "--quiet", "--json", str(out),
                 "--trajectory-states", "120", "--random-states", "90"]) == 0
    report = json.loads(out.read_text())
    assert report["passed"] and report["n_vectors"] >= 200
    # what checked, and what was checked: verify's and the generated C's hash (issue 25, 15)
    assert report["petal_version"] == petal.__version__
    assert report["design_sha256"] == petal.load("crossing-groups").fingerprint()
    assert main(["resources", "sarkar-kar-3x3", "--quiet"]) == 0
    assert "| `sarkar-kar-3x3` | 9 |" in capsys.readouterr().out


FIRMWARE_MAIN = """#include <math.h>
#include "sarkar_kar_3x3_model.h"
/* A firmware project's own main, linked against the library `petal build --target cortex-m4`
 * wrote: one control call on a resting team with the header's sizes, then one step of the
 * library's runtime (its petal_rk4_step is sarkar_kar_3x3_petal_rk4_step). Exit 0 when both
 * are OK and finite. */
static sarkar_kar_3x3_real work[8 * SARKAR_KAR_3X3_N_ROBOTS + 5 * SARKAR_KAR_3X3_N_STATES];
static sarkar_kar_3x3_real x[SARKAR_KAR_3X3_N_STATES];
int main(void) {
  sarkar_kar_3x3_real X[SARKAR_KAR_3X3_X_LEN], Xdot[SARKAR_KAR_3X3_XDOT_LEN] = {0};
  sarkar_kar_3x3_real theta[SARKAR_KAR_3X3_THETA_LEN] = {0};
  sarkar_kar_3x3_real thetadot[SARKAR_KAR_3X3_THETADOT_LEN] = {0};
  sarkar_kar_3x3_real U[SARKAR_KAR_3X3_U_LEN];
  int i;
  for (i = 0; i < SARKAR_KAR_3X3_X_LEN; ++i) X[i] = (sarkar_kar_3x3_real)(3 * i % 7);
  if (sarkar_kar_3x3_control(0.5f, X, Xdot, theta, thetadot, U) != SARKAR_KAR_3X3_OK) return 3;
  for (i = 0; i < SARKAR_KAR_3X3_U_LEN; ++i) if (!isfinite(U[i]) || U[i] == 0.0f) return 4;
  if (petal_work_size(&sarkar_kar_3x3_model) > sizeof work / sizeof work[0]) return 5;
  for (i = 0; i < SARKAR_KAR_3X3_N_STATES; ++i) x[i] = (sarkar_kar_3x3_real)(i % 5);
  if (petal_rk4_step(&sarkar_kar_3x3_model, 1e-4f, 0, x, work, U) != PETAL_OK) return 6;
  for (i = 0; i < SARKAR_KAR_3X3_N_STATES; ++i) if (!isfinite(x[i])) return 7;
  return 0;
}
"""
FIRMWARE_TOOLCHAIN = """set(CMAKE_SYSTEM_NAME Generic)
set(CMAKE_SYSTEM_PROCESSOR arm)
set(CMAKE_C_COMPILER GCC)
set(CMAKE_TRY_COMPILE_TARGET_TYPE STATIC_LIBRARY)
"""
FIRMWARE_CMAKE = """cmake_minimum_required(VERSION 3.13)
project(firmware C)
set(ARCH -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16)
set(M4 "M4DIR")
add_subdirectory(out/fw)
add_executable(app.elf main.c ${M4}/startup.c ${M4}/semihost.c)
target_include_directories(app.elf PRIVATE ${M4})
target_compile_options(app.elf PRIVATE ${ARCH} -O2 -std=c99 -Wall -Wextra -Werror -pedantic)
target_link_options(app.elf PRIVATE ${ARCH} -nostartfiles -nostdlib -T ${M4}/link.ld)
target_link_libraries(app.elf PRIVATE sarkar_kar_3x3 -Wl,--start-group m c gcc -Wl,--end-group)
get_target_property(precision sarkar_kar_3x3 PETAL_PRECISION)
message(STATUS "library precision ${precision}")
"""


def test_the_firmware_product_is_a_library_a_project_links(toolchain, cmake, tmp_path,
                                                            monkeypatch):
    """`petal build --target cortex-m4` writes lib<prefix>.a, its headers, a CMakeLists.txt
    importing it and a README without simulating (no test vectors in the product); a firmware
    CMake project adds the folder, its own main links the library (controller and runtime) and
    runs on QEMU."""
    import petal.simulation
    import petal.simulation.loop as loop

    def no_simulation(*args, **kwargs):
        raise AssertionError("building the product must not simulate")

    for module in (petal.simulation, loop):
        monkeypatch.setattr(module, "simulate", no_simulation)
    monkeypatch.chdir(tmp_path)
    assert main(["build", "sarkar-kar-3x3", "--target", "cortex-m4", "-o", "out/fw"]) == 0
    fw = tmp_path / "out" / "fw"
    assert not [p for p in (tmp_path / "out").iterdir() if p.name != "fw"]   # no leftovers
    assert {p.name for p in fw.iterdir()} == {
        ".petal-output.json", "libsarkar_kar_3x3.a", "petal.h", "petal_config.h",
        "sarkar_kar_3x3.h", "sarkar_kar_3x3_model.h", "CMakeLists.txt", "README.md"}
    symbols = subprocess.run([toolchain.nm, "--defined-only", str(fw / "libsarkar_kar_3x3.a")],
                             capture_output=True, text=True, check=True).stdout
    assert " T sarkar_kar_3x3_control" in symbols and "petal_target_vectors" not in symbols
    assert " T sarkar_kar_3x3_petal_rk4_step" in symbols and " T petal_rk4_step" not in symbols
    readme = (fw / "README.md").read_text()
    for fact in ("SARKAR_KAR_3X3_CONTROL_PERIOD", "does not saturate", "-mfloat-abi=hard",
                 "add_subdirectory", "int sarkar_kar_3x3_control(sarkar_kar_3x3_real t",
                 "**float**", petal.load("sarkar-kar-3x3").fingerprint()):
        assert fact in readme, fact
    (tmp_path / "main.c").write_text(FIRMWARE_MAIN)
    m4 = petal.native.runtime_files.runtime_dir() / "cortex-m4"
    (tmp_path / "CMakeLists.txt").write_text(FIRMWARE_CMAKE.replace("M4DIR", str(m4)))
    (tmp_path / "arm.cmake").write_text(FIRMWARE_TOOLCHAIN.replace("GCC", toolchain.gcc))
    for cmd in ([cmake, "-S", str(tmp_path), "-B", str(tmp_path / "build"),
                 f"-DCMAKE_TOOLCHAIN_FILE={tmp_path / 'arm.cmake'}"],
                [cmake, "--build", str(tmp_path / "build")]):
        proc = subprocess.run(cmd, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "library precision float" in subprocess.run(
        [cmake, "-S", str(tmp_path), "-B", str(tmp_path / "build")], capture_output=True,
        text=True).stdout
    elf = tmp_path / "build" / "app.elf"
    proc = subprocess.run([toolchain.qemu, "-machine", "mps2-an386", "-cpu", "cortex-m4",
                           "-nographic", "-monitor", "none", "-serial", "none",
                           "-semihosting-config", "enable=on,target=native", "-kernel",
                           str(elf)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_the_onboard_library_holds_the_robot_step(toolchain, tmp_path, capsys):
    """`petal build --onboard --target cortex-m4`: the M4F archive also defines the per-robot
    step (heap-free, as the rest), and its header is published; the host target refuses the
    flag in one line."""
    out = tmp_path / "fw"
    assert main(["build", "sarkar-kar-3x3", "--target", "cortex-m4", "--onboard",
                 "-o", str(out)]) == 0
    assert (out / "sarkar_kar_3x3_robot.h").exists()
    symbols = subprocess.run([toolchain.nm, "--defined-only", str(out / "libsarkar_kar_3x3.a")],
                             capture_output=True, text=True, check=True).stdout
    for name in ("sarkar_kar_3x3_robot_init", "sarkar_kar_3x3_robot_receive",
                 "sarkar_kar_3x3_robot_step", "sarkar_kar_3x3_control"):
        assert f" T {name}" in symbols, name
    capsys.readouterr()
    assert main(["build", "sarkar-kar-3x3", "--onboard", "-o", str(tmp_path / "host")]) == 2
    err = capsys.readouterr().err
    assert "--onboard" in err and err.count("\n") == 1 and not (tmp_path / "host").exists()


def test_cli_refuses_double_firmware(capsys):
    assert main(["build", "sarkar-kar-3x3", "--target", "cortex-m4", "--precision", "double",
                 "-o", "unused"]) == 2
    assert "float build" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["target-check", "sarkar-kar-3x3"],
                                  ["resources", "sarkar-kar-3x3"]])
def test_missing_toolchain_is_a_clear_error(monkeypatch, capsys, tmp_path, argv):
    monkeypatch.setenv("PATH", str(tmp_path))
    assert main([*argv, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "arm-none-eabi-gcc" in err and "Traceback" not in err and len(err.splitlines()) == 1


def test_target_vectors_come_from_the_trajectory():
    design = petal.load("sarkar-kar-3x3")
    vectors, x0, steps = firmware_inputs(design, 150, 100)
    assert len(vectors) >= 200
    assert np.all(vectors == vectors.astype(np.float32))      # float-rounded on both sides
    t = vectors[:150, 0]
    assert t.min() == 0 and t.max() >= 0.9 * design.simulation.t_final

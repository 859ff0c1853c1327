"""`petal generate -o DIR` writes a folder that compiles alone: gcc -c *.c and CMake, double
and float, with no include path and no -D; its README and CMakeLists carry no raw design text."""

import shutil
import subprocess

import numpy as np
import pytest

from petal.apps.cli import main
from petal.codegen import CodegenOptions, generate
from petal.codegen.c_folder import markdown_code
from petal.native.runtime_files import RUNTIME_SOURCES, runtime_dir

from ..conftest import make_design

STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2"]
CC = shutil.which("gcc") or shutil.which("cc")


def _folder(tmp_path, precision, design="sarkar-kar-3x3"):
    out = tmp_path / precision
    assert main(["generate", design, "-o", str(out), "--precision", precision]) == 0
    return out


@pytest.mark.parametrize("precision", ["double", "float"])
def test_folder_compiles_with_gcc_alone(tmp_path, precision):
    out = _folder(tmp_path, precision)
    sources = sorted(p.name for p in out.glob("*.c"))
    assert sources == ["petal_stepper.c", "sarkar_kar_3x3.c", "sarkar_kar_3x3_model.c"]
    flags = STRICT + (["-Wdouble-promotion"] if precision == "float" else [])
    proc = subprocess.run([CC, *flags, "-c", *sources], cwd=out, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert len(list(out.glob("*.o"))) == 3
    # the runtime files are copies, byte for byte
    for name in RUNTIME_SOURCES:
        assert (out / name).read_bytes() == (runtime_dir() / name).read_bytes()


@pytest.mark.parametrize("precision", ["double", "float"])
def test_folder_builds_with_cmake(tmp_path, cmake, precision):
    out = _folder(tmp_path, precision)
    build = tmp_path / "build"
    for cmd in ([cmake, "-S", str(out), "-B", str(build)], [cmake, "--build", str(build)]):
        proc = subprocess.run(cmd, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stdout + proc.stderr
    assert (build / "libsarkar_kar_3x3.a").is_file()
    # the float option must match the folder's precision, else CMake refuses
    other = "ON" if precision == "double" else "OFF"
    proc = subprocess.run([cmake, "-S", str(out), "-B", str(tmp_path / "other"),
                           f"-DSARKAR_KAR_3X3_FLOAT={other}"], capture_output=True, text=True)
    assert proc.returncode != 0 and "regenerate it with" in proc.stderr


def test_mismatched_real_type_is_a_compile_error(tmp_path):
    out = _folder(tmp_path, "float")
    proc = subprocess.run([CC, *STRICT, "-DPETAL_REAL=double", "-c", "sarkar_kar_3x3_model.c"],
                          cwd=out, capture_output=True, text=True)
    assert proc.returncode != 0


def test_torque_law_alone_needs_only_its_two_files(tmp_path):
    out = _folder(tmp_path, "double")
    alone = tmp_path / "alone"
    alone.mkdir()
    for name in ("sarkar_kar_3x3.c", "sarkar_kar_3x3.h"):
        shutil.copy(out / name, alone / name)
    proc = subprocess.run([CC, *STRICT, "-c", "sarkar_kar_3x3.c"], cwd=alone,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    readme = (out / "README.md").read_text()
    assert "For the torque law alone only `sarkar_kar_3x3.c` and `sarkar_kar_3x3.h`" in readme


def test_readme_names_abi_sizes_hash_and_flags(paper):
    code = generate(paper, CodegenOptions(precision="float"))
    readme = code.folder()["README.md"].decode()
    assert paper.fingerprint() in readme
    assert "int sarkar_kar_3x3_control(sarkar_kar_3x3_real t" in readme
    assert "| 2n = 18 |" in readme and "n = 9" in readme and "297 reals" in readme
    assert "-std=c99 -Wall -Wextra -Werror -pedantic" in readme and "**float**" in readme


def test_hostile_design_name_stays_out_of_readme_and_cmake(tmp_path, cmake):
    name = "x` # owned <script>`) [a](b) | message(FATAL_ERROR boom) ${ENV{HOME}} *_"
    design = make_design([2, 2], name=name)
    code = generate(design, CodegenOptions(prefix="hostile"))
    files = code.folder()
    readme, lists = files["README.md"].decode(), files["CMakeLists.txt"].decode()
    assert "<script>" not in readme and "` # owned" not in readme and "](b)" not in readme
    assert "boom" not in lists and "owned" not in lists
    assert markdown_code(name) in readme
    shown = markdown_code(name)
    assert shown.count("`") == 2 and "\n" not in shown and "<U+0060>" in shown
    code.write(tmp_path / "src")
    proc = subprocess.run([cmake, "-S", str(tmp_path / "src"), "-B", str(tmp_path / "b")],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_runtime_makefile_from_the_repository_root(tmp_path):
    """`make -f runtime/Makefile GEN=…` from the root: prefix and real type from the folder."""
    root = runtime_dir().parent
    out = _folder(tmp_path, "float")
    proc = subprocess.run(["make", "-s", "-f", "runtime/Makefile", f"GEN={out}",
                           f"OUT={tmp_path / 'lib'}"], cwd=root, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "lib" / "libsarkar_kar_3x3.a").is_file()
    proc = subprocess.run(["make", "-s", "-f", "runtime/Makefile"], cwd=root,
                          capture_output=True, text=True)
    assert proc.returncode != 0 and "make -f runtime/Makefile GEN=" in proc.stderr


# Names that pass as C identifiers but break a build as file or target names (issue 25 H)

BUILD_BREAKING = ["all", "install", "help", "clean", "test", "ALL_BUILD", "stddef", "math",
                  "Math", "stdint", "string", "stdio", "limits", "features", "harness",
                  "startup", "semihost", "m", "c", "con"]


@pytest.mark.parametrize("name", BUILD_BREAKING)
def test_build_breaking_names_are_refused(tmp_path, capsys, name):
    """As a design name (petal check) and as --prefix (petal generate): exit 2, one line
    naming the key, nothing written."""
    path = tmp_path / "d.toml"
    path.write_text(make_design([2, 2], name="fine").to_toml().replace(
        'name = "fine"', f'name = "{name}"'))
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("petal: error: name: ") and len(err.splitlines()) == 1
    assert "rename the design" in err and "Traceback" not in err
    out = tmp_path / "out"
    assert main(["generate", "sarkar-kar-3x3", "-o", str(out), "--prefix", name]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"petal: error: --prefix: '{name}' ") and len(err.splitlines()) == 1
    assert not out.exists()


def _unchecked_folder(tmp_path, monkeypatch, prefix):
    """The folder of `prefix` with the name check bypassed: what the refusal prevents."""
    import petal.codegen.options

    monkeypatch.setattr(petal.codegen.options, "check_c_prefix", lambda p, where: p)
    out = tmp_path / prefix
    generate(make_design([2, 2]), CodegenOptions(prefix=prefix)).write(out)
    return out


@pytest.mark.parametrize("prefix", ["math", "stddef"])
def test_a_header_named_like_the_c_library_breaks_the_build(tmp_path, monkeypatch, prefix):
    out = _unchecked_folder(tmp_path, monkeypatch, prefix)
    proc = subprocess.run([CC, *STRICT, "-I.", "-c", *sorted(p.name for p in out.glob("*.c"))],
                          cwd=out, capture_output=True, text=True)
    assert proc.returncode != 0


def test_a_reserved_target_name_breaks_cmake(tmp_path, monkeypatch, cmake):
    out = _unchecked_folder(tmp_path, monkeypatch, "all")
    proc = subprocess.run([cmake, "-S", str(out), "-B", str(tmp_path / "b")],
                          capture_output=True, text=True)
    assert proc.returncode != 0 and "reserved" in proc.stderr


# What the caller must honour: macros in the header, the same facts in the README (issue 25 4)

CONTRACT_PROBE = r"""#include <stdio.h>
#include "PREFIX.h"
/* Uses every macro of the contract as a firmware would, in the header's own real type. */
int main(void) {
  const PREFIX_real T = UPPER_CONTROL_PERIOD;
  PREFIX_real X[UPPER_X_LEN], Xd[UPPER_XDOT_LEN], th[UPPER_THETA_LEN], thd[UPPER_THETADOT_LEN];
  PREFIX_real U[UPPER_U_LEN];
  int i;
#if UPPER_HAS_TORQUE_LIMIT
  const PREFIX_real limit[UPPER_N_ROBOTS] = UPPER_MAX_TORQUE_OF_ROBOT;
#endif
  (void)X; (void)Xd; (void)th; (void)thd; (void)U;
  printf("period %.9g\n", (double)T);
  printf("lens %d %d %d %d %d\n", UPPER_X_LEN, UPPER_XDOT_LEN, UPPER_THETA_LEN,
         UPPER_THETADOT_LEN, UPPER_U_LEN);
  printf("index %d %d %d\n", UPPER_X_INDEX(3), UPPER_TAU_R_INDEX(3), UPPER_TAU_L_INDEX(3));
  printf("filter %d\n", UPPER_SAFETY_FILTER);
  printf("limited %d\n", UPPER_HAS_TORQUE_LIMIT);
#if UPPER_HAS_TORQUE_LIMIT
  for (i = 0; i < UPPER_N_ROBOTS; ++i) printf("limit %.9g\n", (double)limit[i]);
#endif
  (void)i;
  return 0;
}
"""


def _contract_of(tmp_path, design, precision):
    """Compile the probe against the design's header (strict flags) and read what it prints."""
    code = generate(design, CodegenOptions(precision=precision, prefix="team"))
    folder = tmp_path / precision
    code.write(folder)
    probe = CONTRACT_PROBE.replace("PREFIX", "team").replace("UPPER", "TEAM")
    (folder / "probe.c").write_text(probe)
    flags = STRICT + (["-Wdouble-promotion"] if precision == "float" else [])
    proc = subprocess.run([CC, *flags, "probe.c", "-o", "probe"], cwd=folder,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    out = subprocess.run([str(folder / "probe")], capture_output=True, text=True, check=True)
    lines = [line.split() for line in out.stdout.splitlines()]
    facts = {}
    for key, *values in lines:
        facts.setdefault(key, []).append(values)
    return code, facts


def test_sampled_design_states_period_limits_and_layout(tmp_path):
    """A made-up sampled design (implicit law, a delay, one robot with its own torque limit, one
    without): every number the loop was verified with is a macro, with the right value."""
    design = make_design([2, 3], seed=3, gains={"switching": "implicit"},
                         simulation={"control_period": 0.002, "dt": 5e-4, "t_final": 1.0,
                                     "sensing": {"delay": 2}},
                         robot={"max_torque": 40.0, "overrides": {"2": {"max_torque": 12.5}}})
    assert design.torque_limits == (40.0, 12.5, 40.0, 40.0, 40.0)
    code, facts = _contract_of(tmp_path, design, "float")
    assert float(facts["period"][0][0]) == pytest.approx(0.002, rel=1e-7)
    assert facts["lens"] == [["10", "10", "5", "5", "10"]]
    assert facts["index"] == [["6", "6", "7"]]
    assert facts["filter"] == [["0"]] and facts["limited"] == [["1"]]
    assert [float(v[0]) for v in facts["limit"]] == [40.0, 12.5, 40.0, 40.0, 40.0]
    header = code.files["team.h"]
    assert "#define TEAM_MEASUREMENT_DELAY 2" in header
    assert "TEAM_MAX_TORQUE " not in header            # the limits differ: per robot only
    period = header[header.index("/* Control period"):header.index("#define TEAM_CONTROL_PERIOD")]
    assert "implicit law is only right when called every T" in period
    assert "does not saturate" in header and "counter-clockwise" in header
    readme = code.folder()["README.md"].decode()
    for macro in ("TEAM_CONTROL_PERIOD", "TEAM_MEASUREMENT_DELAY", "TEAM_MAX_TORQUE_OF_ROBOT",
                  "TEAM_SAFETY_FILTER", "TEAM_U_LEN"):
        assert f"`{macro}`" in readme
    assert "| 0.002 s |" in readme and "40, 12.5, 40, 40, 40 N m (per robot)" in readme
    assert "does not saturate" in readme and "robot 1's (tau_r, tau_l) first" in readme


def test_continuous_design_with_the_filter_states_period_zero(tmp_path):
    """Continuous, no torque limit, the CBF filter inside: period 0 with its comment, no limit,
    the filter flagged; the mixed case (one robot limited) gives the others the largest real."""
    design = make_design([2, 2], seed=4, safety={"method": "cbf", "neighbors": 2})
    code, facts = _contract_of(tmp_path, design, "double")
    assert facts["period"] == [["0"]] and facts["filter"] == [["1"]]
    assert facts["limited"] == [["0"]] and "limit" not in facts
    header = code.files["team.h"]
    assert "Continuous design" in header and "TEAM_MEASUREMENT_DELAY" not in header
    mixed = make_design([2, 2], seed=4, robot={"overrides": {"3": {"max_torque": 7.0}}})
    _, facts = _contract_of(tmp_path / "mixed", mixed, "float")
    largest = np.finfo(np.float32).max
    assert [np.float32(v[0]) for v in facts["limit"]] == [largest, largest, 7.0, largest]


# Two generated folders, double and float, in one CMake project and one program (issue 25 5)

STEP_SOURCE = r"""#include <stdio.h>
#include "PREFIX_model.h"
/* Steps this folder's model with this folder's runtime (petal.h next to PREFIX_model.h). */
int step_PREFIX(void) {
  static petal_real x[UPPER_N_STATES] = {X0};
  static petal_real work[WORK];
  petal_real U[2 * UPPER_N_ROBOTS];
  long k;
  int i, rc = 0;
  if (petal_work_size(&PREFIX_model) > WORK) return 90;
  for (k = 0; k < STEPS && rc == 0; ++k) rc = petal_rk4_step(&PREFIX_model, DT, k, x, work, U);
  for (i = 0; i < UPPER_N_STATES; ++i) printf("PREFIX %d %.17g\n", i, (double)x[i]);
  return rc;
}
"""
TWO_FOLDERS_MAIN = r"""#include <stdio.h>
int step_alpha(void);
int step_bravo(void);
int main(void) {
  int a = step_alpha(), b = step_bravo();
  printf("rc %d %d\n", a, b);
  return a || b;
}
"""
TWO_FOLDERS_CMAKE = """cmake_minimum_required(VERSION 3.10)
project(two_folders C)
add_subdirectory(alpha)
add_subdirectory(bravo)
add_executable(app main.c step_alpha.c step_bravo.c)
target_link_libraries(app PRIVATE alpha bravo)
get_target_property(alpha_precision alpha PETAL_PRECISION)
get_target_property(bravo_precision bravo PETAL_PRECISION)
message(STATUS "precisions ${alpha_precision} ${bravo_precision}")
"""


def test_two_folders_of_different_precision_link_into_one_program(tmp_path, cmake):
    """alpha (double) and bravo (float, another made-up team) added to one CMake project built
    with -Werror: no "PETAL_REAL redefined", each folder's runtime under its own names, and the
    program steps each model with its own stepper to the host build's state."""
    from petal.codegen.host import build
    from petal.simulation import initial_state

    designs = {"alpha": ("double", make_design([2, 2], seed=5)),
               "bravo": ("float", make_design([3, 2], seed=6, robot={"mass": 3.0}))}
    steps, dt = 40, 1e-3
    project = tmp_path / "project"
    expected = {}
    for prefix, (precision, design) in designs.items():
        code = generate(design, CodegenOptions(precision=precision, prefix=prefix))
        code.write(project / prefix)
        dtype, suffix = (np.float32, "f") if precision == "float" else (np.float64, "")
        x0 = np.asarray(initial_state(design), dtype)
        n, ns = design.n_robots, len(x0)
        source = (STEP_SOURCE.replace("PREFIX", prefix).replace("UPPER", prefix.upper())
                  .replace("X0", ", ".join(f"{float(v)!r}{suffix}" for v in x0))
                  .replace("WORK", str(8 * n + 5 * ns)).replace("STEPS", str(steps))
                  .replace("DT", f"({dt!r}{suffix})"))
        (project / f"step_{prefix}.c").write_text(source)
        lib = build(design, precision=precision)
        expected[prefix] = lib.simulate(x0, dt, steps)["x_final"]
    (project / "main.c").write_text(TWO_FOLDERS_MAIN)
    (project / "CMakeLists.txt").write_text(TWO_FOLDERS_CMAKE)
    strict = "-std=c99 -Wall -Wextra -Werror -pedantic -ffp-contract=off"
    configure = subprocess.run([cmake, "-S", str(project), "-B", str(tmp_path / "build"),
                                f"-DCMAKE_C_FLAGS={strict}"], capture_output=True, text=True)
    assert configure.returncode == 0, configure.stdout + configure.stderr
    proc = subprocess.run([cmake, "--build", str(tmp_path / "build")], capture_output=True,
                          text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    run = subprocess.run([str(tmp_path / "build" / "app")], capture_output=True, text=True)
    assert run.returncode == 0 and "rc 0 0" in run.stdout, run.stdout
    for prefix, (precision, _) in designs.items():
        got = np.array([float(line.split()[2]) for line in run.stdout.splitlines()
                        if line.startswith(prefix + " ")])
        rtol = 1e-5 if precision == "float" else 1e-12
        np.testing.assert_allclose(got, expected[prefix], rtol=rtol, atol=rtol)
    # each folder's runtime carries its prefix: no symbol of one archive is the other's
    symbols = {}
    for prefix in designs:
        nm = subprocess.run(["nm", "--defined-only", str(tmp_path / "build" / prefix /
                                                         f"lib{prefix}.a")],
                            capture_output=True, text=True, check=True).stdout
        symbols[prefix] = {line.split()[2] for line in nm.splitlines()
                           if len(line.split()) == 3 and line.split()[1] in "TDRB"}
        assert f"{prefix}_petal_rk4_step" in symbols[prefix]
        assert not any(s.startswith("petal_") for s in symbols[prefix])
    assert not symbols["alpha"] & symbols["bravo"]
    assert "precisions double float" in configure.stdout   # the targets' PETAL_PRECISION
    # one file including both folders' model headers is refused at compile time
    (project / "both.c").write_text('#include "alpha_model.h"\n#include "bravo_model.h"\n'
                                    "int both(void) { return 0; }\n")
    proc = subprocess.run([CC, *STRICT, "-Ialpha", "-Ibravo", "-c", "both.c"], cwd=project,
                          capture_output=True, text=True)
    assert proc.returncode != 0 and "bravo_model_needs_its_own_petal_h" in proc.stderr


def test_runtime_functions_list_is_the_stepper_s_symbols(tmp_path):
    """RUNTIME_FUNCTIONS, which petal_config.h renames, is every external symbol the compiled
    stepper defines (a new entry point that the list missed would collide again)."""
    from petal.native.abi import RUNTIME_FUNCTIONS

    obj = tmp_path / "stepper.o"
    subprocess.run([CC, *STRICT, "-DPETAL_REAL=double", f"-I{runtime_dir()}", "-c",
                    str(runtime_dir() / "petal_stepper.c"), "-o", str(obj)], check=True)
    nm = subprocess.run(["nm", "--defined-only", "--extern-only", str(obj)], capture_output=True,
                        text=True, check=True).stdout
    assert sorted(line.split()[2] for line in nm.splitlines()) == sorted(RUNTIME_FUNCTIONS)

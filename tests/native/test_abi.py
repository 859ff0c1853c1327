"""petal.native.abi against the C headers it mirrors: a C program built with runtime/petal.h
and runtime/petal_measure.h prints every macro, every structure's size and every field's
offset, and the runtime's own size functions; the Python mirror must say the same. A generated
header's return codes are the runtime's."""

from __future__ import annotations

import ctypes
import re
import shutil
import subprocess

import pytest

import petal
from petal.codegen import CodegenOptions, generate
from petal.native import abi
from petal.native.runtime_files import runtime_dir

CC = shutil.which("cc")
pytestmark = pytest.mark.skipif(CC is None, reason="needs a C compiler")

FIELDS = {
    "petal_records": [name for name, _ in abi.Records._fields_],
    "petal_sampling": [name for name, _ in abi.Sampling._fields_],
    "petal_probe": [name for name, _ in abi.Probe._fields_],
    "petal_measures": [name for name, _ in abi.Measures._fields_],
    "petal_lanes": [name for name, _ in abi.Lanes._fields_],
}
MACROS = [*abi.RETURN_CODES, "PETAL_LANES", "PETAL_TRACE_PER_LEVEL"]
#: (n robots, n states, levels, potential) of the dummy models whose sizes the C reports
TEAMS = [(1, 5, 1, 0), (9, 45, 3, 0), (22, 110, 3, 1), (7, 40, 2, 1)]


def _program() -> str:
    lines = ['#include <stdio.h>', '#include <stddef.h>', '#include "petal_measure.h"',
             "int main(void) {", "  petal_model m = {0, 0, 0, 0, 0, 0};",
             "  petal_probe p;"]
    for name in MACROS:
        lines.append(f'  printf("macro {name} %ld\\n", (long)({name}));')
    for levels in range(1, 5):
        lines.append(f'  printf("width {levels} %ld\\n", (long)PETAL_TRACE_WIDTH({levels}));')
    for struct, fields in FIELDS.items():
        lines.append(f'  printf("sizeof {struct} %zu\\n", sizeof({struct}));')
        for field in fields:
            lines.append(f'  printf("offsetof {struct}.{field} %zu\\n", '
                         f"offsetof({struct}, {field}));")
    for n, ns, levels, potential in TEAMS:
        key = f"{n}_{ns}_{levels}_{potential}"
        lines += [f"  m.n_robots = {n}; m.n_states = {ns};",
                  f"  p.n_levels = {levels}; p.potential = {potential};",
                  f'  printf("work {key} %zu\\n", petal_work_size(&m));',
                  *(f'  printf("sampled {key} {d} %zu\\n", petal_sampled_work_size(&m, {d}));'
                    for d in (0, 1, 3)),
                  f'  printf("probe {key} %zu\\n", petal_probe_size(&m, &p));']
    return "\n".join([*lines, "  return 0;", "}", ""])


@pytest.fixture(scope="module")
def reported(tmp_path_factory) -> dict[str, int]:
    """What the C program prints, as {key: number}."""
    folder = tmp_path_factory.mktemp("abi")
    (folder / "abi.c").write_text(_program())
    rt = runtime_dir()
    exe = folder / "abi"
    subprocess.run([CC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic",
                    "-DPETAL_REAL=double", f"-I{rt}", str(folder / "abi.c"),
                    str(rt / "petal_stepper.c"), str(rt / "petal_measure.c"), "-lm", "-o",
                    str(exe)], check=True)
    out = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout
    return {" ".join(line.split()[:-1]): int(line.split()[-1]) for line in out.splitlines()}


def test_the_return_codes_and_macros_are_the_headers(reported):
    for name, value in abi.RETURN_CODES.items():
        assert reported[f"macro {name}"] == value, name
    assert reported["macro PETAL_LANES"] == abi.LANES
    assert reported["macro PETAL_TRACE_PER_LEVEL"] == len(abi.TRACE_FIELDS)
    for levels in range(1, 5):
        assert reported[f"width {levels}"] == abi.trace_width(levels)


@pytest.mark.parametrize("struct", sorted(FIELDS))
def test_every_structure_has_the_headers_layout(reported, struct):
    mirror = abi.STRUCTURES[struct]
    assert reported[f"sizeof {struct}"] == ctypes.sizeof(mirror)
    for field in FIELDS[struct]:
        assert reported[f"offsetof {struct}.{field}"] == getattr(mirror, field).offset, field


@pytest.mark.parametrize("team", TEAMS)
def test_the_size_formulas_are_the_runtimes(reported, team):
    n, ns, levels, potential = team
    key = f"{n}_{ns}_{levels}_{potential}"
    assert reported[f"work {key}"] == abi.work_size(n, ns)
    for delay in (0, 1, 3):
        assert reported[f"sampled {key} {delay}"] == abi.sampled_work_size(n, ns, delay)
    assert reported[f"probe {key}"] == abi.ProbeLayout(n, levels, bool(potential)).size


def test_every_structure_and_return_code_is_mirrored():
    """The mirror covers the headers: every typedef'd struct that Python passes, every return
    code macro."""
    header = (runtime_dir() / "petal.h").read_text() + (runtime_dir()
                                                        / "petal_measure.h").read_text()
    codes = set(re.findall(r"#define (PETAL_(?:OK|ERR_\w+|MEASURE_\w+)) ", header))
    assert codes == set(abi.RETURN_CODES)
    structs = set(re.findall(r"\} (petal_\w+);", header))
    assert structs - {"petal_model"} == set(abi.STRUCTURES)   # the model is passed by address


def test_a_seeded_layout_fault_is_found(reported):
    """The comparison can fail: a mirror with a field in the wrong place differs."""

    class Swapped(ctypes.Structure):
        _fields_ = [("delay", ctypes.c_long), ("position_quantum", ctypes.c_double),
                    ("steps_per_period", ctypes.c_long), ("noise", ctypes.c_void_p)]

    assert reported["offsetof petal_sampling.position_quantum"] != \
        Swapped.position_quantum.offset


@pytest.mark.parametrize("precision", ["double", "float"])
def test_a_generated_header_states_the_runtimes_codes(precision):
    code = generate(petal.load("sarkar-kar-3x3"), CodegenOptions(precision=precision))
    header = code.files[f"{code.prefix}.h"]
    P = code.prefix.upper()
    for name, value in (("OK", abi.OK), ("ERR_NONFINITE", abi.ERR_NONFINITE),
                        ("ERR_NONFINITE_OUTPUT", abi.ERR_NONFINITE_OUTPUT)):
        assert re.search(rf"#define {P}_{name} {value}\b", header), name

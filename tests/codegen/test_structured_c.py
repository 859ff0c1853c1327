"""The structured C (``CodegenOptions(form="structured")``): the same calls as the straight-line
C, to 1e-12 relative against it and the CasADi law, on the presets it carries and on random
trees (depths 1–3, uneven groups, custom rows, robot overrides, torque limits, the three plant
states, actuator lags), double and float; strict flags, ASan/UBSan, the finite guards over the
whole arrays, a code size independent of n outside the tables, refusals in one line, the
``auto`` choice and ``petal generate --form``."""

from __future__ import annotations

import ctypes
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import petal
from petal.codegen import CodegenOptions, generate
from petal.codegen.structured_c import CROSSOVER, MAX_ROBOT_KINDS, carries, check_structured
from petal.design.loader import load_with_overrides
from petal.design.presets import preset_names
from petal.errors import DesignError
from petal.model.topology import build_topology
from petal.native import abi
from petal.native.compiler import WARNINGS

from ..conftest import make_design, random_state
from .conftest import CFLAGS, run_sanitized_harness

CC = shutil.which("gcc") or shutil.which("cc")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler")
ROOT = Path(__file__).resolve().parents[2]


class Built:
    """``<prefix>.c`` of one generated folder compiled (CFLAGS: -std=c99 -Wall -Wextra -Werror
    -pedantic -Wdouble-promotion) into a library, called through numpy arrays."""

    def __init__(self, design, folder: Path, form: str, precision: str = "double"):
        self.code = generate(design, CodegenOptions(form=form, precision=precision))
        self.code.write(folder)
        p, self.n = self.code.prefix, design.n_robots
        self.ns = self.code.info.n_states
        done = subprocess.run([CC, *CFLAGS, "-shared", "-fPIC", str(folder / f"{p}.c"), "-o",
                               str(folder / "lib.so"), "-lm"], capture_output=True, text=True)
        assert done.returncode == 0, done.stderr[-3000:]
        self.lib = ctypes.CDLL(str(folder / "lib.so"))
        self.velocity = design.actuation.velocity
        self.dtype = np.float64 if precision == "double" else np.float32
        self.scalar = ctypes.c_double if precision == "double" else ctypes.c_float
        self._control = getattr(self.lib, f"{p}_control")
        self._output = getattr(self.lib, f"{p}_plant_output")
        self._rhs = getattr(self.lib, f"{p}_plant_rhs")

    def _arr(self, v) -> np.ndarray:
        return np.ascontiguousarray(v, self.dtype)

    def control(self, t, X, Xdot, theta, thetadot, U=None):
        """(return code, U): U is the given array (untouched unless OK) or a fresh one (a
        velocity design's call reads X and theta only)."""
        arrays = [self._arr(v) for v in ((X, theta) if self.velocity
                                         else (X, Xdot, theta, thetadot))]
        U = np.zeros(2 * self.n, self.dtype) if U is None else U
        rc = self._control(self.scalar(t), *(a.ctypes.data_as(ctypes.c_void_p)
                                             for a in (*arrays, U)))
        return rc, U

    def output(self, x):
        x = self._arr(x)
        out = [np.zeros(2 * self.n, self.dtype), np.zeros(2 * self.n, self.dtype),
               np.zeros(self.n, self.dtype), np.zeros(self.n, self.dtype)]
        self._output(x.ctypes.data_as(ctypes.c_void_p),
                     *(a.ctypes.data_as(ctypes.c_void_p) for a in out))
        return out

    def rhs(self, x, U):
        x, U = self._arr(x), self._arr(U)
        xdot = np.zeros(self.ns, self.dtype)
        self._rhs(*(a.ctypes.data_as(ctypes.c_void_p) for a in (x, U, xdot)))
        return xdot


def per_robot_error(U: np.ndarray, ref: np.ndarray) -> float:
    """max over robots of |ΔU_i|∞ / |U_i|∞."""
    return float((np.abs(U - ref).reshape(-1, 2).max(axis=1)
                  / np.abs(ref).reshape(-1, 2).max(axis=1)).max())


def compare(design, tmp_path, precision="double", samples=60, seed=0, scale=None):
    """Worst per-robot relative differences of the structured C against the straight-line C
    and against the CasADi law, and of the structured plant against the straight-line
    plant (relative to its largest rate), on random states and times (positions ~ ``scale``
    m: default 10, 1.5 with a potential, every pair's repulsion felt)."""
    scale = scale or (10.0 if design.potential is None else 1.5)
    structured = Built(design, tmp_path / f"structured-{precision}", "structured", precision)
    straight = Built(design, tmp_path / f"straight-{precision}", "straight", precision)
    rng = np.random.default_rng(seed)
    n = design.n_robots
    worst = {"straight": 0.0, "casadi": 0.0, "plant": 0.0}
    for t in rng.uniform(0, 30, samples):
        state = random_state(n, rng, scale)
        rc, U = structured.control(t, *state)
        rc_line, U_line = straight.control(t, *state)
        assert rc == rc_line == abi.OK
        exact = np.array(design.controller(t, *((state[0], state[2])
                                                 if design.actuation.velocity else state)),
                         float).ravel()
        worst["straight"] = max(worst["straight"], per_robot_error(U, U_line))
        worst["casadi"] = max(worst["casadi"], per_robot_error(U, exact))
        x = rng.normal(size=structured.ns) * 3
        for a, b in zip(structured.output(x), straight.output(x), strict=True):
            worst["plant"] = max(worst["plant"], np.abs(a - b).max() / max(np.abs(b).max(), 1))
        a, b = structured.rhs(x, U_line), straight.rhs(x, U_line)
        worst["plant"] = max(worst["plant"], np.abs(a - b).max() / np.abs(b).max())
    return worst


CARRIED = [name for name in preset_names() if carries(petal.load(name))]


def test_the_form_carries_every_preset():
    """(the safety filter's: tests/codegen/test_structured_safety.py)"""
    assert CARRIED == preset_names()


@pytest.mark.parametrize("preset", CARRIED)
def test_structured_equals_straight_line_and_casadi_on_the_presets(preset, tmp_path):
    """Measured (per robot): 2.8e-15 on sarkar-kar-3x3, 8.6e-15 on petal-flower (robots within
    metres of each other: the potential's all-pairs sum); the plant to the bit."""
    worst = compare(petal.load(preset), tmp_path)
    assert max(worst.values()) <= 1e-12, worst


@pytest.mark.parametrize("potential", [{"b": 4.0, "c": 2.0, "mode": "robust"},
                                       {"b": 4.0, "c": 2.0, "cutoff": 2.5},
                                       {"b": 4.0, "c": 2.0, "cutoff": 2.5, "mode": "robust",
                                        "levels": ["intra"]}])
def test_the_potential_in_each_mode(potential, tmp_path):
    """All pairs (robust: no rate), the grid pair loop within r_c (exact and robust, on one
    level only): robots packed within a few metres, against both roads."""
    design = make_design([[2, 3], [4, 1, 2]], potential=potential,
                         gains={"lambda": 1.0, "delta": 1.0, "epsilon": [0.3, 0.3, 0.5],
                                "switching": "sat", "boundary_layer": 1.0})
    worst = compare(design, tmp_path, samples=40)
    assert max(worst.values()) <= 1e-12, worst
    without = compare(design.replace_source("potential", enabled=False), tmp_path / "off",
                      samples=5)
    assert max(without.values()) <= 1e-12


def random_groups(rng, depth: int) -> list:
    """Uneven groups: one group (depth 1), a flat list (2), groups of groups (3); sizes from 1
    up (a one-robot group has no shape vector)."""
    if depth == 1:
        return [int(rng.integers(2, 8))]
    if depth == 2:
        return [int(k) for k in rng.integers(1, 7, size=int(rng.integers(2, 6)))]
    return [random_groups(rng, 2) for _ in range(int(rng.integers(2, 4)))]


def custom_rows(rng, k: int) -> list[list[float]]:
    """k − 1 random rows of small integers over 4 (exact in binary), each summing to zero, of
    full rank."""
    while True:
        rows = rng.integers(-8, 9, size=(k - 1, k)).astype(float)
        rows[:, -1] = -rows[:, :-1].sum(axis=1)
        if np.linalg.matrix_rank(rows) == k - 1:
            return (rows / 4).tolist()


SWITCHING = ("sign", "sat", "tanh", "implicit", "fixed-time")


def random_design(seed: int):
    """A random tree with a random law, robots, plant state and transform."""
    rng = np.random.default_rng(seed)
    depth = 1 + seed % 3
    groups = random_groups(rng, depth)
    switching = SWITCHING[seed % len(SWITCHING)]
    levels = len(build_topology(groups).levels)
    gains = {"lambda": float(rng.uniform(0.5, 2)), "delta": float(rng.uniform(0.5, 2)),
             "epsilon": [float(e) for e in rng.uniform(0.2, 0.9, levels - 1)],
             "switching": switching, "boundary_layer": float(rng.uniform(0.5, 5))}
    if switching == "fixed-time":
        gains.update(fixed_time_a=0.7, fixed_time_b=1.3)
    topology = {"groups": groups, "transform": ("jacobi", "jacobi-paper", "custom")[seed % 3]}
    if topology["transform"] == "custom":   # the root's rows, and the first group's
        first = groups[0] if isinstance(groups[0], list) else groups
        custom = {"root": custom_rows(rng, len(groups))} if len(groups) > 1 else {}
        if isinstance(groups[0], list) and len(first) > 1:
            custom["1"] = custom_rows(rng, len(first))
        topology["custom"] = custom
    n = build_topology(groups).n_robots
    robot = {"overrides": {str(int(rng.integers(1, n + 1))): {"mass": 5.5, "offset": 0.07}}}
    simulation = {"state": ("constraint-exact", "six-state", "wheel-axis")[seed % 3]}
    if seed >= 9:   # a velocity team: twist or wheel speeds, limits on some robots
        robot = {"interface": ("twist", "wheel_speed")[seed % 2], "max_speed": 0.5,
                 "overrides": {"1": {"max_turn_rate": 1.5, "offset": 0.07}}}
        simulation = {}
    elif seed % 2:
        robot["max_torque"] = 3.0
    if seed % 4 == 3 and seed < 9:
        robot["actuator_lag"] = 0.02
    if switching == "implicit":
        simulation["control_period"] = 0.01
    return make_design(groups, seed=seed, topology=topology, gains=gains, robot=robot,
                       simulation=simulation)


@pytest.mark.parametrize("seed", range(11))
def test_structured_equals_straight_line_and_casadi_on_random_trees(seed, tmp_path):
    """Torque teams (seeds 0–8; measured 1.4e-15 to 1.7e-14) and velocity teams (9, 10)."""
    design = random_design(seed)
    worst = compare(design, tmp_path, samples=40, seed=seed)
    assert max(worst.values()) <= 1e-12, (design.topology, worst)


@pytest.mark.parametrize("interface, override", [
    ("twist", None), ("wheel_speed", 'robot.overrides={"3"={max_turn_rate=2.0, offset=0.06}}')])
def test_a_velocity_design(interface, override, tmp_path):
    """robotarium-9 without its safety filter (limits on v, ω and the wheel speeds; twist, and
    a wheel-speed variant whose robot 3 has its own offset and turn-rate limit): the commands
    of both roads, and the kinematic plant; some commands at a limit (the limits acted)."""
    design = load_with_overrides("robotarium-9", ['safety.method="none"',
                                                  f'robot.interface="{interface}"',
                                                  *([override] if override else [])])
    worst = compare(design, tmp_path, samples=60, scale=1.0)
    assert max(worst.values()) <= 1e-12, worst
    built = Built(design, tmp_path / "limits", "structured")
    rng = np.random.default_rng(4)
    act, at_limit = design.actuation, 0
    for t in rng.uniform(0, 30, 40):
        rc, U = built.control(t, *random_state(9, rng, 5.0))
        assert rc == abi.OK
        for i, robot in enumerate(design.robots):   # the largest of its limits' ratios
            R, r = robot.axle, robot.wheel_radius
            if interface == "twist":
                v, w = U[2 * i:2 * i + 2]
                wheels = ((v + w * R / 2) / r, (v - w * R / 2) / r)
            else:
                wheels = U[2 * i:2 * i + 2]
                v, w = r * (wheels[0] + wheels[1]) / 2, r * (wheels[0] - wheels[1]) / R
            ratio = max(abs(v) / act.max_speed[i], abs(w) / act.max_turn_rate[i],
                        max(map(abs, wheels)) / act.max_wheel_speed[i])
            assert ratio <= 1
            at_limit += abs(ratio - (1 - 2.0**-20)) < 1e-9
    assert at_limit > 20


@pytest.mark.parametrize("groups", [[1], [[1], [3, 1]], [1, 1, 1], [[[2, 1], [3]], [[2]]]])
def test_edge_trees(groups, tmp_path):
    """One robot, one-robot groups (nodes without shape vectors), a four-level tree."""
    levels = len(build_topology(groups).levels)
    design = make_design(groups, gains={"lambda": 1.0, "delta": 1.0, "switching": "sat",
                                        "epsilon": [0.4] * (levels - 1), "boundary_layer": 2.0})
    worst = compare(design, tmp_path, samples=20)
    assert max(worst.values()) <= 1e-12, worst


@pytest.mark.parametrize("which", ["paper", "tree", "cutoff", "velocity"])
def test_the_float_build_agrees_to_float_rounding(which, tmp_path):
    """float against the double CasADi law (the paper's team with a sat law, a random tree,
    crossing-groups with a cut-off): float's rounding, measured 3.7e-7 to 6.6e-6 per robot
    (and 5.6e-7 to 3.4e-6 between the two float forms); required within 1e-4."""
    design = {"paper": lambda: petal.load("sarkar-kar-3x3-onboard"),
              "tree": lambda: random_design(4),
              "cutoff": lambda: petal.load("crossing-groups").replace_source(
                  "potential", cutoff=3.0),
              "velocity": lambda: load_with_overrides(
                  "robotarium-9", ['safety.method="none"', 'robot.interface="wheel_speed"'])
              }[which]()
    scale = 10.0 if design.potential is None else 1.5
    structured = Built(design, tmp_path / "s", "structured", "float")
    straight = Built(design, tmp_path / "l", "straight", "float")
    rng = np.random.default_rng(len(which))
    worst, between = 0.0, 0.0
    for t in rng.uniform(0, 30, 40):
        state = [np.float32(v).astype(float)
                 for v in random_state(design.n_robots, rng, scale)]
        (rc, U), (rc_line, U_line) = structured.control(t, *state), straight.control(t, *state)
        assert rc == rc_line == abi.OK
        exact = np.array(design.controller(np.float32(t), *((state[0], state[2])
                                                             if structured.velocity
                                                             else state)), float).ravel()
        worst = max(worst, per_robot_error(U.astype(float), exact))
        between = max(between, per_robot_error(U.astype(float), U_line.astype(float)))
    assert worst <= 1e-4 and between <= 1e-4, (worst, between)


def assert_nonfinite_inputs_refused(built, state, n: int) -> np.ndarray:
    """A NaN or ±inf at the first, middle or last entry of every input array, and a NaN t:
    ERR_NONFINITE, and U untouched (returned: 2n sevens, for the caller's next calls)."""
    for which, array in enumerate(state):
        for at in (0, len(array) // 2, len(array) - 1):
            for bad in (np.nan, np.inf, -np.inf):
                seeded = [a.copy() for a in state]
                seeded[which][at] = bad
                U = np.full(2 * n, 7.0)
                assert built.control(1.0, *seeded, U=U)[0] == abi.ERR_NONFINITE
                assert (U == 7.0).all()
    U = np.full(2 * n, 7.0)
    assert built.control(np.nan, *state, U=U)[0] == abi.ERR_NONFINITE
    return U

def test_a_non_finite_input_anywhere_or_output_is_never_ok(tmp_path):
    """NaN or ±inf seeded at the first, a middle and the last entry of every input array (the
    loop guards cover every entry): ERR_NONFINITE; a finite input whose torque overflows:
    ERR_NONFINITE_OUTPUT; U untouched either way."""
    design = random_design(4)
    built = Built(design, tmp_path, "structured")
    n = design.n_robots
    rng = np.random.default_rng(1)
    state = random_state(n, rng)
    U = assert_nonfinite_inputs_refused(built, state, n)
    huge = [a.copy() for a in state]
    huge[3][n - 1] = 1e200   # the last robot's turn rate: C ~ d θ̇² overflows
    assert built.control(1.0, *huge, U=U)[0] == abi.ERR_NONFINITE_OUTPUT
    assert (U == 7.0).all()
    assert built.control(1.0, *state, U=U)[0] == abi.OK


SANITIZED = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include "PREFIX.h"
#include "PREFIX_model.h"

int main(void) {
  static PREFIX_real x[PFX_N_STATES], U[PFX_U_LEN];
  static PREFIX_real X[PFX_X_LEN], V[PFX_X_LEN], th[PFX_THETA_LEN], thd[PFX_THETA_LEN];
  PREFIX_real *work = malloc(sizeof(PREFIX_real) * petal_work_size(&PREFIX_model));
  long done = 0;
  int i, rc, bad = work == 0;
  for (i = 0; i < PFX_N_STATES; ++i) x[i] = (PREFIX_real)(0.3 * ((i * 7) % 11) - 1.0);
  for (i = 0; i < PFX_N_ROBOTS; ++i) {   /* the last n states: headings or turn rates */
    x[PFX_N_STATES - PFX_N_ROBOTS + i] = (PREFIX_real)(0.2 * i);
  }
  rc = petal_simulate(&PREFIX_model, (PREFIX_real)0.001, 0, 300, 1, 0, x, work, 0, &done);
  if (rc != PFX_OK || done != 300) bad = 1;
  PREFIX_plant_output(x, X, V, th, thd);
  V[PFX_X_LEN - 1] = (PREFIX_real)NAN;
  th[PFX_THETA_LEN - 1] = (PREFIX_real)NAN;   /* (a velocity design reads X and theta) */
  if (PREFIX_model.control((PREFIX_real)0.3, X, V, th, thd, U) != PFX_ERR_NONFINITE) bad = 1;
  free(work);
  printf("%s\n", bad ? "bad" : "ok");
  return bad;
}
"""


@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("which", ["tree", "cutoff", "velocity"])
def test_a_closed_loop_through_the_runtime_is_sanitizer_clean(which, precision, tmp_path):
    """The structured controller and plant stepped by the runtime's RK4 (300 steps) under
    ASan/UBSan: a three-level tree with a custom node and two robot kinds; crossing-groups
    with a cut-off (the grid's pair loop); robotarium-9 without its filter (twist)."""
    design = {"tree": lambda: random_design(2),
              "cutoff": lambda: petal.load("crossing-groups").replace_source("potential",
                                                                             cutoff=3.0),
              "velocity": lambda: load_with_overrides("robotarium-9",
                                                      ['safety.method="none"'])}[which]()
    code = generate(design, CodegenOptions(form="structured", precision=precision))
    done = run_sanitized_harness(tmp_path, code, SANITIZED, precision)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr[-2000:]


def test_the_closed_loop_equals_the_straight_line_one(tmp_path):
    """RK4 of the plant under the law (200 steps of 1 ms, a sat law's layer wide enough that
    no robot's command jumps): the two forms' states stay within 1e-12 of each other."""
    design = random_design(1)
    forms = [Built(design, tmp_path / form, form) for form in ("structured", "straight")]
    rng = np.random.default_rng(3)
    x0 = rng.normal(size=forms[0].ns)
    states = []
    for built in forms:
        x, dt = x0.copy(), 1e-3

        def field(t, x, built=built):
            rc, U = built.control(t, *built.output(x))
            assert rc == abi.OK
            return built.rhs(x, U)
        for k in range(200):
            t = k * dt
            k1 = field(t, x)
            k2 = field(t + dt / 2, x + dt / 2 * k1)
            k3 = field(t + dt / 2, x + dt / 2 * k2)
            k4 = field(t + dt, x + dt * k3)
            x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        states.append(x)
    assert np.abs(states[0] - states[1]).max() <= 1e-12 * np.abs(states[1]).max()
    assert np.abs(states[1] - x0).max() > 1e-3   # the loop moved


TABLE = re.compile(r"^static const (?:int|\w+_real) \w+\[[^\n]*= \{\n(?:  [^\n]*\n)*\};\n",
                   re.MULTILINE)


def test_the_code_outside_the_tables_does_not_grow_with_the_team():
    """Flat teams of groups of 3 with 9, 90 and 900 robots: ``<prefix>.c`` without its
    ``static const`` tables (and the header without its per-robot macros) within 5 % of each
    other (the whole .c grows 6.8×); the straight-line .c grows ~10× from 9 to 90."""
    sizes, outside = [], []
    for n in (9, 90, 900):
        code = generate(make_design([3] * (n // 3), robot={"max_torque": 2.0}),
                        CodegenOptions(form="structured"))
        text = code.files[f"{code.prefix}.c"]
        stripped = TABLE.sub("", text)
        assert not re.search(r"^static const \w+ \w+\[", stripped, re.MULTILINE)   # all matched
        header = re.sub(r"\{[^}]*\}", "{}", code.files[f"{code.prefix}.h"])
        outside.append(len(stripped) + len(header))
        sizes.append(len(text))
    assert max(outside) <= 1.05 * min(outside), outside
    assert sizes[2] > 5 * sizes[0]   # the tables did grow
    line = [len(generate(make_design([3] * (n // 3))).files["test_design.c"]) for n in (9, 90)]
    assert line[1] > 8 * line[0]


@pytest.mark.parametrize("override, key", [
    ('gains.switching="super-twisting" simulation.control_period=0.01', "gains.switching"),
    ('robot.interface="twist" robot.limit_scaling="team"', "robot.limit_scaling"),
    ('robot.interface="twist" potential.b=4.0 potential.c=2.0', "potential"),
])
def test_what_the_form_does_not_carry_is_refused_in_one_line(override, key):
    design = load_with_overrides("sarkar-kar-3x3", override.split())
    with pytest.raises(DesignError) as err:
        generate(design, CodegenOptions(form="structured"))
    assert str(err.value).startswith(key) and "\n" not in str(err.value)
    assert not carries(design)
    auto = generate(design, CodegenOptions(form="auto"))   # auto: the straight line
    assert auto.files == generate(design).files


def test_more_robot_kinds_than_the_plant_has_kernels_for_are_refused():
    n = MAX_ROBOT_KINDS + 1
    design = make_design([n], robot={"overrides": {str(i + 1): {"mass": 4.0 + 0.1 * i}
                                                   for i in range(n)}})
    with pytest.raises(DesignError, match="^robot.overrides"):
        check_structured(design)


def test_auto_picks_the_structured_form_from_the_crossover_on():
    small = make_design([CROSSOVER - 1])
    large = make_design([4] * (CROSSOVER // 4 + 1))
    assert generate(small, CodegenOptions(form="auto")).files == generate(small).files
    assert (generate(large, CodegenOptions(form="auto")).files
            == generate(large, CodegenOptions(form="structured")).files)
    assert "_zero_sum" not in generate(large).files["test_design.c"]   # the default: straight
    with pytest.raises(DesignError, match="^form: 'loops'"):
        generate(large, CodegenOptions(form="loops"))


def test_petal_generate_form(tmp_path):
    """``--form structured`` writes the structured folder (compiles with the project's
    warnings, the model file with the runtime's header); a bad value is one line, exit 2."""
    run = [sys.executable, "-m", "petal.apps.cli", "generate", "sarkar-kar-3x3"]
    env = {"PYTHONPATH": str(ROOT / "design"), "PATH": "/usr/bin:/bin"}
    done = subprocess.run([*run, "--form", "structured", "-o", str(tmp_path / "out")],
                          capture_output=True, text=True, env=env)
    assert done.returncode == 0, done.stderr
    source = (tmp_path / "out" / "sarkar_kar_3x3.c").read_text()
    assert "sarkar_kar_3x3_zero_sum" in source
    from petal.native.runtime_files import runtime_dir

    for name in ("sarkar_kar_3x3.c", "sarkar_kar_3x3_model.c"):
        subprocess.run([CC, *WARNINGS, f"-I{runtime_dir()}", "-c", str(tmp_path / "out" / name),
                        "-o", str(tmp_path / (name + ".o"))], check=True)
    bad = subprocess.run([*run, "--form", "loops", "-o", str(tmp_path / "bad")],
                         capture_output=True, text=True, env=env)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert "argument --form: invalid choice: 'loops'" in bad.stderr.strip().splitlines()[-1]


def test_large_team_benchmark_check():
    """scripts/large_team_benchmark.py --check: both shapes at 100 and 1,000 robots, the
    straight line at 100, run to the end; the two forms' torques on the same state agree
    (its exit code) and every row and ratio is printed, and the structured closed loop's
    robot-steps per second (law + potential) at both sizes, its final states finite, and one
    ``petal verify`` of 100 robots with its wall time and peak memory printed. Times
    are the benchmark's to report, not a unit test's to assert (a shared machine's timing is
    not a verdict)."""
    script = ROOT / "scripts" / "large_team_benchmark.py"
    proc = subprocess.run([sys.executable, str(script), "--check"], capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rows = re.findall(r"^(\S+) +structured n= *(\d+)  derive\+generate +([\d.]+) s  compile +"
                      r"([\d.]+) s +([\d.]+) ns/robot", proc.stdout, re.MULTILINE)
    assert len(rows) == 4, proc.stdout
    for shape in ("flat", "three-level"):
        assert re.search(rf"^{shape} +structured ns per robot at n=1000 over n=100: [\d.]+",
                         proc.stdout, re.MULTILINE), proc.stdout
    assert "straight/structured" in proc.stdout
    loops = re.findall(r"^closed loop three-level law \+ potential structured +n= *(\d+)  build "
                       r"+[\d.]+ s +\d+ RK4 steps +([\d,]+) robot-steps/s  finite True$",
                       proc.stdout, re.MULTILINE)
    assert [n for n, _ in loops] == ["100", "1000"], proc.stdout
    # one petal verify of 100 robots in its own process: its figures and a verdict's exit
    verify = re.findall(r"^verify three-level \+ potential cutoff n= *(\d+)  --t-final 1  wall +"
                        r"[\d.]+ s  CPU +[\d.]+ s  peak +[\d.]+ GiB  exit [01]$", proc.stdout,
                        re.MULTILINE)
    assert verify == ["100"], proc.stdout


def test_the_onboard_files_sit_beside_the_structured_central_folder(tmp_path):
    """``generate_onboard`` with the structured form: the central files are the structured
    ones, the per-robot step's are unchanged, and both compile and link into one program
    (their kernels are static: the same names in two files do not clash)."""
    from petal.codegen.onboard_c import generate_onboard

    design = petal.load("sarkar-kar-3x3")
    code = generate_onboard(design, CodegenOptions(form="structured"))
    plain = generate_onboard(design)
    p = code.prefix
    assert code.files[f"{p}.c"] == generate(design, CodegenOptions(form="structured")).files[
        f"{p}.c"]
    assert code.files[f"{p}_robot.c"] == plain.files[f"{p}_robot.c"]
    code.write(tmp_path)
    (tmp_path / "main.c").write_text(
        f'#include "{p}_robot.h"\nint main(void) {{\n  {p}_robot r;\n'
        f"  {p}_real X[{p.upper()}_X_LEN] = {{0}}, U[{p.upper()}_U_LEN];\n"
        f"  return {p}_robot_init(&r, 1) | {p}_control(0, X, X, X, X, U);\n}}\n")
    subprocess.run([CC, *CFLAGS, f"-I{tmp_path}", str(tmp_path / "main.c"),
                    str(tmp_path / f"{p}.c"), str(tmp_path / f"{p}_robot.c"), "-lm", "-o",
                    str(tmp_path / "main")], check=True)
    assert subprocess.run([str(tmp_path / "main")]).returncode == 0

"""The structured C with the CBF safety filter (``[safety] method = "cbf"``, docs/safety.md):
control = the robots' maps ∘ filter ∘ nominal, the nominal from the structured law's loops,
the filter the straight-line form's hand-written C with its grid neighbour search. Against
the straight-line C and the CasADi controller (filter ∘ nominal in CasADi) to 1e-12 relative
per robot, on the presets with the filter (torque: head-on, circle-swap; velocity:
robotarium-9 with its walls) and random trees with the filter and a potential cut-off, on
states where the filter acts (robots packed) and where it does not (spread out); the
exported ``<prefix>_safety_filter``; float strict flags; the finite guards; ASan/UBSan."""

from __future__ import annotations

import ctypes
import re
import subprocess
import sys

import numpy as np
import pytest

import petal
from petal.codegen import CodegenOptions, generate
from petal.codegen.structured_c import carries, check_structured
from petal.errors import DesignError
from petal.law.onboard import check_onboard
from petal.native import abi

from ..conftest import make_design, random_state
from .conftest import run_sanitized_harness
from .test_structured_c import (
    ROOT,
    SANITIZED,
    Built,
    assert_nonfinite_inputs_refused,
    per_robot_error,
    random_design,
)

SAFETY_PRESETS = ["head-on", "circle-swap", "robotarium-9"]


def filtered_tree(seed: int, potential: bool = True):
    """A random torque tree of :func:`random_design` (seeds 0–8) with the filter (k = 3
    nearest) and, with ``potential``, a repulsion within a cut-off of 2.5 m."""
    base = random_design(seed)
    design = base.replace_source("safety", method="cbf", neighbors=3)
    if potential:
        design = design.replace_source("potential", enabled=True, b=4.0, c=2.0, cutoff=2.5)
    return design


def states(design, rng, packed: bool):
    """Robots packed in a square of 0.6 √n m side (many pairs near D: the filter acts), or
    spread out (no barrier row active): on a lattice 40 m apart, or with walls a lattice
    inside the arena away from them."""
    n = design.n_robots
    X, V, th, w = random_state(n, rng, 10.0)
    boundary = design.safety.boundary
    if packed:
        side = 0.6 * np.sqrt(n)
        X = rng.uniform(-side / 2, side / 2, 2 * n)
    elif boundary is None:
        X = np.repeat(np.arange(n) * 40.0, 2) + rng.uniform(-1, 1, 2 * n)
        X[1::2] += 40.0 * (np.arange(n) % 3)
    else:
        x0, x1, y0, y1 = boundary
        side = int(np.ceil(np.sqrt(n)))
        gx = np.linspace(x0 + 0.5, x1 - 0.5, side)
        gy = np.linspace(y0 + 0.4, y1 - 0.4, side)
        X = np.array([[gx[i % side], gy[i // side]] for i in range(n)]).ravel()
        X += rng.uniform(-0.02, 0.02, 2 * n)
    return X, V, th, w


def compare(design, tmp_path, samples=30, seed=0, precision="double"):
    """Worst per-robot relative differences of the structured C against the straight-line C
    and the CasADi controller, and how many packed states the filter changed (against the
    same design without it)."""
    structured = Built(design, tmp_path / "structured", "structured", precision)
    straight = Built(design, tmp_path / "straight", "straight", precision)
    plain = Built(design.replace_source("safety", method="none"), tmp_path / "plain",
                  "structured", precision)
    rng = np.random.default_rng(seed)
    worst = {"straight": 0.0, "casadi": 0.0}
    acted = {True: 0, False: 0}
    for k, t in enumerate(rng.uniform(0, 30, samples)):
        packed = k % 2 == 0
        state = states(design, rng, packed)
        rc, U = structured.control(t, *state)
        rc_line, U_line = straight.control(t, *state)
        assert rc == rc_line == abi.OK
        args = (state[0], state[2]) if design.actuation.velocity else state
        exact = np.array(design.controller(t, *args), float).ravel()
        worst["straight"] = max(worst["straight"], per_robot_error(U, U_line))
        worst["casadi"] = max(worst["casadi"], per_robot_error(U, exact))
        acted[packed] += per_robot_error(plain.control(t, *state)[1], U) > 1e-9
    return worst, acted


@pytest.mark.parametrize("preset", SAFETY_PRESETS)
def test_the_presets_with_the_filter(preset, tmp_path):
    """The filter acted on every packed state and on no spread one (robotarium-9: its
    nominal velocities of up to 1.4 m/s meet the walls' rows, γ w ≈ 1.2 m/s at 0.4 m, and
    the pair turns on spread states too). Measured per robot: 2e-16 (head-on), 1.6e-15
    (circle-swap), 5.7e-15 (robotarium-9), against both roads."""
    design = petal.load(preset)
    worst, acted = compare(design, tmp_path)
    assert max(worst.values()) <= 1e-12, worst
    assert acted[True] >= 10, acted
    if design.safety.boundary is None:
        assert acted[False] == 0, acted


@pytest.mark.parametrize("seed", range(9))
def test_random_trees_with_the_filter_and_a_potential_cutoff(seed, tmp_path):
    """Torque trees of depth 1–3 (custom rows, overrides, torque limits, the three states,
    lags) with the filter (k = 3) and, on even seeds, a potential within a 2.5 m cut-off
    (the grid source shared by the pair loop and the filter). Measured: 6.4e-16 to 1.2e-14
    per robot."""
    design = filtered_tree(seed, potential=seed % 2 == 0)
    worst, acted = compare(design, tmp_path, samples=20, seed=seed)
    assert max(worst.values()) <= 1e-12, (design.topology, worst)
    assert acted[True] >= 5 and acted[False] == 0, acted


def test_the_exported_filter_equals_the_straight_line_one(tmp_path):
    """``<prefix>_safety_filter`` of the structured folder (declared in the same header)
    against the straight-line one, bit for bit (the same filter source) on packed states and
    random nominals; a non-finite input anywhere is ERR_NONFINITE, outputs untouched."""
    design = filtered_tree(4, potential=False)
    n = design.n_robots
    forms = [Built(design, tmp_path / form, form) for form in ("structured", "straight")]
    assert "_safety_filter(" in forms[0].code.files[f"{forms[0].code.prefix}.h"]
    filters = [getattr(b.lib, f"{b.code.prefix}_safety_filter") for b in forms]
    rng = np.random.default_rng(5)
    changed = 0

    def call(f, X, V, A):
        a, diag = np.full(2 * n, 7.0), np.full(4, 7.0)
        args = [np.ascontiguousarray(v, float) for v in (X, V, A)] + [a, diag]
        return f(*(v.ctypes.data_as(ctypes.c_void_p) for v in args)), a, diag

    for _ in range(20):
        X, V, _, _ = states(design, rng, packed=True)
        A = rng.normal(size=2 * n) * 5
        (rc, a, diag), (rc_line, a_line, diag_line) = (call(f, X, V, A) for f in filters)
        assert rc == rc_line == abi.OK
        assert (a == a_line).all() and (diag == diag_line).all()
        changed += diag[0] > 0
    assert changed >= 10
    for which in range(3):
        for at in (0, n, 2 * n - 1):
            seeded = [X.copy(), V.copy(), A.copy()]
            seeded[which][at] = np.nan
            rc, a, diag = call(filters[0], *seeded)
            assert rc == abi.ERR_NONFINITE and (a == 7.0).all() and (diag == 7.0).all()


def test_a_non_finite_input_or_output_is_never_ok(tmp_path):
    """NaN or ±inf at the first, a middle and the last entry of every input array:
    ERR_NONFINITE; a finite turn rate so large that the torque overflows:
    ERR_NONFINITE_OUTPUT; a finite velocity so large that a barrier row overflows (the
    filter's count of non-finite rows): ERR_NONFINITE_OUTPUT; U untouched each time."""
    design = filtered_tree(2)
    built = Built(design, tmp_path, "structured")
    n = design.n_robots
    rng = np.random.default_rng(1)
    state = states(design, rng, packed=True)
    U = assert_nonfinite_inputs_refused(built, state, n)
    for which, at in ((3, n - 1), (1, 0)):   # θ̇ of the last robot; ẋ of the first
        huge = [a.copy() for a in state]
        huge[which][at] = 1e200
        assert built.control(1.0, *huge, U=U)[0] == abi.ERR_NONFINITE_OUTPUT
        assert (U == 7.0).all()
    assert built.control(1.0, *state, U=U)[0] == abi.OK


@pytest.mark.parametrize("which", ["head-on", "tree", "robotarium-9"])
def test_the_float_build_agrees_to_float_rounding(which, tmp_path):
    """The float folders compile under the strict flags (-Werror -pedantic
    -Wdouble-promotion, :class:`Built`); against the double CasADi controller on spread and
    packed states within 1e-4 per robot (float's rounding; the filter's rows are continuous
    in the state, so float moves them by rounding too). Measured against CasADi: 1.4e-6
    (head-on), 6.8e-5 (the tree), 3.7e-6 (robotarium-9); between the two float forms
    2.9e-7 to 4.0e-6."""
    design = filtered_tree(4) if which == "tree" else petal.load(which)
    structured = Built(design, tmp_path / "s", "structured", "float")
    straight = Built(design, tmp_path / "l", "straight", "float")
    rng = np.random.default_rng(len(which))
    worst = between = 0.0
    for k, t in enumerate(rng.uniform(0, 30, 30)):
        state = [np.float32(v).astype(float) for v in states(design, rng, k % 2 == 0)]
        (rc, U), (rc_line, U_line) = structured.control(t, *state), straight.control(t, *state)
        assert rc == rc_line == abi.OK
        args = (state[0], state[2]) if design.actuation.velocity else state
        exact = np.array(design.controller(np.float32(t), *args), float).ravel()
        worst = max(worst, per_robot_error(U.astype(float), exact))
        between = max(between, per_robot_error(U.astype(float), U_line.astype(float)))
    assert worst <= 1e-4 and between <= 1e-4, (worst, between)


@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("which", ["head-on", "tree", "robotarium-9"])
def test_a_closed_loop_through_the_runtime_is_sanitizer_clean(which, precision, tmp_path):
    """The structured controller with the filter and its plant stepped by the runtime's RK4
    (300 steps) under ASan/UBSan, then a NaN velocity: ERR_NONFINITE. The tree: seed 0's
    seven robots with the cut-off potential (the harness's start repeats its coordinates
    every 11 entries, so a larger team starts with robots inside each other, and both forms
    alike stop on a non-finite torque)."""
    design = filtered_tree(0) if which == "tree" else petal.load(which)
    code = generate(design, CodegenOptions(form="structured", precision=precision))
    assert re.search(r"_v?cbf_filter\(X, ", code.files[f"{code.prefix}.c"])
    done = run_sanitized_harness(tmp_path, code, SANITIZED, precision)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr[-2000:]


def test_the_per_robot_step_still_refuses_the_filter():
    """The structured central call sees the whole team and carries the filter; one robot's
    step does not (the filter needs its neighbours' nominals), in one line naming the key."""
    design = petal.load("head-on")
    check_structured(design)
    assert carries(design)
    with pytest.raises(DesignError) as err:
        check_onboard(design)
    assert str(err.value).startswith("safety.method") and "\n" not in str(err.value)
    from petal.codegen.onboard_c import generate_onboard

    with pytest.raises(DesignError, match="^safety.method"):
        generate_onboard(design)


def test_auto_with_the_filter():
    """``auto``: the straight line below the crossover, the structured form above it."""
    small = petal.load("head-on")
    assert generate(small, CodegenOptions(form="auto")).files == generate(small).files
    large = make_design([4] * 10, safety={"method": "cbf", "neighbors": 8})
    code = generate(large, CodegenOptions(form="auto"))
    assert code.files == generate(large, CodegenOptions(form="structured")).files
    assert "_zero_sum" in code.files[f"{code.prefix}.c"]


def test_the_code_outside_the_tables_does_not_grow_with_the_team():
    """With the filter (k = 8): ``<prefix>.c`` at 100 and 1,000 robots differs outside its
    per-robot tables only in the numbers that size its arrays (the digits of N, 2N and the
    grid's table): the same text, past the banner (the design's hash), once every number is
    blanked (measured: 31,859 and 31,901 characters; the whole .c 41,688 and 123,463)."""
    texts, sizes = [], []
    for n in (100, 1000):
        code = generate(make_design([10] * (n // 10), safety={"method": "cbf", "neighbors": 8}),
                        CodegenOptions(form="structured"))
        text = code.files[f"{code.prefix}.c"]
        sizes.append(len(text))
        text = re.sub(r"^static const [^\n]*= \{(?:[^;]*)\};\n", "", text.split("\n", 2)[2],
                      flags=re.MULTILINE)
        texts.append(re.sub(r"\d+", "#", text))
    assert texts[0] == texts[1]
    assert len(texts[0]) < 40_000 and sizes[1] > 2.5 * sizes[0]   # the tables did grow


def test_structured_safety_benchmark_runs():
    """scripts/structured_safety_benchmark.py at 100 robots (one supergroup of ten groups):
    the row with the filter's and the plain call's ns per robot, the stack of the call chain
    (the filter's work arrays make it larger than without), the robot-steps/s bound, and
    the runtime's closed loop run to its end (5 steps).
    Times are the benchmark's to report, not a unit test's to assert."""
    script = ROOT / "scripts" / "structured_safety_benchmark.py"
    proc = subprocess.run([sys.executable, str(script), "--sizes", "100", "--rounds", "1",
                           "--closed-loop", "--steps", "5"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    row = re.search(r"n=   100  structured with the filter \(k=8\) +([\d.]+) ns/robot  without +"
                    r"([\d.]+) ns/robot  stack +([\d.]+) kB \(without ([\d.]+) kB\)  "
                    r"robot-steps/s bound \(4 calls per RK4 step\) ([\d,]+)", proc.stdout)
    assert row, proc.stdout
    ns, plain, stack, plain_stack = (float(row.group(k)) for k in range(1, 5))
    assert ns > 0 and plain > 0 and stack > plain_stack > 0
    bound = int(row.group(5).replace(",", ""))   # ns printed to 0.01: the bound to 1e-3
    assert abs(bound - 1e9 / (4 * ns)) <= 1e-3 * bound
    assert re.search(r"n=   100  closed loop \(petal_simulate, RK4, the filter, 5 steps\) "
                     r"[\d,]+ robot-steps/s", proc.stdout), proc.stdout

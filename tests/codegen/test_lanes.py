"""Lanes (petal.codegen.lanes): a CasADi graph on a vector of runs gives each lane the bits of the
scalar code (petal.codegen.c_printer.CPrinter.body) for its run, for every operation either emits;
the measuring loop on lanes gives each run what it gives measured alone."""

from __future__ import annotations

import dataclasses
import shutil
import subprocess

import casadi as ca
import numpy as np
import pytest

from petal.codegen.c_printer import CPrinter
from petal.codegen.lanes import LanePrinter
from petal.native.abi import LANES
from petal.native.compiler import WARNINGS
from petal.simulation import measured

from ..sweeps.real import small_design

CC = shutil.which("cc") or shutil.which("gcc")


def every_operation() -> ca.Function:
    t, x = ca.SX.sym("t"), ca.SX.sym("x", 6)
    a, b, c, d, e, f = (x[i] for i in range(6))
    Y = ca.vertcat(ca.sin(a), ca.cos(a), ca.tan(b), ca.sign(b), ca.fabs(b), a < b, a <= b,
                   a == b, a != b, ca.if_else(c > 0, d, 0), ca.fmin(c, d), ca.fmax(c, d),
                   e * e, e + e, 1 / f, -f, ca.sqrt(ca.fabs(f)), ca.exp(a / 10),
                   ca.log(ca.fabs(b) + 1), ca.tanh(c), ca.fabs(a) ** b, d ** 3,
                   ca.logic_and(a, b), ca.logic_or(c, 0), ca.logic_not(d), t * a + 2.5)
    U = ca.vertcat(a * b - c / d, ca.sin(t) * e)
    xdot = ca.vertcat(Y[:4] * f, U)
    return ca.Function("f", [t, x], [Y, U, xdot])


SPECIAL = [0.0, -0.0, 1.0, -1.0, 0.5, 1e300, -1e-310, np.inf, -np.inf, np.nan, 3.0, 2.0]


def test_every_operation_of_the_scalar_code_has_a_lane_form():
    assert LanePrinter().supported(every_operation())


def test_each_lane_is_the_scalar_code_bit_for_bit(tmp_path):
    """Random and special values (±0, ±inf, NaN, subnormals, huge) on every lane, the time
    shared; outputs equal bit for bit (a NaN for a NaN), and the guards flag exactly the
    lanes whose Y leaves the limit or whose first torques are not finite."""
    f = every_operation()
    rng = np.random.default_rng(4)
    cases = rng.normal(size=(64, LANES, 6)) * 3
    cases[::3] = rng.choice(SPECIAL, size=cases[::3].shape)
    ny, nu, nx = f.nnz_out(0), f.nnz_out(1), f.nnz_out(2)
    body = CPrinter("double").body(f, "double", ["t_in", "x"], ["Y", "U", "xdot"])
    lanes = LanePrinter().body(f, ["t_in", "x"], ["Y", "out", "xdot"], frozenset({"t_in"}),
                            guard=(0, 1, nu))
    src = "\n".join([
        "#include <float.h>", "#include <math.h>", "#include <stdio.h>", LanePrinter().prelude(),
        "static void scalar(double t, const double x[], double Y[], double U[], double xdot[]) {",
        "  const double t_in[1] = {t};", *body, "}",
        "static void lanes(double t, double limit, const double x[], double Y[], double out[],",
        "                  double xdot[], double bad[]) {", "  const double t_in[1] = {t};",
        *lanes, "}",
        "int main(void) {",
        f"  double x[{LANES * 6}], Y[{ny * LANES}], U[{nu * LANES}], xd[{nx * LANES}], "
        f"bad[{2 * LANES}], s[6], Ys[{ny}], Us[{nu}], xds[{nx}];",
        "  int i, l;",
        "  while (scanf(\"%la\", &x[0]) == 1) {",
        f"    for (i = 1; i < {LANES * 6}; ++i) if (scanf(\"%la\", &x[i]) != 1) return 1;",
        "    lanes(0.25, 50.0, x, Y, U, xd, bad);",
        f"    for (l = 0; l < {LANES}; ++l) {{",
        f"      for (i = 0; i < 6; ++i) s[i] = x[i * {LANES} + l];",
        "      scalar(0.25, s, Ys, Us, xds);",
        f"      for (i = 0; i < {ny}; ++i) printf(\"%a %a\\n\", Ys[i], Y[i * {LANES} + l]);",
        f"      for (i = 0; i < {nu}; ++i) printf(\"%a %a\\n\", Us[i], U[i * {LANES} + l]);",
        f"      for (i = 0; i < {nx}; ++i) printf(\"%a %a\\n\", xds[i], xd[i * {LANES} + l]);",
        f"      printf(\"guard %g %g\\n\", bad[l], bad[{LANES} + l]);",
        "    }", "  }", "  return 0;", "}", ""])
    (tmp_path / "lanes.c").write_text(src)
    exe = tmp_path / "lanes"
    subprocess.run([CC, *WARNINGS, "-O2", "-ffp-contract=off", "-fno-fast-math",
                    str(tmp_path / "lanes.c"), "-lm", "-o", str(exe)], check=True)
    lane_major = cases.transpose(0, 2, 1).reshape(len(cases), -1)   # lane-minor per case
    stdin = "\n".join(" ".join(float(v).hex() for v in row) for row in lane_major)
    out = subprocess.run([str(exe)], input=stdin, capture_output=True, text=True,
                         check=True).stdout.split("\n")
    values = [ln.split() for ln in out if ln and not ln.startswith("guard")]
    guards = [ln.split()[1:] for ln in out if ln.startswith("guard")]
    assert len(values) == len(cases) * LANES * (ny + nu + nx)
    for want, got in values:
        w, g = float.fromhex(want), float.fromhex(got)
        assert (np.isnan(w) and np.isnan(g)) or np.float64(w).tobytes() == np.float64(g).tobytes()
    # the guards, from the scalar outputs
    rows = iter(values)
    for case in range(len(cases)):
        for lane in range(LANES):
            Ys = [float.fromhex(next(rows)[0]) for _ in range(ny)]
            Us = [float.fromhex(next(rows)[0]) for _ in range(nu)]
            for _ in range(nx):
                next(rows)
            beyond = any(not abs(v) <= 50.0 for v in Ys)
            refused = any(not np.isfinite(v) for v in Us)
            assert guards[case * LANES + lane] == [str(int(beyond)), str(int(refused))]


def _runs(design, count, seed):
    rng = np.random.default_rng(seed)
    base = design.simulation.initial or measured.default_initial(design)
    runs = []
    for k in range(count):
        robots = tuple(dataclasses.replace(r, mass=r.mass * rng.uniform(0.8, 1.2),
                                           inertia=r.inertia * rng.uniform(0.8, 1.2))
                       for r in design.robots)
        start = dataclasses.replace(base, positions=base.positions
                                    + rng.uniform(-5, 5, base.positions.shape),
                                    headings=rng.uniform(-3, 3, base.headings.shape))
        runs.append((robots if k % 3 else None, start))
    return runs


def _alone(design, run, t_final):
    (_, measures), = measured.measure_runs(design, [run], t_final=t_final, lanes=True)
    return measures


def _same(a, b) -> bool:
    if (a is None) != (b is None):
        return False
    if a is None:
        return True
    for field in dataclasses.fields(a):
        va, vb = getattr(a, field.name), getattr(b, field.name)
        if isinstance(va, np.ndarray):
            if not np.array_equal(va, vb, equal_nan=True):
                return False
        elif va != vb:
            return False
    return True


@pytest.mark.parametrize("count", [7, 4])
def test_runs_measured_on_lanes_are_the_runs_measured_alone(count):
    """Mismatched plants (the lifted plant's constants per lane) and the model's plant,
    chunks of four and a remainder; every field of every run equal to the run measured alone
    (the one-lane loop, petal_measure, in the same library: verify's loop)."""
    design = small_design(potential={"b": 4.0, "c": 2.0})
    runs = _runs(design, count, count)
    together = dict(measured.measure_runs(design, runs, t_final=0.4, lanes=True))
    assert sorted(together) == list(range(count))
    for k, run in enumerate(runs):
        alone = _alone(design, run, 0.4)
        assert alone is not None and _same(together[k], alone), k


def test_a_lane_that_diverges_is_refused_alone():
    """A start beyond the divergence limit on one lane: that run is None (as measured alone),
    its neighbours are measured as if it were not there."""
    design = small_design(potential={"b": 4.0, "c": 2.0})
    runs = _runs(design, 4, 9)
    robots, start = runs[2]
    runs[2] = (robots, dataclasses.replace(start, positions=start.positions * 1e7))
    together = dict(measured.measure_runs(design, runs, t_final=0.2, lanes=True))
    assert together[2] is None and _alone(design, runs[2], 0.2) is None
    for k in (0, 1, 3):
        assert _same(together[k], _alone(design, runs[k], 0.2)), k

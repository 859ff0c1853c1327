"""The fixed-time reaching law (gains.switching = "fixed-time", petal.law.sliding_mode): the
CasADi law against an independent numpy form (the closed-loop identity through the plain numpy
plant of conftest), the generated C against CasADi, at exactly s = 0 and where a power would
overflow, the two backends bit for bit, the design file's rules, verify's T_max check with a
seeded fault, its closed form against the exact integral, and the acceptance script's check."""

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import petal
from petal.codegen import CodegenOptions, generate
from petal.codegen.host import build
from petal.design import from_dict
from petal.design.fixed_time import fixed_time_bound
from petal.errors import DesignError
from petal.native import abi
from petal.verification.reaching import ReachingLaw

from ..conftest import make_design, random_state
from .test_super_twisting import _surface_rates

ROOT = Path(__file__).resolve().parents[2]


def fixed_time(period: float = 0.0, **gains) -> petal.Design:
    """The paper's case with the fixed-time law (sampled at ``period`` when > 0)."""
    source = json.loads(json.dumps(petal.load("sarkar-kar-3x3").source))
    source["gains"].update(switching="fixed-time", **gains)
    source["simulation"]["control_period"] = period
    return from_dict(source)


def at_rest_on_its_surface():
    """Two robots on their slots, at rest, the centroid's reference at the origin: s = 0 and
    ė = 0 exactly in every component (the products by ±1 and the sums are exact)."""
    return make_design([2], basis=[[1.0, 0.0], [-1.0, 0.0]],
                       gains={"switching": "fixed-time", "fixed_time_a": 0.3},
                       trajectory={"centroid": ["0", "0"]})


def _per_component(design):
    K = np.concatenate([np.full(2 * lv.size, g.reaching_rate) for lv, g in
                        zip(design.topology.levels, design.level_gains(), strict=True)])
    return K, design.gains.exponents


def _states(design, count, seed):
    """Random team states, a third of them scaled up to 10³ m, a third brought near their
    surfaces (Ẋ chosen so that s ≈ 1e-9 relative): the law's both regimes and its root."""
    rng = np.random.default_rng(seed)
    phi = design.cbt.matrix()
    for k in range(count):
        t = rng.uniform(0, 20)
        X, Xdot, theta, thetadot = random_state(design.n_robots, rng,
                                                scale=1e3 if k % 3 == 1 else 10.0)
        if k % 3 == 2:   # Ẋ with s ≈ 0: ė = −λ e + tiny
            e, edot, s = (np.array(v).ravel() for v in design.symbolic.surfaces(t, X, Xdot)[:3])
            Xdot = np.linalg.solve(phi, phi @ Xdot - s + rng.normal(size=s.size) * 1e-9)
        yield t, X, Xdot, theta, thetadot


def test_law_against_an_independent_numpy_form():
    """ṡ of the CasADi controller, through the numpy plant, is −K_k(|s|^a + |s|^b) sgn(s) in
    every component (the law's own equation, numpy powers; not the same code path)."""
    design = fixed_time()
    K, (a, b) = _per_component(design)
    worst = 0.0
    for t, X, Xdot, theta, thetadot in _states(design, 150, 3):
        U = np.array(design.controller(t, X, Xdot, theta, thetadot)).ravel()
        s, sdot = _surface_rates(design, t, X, Xdot, theta, thetadot, U)
        expected = -K * (np.abs(s) ** a + np.abs(s) ** b) * np.sign(s)
        worst = max(worst, float(np.abs((sdot - expected) / np.maximum(1.0, np.abs(sdot))).max()))
    assert worst < 1e-6   # the finite-difference centroid derivatives: ~1e-8 here


def test_generated_c_matches_casadi_and_is_finite_at_zero():
    design = fixed_time()
    lib = build(design)
    worst = 0.0
    for t, *state in _states(design, 300, 5):
        U_ref = np.array(design.controller(t, *state)).ravel()
        U = lib.control(t, *state)
        worst = max(worst, float(np.abs(U - U_ref).max() / np.abs(U_ref).max()))
    assert worst <= 1e-12
    rest = at_rest_on_its_surface()
    s = np.array(rest.symbolic.surfaces(0.0, rest.basis.ravel(), np.zeros(4))[2]).ravel()
    assert not s.any()   # exactly 0: the fractional powers' root, where their slope is infinite
    rc, U = build(rest).control_raw(0.0, rest.basis.ravel(), np.zeros(4), np.zeros(2),
                                    np.zeros(2))
    U_ref = np.array(rest.controller(0.0, rest.basis.ravel(), np.zeros(4), np.zeros(2),
                                     np.zeros(2))).ravel()
    assert rc == abi.OK and np.all(np.isfinite(U)) and np.array_equal(U, U_ref)


def test_generated_c_is_never_ok_with_a_non_finite_torque():
    """|s|^b overflows at |s| ≈ 1e206 (b = 1.5): the guard refuses, nothing written."""
    design = fixed_time()
    lib = build(design)
    X, Xdot, theta, thetadot = random_state(design.n_robots, np.random.default_rng(1))
    rc, U = lib.control_raw(0.5, X * 1e300, Xdot, theta, thetadot)
    assert rc != abi.OK and not U.any()
    with np.errstate(over="ignore", invalid="ignore"):
        assert not np.all(np.isfinite(np.array(design.controller(0.5, X * 1e300, Xdot, theta,
                                                                 thetadot))))


@pytest.mark.parametrize("precision", ["double", "float"])
def test_generated_c_is_strict_c99_and_finite_at_zero(tmp_path, precision):
    """The folder compiles under the strict flags; at s = ė = 0 exactly the law returns OK
    with finite torques (no negative power of 0 evaluated)."""
    design = at_rest_on_its_surface()
    code = generate(design, CodegenOptions(precision=precision))
    code.write(tmp_path)
    p, P = code.prefix, code.prefix.upper()
    (tmp_path / "main.c").write_text(f"""
#include <math.h>
#include <stdio.h>
#include "{p}.h"
int main(void) {{
  {p}_real X[{P}_X_LEN] = {{1, 0, -1, 0}}, Xd[{P}_X_LEN] = {{0}};
  {p}_real th[{P}_THETA_LEN] = {{0}}, thd[{P}_THETA_LEN] = {{0}}, U[{P}_U_LEN] = {{0}};
  int i;
  if ({p}_control(0, X, Xd, th, thd, U) != {P}_OK) return 1;
  for (i = 0; i < {P}_U_LEN; ++i) if (!isfinite(U[i])) return 2;
  puts("ok");
  return 0;
}}
""")
    flags = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wdouble-promotion"]
    subprocess.run(["gcc", *flags, f"{p}.c", "main.c", "-lm", "-o", "main"], cwd=tmp_path,
                   check=True)
    run = subprocess.run(["./main"], cwd=tmp_path, capture_output=True, text=True)
    assert run.returncode == 0 and run.stdout.strip() == "ok", run


@pytest.mark.parametrize("period", [0.0, 0.001])
def test_backends_agree_bit_for_bit(period):
    runs = [petal.simulate(fixed_time(period), backend=b, t_final=0.3) for b in ("casadi", "c")]
    assert runs[0].diverged_at is None
    np.testing.assert_array_equal(runs[0].X, runs[1].X)


@pytest.mark.parametrize("change, message", [
    ({"fixed_time_a": 1.0}, "gains.fixed_time_a: must be < 1"),
    ({"fixed_time_a": 0.0}, "gains.fixed_time_a: must be > 0"),
    ({"fixed_time_b": 1.0}, "gains.fixed_time_b: must be > 1"),
    ({"fixed_time_b": 3.5}, "gains.fixed_time_b: must be ≤ 3"),
    ({"fixed_time_b": float("nan")}, "gains.fixed_time_b"),
    ({"switching": "sign", "fixed_time_a": 0.5}, "gains.fixed_time_a: only read by"),
])
def test_design_rules(change, message):
    source = json.loads(json.dumps(fixed_time().source))
    source["gains"].update(change)
    with pytest.raises(DesignError, match=message):
        from_dict(source)


def test_cli_refuses_in_one_line(tmp_path):
    source = json.loads(json.dumps(fixed_time().source))
    source["gains"]["fixed_time_b"] = 0.5
    path = tmp_path / "ft.toml"
    path.write_text(petal.design.toml_writer.to_toml(source))
    proc = subprocess.run([sys.executable, "-m", "petal.apps.cli", "check", str(path)],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert "gains.fixed_time_b" in proc.stderr


@pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                    reason="no C compiler")
def test_the_onboard_team_gives_the_central_commands(tmp_path):
    """The per-robot step (``petal generate --onboard``) carries the design's exponents: over an
    ideal network, sampled at 1 ms with a = 0.6, b = 1.4 (not the defaults), every robot's
    command equals the central C's to 1e-9 relative at every period of 0.5 s."""
    from ..codegen.test_onboard_c import closed_loop_errors

    source = json.loads(json.dumps(fixed_time(1e-3, fixed_time_a=0.6, fixed_time_b=1.4).source))
    source["simulation"]["t_final"] = 0.5
    rel, _, scale = closed_loop_errors(from_dict(source), tmp_path, record_every=10)
    assert rel.shape == (500, 9) and scale > 0
    assert rel.max() <= 1e-9


def test_closed_form_and_bound():
    """For a = ½, b = 3/2 the reaching time is exact: ∫ ds/(K(√s + s^{3/2})) = (2/K) arctan √s,
    whose supremum π/K lies below T_max = 4/K; verify's quadrature matches it."""
    K, band = 7.0, 1e-3
    law = ReachingLaw("fixed-time", K, 0.0, band, exponents=(0.5, 1.5))
    for x in (2e-3, 0.5, 1.0, 3.0, 1e3, 1e9):
        exact = 2 / K * (math.atan(math.sqrt(x)) - math.atan(math.sqrt(band)))
        assert law.entry_time(x) == pytest.approx(exact, rel=1e-9)
        assert law.closed_form(x) == pytest.approx(2 / K * math.atan(math.sqrt(x)), rel=1e-9)
        assert law.closed_form(x) < law.bound(x) == fixed_time_bound(K, 0.5, 1.5) == 4 / K
    assert fixed_time_bound(K, 0.8, 1.25) == pytest.approx((5 + 4) / K)


def _fixed_time_checks(report):
    return {c.name: c for c in report.checks if c.name.startswith("reaching-fixed-time-")}


@pytest.mark.parametrize("period", [0.0, 0.001])
def test_verify_checks_the_bound(period):
    """Verify on the paper's case: reaching-fixed-time-<level> is required and passes; the
    continuous closed form (the law's quadrature) too (sampled: informational, with the
    reason); the first-order bound T* and envelope are not made."""
    from petal.verification import verify

    design = fixed_time(period).replace_source("simulation", t_final=4.5)
    report = verify(design, backend="c", certificates=False, record=period > 0)
    checks = _fixed_time_checks(report)
    assert len(checks) == 3 and all(c.required and c.passed for c in checks.values())
    assert all(c.value < fixed_time_bound(g.reaching_rate, 0.5, 1.5) for c, g in
               zip(checks.values(), design.level_gains(), strict=True))
    closed = [c for c in report.checks if c.name.startswith("reaching-closed-form-")]
    assert closed and all(c.passed for c in closed if c.required)
    assert all(c.required == (period == 0) for c in closed)
    assert all("reaching-fixed-time" in c.detail for c in closed if not c.required)
    assert not [c for c in report.checks
                if c.name.startswith(("lyapunov-envelope-", "reaching-bound-"))]


def test_verify_fails_on_a_controller_with_half_the_gain(monkeypatch):
    """Seeded fault: the loop runs a controller compiled with δ halved (K_k/2) while verify
    computes T_max from the design's K_k: the centroid (|s(0)| ≈ 7 m/s) then reaches after
    (4/K) arctan √7 ≈ 4.8 s > T_max = 4 s, and the check fails."""
    import petal.simulation.sampled as sampled
    from petal.law.derive import loop_controller as real
    from petal.verification import verify

    def weaker(design):
        return real(design.with_gains(delta=0.5))

    monkeypatch.setattr(sampled, "loop_controller", weaker)
    design = fixed_time(0.001).replace_source("simulation", t_final=6.0)
    report = verify(design, backend="casadi", certificates=False)
    centroid = _fixed_time_checks(report)["reaching-fixed-time-centroid"]
    assert centroid.required and not centroid.passed and centroid.value > 4.5, centroid
    assert not report.passed


def test_terminal_reaching_check_mode():
    """scripts/terminal_reaching.py --check: 10 starts with position errors from 1e-3 to
    1e3 m, every level within its T_max (continuous evaluation, C backend)."""
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "terminal_reaching.py"),
                           "--check"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr[-2000:]
    assert "initial position error 0.001 to 1e+03 m" in proc.stdout
    assert proc.stdout.count("| 10/10 |") == 3

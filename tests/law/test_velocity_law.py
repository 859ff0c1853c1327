"""The velocity-commanded law (robot.interface twist / wheel_speed) by two roads: an independent
numpy implementation written from the equations of docs/concepts.md ("Robots that take velocity
commands") against the CasADi function, and the generated C against the CasADi function."""

import shutil

import numpy as np
import pytest

from petal.codegen import CodegenOptions, generate
from petal.codegen.host import build
from petal.model.unicycle import LIMIT_MARGIN

from ..codegen.conftest import run_sanitized_harness
from ..conftest import make_design

CC = shutil.which("cc") or shutil.which("gcc")
GROUPS = [2, 3]
SLOTS = [[0.0, 0.0], [1.0, 0.0], [4.0, 0.0], [5.0, 0.5], [4.5, 1.0]]


def velocity_design(interface, switching="sign", limits=None, scaling="robot", potential=None,
                    period=0.02):
    robot = {"interface": interface, "offset": 0.08, "axle": 0.3, "wheel_radius": 0.05,
             "limit_scaling": scaling, **(limits or {})}
    sections = {"robot": robot,
                "gains": {"lambda": [0.8, 0.6, 0.5], "delta": [0.4, 0.3, 0.2],
                          "epsilon": [0.5, 0.4], "switching": switching,
                          "boundary_layer": 0.07},
                "simulation": {"dt": 1e-3, "control_period": period, "t_final": 1.0}}
    if potential:
        sections["potential"] = potential
    return make_design(GROUPS, basis=SLOTS, **sections)


# -- the law from its equations, in numpy ------------------------------------------------------

def numpy_law(design, t, X, theta):
    """U of the relative-degree-one law, from the equations (not from the CasADi graph)."""
    n = design.n_robots
    phi = design.cbt.matrix()
    shape = phi @ np.asarray(SLOTS).ravel()
    Zd = np.concatenate([shape[:-2], [0.5 * t, 3 * np.sin(0.2 * t)]])
    Zd_dot = np.concatenate([np.zeros(2 * n - 2), [0.5, 0.6 * np.cos(0.2 * t)]])
    lam, K = np.zeros(2 * n), np.zeros(2 * n)
    for level, g in zip(design.topology.levels, design.level_gains(), strict=True):
        lam[level.slice()] = g.lam
        K[level.slice()] = g.delta / g.epsilon
    e = phi @ X - Zd
    F = np.zeros(2 * n)
    if design.potential is not None:   # f_i = Σ_j b (p_i − p_j) exp(−‖p_i − p_j‖²/c)
        P = X.reshape(n, 2)
        diff = P[:, None, :] - P[None, :, :]
        w = np.exp(-(diff ** 2).sum(-1) / design.potential.c)
        f = design.potential.b * (diff * w[..., None]).sum(1)
        F = phi @ f.ravel()
    s = e - F / lam
    law, T, phi_layer = design.gains.switching, design.simulation.control_period, 0.07
    if law == "sign":
        sw = np.sign(s)
    elif law == "sat":
        sw = np.clip(s / phi_layer, -1, 1)
    elif law == "tanh":
        sw = np.tanh(s / phi_layer)
    if law == "implicit":   # backward Euler of ṡ = −λ s − K σ over T
        G = Zd_dot - (lam * s + K * np.clip(s / (K * T), -1, 1)) / (1 + lam * T)
    else:
        G = Zd_dot - lam * s - K * sw
    u = np.linalg.solve(phi, G).reshape(n, 2)
    out = np.zeros((n, 2))
    alphas = []
    for i, r in enumerate(design.robots):
        c, sn = np.cos(theta[i]), np.sin(theta[i])
        v = c * u[i, 0] + sn * u[i, 1]
        w = (-sn * u[i, 0] + c * u[i, 1]) / r.offset
        wr, wl = (v + r.axle * w / 2) / r.wheel_radius, (v - r.axle * w / 2) / r.wheel_radius
        alpha = 1.0
        for value, limit in ((abs(v), design.actuation.limits(i)[0]),
                             (abs(w), design.actuation.limits(i)[1]),
                             (max(abs(wr), abs(wl)), design.actuation.limits(i)[2])):
            if limit is not None:
                reduced = limit * (1 - LIMIT_MARGIN)
                alpha = min(alpha, reduced / max(value, reduced))
        alphas.append(alpha)
        out[i] = (v, w) if design.actuation.interface == "twist" else (wr, wl)
    alphas = np.array(alphas)
    if design.actuation.limit_scaling == "team":
        alphas[:] = alphas.min()
    return (out * alphas[:, None]).ravel()


def random_states(design, count, seed):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield (rng.uniform(0, 10), np.asarray(SLOTS).ravel() + rng.normal(size=10) * 1.5,
               rng.uniform(-np.pi, np.pi, design.n_robots))


CASES = [("twist", "sign", None, "robot", None),
         ("twist", "implicit", None, "robot", None),
         ("twist", "sat", {"max_speed": 0.4, "max_turn_rate": 2.0}, "robot", None),
         ("wheel_speed", "tanh", {"max_wheel_speed": 9.0}, "team", None),
         ("wheel_speed", "implicit", {"max_speed": 0.5, "max_wheel_speed": 8.0}, "robot",
          {"b": 0.3, "c": 1.5, "mode": "robust"}),
         ("twist", "sign", {"max_speed": 0.3, "max_wheel_speed": 7.0}, "team",
          {"b": 0.2, "c": 2.0})]


@pytest.mark.parametrize("case", CASES, ids=[f"{c[0]}-{c[1]}-{c[3]}" for c in CASES])
def test_casadi_equals_numpy_and_c(case):
    interface, law, limits, scaling, potential = case
    design = velocity_design(interface, law, limits, scaling, potential)
    assert design.controller.name_in() == ["t", "X", "theta"]
    lib = build(design) if CC else None
    limited = 0
    for t, X, theta in random_states(design, 40, seed=hash(case[:2]) % 1000):
        U = np.array(design.controller(t, X, theta)).ravel()
        expected = numpy_law(design, t, X, theta)
        np.testing.assert_allclose(U, expected, rtol=1e-9, atol=1e-12)
        if lib is not None:
            np.testing.assert_allclose(lib.control(t, X, theta), U, rtol=1e-12, atol=1e-300)
        if limits:
            limited += not np.allclose(U, numpy_law(velocity_design(interface, law, None,
                                                                    scaling, potential),
                                                    t, X, theta))
    if limits:   # the limits were active on some of the states, so the scaling was tested
        assert limited > 5


def test_limits_hold_after_the_robots_own_arithmetic():
    """The scaled command stays ≤ each limit after the robot computes its wheel speeds (the
    Robotarium's formula), in double and in single precision (the ulp trap)."""
    limits = {"max_speed": 0.2, "max_wheel_speed": 12.5}
    for precision, dtype in (("double", np.float64), ("float", np.float32)):
        design = velocity_design("twist", "sign", limits)
        lib = build(design, precision=precision) if CC else None
        for t, X, theta in random_states(design, 200, seed=7):
            X = X * 5   # far from the slots: saturated
            U = (lib.control(t, X.astype(dtype), theta.astype(dtype)) if lib is not None
                 else np.array(design.controller(t, X, theta)).ravel()).astype(dtype)
            v, w = U[0::2], U[1::2]
            half, r = dtype(0.3 / 2), dtype(0.05)
            wheels = np.maximum(np.abs((v + half * w) / r), np.abs((v - half * w) / r))
            assert np.all(np.abs(v) <= dtype(0.2)) and np.all(wheels <= dtype(12.5))
            assert np.max(wheels) > 12.5 * (1 - 1e-5) or np.max(np.abs(v)) > 0.2 * (1 - 1e-5)


def test_zero_command_at_the_reference():
    """At the formation on its trajectory, the law commands the trajectory's rate: (v, ω) moves
    every point at ż_cd (no switching: s = 0)."""
    design = velocity_design("twist", "implicit")
    t = 1.3
    X = (np.asarray(SLOTS) + [0.5 * t, 3 * np.sin(0.2 * t)]
         - np.asarray(SLOTS).mean(0)).ravel()
    theta = np.linspace(-2, 2, design.n_robots)
    U = np.array(design.controller(t, X, theta)).ravel()
    v, w = U[0::2], U[1::2]
    d = 0.08
    pdot = np.stack([v * np.cos(theta) - d * w * np.sin(theta),
                     v * np.sin(theta) + d * w * np.cos(theta)], 1)
    np.testing.assert_allclose(pdot, np.tile([0.5, 0.6 * np.cos(0.2 * t)], (5, 1)), atol=1e-12)


HARNESS = r"""
#include <math.h>
#include <stdio.h>
#include "petal.h"
#include "PREFIX.h"
#include "PREFIX_model.h"
int main(void) {
  enum { N = PFX_N_ROBOTS, NS = PFX_N_STATES };
  PREFIX_real X[2 * N], th[N], U[2 * N], x[NS];
  petal_real work[8 * N + 5 * NS], rX[10 * 2 * N], rU[10 * 2 * N];
  petal_records rec = {rX, NULL, NULL, NULL, rU};
  long done = 0;
  int i, k, rc;
  unsigned s = 1u;
  for (k = 0; k < 200; ++k) {
    for (i = 0; i < 2 * N; ++i) {
      s = s * 1103515245u + 12345u;
      X[i] = (PREFIX_real)(s % 1000) / 50;
    }
    for (i = 0; i < N; ++i) th[i] = (PREFIX_real)(i % 7) - 3;
    if (PREFIX_control((PREFIX_real)k / 10, X, th, U) != PFX_OK) return 1;
  }
  for (i = 0; i < 2 * N; ++i) U[i] = 7;
  th[1] = (PREFIX_real)NAN;
  if (PREFIX_control(0, X, th, U) != PFX_ERR_NONFINITE || U[0] != 7) return 2;
  for (i = 0; i < NS; ++i) x[i] = (PREFIX_real)((i * 7) % 11) - 5;
  rc = petal_simulate(&PREFIX_model, (petal_real)1e-3, 0, 100, 10, 0, x, work, &rec, &done);
  if (rc != 0 || done != 100) return 3;
  for (i = 0; i < NS; ++i) if (!isfinite(x[i])) return 4;
  puts("ok");
  return 0;
}
"""


@pytest.mark.skipif(CC is None, reason="no C compiler")
@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("interface", ["twist", "wheel_speed"])
def test_strict_and_sanitizer_clean(tmp_path, precision, interface):
    """-std=c99 -Wall -Wextra -Werror -pedantic, ASan/UBSan, the non-finite guard, and the
    runtime's stepper on the generated kinematic model."""
    design = velocity_design(interface, "implicit", {"max_speed": 0.5, "max_wheel_speed": 9.0})
    code = generate(design, CodegenOptions(precision=precision))
    p = code.prefix
    proc = run_sanitized_harness(tmp_path, code, HARNESS, precision)
    assert proc.returncode == 0 and "ok" in proc.stdout, proc.stderr
    header = (tmp_path / f"{p}.h").read_text()
    assert f"int {p}_control({p}_real t, const {p}_real X[], const {p}_real theta[]" in header
    assert f"#define {p.upper()}_MAX_SPEED_OF_ROBOT {{" in header
    assert "TORQUE_OF_ROBOT" not in header
    flat = header.replace("\n * ", " ")
    assert ("U: twists" if interface == "twist" else "U: wheel speeds") in flat

"""petal.model.lagrangian: the plant derived from physics, checked against eq. (1)
(docs/concepts.md).

Eq. (1)'s A, B, C are written here again, independently, in SymPy; the numeric checks compare
with petal.model.robot (what the controller uses). Seeded faults show the comparison is not vacuous.
"""

from __future__ import annotations

import ast
import dataclasses
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
import sympy as sp

from petal.errors import DesignError
from petal.model import lagrangian, robot
from petal.model.lagrangian import (
    PARAMETER_NAMES,
    casadi_dynamics,
    casadi_point_acceleration,
    numpy_point_acceleration,
    wheel_axis_model,
)

MODEL = wheel_axis_model()


@pytest.fixture
def rng():
    return np.random.default_rng(20240611)


def random_case(rng):
    """[m, I, d, R, r] with J > 0 and d ≠ 0, and a state (θ, θ̇, ṗ, u)."""
    m = rng.uniform(0.5, 10.0)
    d = rng.choice([-1.0, 1.0]) * rng.uniform(0.02, 0.5)
    J = rng.uniform(0.02, 2.0)
    params = np.array([m, J + m * d**2, d, rng.uniform(0.05, 0.5), rng.uniform(0.01, 0.2)])
    return (params, rng.uniform(-np.pi, np.pi), rng.normal(0, 2), rng.normal(0, 2, 2),
            rng.normal(0, 5, 2))


# --- eq. (1) in SymPy, written from the model statement, not from petal.model.robot ---------------

def eq1_sympy(flip_A: bool = False, J_is_I: bool = False):
    """(p̈ of eq. (1), θ̈ of eq. (1)) in the model's symbols, with optional seeded faults."""
    M = MODEL
    s, c = sp.sin(M.theta), sp.cos(M.theta)
    m, I, d, R, r = M.parameters
    J = I if J_is_I else I - m * d**2
    w = M.thetadot
    A = w * sp.Matrix([[-s * c, -s**2], [c**2, s * c]])
    B = sp.Matrix([[c / (m * r) - d * R * s / (J * r), c / (m * r) + d * R * s / (J * r)],
                   [s / (m * r) + d * R * c / (J * r), s / (m * r) - d * R * c / (J * r)]])
    C = -d * w**2 * sp.Matrix([c, s])
    pdot = sp.Matrix([M.x0dot, M.y0dot]) + d * w * sp.Matrix([-s, c])   # ṗ = q̇ + d θ̇ n
    u = sp.Matrix([M.tau_r, M.tau_l])
    return (-A if flip_A else A) * pdot + B * u + C, R * (M.tau_r - M.tau_l) / (J * r)


def lagrangian_minus_eq1(**fault):
    pdd_eq1, _ = eq1_sympy(**fault)
    return [sp.simplify(MODEL.point_acceleration[k] - pdd_eq1[k]) for k in range(2)]


def test_eq1_follows_from_the_lagrangian_symbolically():
    assert lagrangian_minus_eq1() == [0, 0]
    _, thdd_eq1 = eq1_sympy()
    assert sp.simplify(MODEL.axis_acceleration[2] - thdd_eq1) == 0


@pytest.mark.parametrize("fault", [{"flip_A": True}, {"J_is_I": True}])
def test_seeded_fault_in_eq1_is_caught_symbolically(fault):
    assert lagrangian_minus_eq1(**fault) != [0, 0]


def test_derivation_ingredients():
    M = MODEL
    s, c = sp.sin(M.theta), sp.cos(M.theta)
    m, I, d, R, r = M.parameters
    assert sp.simplify(M.constraint - (-s * M.x0dot + c * M.y0dot)) == 0
    assert sp.simplify(M.kinetic_energy - (m * (M.x0dot**2 + M.y0dot**2)
                                           + (I - m * d**2) * M.thetadot**2) / 2) == 0
    force = (M.tau_r + M.tau_l) / r
    expected_Q = [force * c, force * s, R * (M.tau_r - M.tau_l) / r]
    assert [sp.simplify(a - b) for a, b in zip(M.generalized_force, expected_Q,
                                                strict=True)] == [0, 0, 0]
    assert M.parameters == tuple(getattr(M, n) for n in PARAMETER_NAMES)


# --- the rolling constraint and its multiplier -----------------------------------------------

def constraint_rate(xdd, ydd):
    """d/dt(−sθ ẋ0 + cθ ẏ0) for given accelerations."""
    M = MODEL
    s, c = sp.sin(M.theta), sp.cos(M.theta)
    return -c * M.thetadot * M.x0dot - s * M.thetadot * M.y0dot - s * xdd + c * ydd


def test_multiplier_keeps_the_no_slip_constraint():
    M = MODEL
    s, c = sp.sin(M.theta), sp.cos(M.theta)
    xdd, ydd, _ = M.axis_acceleration
    assert sp.simplify(constraint_rate(xdd, ydd)) == 0
    # λ is the centripetal lateral force m θ̇ v, v = e·q̇ ...
    v = c * M.x0dot + s * M.y0dot
    assert sp.simplify(M.multiplier - M.mass * M.thetadot * v) == 0
    # ... and it is needed: without it (λ = 0) the robot would slip sideways.
    free = [sp.simplify(acc - k * M.multiplier / M.mass)
            for acc, k in ((xdd, -s), (ydd, c))]
    assert sp.simplify(constraint_rate(*free)) != 0


def test_point_constraint_rate_is_zero_numerically(rng):
    """The constraint d θ̇ = −sθ ẋ + cθ ẏ at the point p: its rate along the dynamics is 0."""
    for _ in range(50):
        params, theta, w, _, u = random_case(rng)
        d = params[2]
        v = rng.normal()
        pdot = v * np.array([np.cos(theta), np.sin(theta)]) + d * w * np.array(
            [-np.sin(theta), np.cos(theta)])
        pdd = numpy_point_acceleration(params, theta, w, pdot, u)
        qdot = v * np.array([np.cos(theta), np.sin(theta)])
        thdd = float(ca.DM(casadi_dynamics(params, theta, w, qdot, u)[1]))
        rate = (d * thdd - (-np.cos(theta) * w * pdot[0] - np.sin(theta) * w * pdot[1]
                            - np.sin(theta) * pdd[0] + np.cos(theta) * pdd[1]))
        assert abs(rate) <= 1e-12 * (abs(d * thdd) + np.abs(pdd).sum() + abs(w) * abs(v) + 1)


# --- numerically against petal.model.robot (what the controller uses) -----------------------------

class _JEqualsI(robot.RobotParams):
    """Seeded fault: J = I instead of I − m d²."""

    @property
    def J(self) -> float:
        return self.inertia


def eq1_robot(params, theta, w, pdot, u, flip_A=False, J_is_I=False):
    """p̈ of eq. (1) from petal.model.robot, and the magnitude of its terms (for a relative
    bound)."""
    p = (_JEqualsI if J_is_I else robot.RobotParams)(*params)
    A = np.array(robot.drift_matrix(p, theta, w), dtype=float) * (-1 if flip_A else 1)
    terms = (A @ pdot, np.array(robot.input_matrix(p, theta), dtype=float) @ u,
             np.array(robot.centripetal_term(p, theta, w), dtype=float).ravel())
    return sum(terms), sum(np.abs(t) for t in terms)


def sx_point_acceleration():
    P, th, w = ca.SX.sym("P", 5), ca.SX.sym("theta"), ca.SX.sym("thetadot")
    pd, u = ca.SX.sym("pdot", 2), ca.SX.sym("u", 2)
    return ca.Function("pdd", [P, th, w, pd, u], [casadi_point_acceleration(P, th, w, pd, u)])


def test_parameter_names_match_robot_params():
    # every dynamic parameter, in order; the collision radius is geometry, the wheel-floor
    # friction contact and the actuator lag the motor's (the plant's), not dynamics of eq. (1)
    names = tuple(f.name for f in dataclasses.fields(robot.RobotParams))
    assert PARAMETER_NAMES + ("radius", "friction", "actuator_lag") == names


def test_point_acceleration_matches_eq1_of_petal_robot(rng):
    compiled = sx_point_acceleration()
    worst = 0.0
    for _ in range(200):
        params, theta, w, pdot, u = random_case(rng)
        expected, scale = eq1_robot(params, theta, w, pdot, u)
        numeric = np.array(ca.DM(casadi_point_acceleration(list(params), theta, w, pdot, u)),
                           dtype=float).ravel()
        symbolic = np.array(compiled(params, theta, w, pdot, u), dtype=float).ravel()
        for got in (numeric, symbolic, numpy_point_acceleration(params, theta, w, pdot, u)):
            err = np.abs(got - expected) / scale
            worst = max(worst, float(err.max()))
    assert worst <= 1e-12, worst


@pytest.mark.parametrize("fault", [{"flip_A": True}, {"J_is_I": True}])
def test_seeded_fault_in_eq1_is_caught_numerically(rng, fault):
    worst = 0.0
    for _ in range(200):
        params, theta, w, pdot, u = random_case(rng)
        faulty, scale = eq1_robot(params, theta, w, pdot, u, **fault)
        got = numpy_point_acceleration(params, theta, w, pdot, u)
        worst = max(worst, float((np.abs(got - faulty) / scale).max()))
    assert worst > 0.1, worst


# --- the interface: CasADi types, numpy broadcasting, caching, independence ---------------

def test_casadi_dynamics_numbers_sx_and_mx(rng):
    params, theta, w, qdot, u = random_case(rng)
    m, _, _, R, r = params
    e, n = np.array([np.cos(theta), np.sin(theta)]), np.array([-np.sin(theta), np.cos(theta)])
    J = params[1] - m * params[2] ** 2
    expected_q = (u.sum() / (m * r)) * e + w * (e @ qdot) * n
    expected_th = R * (u[0] - u[1]) / (J * r)
    qdd, thdd = casadi_dynamics(params, theta, w, qdot, u)
    assert isinstance(qdd, ca.SX) and qdd.shape == (2, 1) and isinstance(thdd, ca.SX)
    np.testing.assert_allclose(np.array(ca.DM(qdd)).ravel(), expected_q, rtol=1e-13)
    assert float(ca.DM(thdd)) == pytest.approx(expected_th, rel=1e-13)
    for sym in (ca.SX, ca.MX):
        P, th, om = sym.sym("P", 5), sym.sym("th"), sym.sym("om")
        qd, tq = sym.sym("qd", 2), sym.sym("u", 2)
        f = ca.Function("f", [P, th, om, qd, tq], list(casadi_dynamics(P, th, om, qd, tq)))
        got_q, got_th = f(params, theta, w, qdot, u)
        np.testing.assert_allclose(np.array(got_q).ravel(), expected_q, rtol=1e-13)
        assert float(got_th) == pytest.approx(expected_th, rel=1e-13)


def test_mixed_list_of_symbols_and_numbers(rng):
    params, theta, w, pdot, u = random_case(rng)
    mass = ca.SX.sym("mass")
    expr = casadi_point_acceleration([mass, *params[1:]], theta, w, pdot, u)
    f = ca.Function("f", [mass], [expr])
    expected, scale = eq1_robot(params, theta, w, pdot, u)
    assert np.all(np.abs(np.array(f(params[0])).ravel() - expected) <= 1e-12 * scale)


def test_numpy_point_acceleration_broadcasts(rng):
    cases = [random_case(rng) for _ in range(7)]
    params = np.stack([c[0] for c in cases], axis=1)
    theta, w = np.array([c[1] for c in cases]), np.array([c[2] for c in cases])
    pdot, u = np.stack([c[3] for c in cases], axis=1), np.stack([c[4] for c in cases], axis=1)
    out = numpy_point_acceleration(params, theta, w, pdot, u)
    assert out.shape == (2, 7)
    for k, case in enumerate(cases):
        np.testing.assert_allclose(out[:, k], numpy_point_acceleration(*case), rtol=1e-14)
    # one parameter set for many states
    out = numpy_point_acceleration(params[:, 0], theta, w, pdot, u)
    assert out.shape == (2, 7)


@pytest.mark.parametrize("bad", [{"params": [1.0, 2.0]}, {"pdot": [1.0, 2.0, 3.0]},
                                 {"torque": [1.0]}])
def test_wrong_lengths_are_refused(bad):
    args = {"params": [4.0, 0.5, 0.1, 0.3, 0.05], "theta": 0.1, "thetadot": 0.2,
            "pdot": [0.0, 1.0], "torque": [0.1, 0.2]} | bad
    with pytest.raises(DesignError, match=next(iter(bad))):
        casadi_point_acceleration(**args)
    with pytest.raises(DesignError, match=next(iter(bad))):
        numpy_point_acceleration(**args)


def test_model_is_cached_and_frozen():
    assert wheel_axis_model() is MODEL
    with pytest.raises(dataclasses.FrozenInstanceError):
        MODEL.multiplier = sp.Integer(0)  # type: ignore[misc]


def test_module_does_not_use_petal_robot():
    tree = ast.parse(Path(lagrangian.__file__).read_text(encoding="utf-8"))
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            imported.add(f"{'.' * node.level}{node.module or ''}")
            imported |= {f"{'.' * node.level}{alias.name}" for alias in node.names
                         if node.module is None}
    assert not {name for name in imported if name.split(".")[-1] == "robot"}, imported


def test_paper_wording_centre_of_mass_ahead_of_axle_contradicts_eq1():
    """Backs the docstring finding: with the centre of mass at p (d ahead of the axle), the
    yaw equation gains −m d θ̇ v, which eq. (1) lacks."""
    t = sp.Symbol("t")
    m, Ic, d, R, r = sp.symbols("m I_c d R r", positive=True)
    tr, tl, lam, v, w = sp.symbols("tau_r tau_l lambda v w")
    x, y, th = (sp.Function(name)(t) for name in ("x", "y", "th"))
    q = sp.Matrix([x, y, th])
    e = sp.Matrix([sp.cos(th), sp.sin(th)])
    centre = sp.Matrix([x, y]) + d * e
    T = m * centre.diff(t).dot(centre.diff(t)) / 2 + Ic * th.diff(t) ** 2 / 2
    Q = sp.Matrix([(tr + tl) / r * sp.cos(th), (tr + tl) / r * sp.sin(th), R * (tr - tl) / r])
    a = sp.Matrix([[-sp.sin(th), sp.cos(th), 0]])
    qd, qdd = q.diff(t), q.diff(t, 2)
    eqs = list(sp.Matrix([T.diff(qd[k]).diff(t) - T.diff(q[k]) for k in range(3)]) - Q
               - a.T * lam) + [(a * qd)[0].diff(t)]
    sol = sp.solve(eqs, [*qdd, lam], dict=True)[0]
    rolling = {qd[0]: v * sp.cos(th), qd[1]: v * sp.sin(th)}
    thdd = sp.simplify(sol[qdd[2]].subs(rolling).subs(qd[2], w))
    expected = (R * (tr - tl) / r - m * d * w * v) / (Ic + m * d**2)
    assert sp.simplify(thdd - expected) == 0

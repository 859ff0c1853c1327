"""The derived controller, by a second road: SymPy P and R, the closed-loop identity
ṡ_k = −(δ_k/ε_k) sgn(s_k) through an independent numpy plant, sign conventions, scaling."""

import numpy as np
import pytest
import sympy as sp

from petal import expr
from petal.design import from_dict

from ..conftest import make_design, plant_acceleration, random_state


def _paper_phi_sympy():
    """Φ_M of the paper's section IV, written by hand from its printed Jacobi vectors."""
    rows = []
    for g in range(3):
        r1, r2 = [0] * 9, [0] * 9
        r1[3 * g], r1[3 * g + 1] = -1 / sp.sqrt(2), 1 / sp.sqrt(2)
        r2[3 * g], r2[3 * g + 1], r2[3 * g + 2] = -sp.Rational(1, 2), -sp.Rational(1, 2), 1
        rows += [r1, r2]
    third = sp.Rational(1, 3)
    rows.append([-third / sp.sqrt(2)] * 3 + [third / sp.sqrt(2)] * 3 + [0] * 3)
    rows.append([-third / 2] * 6 + [third] * 3)
    rows.append([sp.Rational(1, 9)] * 9)
    return sp.kronecker_product(sp.Matrix(rows), sp.eye(2))


def test_sympy_P_R_agree_with_casadi(paper):
    th, om = sp.symbols("th1:10"), sp.symbols("om1:10")
    d = paper.robots[0].offset
    blocks, c = [], []
    for i in range(9):
        s, co = sp.sin(th[i]), sp.cos(th[i])
        blocks.append(om[i] * sp.Matrix([[-s * co, -s**2], [co**2, s * co]]))
        c += [-d * om[i]**2 * co, -d * om[i]**2 * s]
    phi = _paper_phi_sympy()
    P = sp.lambdify([th, om], phi * sp.diag(*blocks) * phi.inv(), "numpy")
    R = sp.lambdify([th, om], phi * sp.Matrix(c), "numpy")
    rng = np.random.default_rng(3)
    worst = 0.0
    for _ in range(100):
        t, w = rng.uniform(-np.pi, np.pi, 9), rng.normal(size=9) * 2
        p_ref, r_ref = np.array(P(t, w), dtype=float), np.array(R(t, w), dtype=float).ravel()
        p_cas = np.array(paper.symbolic.P(t, w))
        r_cas = np.array(paper.symbolic.R(t, w)).ravel()
        worst = max(worst, np.abs(p_cas - p_ref).max() / max(1, np.abs(p_ref).max()),
                    np.abs(r_cas - r_ref).max() / max(1, np.abs(r_ref).max()))
    assert worst < 1e-12


def _sympy_centroid_derivatives(design, t):
    ts = sp.Symbol("t")
    zs = [e.evaluate(ts, "sympy") for e in design.trajectory]
    return (np.array([float(sp.diff(z, ts).subs(ts, t)) for z in zs]),
            np.array([float(sp.diff(z, ts, 2).subs(ts, t)) for z in zs]))


def _check_closed_loop(design, n_states=20, seed=0):
    rng = np.random.default_rng(seed)
    phi = design.cbt.matrix()
    zd_shape = design.desired_shape()
    worst = 0.0
    for _ in range(n_states):
        t = rng.uniform(0, 20)
        X, Xdot, th, thd = random_state(design.n_robots, rng)
        U = np.array(design.controller(t, X, Xdot, th, thd)).ravel()
        Xddot = plant_acceleration(design, X, Xdot, th, thd, U)
        zc = np.array([e.evaluate(t, "numpy") for e in design.trajectory], dtype=float)
        zc_dot, zc_ddot = _sympy_centroid_derivatives(design, t)
        e = phi @ X - np.concatenate([zd_shape, zc])
        edot = phi @ Xdot - np.concatenate([0 * zd_shape, zc_dot])
        eddot = phi @ Xddot - np.concatenate([0 * zd_shape, zc_ddot])
        for level, g in zip(design.topology.levels, design.level_gains(), strict=True):
            sl = level.slice()
            s = g.lam * e[sl] + edot[sl]
            sdot = g.lam * edot[sl] + eddot[sl]
            worst = max(worst, np.abs(sdot + g.reaching_rate * np.sign(s)).max()
                        / max(1.0, g.reaching_rate))
    return worst


@pytest.mark.parametrize("case", ["paper", "flower", "unequal", "three-level", "scaled"])
def test_closed_loop_identity(case, paper, flower):
    import petal

    design = {"paper": paper, "flower": flower,
              "unequal": make_design([2, 5, 3, 4]),
              "three-level": make_design([[3, 3], [4, 4, 4]],
                                         gains={"epsilon": [0.2, 0.3, 0.4],
                                                "lambda": [2, 1.5, 1, 0.5]}),
              "scaled": petal.load("sarkar-kar-3x3-scaled")}[case]
    assert _check_closed_loop(design) < 1e-9


def test_sign_of_a_shape_vector_does_not_change_U(paper):
    rng = np.random.default_rng(5)
    printed = [[-1 / np.sqrt(2), 1 / np.sqrt(2), 0], [-0.5, -0.5, 1]]
    unlisted = {"2": printed, "3": printed}
    rows_flip = {"1": [[1 / np.sqrt(2), -1 / np.sqrt(2), 0], [-0.5, -0.5, 1]],
                 "root": [[np.sqrt(2) / 2, -np.sqrt(2) / 2, 0], [-0.5, -0.5, 1]], **unlisted}
    rows_scaled = {"1": [[-1.0, 1.0, 0], [-0.5, -0.5, 1]], "root": printed, **unlisted}
    source = dict(paper.source)
    variants = {}
    for key, rows in (("flip", rows_flip), ("scale", rows_scaled)):
        data = {**source, "topology": {**source["topology"], "transform": "custom",
                                       "custom": rows}}
        variants[key] = from_dict(data)
    diffs_flip, diffs_scale = [], []
    for _ in range(50):
        t = rng.uniform(0, 10)
        state = random_state(9, rng)
        u0 = np.array(paper.controller(t, *state)).ravel()
        diffs_flip.append(np.abs(np.array(variants["flip"].controller(t, *state)).ravel()
                                 - u0).max() / np.abs(u0).max())
        diffs_scale.append(np.abs(np.array(variants["scale"].controller(t, *state)).ravel()
                                  - u0).max() / np.abs(u0).max())
    assert max(diffs_flip) < 1e-12
    assert min(diffs_scale) > 1e-3


def test_desired_trajectory_is_differentiated_exactly(paper):
    import casadi as ca

    from petal.law.derive import desired_centroid

    t = ca.SX.sym("t")
    z, zd, zdd = desired_centroid(paper, t)
    f = ca.Function("f", [t], [z, zd, zdd])
    for tv in (0.0, 3.7, 12.0):
        _, d1, d2 = (np.array(v).ravel() for v in f(tv))
        assert np.allclose(d1, [1, 3 * np.cos(0.1 * tv)], atol=1e-14)
        assert np.allclose(d2, [0, -0.3 * np.sin(0.1 * tv)], atol=1e-14)
    assert expr.parse("t").evaluate(2.0, "numpy") == 2.0


def test_operation_count_grows_linearly():
    ops = {}
    for n, groups in ((100, [[10] * 5] * 2), (1000, [[10] * 10] * 10)):
        d = make_design(groups, gains={"epsilon": [0.2, 0.2, 0.2]})
        assert d.n_robots == n
        ops[n] = d.symbolic.n_operations
    assert ops[1000] / ops[100] <= 12


def test_controller_signature(paper):
    f = paper.controller
    assert f.name() == "controller"
    assert f.name_in() == ["t", "X", "Xdot", "theta", "thetadot"]
    assert [f.size1_in(i) for i in range(5)] == [1, 18, 18, 9, 9]
    assert f.name_out() == ["U"] and f.size1_out(0) == 18


def test_a_derived_design_pickles_with_its_controllers(paper):
    """A sweep sends designs to its workers: the derivation travels with the controllers it
    built (its lazy builder, a local function, does not)."""
    import pickle

    paper.symbolic.controller  # noqa: B018
    again = pickle.loads(pickle.dumps(paper))
    assert again.symbolic.laws is None
    assert again.controller.n_instructions() == paper.controller.n_instructions()

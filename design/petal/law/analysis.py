"""python-control views of a design (docs/verification.md): the linearized boundary-layer
closed loop as a ``control.StateSpace``, whole and per level, and the nonlinear closed loop as a
``control.NonlinearIOSystem`` that ``control.input_output_response`` simulates.

With the boundary layer sat(s/φ) in place of sgn, on the desired trajectory the error of every
component of level k obeys ë = −λ_k ė − (K_k/φ)(λ_k e + ė), K_k = δ_k/ε_k (exact cancellation
of P Ż + R): a decoupled second-order loop with poles −λ_k and −K_k/φ. :func:`linearized_loop`
derives A exactly (CasADi AD of the closed loop through the plant), so model mismatch
(``plant_robots``) and coupling show up in it; :func:`level_systems` cuts it by level and
:func:`level_coupling` measures what the cut leaves out.

Verify's eigen view (:func:`level_eigen_view`) never forms that dense 4n-state matrix: with the
plant equal to the model the torque map cancels (Z̈ = G, the levels' own law), so the loop is
ë_k = G_k(e, ė) − Z̈_kd, written directly in Z by :func:`.sliding_mode.sliding_mode_level`
(:func:`boundary_layer_rhs`). Its Jacobian is sparse: without a potential each component is its
own 2-state loop (the levels and their components decouple), and only the potential, through
the positions X = Φ_M⁻¹(Z_d + e), couples them. The eigenvalues are taken per connected block
of that sparsity (O(n) in all without a potential) and the coupling from the same sparse
matrix. With a potential the Jacobian is dense, O(n) sweeps over an O(n²) expression: it is
computed up to :data:`EIGEN_MAX_COUPLED_ROBOTS` robots and said to be skipped above.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from ..model import robot as rb
from ..model.plant import build_plant
from .derive import desired_formation, potential_terms
from .sliding_mode import sliding_mode_level

if TYPE_CHECKING:
    import control

    from ..design import Design


def linearized_loop(design: Design, t: float, theta: np.ndarray, thetadot: np.ndarray,
                    plant_robots=None):
    """The boundary-layer closed loop linearized on the desired trajectory at time ``t``.

    State [e; ė] (Z order), sat(s/φ) in place of sgn, the heading held at ``theta``,
    ``thetadot``. Returns ``control.StateSpace(A, B=[0; I], C=[I 0], 0)`` with A of
    :func:`loop_matrix`.
    """
    import control  # python-control (and scipy.signal, matplotlib) only when asked

    A = loop_matrix(design, t, theta, thetadot, plant_robots)
    n2 = 2 * design.n_robots
    B = np.vstack([np.zeros((n2, n2)), np.eye(n2)])
    C = np.hstack([np.eye(n2), np.zeros((n2, n2))])
    return control.ss(A, B, C, np.zeros((n2, n2)))


def loop_matrix(design: Design, t: float, theta: np.ndarray, thetadot: np.ndarray,
                plant_robots=None) -> np.ndarray:
    """A of :func:`linearized_loop` (numpy): the Jacobian of [ė; ë] in [e; ė], exact (CasADi
    AD), not finite differences."""
    bl = design if design.gains.switching == "sat" else design.with_gains(switching="sat")
    n = design.n_robots
    e, edot = ca.SX.sym("e", 2 * n), ca.SX.sym("edot", 2 * n)
    Zd, Zd_dot, Zd_ddot = (ca.DM(v) for v in desired_formation(design, t))
    phi_inv = np.kron(design.cbt.inverse_coefficients(), np.eye(2))
    phi = design.cbt.matrix()
    X, Xdot = ca.mtimes(ca.DM(phi_inv), Zd + e), ca.mtimes(ca.DM(phi_inv), Zd_dot + edot)
    U = bl.controller(t, X, Xdot, ca.DM(theta), ca.DM(thetadot))
    acc = []
    for i, p in enumerate(plant_robots or design.robots):
        acc.append(rb.point_acceleration(p, theta[i], thetadot[i], Xdot[2 * i:2 * i + 2],
                                         U[2 * i:2 * i + 2]))
    eddot = ca.mtimes(ca.DM(phi), ca.vertcat(*acc)) - Zd_ddot
    w = ca.vertcat(e, edot)
    jac = ca.Function("loop_jacobian", [w], [ca.jacobian(eddot, w)])(np.zeros(4 * n))
    return np.block([[np.zeros((2 * n, 2 * n)), np.eye(2 * n)], [np.array(jac)]])


EIGEN_MAX_COUPLED_ROBOTS = 32
"""With a potential (which couples every robot in the linearised loop) the eigen view is
computed up to this many robots: its Jacobian takes O(n) AD sweeps over the O(n²) all-pairs
expression, growing as n³ (12 s at 50 robots, 94 s at 100; 0.05 s at 50 robots and 0.25 s at
300 without a potential)."""
EIGEN_MAX_BLOCK = 2000
"""The largest coupled block of states whose eigenvalues are computed (a dense eigenproblem)."""


def boundary_layer_rhs(design: Design, t: float) -> tuple[ca.SX, ca.SX]:
    """w = [e; ė] (4n, Z order) and ë(w) of the boundary-layer loop on the desired trajectory
    at time ``t`` with the plant equal to the model: ë_k = G_k − Z̈_kd, G_k of
    :func:`derive.sliding_mode_level` with sat(s/φ), its potential terms at the positions
    X = Φ_M⁻¹(Z_d + e), Ẋ = Φ_M⁻¹(Ż_d + ė) (node by node, O(n)). The safety filter is left
    out: the eigen view is the sliding-mode law's."""
    n = design.n_robots
    e, edot = ca.SX.sym("e", 2 * n), ca.SX.sym("edot", 2 * n)
    Zd, Zd_dot, Zd_ddot = desired_formation(design, t)   # the law is not derived for it
    F_pot = F_rate = ca.SX.zeros(2 * n)
    if design.potential is not None:
        X, Xdot = ca.SX.sym("X", 2 * n), ca.SX.sym("Xdot", 2 * n)
        terms = ca.Function("potential_terms", [X, Xdot], [*potential_terms(design, X, Xdot)])
        F_pot, F_rate = terms(ca.vertcat(*design.cbt.inverse(_pairs(ca.DM(Zd) + e))),
                              ca.vertcat(*design.cbt.inverse(_pairs(ca.DM(Zd_dot) + edot))))
        if design.potential.mode == "robust":   # the law leaves the rate out
            F_rate = ca.SX.zeros(2 * n)
    rhs = []
    for level, gains in zip(design.topology.levels, design.level_gains(), strict=True):
        sl = level.slice()
        _, G = sliding_mode_level(e[sl], edot[sl], ca.DM(Zd_ddot[sl]), gains, "sat",
                                  design.gains.boundary_layer, F_pot[sl], F_rate[sl])
        rhs.append(G - ca.DM(Zd_ddot[sl]))
    return ca.vertcat(e, edot), ca.vertcat(*rhs)


def _pairs(v) -> list:
    return [v[2 * i:2 * i + 2] for i in range(v.shape[0] // 2)]


def loop_jacobian(design: Design, t: float):
    """A = [[0, I], [∂ë/∂e, ∂ë/∂ė]] of :func:`boundary_layer_rhs` at w = 0, exact (CasADi AD),
    as a ``scipy.sparse`` matrix (4n × 4n)."""
    import scipy.sparse as sp

    n2 = 2 * design.n_robots
    w, rhs = boundary_layer_rhs(design, t)
    lower = ca.Function("loop_jacobian", [w], [ca.jacobian(rhs, w)])(np.zeros(2 * n2)).sparse()
    upper = sp.hstack([sp.csr_matrix((n2, n2)), sp.identity(n2, format="csr")])
    return sp.vstack([upper, lower], format="csr")


def level_eigen_view(design: Design, t: float) -> dict:
    """:func:`eigen_view` of the loop at ``t`` from its sparse Jacobian (module docstring),
    with ``"note"`` saying what was not computed (None when everything was)."""
    n = design.n_robots
    if design.potential is not None and n > EIGEN_MAX_COUPLED_ROBOTS:
        view = _view(design, {lv.name: [] for lv in design.topology.levels}, None)
        view["note"] = (f"Eigen view of the linearised loop not computed: the potential couples "
                        f"all {n} robots (dense Jacobian, cost ∝ n³; computed up to "
                        f"{EIGEN_MAX_COUPLED_ROBOTS} robots).")
        return view
    A = loop_jacobian(design, t)
    groups, skipped = {}, []
    for level in design.topology.levels:
        idx = _level_index(design, level)
        groups[level.name] = _block_eigenvalues(A[idx][:, idx])
        if groups[level.name] is None:
            groups[level.name] = []
            skipped.append(level.name)
    view = _view(design, groups, _sparse_coupling(design, A))
    view["note"] = (None if not skipped else
                    f"Eigenvalues of level {', '.join(skipped)} not computed: a coupled block "
                    f"of more than {EIGEN_MAX_BLOCK} states.")
    return view


def _block_eigenvalues(block) -> list[complex] | None:
    """The eigenvalues of a sparse square matrix, one dense eigenproblem per connected block
    of its sparsity (batched by size); None when a block exceeds :data:`EIGEN_MAX_BLOCK`."""
    from scipy.sparse.csgraph import connected_components

    count, label = connected_components(abs(block) + abs(block).T, directed=False)
    members = [np.nonzero(label == c)[0] for c in range(count)]
    if max(map(len, members), default=0) > EIGEN_MAX_BLOCK:
        return None
    dense, out = block.tocsr(), []
    for size in sorted({len(m) for m in members}):
        same = np.array([m for m in members if len(m) == size])
        stack = np.stack([dense[m][:, m].toarray() for m in same])
        if np.all(np.isfinite(stack)):
            out += list(np.linalg.eigvals(stack).ravel())
    return out


def _sparse_coupling(design: Design, A) -> float:
    """:func:`level_coupling` of a sparse A."""
    owner = np.empty(A.shape[0], int)
    for k, level in enumerate(design.topology.levels):
        owner[_level_index(design, level)] = k
    coo = A.tocoo()
    off = owner[coo.row] != owner[coo.col]
    return float(np.abs(coo.data[off]).max()) if off.any() else 0.0


def eigen_view(design: Design, sys_) -> dict:
    """Eigenvalues of each level's own block [e_k; ė_k] of the linearized loop (``sys_`` its
    StateSpace or its matrix A), and the gap between adjacent levels' slowest modes.

    The spectrum is taken per diagonal block (:func:`level_systems`), not by assigning each
    eigenvalue of the whole A to the level its eigenvector weighs most on: when levels share an
    eigenvalue (every level has −λ_k = −1 in the paper's case) the eigenvectors of the whole A
    mix levels and that assignment is arbitrary. What the cut leaves out is
    :func:`level_coupling` (``"coupling"`` here): 0 when the law decouples the levels.
    """
    A = np.asarray(getattr(sys_, "A", sys_))
    groups: dict[str, list[complex]] = {}
    for level in design.topology.levels:
        idx = _level_index(design, level)
        block = A[np.ix_(idx, idx)]
        finite = np.all(np.isfinite(block))
        groups[level.name] = list(np.linalg.eigvals(block)) if finite else []
    return _view(design, groups, level_coupling(design, A))


def _view(design: Design, groups: dict[str, list[complex]], coupling: float | None) -> dict:
    """The eigen view's figures from each level's eigenvalues and the coupling."""
    out = {"levels": {}, "gaps": [], "coupling": coupling}
    names = [lv.name for lv in design.topology.levels]
    for name in names:
        mags = sorted(abs(v.real) for v in groups[name])
        out["levels"][name] = {"slowest": mags[0] if mags else None,
                               "fastest": mags[-1] if mags else None,
                               "eigenvalues": sorted({round(v.real, 9) for v in groups[name]})}
    for fast, slow in zip(names, names[1:], strict=False):
        a, b = out["levels"][fast]["slowest"], out["levels"][slow]["slowest"]
        out["gaps"].append({"faster": fast, "slower": slow,
                            "slowest_mode_ratio": None if not (a and b) else a / b})
    return out


def _level_index(design: Design, level) -> np.ndarray:
    n2 = 2 * design.n_robots
    idx = np.arange(n2)[level.slice()]
    return np.concatenate([idx, n2 + idx])


def level_systems(design: Design, sys_: control.StateSpace) -> dict[str, control.StateSpace]:
    """The loop of each level k alone: states [e_k; ė_k], input the acceleration disturbance
    of its components, output e_k (a block of :func:`linearized_loop`'s system)."""
    import control

    out = {}
    n2 = 2 * design.n_robots
    for level in design.topology.levels:
        idx = _level_index(design, level)
        comp = np.arange(n2)[level.slice()]
        out[level.name] = control.ss(sys_.A[np.ix_(idx, idx)], sys_.B[np.ix_(idx, comp)],
                                     sys_.C[np.ix_(comp, idx)], np.zeros((comp.size, comp.size)),
                                     name=level.name)
    return out


def level_coupling(design: Design, sys_: control.StateSpace | np.ndarray) -> float:
    """max |A_ij| over i, j in different levels: 0 when the law decouples the levels."""
    A = np.asarray(getattr(sys_, "A", sys_))
    mask = np.ones_like(A, bool)
    for level in design.topology.levels:
        idx = _level_index(design, level)
        mask[np.ix_(idx, idx)] = False
    return float(np.abs(A[mask]).max()) if mask.any() else 0.0


def closed_loop_system(design: Design, plant_robots=None, state: str | None = None,
                       name: str | None = None) -> control.NonlinearIOSystem:
    """The closed loop of eq. (1) under the derived controller as a python-control system.

    State: the plant state x of ``simulation.state`` (see :mod:`petal.model.plant`); input: a torque
    disturbance d added to U (2n, ``d[i]``); outputs: positions X (2n) and torques U (2n).
    Simulate with ``control.input_output_response(sys, T, 0, x0)``; ``x0`` from
    :func:`petal.simulation.initial_state`.
    """
    n = design.n_robots
    plant = build_plant(tuple(plant_robots or design.robots), state or design.simulation.state)
    t, x, d = ca.SX.sym("t"), ca.SX.sym("x", plant.n_states), ca.SX.sym("d", 2 * n)
    X, Xdot, theta, thetadot = plant.output(x)
    U = design.controller(t, X, Xdot, theta, thetadot) + d
    f = ca.Function("closed_loop", [t, x, d], [plant.rhs(x, U), ca.vertcat(X, U)])

    def updfcn(t_, x_, u_, params):
        return np.array(f(t_, x_, u_)[0]).ravel()

    def outfcn(t_, x_, u_, params):
        return np.array(f(t_, x_, u_)[1]).ravel()

    import control

    return control.nlsys(updfcn, outfcn, inputs=[f"d[{i}]" for i in range(2 * n)],
                         outputs=[f"X[{i}]" for i in range(2 * n)]
                         + [f"U[{i}]" for i in range(2 * n)],
                         states=plant.n_states, name=name or design.name)

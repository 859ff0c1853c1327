"""SymPy view of the transformed dynamics, for display (``petal derive --latex``) and as the
independent road of the cross-checks: P = Φ_M A Φ_M⁻¹ and R = Φ_M C (paper eq. 6) built from
plain SymPy matrices, without CasADi.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import sympy as sp

if TYPE_CHECKING:
    from ..design import Design

_SURDS = [sp.sqrt(2), sp.sqrt(3), sp.sqrt(6)]


def exact(x: float) -> sp.Expr:
    """A float coefficient as an exact SymPy number where one is near (√2/2, 1/3, …)."""
    return sp.nsimplify(x, _SURDS, tolerance=1e-12) if x else sp.Integer(0)


def robot_matrices(design: Design):
    """Block-diagonal A and stacked C of eq. (1) as SymPy matrices, with their symbols."""
    n = design.n_robots
    theta = sp.symbols(f"theta1:{n + 1}")
    omega = sp.symbols(f"thetadot1:{n + 1}")
    blocks, c = [], []
    for i, p in enumerate(design.robots):
        s, co, w = sp.sin(theta[i]), sp.cos(theta[i]), omega[i]
        blocks.append(w * sp.Matrix([[-s * co, -s**2], [co**2, s * co]]))
        c += [-exact(p.offset) * w**2 * co, -exact(p.offset) * w**2 * s]
    return theta, omega, sp.diag(*blocks), sp.Matrix(c)


def transformed_dynamics(design: Design):
    """(theta, thetadot, P, R) with P = Φ_M A Φ_M⁻¹ and R = Φ_M C, exact where possible."""
    def kron2(m):
        return sp.kronecker_product(sp.Matrix(m).applyfunc(exact), sp.eye(2))

    phi, phi_inv = kron2(design.cbt.coefficients()), kron2(design.cbt.inverse_coefficients())
    theta, omega, a, c = robot_matrices(design)
    p = (phi * a * phi_inv).applyfunc(lambda e: sp.factor_terms(sp.expand(e)))
    return theta, omega, p, phi * c


def latex_blocks(design: Design) -> str:
    """LaTeX of the P and R blocks of every level (rows of Z), as the paper writes them."""
    _, _, p, r = transformed_dynamics(design)
    out = []
    for level in design.topology.levels:
        sl = level.slice()
        out.append(f"% level {level.name}: rows {sl.start + 1}..{sl.stop} of Z")
        out.append(f"P_{{{level.name}}} = {sp.latex(p[sl, :])}")
        out.append(f"R_{{{level.name}}} = {sp.latex(r[sl, :])}")
    return "\n".join(out)

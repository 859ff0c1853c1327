"""The velocity safety filter of :mod:`petal.law.velocity_barrier` as one CasADi SX expression.

The same per-robot projection as the acceleration filter (:func:`petal.law.safety_filter.
projection`: neighbour masks, Hildreth's sweeps, walls after pairs), with the relative-degree-one
rows n̂ᵀu_i ≥ −γ h/(4r), h = ‖Δp‖² − D², the walls' n̂_wᵀu_i ≥ −γ w and the pair turn. Every
expression is written in the operation order of ``templates/vcbf.c.in`` so that double C and
CasADi agree to the last bit (signed zeros aside), as for the acceleration filter.
"""

from __future__ import annotations

import casadi as ca

from .barrier import SafetySpec
from .safety_filter import both_masks, check_sizes, pair_normal, pair_turns, projection
from .velocity_barrier import constants
from .walls import WALL_NORMALS


def _row(X, i: int, j: int, spec: SafetySpec, c: dict):
    """(n_x, n_y, b, ‖n̂‖², t̂ᵀ(ξ_i − ξ_j)) of robot i's row for neighbour j (the last 0 without
    slots: σ = +1)."""
    d2, r, nx, ny = pair_normal(X, i, j, c)
    D = spec.pair_distance(i, j)
    b = c["neg_quarter_gamma"] * (d2 - D * D) / ca.fmax(r, c["r_min"])
    if spec.slots is None:
        side = 0.0
    else:
        sx = spec.slots[i][0] - spec.slots[j][0]
        sy = spec.slots[i][1] - spec.slots[j][1]
        side = nx * sy - ny * sx
    return nx, ny, b, nx * nx + ny * ny, side


def _wall_rows(X, i: int, spec: SafetySpec, c: dict) -> list[tuple]:
    x_lo, x_hi, y_lo, y_hi = spec.wall_limits(i)
    x, y = X[2 * i], X[2 * i + 1]
    return [(gx, gy, c["neg_gamma"] * w, 1.0, None)
            for (gx, gy), w in zip(WALL_NORMALS, (x - x_lo, x_hi - x, y - y_lo, y_hi - y),
                                   strict=True)]


def _pair_turn_starts(rows, mask, others, nominal, i: int, c: dict):
    """The pair turn's start (ux, uy) for robot i and whether it turned (SX): the start's
    component along each blocked pair's t̂ replaced by σρ (:mod:`petal.law.velocity_barrier`)."""
    def fires(row, pn, rn):
        return ca.logic_and(pn < row[2] + row[2], pn < c["neg_cos"] * rn)

    def turn(row, rx, ry, rn, rho):   # σρ, σ by the side of the slots' relative position
        return ca.if_else(row[4] < 0.0, -rho, rho)

    return pair_turns(rows, mask, others, nominal, i, c, fires, turn, replace=True)


def _shrink(ax, ay, rows, mask):
    """α (ax, ay) with α the largest in [0, 1] meeting every active row with b ≤ 0
    (:func:`petal.law.velocity_barrier.shrink_to_rows`)."""
    alpha = 1.0
    for (gx, gy, b, _, _), m in zip(rows, mask, strict=True):
        gu = gx * ax + gy * ay
        ratio = b / gu
        tighter = both_masks(m, ca.logic_and(ca.logic_and(gu < b, b <= 0.0), ratio < alpha))
        alpha = ca.if_else(tighter, ratio, alpha)
    return alpha * ax, alpha * ay


def velocity_filter_expression(X, u_nom, spec: SafetySpec):
    """(u, diag) as SX column vectors (2n and 4) for SX inputs X (controlled points) and u_nom
    (their nominal velocities); diag as :func:`petal.law.velocity_barrier.filter_velocities`."""
    check_sizes(spec, X=X, u_nom=u_nom)
    c = {**spec.constants(), **constants(spec)}
    return projection(X, u_nom, spec, lambda i, j: _row(X, i, j, spec, c),
                      lambda i: _wall_rows(X, i, spec, c),
                      lambda *args: _pair_turn_starts(*args, c), _shrink)


def velocity_filter_function(spec: SafetySpec, name: str = "velocity_filter") -> ca.Function:
    """A CasADi Function (X, u_nom) → (u, diag) of :func:`velocity_filter_expression`."""
    n = spec.n_robots
    X, u_nom = ca.SX.sym("X", 2 * n), ca.SX.sym("u_nom", 2 * n)
    u, diag = velocity_filter_expression(X, u_nom, spec)
    return ca.Function(name, [X, u_nom], [u, diag], ["X", "u_nom"], ["u", "diag"])

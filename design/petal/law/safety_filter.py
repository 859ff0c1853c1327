"""The CBF safety filter of :mod:`petal.law.barrier` as one CasADi SX expression.

For Petal's CasADi reference controller and simulation backend. Every robot has a row for every
other robot, in ascending index order, gated by a neighbour mask (an SX 0/1 expression):

* radius: mask_ij = ‖Δp‖² < radius²;
* k nearest: mask_ij = (#{l ≠ i, j : (d²_il, l) < (d²_ij, j)} < k), the lexicographic order of
  (squared distance, index), i.e. ties broken by index; O(n³) comparisons, for small teams.

A masked-out row must leave a and λ bit for bit as they were, so its updates are written
``a + if_else(mask, update, 0)`` (an SX if_else with a zero branch is a single
``mask ? update : 0``, and a + 0 = a exactly) and ``λ = if_else(mask, λ_new, λ)``. Masked rows
thus reproduce the generated C (:mod:`petal.codegen.safety_c`), which visits only the neighbours,
in the same order.

Operation order. Each arithmetic expression below is written exactly as in the C template
``templates/cbf.c.in``, with the same parenthesisation and the same constants (from
:meth:`SafetySpec.constants`), so that CasADi's double evaluation and the compiled double C
agree to the last bit (tests/safety/test_c_source.py). CasADi rewrites some patterns while it
builds an expression, and some of those rewrites are not exact in floating point
(``x + (y − x) → y``, ``(x + y) − y → x``, ``x·y/y → x``, ``c₁·(c₂·x) → (c₁c₂)·x``); the
formulas avoid them (λ is replaced by λ_new rather than incremented by λ_new − λ, and no constant
multiplies a product with a constant factor). The exceptions are signed zeros (a masked
``−0 + 0`` gives +0: equal under ==, not bit for bit) and the caveat that when ``a_nom`` is
itself an expression with a constant factor, ``cos φ · (c x)`` may fold; call the filter as a
separate :class:`casadi.Function` to keep its inputs evaluated first.
"""

from __future__ import annotations

import casadi as ca

from ..errors import DesignError
from .barrier import SafetySpec
from .walls import WALL_NORMALS


def _select(mask, value, other):
    """if_else with Python True as the constant 'always' mask."""
    return value if mask is True else ca.if_else(mask, value, other)


def both_masks(m1, m2):
    """m1 and m2 for masks that are SX 0/1 or Python True (always)."""
    if m1 is True:
        return m2
    if m2 is True:
        return m1
    return ca.logic_and(m1, m2)


def _distance2(X, i: int, j: int):
    """‖p_j − p_i‖², as the C grid computes it."""
    ex, ey = X[2 * j] - X[2 * i], X[2 * j + 1] - X[2 * i + 1]
    return ex * ex + ey * ey


def neighbor_masks(X, spec: SafetySpec) -> list[list]:
    """mask[i][j] (an SX 0/1 or Python True; the diagonal is None) of the module docstring."""
    n, k = spec.n_robots, spec.neighbors
    if spec.by_radius:
        r2 = spec.constants()["radius2"]
        return [[None if i == j else _distance2(X, i, j) < r2 for j in range(n)]
                for i in range(n)]
    if k >= n - 1:
        return [[None if i == j else True for j in range(n)] for i in range(n)]
    masks = []
    for i in range(n):
        d2 = [None if i == j else _distance2(X, i, j) for j in range(n)]
        row = []
        for j in range(n):
            if j == i:
                row.append(None)
                continue
            rank = 0
            for ell in range(n):
                if ell in (i, j):
                    continue
                rank = rank + (d2[ell] <= d2[j] if ell < j else d2[ell] < d2[j])
            row.append(rank < k)
        masks.append(row)
    return masks


def pair_normal(X, i: int, j: int, c: dict):
    """(‖Δp‖², ‖Δp‖, n̂_x, n̂_y) of robot i's pair with j, Δp = p_i − p_j, n̂ = ±x̂ (+ for
    i < j) for coincident robots; both filters' rows start with it, in the C templates' order."""
    dx, dy = X[2 * i] - X[2 * j], X[2 * i + 1] - X[2 * j + 1]
    d2 = dx * dx + dy * dy
    r = ca.sqrt(d2)
    far = r > c["r_min"]
    return (d2, r, ca.if_else(far, dx / r, 1.0 if i < j else -1.0),
            ca.if_else(far, dy / r, 0.0))


def class_k(h, spec: SafetySpec, c: dict):
    """α(h) of :meth:`petal.law.barrier.SafetySpec.class_k`, in the C template's order."""
    if not spec.sampled:
        return c["gamma"] * (h * h * h)
    e = h - c["margin"]
    return ca.fmin(c["gamma"] * (e * e * e), c["rate"] * e)


def _row(X, Xdot, i: int, j: int, spec: SafetySpec, c: dict):
    """(g_x, g_y, b, ‖g‖², ‖ṗ_i‖² + ‖ṗ_j‖²) of robot i's row for neighbour j, in the C template's
    order."""
    dvx, dvy = Xdot[2 * i] - Xdot[2 * j], Xdot[2 * i + 1] - Xdot[2 * j + 1]
    _, r, nx, ny = pair_normal(X, i, j, c)
    vn = nx * dvx + ny * dvy
    s = ca.sqrt(c["four_a"] * ca.fmax(0.0, r - spec.pair_distance(i, j)))
    h = s + vn
    tt = dvx * dvx + dvy * dvy - vn * vn
    cc = (tt / ca.fmax(r, c["r_min"]) + c["two_a"] * vn / ca.fmax(s, c["s_floor"])
          + class_k(h, spec, c))
    vv = ((Xdot[2 * i] * Xdot[2 * i] + Xdot[2 * i + 1] * Xdot[2 * i + 1])
          + (Xdot[2 * j] * Xdot[2 * j] + Xdot[2 * j + 1] * Xdot[2 * j + 1]))
    return nx, ny, -0.5 * cc, nx * nx + ny * ny, vv


def _wall_rows(X, Xdot, i: int, spec: SafetySpec, c: dict) -> list[tuple]:
    """Robot i's four wall rows (g_x, g_y, b, ‖g‖², unused) in the C template's order
    (:func:`petal.law.walls.wall_rows`)."""
    x_lo, x_hi, y_lo, y_hi = spec.wall_limits(i)
    x, y, vx, vy = X[2 * i], X[2 * i + 1], Xdot[2 * i], Xdot[2 * i + 1]
    out = []
    for (gx, gy), w, vn in zip(WALL_NORMALS, (x - x_lo, x_hi - x, y - y_lo, y_hi - y),
                               (vx, -vx, vy, -vy), strict=True):
        s = ca.sqrt(c["two_a"] * ca.fmax(0.0, w))
        h = s + vn
        cc = c["max_a"] * vn / ca.fmax(s, c["s_floor_wall"]) + c["gamma"] * (h * h * h)
        out.append((gx, gy, -cc, 1.0, None))
    return out


def pair_turns(rows, mask, others, nominal, i: int, c: dict, fires, turn,
               replace: bool = False):
    """Robot i's start after a deadlock rule's pair turns (SX) and whether any fired: for each
    row (neighbour j) with Δ = nominal_i − nominal_j, p_n = gᵀΔ, ‖Δ‖, the rule fires where
    ``fires(row, p_n, ‖Δ‖)`` and adds σρ = ``turn(row, rx, ry, ρ)`` along t̂ (ρ = ½ sin φ ‖Δ‖,
    t̂ = (−g_y, g_x)), or with ``replace`` sets the start's component along t̂ to σρ; both
    filters' rules (the right-hand rule adds, the velocity pair turn replaces) use it."""
    anx, any_ = nominal[2 * i], nominal[2 * i + 1]
    ax, ay, turned = anx, any_, 0
    for row, m, j in zip(rows, mask, others, strict=True):
        gx, gy = row[0], row[1]
        rx, ry = anx - nominal[2 * j], any_ - nominal[2 * j + 1]
        pn = gx * rx + gy * ry
        rn = ca.sqrt(rx * rx + ry * ry)
        fire = both_masks(m, fires(row, pn, rn))
        srho = turn(row, rx, ry, rn, c["half_sin"] * rn)
        if replace:                        # slip = t̂ᵀstart − σρ, start ← start − slip t̂
            slip = gx * ay - gy * ax - srho
            ax, ay = ca.if_else(fire, ax + slip * gy, ax), ca.if_else(fire, ay - slip * gx, ay)
        else:
            ax = ax - ca.if_else(fire, srho * gy, 0.0)
            ay = ay + ca.if_else(fire, srho * gx, 0.0)
        turned = ca.logic_or(turned, fire)
    return ax, ay, turned


def _right_hand_turns(rows, mask, others, nominal, i: int, c: dict):
    """The right-hand rule's start (ax, ay) for robot i and whether it turned (SX)."""
    def fires(row, pn, rn):
        return ca.logic_and(ca.logic_and(row[4] < c["pair_speed2"], pn < row[2] + row[2]),
                            pn < c["neg_cos"] * rn)

    return pair_turns(rows, mask, others, nominal, i, c, fires, lambda row, rx, ry, rn, rho: rho)


def hildreth_sweeps(rows, mask, several, ax, ay, spec: SafetySpec):
    """(ax, ay) after Hildreth's sweeps from λ = 0 over the masked rows (one sweep for a single
    row; ``several``: an SX 0/1, or a Python bool, that the robot has two rows or more)."""
    lam = [0.0] * len(rows)
    for sweep in range(spec.iterations):
        for k, ((gx, gy, b, gg, _), m) in enumerate(zip(rows, mask, strict=True)):
            act = m if sweep == 0 else (False if several is False else both_masks(m, several))
            if act is False:
                continue
            delta = (b - (gx * ax + gy * ay)) / gg
            ln = ca.fmax(0.0, lam[k] + delta)
            dl = ln - lam[k]
            lam[k] = _select(act, ln, lam[k])
            ax = ax + _select(act, dl * gx, 0.0)
            ay = ay + _select(act, dl * gy, 0.0)
    return ax, ay


def incremental_solve(rows, mask, ax, ay, c: dict):
    """(x, y) = argmin ‖a − (ax, ay)‖² over the masked rows, exactly: the incremental
    algorithm of :func:`petal.law.barrier.closest_acceleration`, each step an if_else of the
    C template's branch (``templates/cbf_solve.c.in``)."""
    x, y = ax, ay
    for k, ((gx, gy, b, gg, _), m) in enumerate(zip(rows, mask, strict=True)):
        violated = both_masks(m, gx * x + gy * y < b)
        fx, fy = b / gg * gx, b / gg * gy
        u = (gx * ay - gy * ax) / gg
        lo, hi = -ca.inf, ca.inf
        for (hx, hy, hb, _, _), mj in zip(rows[:k], mask[:k], strict=True):
            den = hy * gx - hx * gy
            if isinstance(den, float) and abs(den) <= c["parallel"]:
                continue        # two constant normals (walls), parallel: no bound on u
            num = hb - (hx * fx + hy * fy)
            lo = ca.if_else(both_masks(mj, den > c["parallel"]), ca.fmax(lo, num / den), lo)
            hi = ca.if_else(both_masks(mj, den < -c["parallel"]), ca.fmin(hi, num / den), hi)
        u = ca.if_else(lo > hi, ca.fmin(ca.fmax(u, hi), lo), ca.fmin(ca.fmax(u, lo), hi))
        x, y = ca.if_else(violated, fx - u * gy, x), ca.if_else(violated, fy + u * gx, y)
    return x, y


def projection(X, nominal, spec: SafetySpec, pair_row, wall_rows, turns, after_sweeps=None,
               exact: bool = False):
    """(filtered, diag) of the per-robot projection every safety filter shares: for robot i
    its pair rows ``pair_row(i, j)`` (g_x, g_y, b, ‖g‖², extra) gated by the neighbour masks,
    the start ``turns(rows, mask, others, nominal, i)`` → (x, y, turned) when
    ``deadlock_resolution`` is on, then ``wall_rows(i)`` with a boundary, then Hildreth's
    sweeps (:func:`petal.law.barrier.filter_robot`: one sweep for a single row), then
    ``after_sweeps(ax, ay, rows, mask)`` → (ax, ay) if given."""
    n = spec.n_robots
    c = spec.constants()
    masks = neighbor_masks(X, spec)
    out, changed, resmax, bad, dead = [], 0, 0, 0, 0
    for i in range(n):
        others = [j for j in range(n) if j != i]
        rows = [pair_row(i, j) for j in others]
        mask = [masks[i][j] for j in others]
        anx, any_ = nominal[2 * i], nominal[2 * i + 1]
        ax, ay = anx, any_
        if spec.deadlock_resolution and rows:   # the deadlock rule, pair by pair
            ax, ay, turned = turns(rows, mask, others, nominal, i)
            dead = dead + turned
        if spec.boundary is not None:                  # four wall rows, always active
            rows += wall_rows(i)
            mask += [True] * len(WALL_NORMALS)
            several = True
        elif spec.by_radius:
            several = sum(1 if m is True else m for m in mask) > 1   # SX: ≥ 2 rows → sweeps
        else:
            several = min(spec.neighbors, n - 1) > 1                 # exactly min(k, n−1) rows
        if exact:
            ax, ay = incremental_solve(rows, mask, ax, ay, c)
        else:
            ax, ay = hildreth_sweeps(rows, mask, several, ax, ay, spec)
        if after_sweeps is not None:
            ax, ay = after_sweeps(ax, ay, rows, mask)
        res = 0.0
        for (gx, gy, b, _, _), m in zip(rows, mask, strict=True):
            res = ca.fmax(res, _select(m, ca.fmax(0.0, b - (gx * ax + gy * ay)), 0.0))
        changed = changed + ca.logic_or(ax != anx, ay != any_)
        resmax = ca.fmax(resmax, res)
        bad = bad + (res > c["tolerance"])
        out += [ax, ay]
    return ca.vertcat(*out), ca.vertcat(changed, resmax, bad, dead)


def check_sizes(spec: SafetySpec, **vectors) -> None:
    """Every given SX vector has 2n entries, else a DesignError naming it."""
    n = spec.n_robots
    for name, v in vectors.items():
        if v.numel() != 2 * n:
            raise DesignError(f"safety: {name} must have 2 × {n} entries, got {v.numel()}")


def filter_expression(X, Xdot, a_nom, spec: SafetySpec):
    """(a, diag) as SX column vectors (2n and 4) of the filter, for SX inputs X, Xdot, a_nom
    (2n each, [x1, y1, x2, y2, …]); diag as :func:`petal.law.barrier.filter_accelerations`."""
    check_sizes(spec, X=X, Xdot=Xdot, a_nom=a_nom)
    c = spec.constants()
    return projection(X, a_nom, spec, lambda i, j: _row(X, Xdot, i, j, spec, c),
                      lambda i: _wall_rows(X, Xdot, i, spec, c),
                      lambda *args: _right_hand_turns(*args, c), exact=True)


def filter_function(spec: SafetySpec, name: str = "cbf_filter") -> ca.Function:
    """A CasADi Function (X, Xdot, a_nom) → (a, diag) of :func:`filter_expression`."""
    n = spec.n_robots
    X, Xdot, a_nom = (ca.SX.sym(s, 2 * n) for s in ("X", "Xdot", "a_nom"))
    a, diag = filter_expression(X, Xdot, a_nom, spec)
    return ca.Function(name, [X, Xdot, a_nom], [a, diag], ["X", "Xdot", "a_nom"],
                       ["a", "diag"])

"""The interval certificate of reaching under parameter uncertainty (docs/verdicts.md):
branch-and-bound with interval arithmetic (mpmath's ``iv``, outward rounding) proves
K_k − sup|Δ_k| ≥ η on every level k over the boxes of ``[certificate]``, or returns the box
where the bound fails as a counterexample candidate.

With the plant off the controller's model, each component of level k obeys
ṡ_k,i = −K_k sw(s_k,i) + Δ_k,i, Δ = Φ_M δ (docs/verification.md, "With
[verify.uncertainty]"), where δ_j = p̈_j − a_j is robot j's acceleration error: its plant
(eq. 1 with the plant's parameters, :func:`petal.model.robot.point_acceleration`) driven by the
law's torque map for its commanded acceleration a_j (:func:`petal.model.robot.input_matrix_inverse`
of the model; :func:`mismatch_function`). δ_j depends on robot j's parameters and state only:

    sup|Δ_k,i| ≤ Σ_j |Φ_M,ij| · D_j,   D_j = sup over robot j's box of ‖δ_j‖₂,

and K_k − max_i Σ_j |Φ_M,ij| D_j ≥ η on every level is what is proved.

**Every heading at once.** SymPy shows δ(θ, R(θ) b) = R(θ) δ(0, b) for the body-frame
acceleration b (the identity's numerator reduced modulo cos²θ + sin²θ − 1 to zero): the
mismatch turns with the robot, so ‖δ‖₂ is δ(0, b)'s, with ‖b‖₂ = ‖a‖₂ ≤ √2 A when each world
component of a is within ±A. At θ = 0, δ is affine in b: δ_c = Σ_b coefficient_c,b · b +
rest_c, each coefficient a simplified rational function of the parameters, ω and v; they are
bounded in intervals separately, which keeps the bound tight where the naive expression
B_p B_m⁻¹ a − a would lose all (a − a over an interval is not 0).

**Branch and bound.** Each robot's box holds its five parameters within ± the declared
fractions of its model, ω and v in the declared ranges and b in [−√2 A, √2 A]². The box with
the largest bound is split in half along its widest dimension (relative to the declared box)
until every box left is below the target D* = min_k (K_k − η)/max_i Σ_j |Φ_M,ij| (proved), a
box's centre (evaluated in intervals of width 0) already exceeds it (that box is returned:
a counterexample candidate), or the budget of boxes is spent (the worst box is returned).
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass
from functools import cache
from types import SimpleNamespace

import casadi as ca
import numpy as np

from ..design.certificate import PARAMETERS, CertificateSpec
from ..model import robot as rb
from .arithmetic import evaluate, sympy_ops

DIMENSIONS = (*PARAMETERS, "turn_rate", "speed", "b_forward", "b_lateral")
_SYMBOLS = ("m", "I", "d", "R", "r", "omega", "v", "b_e", "b_n")


@dataclass(frozen=True)
class Bound:
    """The branch and bound of one robot: ``upper`` a proved bound on D_j (the largest left
    when it stopped), ``lower`` the largest point value found, ``worst`` the box (name ->
    [lo, hi]) with the largest bound left, ``boxes`` evaluated, ``closed`` whether upper ≤ the
    target, ``violated`` whether a point already exceeds it."""

    upper: float
    lower: float
    worst: dict
    boxes: int
    closed: bool
    violated: bool


def mismatch_function(model: rb.RobotParams) -> ca.Function:
    """δ(plant parameters, θ, ω, v, a) = p̈_plant − a for the law's torques on ``model``'s
    robot (the plant's point moves as its own offset makes it)."""
    params = [ca.SX.sym(n) for n in PARAMETERS]
    plant = SimpleNamespace(**dict(zip(PARAMETERS, params, strict=True)))
    plant.J = plant.inertia - plant.mass * plant.offset**2
    theta, omega, v, a = ca.SX.sym("theta"), ca.SX.sym("omega"), ca.SX.sym("v"), ca.SX.sym("a", 2)
    s, c = ca.sin(theta), ca.cos(theta)
    pdot = ca.vertcat(v * c - plant.offset * omega * s, v * s + plant.offset * omega * c)
    u = ca.mtimes(rb.input_matrix_inverse(model, theta),
                  a - rb.drift_acceleration(model, theta, omega, pdot))
    delta = rb.point_acceleration(plant, theta, omega, pdot, u) - a
    return ca.Function("mismatch", [*params, theta, omega, v, a], [delta])


@dataclass(frozen=True)
class BodyMismatch:
    """δ(0, b) = Σ coefficient · b + rest per body component (SymPy), and whether the
    rotation identity δ(θ, R(θ) b) = R(θ) δ(0, b) was shown."""

    terms: tuple   # per component: ((coefficient, symbol or 1), …)
    equivariant: bool


@cache
def body_mismatch(model: rb.RobotParams) -> BodyMismatch:
    """The affine form of δ at θ = 0 for ``model``'s robot, with the rotation identity."""
    import sympy as sp

    ops, constant = sympy_ops()
    f = mismatch_function(model)
    sym = sp.symbols(" ".join(_SYMBOLS), real=True)
    params, (omega, v, be, bn) = list(sym[:5]), sym[5:]
    th = sp.Symbol("theta", real=True)
    c, s = sp.cos(th), sp.sin(th)
    turned = evaluate(f, [*[[p] for p in params], [th], [omega], [v],
                          [c * be - s * bn, s * be + c * bn]], ops, constant)[0]
    body = evaluate(f, [*[[p] for p in params], [0], [omega], [v], [be, bn]], ops,
                    constant)[0]
    S, C = sp.symbols("S C", real=True)
    equivariant = True
    for got, want in zip(turned, (c * body[0] - s * body[1], s * body[0] + c * body[1]),
                         strict=True):
        numerator = sp.numer(sp.together(sp.expand(got - want))).xreplace({s: S, c: C})
        if sp.expand(sp.rem(sp.expand(numerator), S**2 + C**2 - 1, S)) != 0:
            equivariant = False
    terms = []
    for component in body:
        expr = sp.expand(component)
        parts = [(sp.factor(expr.coeff(b)), b) for b in (be, bn)]
        rest = sp.factor(sp.expand(expr - sum(k * b for k, b in parts)))
        terms.append(tuple(parts) + ((rest, sp.Integer(1)),))
    return BodyMismatch(tuple(terms), equivariant)


def _interval(expr, env: dict):
    """``expr`` (SymPy: sums, products, integer powers, symbols, rationals) in intervals."""
    import sympy as sp
    from mpmath import iv

    if expr.is_Symbol:
        return env[expr.name]
    if expr.is_Rational:
        return iv.mpf(expr.p) / expr.q
    args = [_interval(a, env) for a in expr.args]
    if isinstance(expr, sp.Add):
        return sum(args[1:], args[0])
    if isinstance(expr, sp.Mul):
        out = args[0]
        for a in args[1:]:
            out = out * a
        return out
    if isinstance(expr, sp.Pow) and expr.exp.is_Integer:
        k = int(expr.exp)
        return args[0] ** k if k >= 0 else 1 / args[0] ** (-k)
    raise ValueError(f"interval certificate: no interval form of {type(expr).__name__}")


def _box(model: rb.RobotParams, spec: CertificateSpec) -> np.ndarray:
    """The declared box of one robot, (9, 2) over :data:`DIMENSIONS`."""
    errors = dict(spec.errors)
    rows = [sorted((getattr(model, n) * (1 - errors[n]), getattr(model, n) * (1 + errors[n])))
            for n in PARAMETERS]
    reach = math.sqrt(2.0) * spec.acceleration * (1 + 1e-15)   # ‖b‖ ≤ √2 A, rounded up
    rows += [spec.turn_rate, spec.speed, (-reach, reach), (-reach, reach)]
    return np.array(rows, float)


def _evaluate(mismatch: BodyMismatch, box: np.ndarray) -> tuple[float, float]:
    """(upper bound of ‖δ‖₂ over ``box``, a lower bound of its value at the box's centre)."""
    from mpmath import iv

    def norm(env) -> tuple[float, float]:
        squares = []
        for terms in mismatch.terms:
            total = iv.mpf(0)
            for coefficient, factor in terms:
                total = total + _interval(coefficient, env) * _interval(factor, env)
            squares.append(total**2)
        value = iv.sqrt(squares[0] + squares[1])
        return float(value.b), float(value.a)

    upper, _ = norm({n: iv.mpf([float(lo), float(hi)]) for n, (lo, hi) in zip(
        _SYMBOLS, box, strict=True)})
    _, lower = norm({n: iv.mpf(float(x)) for n, x in zip(_SYMBOLS, box.mean(axis=1),
                                                           strict=True)})
    return upper, lower


def branch_and_bound(model: rb.RobotParams, spec: CertificateSpec, target: float,
                     budget: int | None = None) -> Bound:
    """Bound D_j for ``model``'s robot over its declared box against ``target`` (D*)."""
    mismatch = body_mismatch(model)
    full = _box(model, spec)
    width = np.where(full[:, 1] > full[:, 0], full[:, 1] - full[:, 0], 1.0)
    budget = spec.boxes if budget is None else budget
    upper, lower = _evaluate(mismatch, full)
    heap = [(-upper, 0, full)]
    best_point, count, tie = lower, 1, 1
    while True:
        neg_upper, _, box = heap[0]
        if -neg_upper <= target:
            return Bound(-neg_upper, best_point, _named(box), count, True, False)
        if best_point > target or count >= budget:
            return Bound(-neg_upper, best_point, _named(box), count, False, best_point > target)
        heapq.heappop(heap)
        axis = int(np.argmax((box[:, 1] - box[:, 0]) / width))
        middle = 0.5 * (box[axis, 0] + box[axis, 1])
        for lo, hi in ((box[axis, 0], middle), (middle, box[axis, 1])):
            child = box.copy()
            child[axis] = (lo, hi)
            up, low = _evaluate(mismatch, child)
            count += 1
            best_point = max(best_point, low)
            heapq.heappush(heap, (-up, tie, child))
            tie += 1


def _named(box: np.ndarray) -> dict:
    return {name: [float(lo), float(hi)] for name, (lo, hi) in zip(DIMENSIONS, box, strict=True)}


def row_weights(design, level) -> float:
    """max_i Σ_j |Φ_M,ij| over the rows of ``level`` (Z components come in x, y pairs)."""
    phi = np.abs(design.cbt.coefficients())
    sl = level.slice()
    return float(phi[sl.start // 2:sl.stop // 2].sum(axis=1).max())


def interval_certificates(design) -> list[dict]:
    """``interval-<level>`` for every level: ``proved`` over the ``[certificate]`` boxes with
    its assumptions and margin, else ``untested`` with the failing box (no section:
    ``untested``)."""
    spec: CertificateSpec | None = design.certificate
    levels = [(k, lv) for k, lv in enumerate(design.topology.levels) if lv.size]
    if design.actuation.velocity:   # its boxes bound eq. (1)'s torque map
        return [{"name": f"interval-{lv.name}", "verdict": "untested", "assumptions": [],
                 "note": "the interval certificate bounds the torque law's mass and "
                         "inertia mismatch; the velocity law uses neither"} for _, lv in levels]
    if spec is None:
        return [{"name": f"interval-{lv.name}", "verdict": "untested", "assumptions": [],
                 "note": "no [certificate] boxes declared"} for _, lv in levels]
    gains = design.level_gains()
    equivariant = all(body_mismatch(m).equivariant for m in dict.fromkeys(design.robots))
    phi = np.abs(design.cbt.coefficients())
    out = []
    for k, lv in levels:
        started = time.perf_counter()
        K = gains[k].reaching_rate
        target = max((K - spec.margin) / row_weights(design, lv), 0.0)
        # one bound per distinct robot, refined until this level's target is decided
        bounds = {m: branch_and_bound(m, spec, target) for m in dict.fromkeys(design.robots)}
        per_robot = [bounds[m] for m in design.robots]
        sl = lv.slice()
        sup = float((phi[sl.start // 2:sl.stop // 2] @ np.array([b.upper for b in per_robot]))
                    .max())
        entry = {"name": f"interval-{lv.name}", "assumptions": spec.assumptions() + [
            "the plant is eq. (1) with parameters in the box, and every robot's state stays in "
            "the box while the claim is used"], "margin_required": spec.margin,
            "reaching_rate": K, "delta_bound": sup, "margin": K - sup,
            "boxes": sum(b.boxes for b in bounds.values()),
            "seconds": round(time.perf_counter() - started, 3)}
        if K - sup >= spec.margin and equivariant:
            entry.update(verdict="proved",
                         claim=f"K − sup|Δ| ≥ {K - sup:.4g} ≥ η = {spec.margin:g} m/s²")
        else:
            worst = max(per_robot, key=lambda b: b.lower)
            note = (f"a point of the box has |δ| = {worst.lower:.4g} > D* = {target:.4g} m/s²: "
                    "a counterexample candidate" if worst.violated else
                    "the rotation identity did not simplify to zero" if not equivariant else
                    f"the budget of {spec.boxes} boxes did not close the bound")
            entry.update(verdict="untested", failing_box=worst.worst, note=note,
                         needed=target)
        out.append(entry)
    return out

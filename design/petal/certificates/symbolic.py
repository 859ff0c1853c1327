"""The symbolic certificate: under the nominal model every level's closed loop is exactly
ṡ_k = −K_k sw(s_k), shown by SymPy with the identity simplified to zero (docs/verdicts.md).

The proof has three parts, each read from the expressions Petal builds the controller from
(CasADi, translated instruction by instruction, :mod:`.arithmetic`), never retyped:

1. **The robot** (for symbolic m, I, d, R, r, heading θ, forward speed v, turn rate ω and a
   commanded acceleration a): the torque map of the law, u = B(θ)⁻¹ (a − A(θ, θ̇) ṗ − C(θ, θ̇))
   (:func:`petal.model.robot.input_matrix_inverse`, :func:`petal.model.robot.drift_acceleration`),
   put into the robot derived independently from its Lagrangian (:mod:`petal.model.lagrangian`),
   gives p̈ − a ≡ 0. With ṗ = v[cθ, sθ] + d ω[−sθ, cθ] the state is on the rolling constraint.
2. **The transform**: Z̈ = Φ_M p̈ = Φ_M Φ_M⁻¹ G = G (the CBT's inverse; in floating point its
   residual max|Φ_M Φ_M⁻¹ − I| is measured and stated as an assumption).
3. **Each level** k: with s_k = λ_k e_k + ė_k − F_pot,k and G_k as
   :func:`petal.law.sliding_mode.sliding_mode_level` builds them (the one construction every level
   shares), ë_k = G_k − Z̈_kd from 1 and 2, and dF_pot,k/dt the exact rate (forward AD of a
   function of X alone), ṡ_k + K_k σ_k simplifies to 0 for a symbolic switching value σ_k: so
   ṡ_k = −K_k sw(s_k) for every switching law.

A plant that differs from the model (``plant_robots``, a seeded mismatch) leaves part 1's
residual p̈ − a non-zero: the certificate is then ``falsified``, the residual shown with a
state where it is non-zero. The potential's robust mode leaves its rate out of the law: part
3's residual is −dF_pot,k/dt: there the certificate proves ṡ_k = −K_k sw(s_k) − dF_pot,k/dt,
the identity that mode claims (the rate is left to the reaching margin).
"""

from __future__ import annotations

from functools import cache
from types import SimpleNamespace

import casadi as ca
import numpy as np

from ..design.twisting import SUPER_TWISTING
from ..law.sliding_mode import sliding_mode_level
from ..model import robot as rb
from .arithmetic import evaluate, sympy_ops
from .identity import Outcome, on_the_circle
from .velocity import velocity_robot_residual

MAX_ROBOTS = 300
"""Largest team certified (part 2 builds Φ_M densely)."""
PARAMETER_NAMES = ("mass", "inertia", "offset", "axle", "wheel_radius")
SHOWN = 400   # characters of a residual shown in the report


def _sympy(f: ca.Function, inputs) -> list:
    ops, constant = sympy_ops()
    return evaluate(f, inputs, ops, constant)


def _symbolic_robot() -> tuple[SimpleNamespace, list[ca.SX]]:
    """A robot whose parameters are CasADi symbols (the model's functions take it as a
    RobotParams: they read mass, inertia, offset, axle, wheel_radius and J)."""
    sym = [ca.SX.sym(n) for n in PARAMETER_NAMES]
    robot = SimpleNamespace(**dict(zip(PARAMETER_NAMES, sym, strict=True)))
    robot.J = robot.inertia - robot.mass * robot.offset**2
    return robot, sym


@cache
def robot_residual(plant_ratio: tuple[float, ...] = (1.0,) * 5) -> Outcome:
    """Part 1: p̈_plant − a for the law's torques, with the plant's parameters the model's
    times ``plant_ratio`` (mass, inertia, offset, axle, wheel radius; 1: the nominal
    model), simplified."""
    import sympy as sp

    from ..model.lagrangian import acceleration_model

    model, params = _symbolic_robot()
    theta, v, omega = ca.SX.sym("theta"), ca.SX.sym("v"), ca.SX.sym("omega")
    a, plant_offset = ca.SX.sym("a", 2), ca.SX.sym("d_plant")
    s, c = ca.sin(theta), ca.cos(theta)
    # the controlled point moves as the plant's robot moves it (its offset, on the constraint)
    pdot = ca.vertcat(v * c - plant_offset * omega * s, v * s + plant_offset * omega * c)
    u = ca.mtimes(rb.input_matrix_inverse(model, theta),
                  a - rb.drift_acceleration(model, theta, omega, pdot))
    law = ca.Function("torque_map", [*params, plant_offset, theta, v, omega, a], [u])
    m, inertia, d, R, r = sp.symbols("m I d R r", positive=True)
    th, sv, om, ax, ay = sp.symbols("theta v omega a_x a_y", real=True)
    ratio = [sp.Rational(repr(x)) for x in plant_ratio]   # 1.02 as 51/50, as written
    torque = _sympy(law, [[m], [inertia], [d], [R], [r], [d * ratio[2]],
                          [th], [sv], [om], [ax, ay]])[0]
    # the plant: the Lagrangian robot, its parameters the model's times the ratio
    point = acceleration_model().point_acceleration
    plant_params = dict(zip(("m", "I", "d", "R", "r"), (m, inertia, d, R, r), strict=True))
    subs = {}
    for expr in point:
        for symbol in expr.free_symbols:
            if symbol.name in plant_params:
                k = ("m", "I", "d", "R", "r").index(symbol.name)
                subs[symbol] = plant_params[symbol.name] * ratio[k]
            elif symbol.name == "theta":
                subs[symbol] = th
            elif symbol.name == "theta_dot":
                subs[symbol] = om
            elif symbol.name == "x0_dot":
                subs[symbol] = sv * sp.cos(th)
            elif symbol.name == "y0_dot":
                subs[symbol] = sv * sp.sin(th)
            elif symbol.name in ("tau_r", "tau_l"):
                subs[symbol] = torque[0 if symbol.name == "tau_r" else 1]
    # the point p is at the plant's offset from the axle: the constraint is the plant's
    residual = tuple(on_the_circle(expr.xreplace(subs) - target, th)
                     for expr, target in zip(point, (ax, ay), strict=True))
    return Outcome(residual, "; ".join(f"p̈_{xy} − a_{xy} = {sp.sstr(e)}"
                                       for xy, e in zip("xy", residual, strict=True)))


def transform_residual(design) -> float:
    """Part 2, in floating point: max |Φ_M Φ_M⁻¹ − I| of the CBT's matrices."""
    phi = design.cbt.coefficients()
    return float(np.max(np.abs(phi @ design.cbt.inverse_coefficients() - np.eye(len(phi)))))


def level_residual(design, index: int) -> Outcome:
    """Part 3 for level ``index``: ṡ_k + K_k σ_k with s_k and G_k from
    :func:`sliding_mode_level`, ë_k = G_k − Z̈_kd, simplified."""
    level = design.topology.levels[index]
    potential = design.potential is not None and level.name in design.potential.levels
    return _level_residual(level.size * 2, design.level_gains()[index], design.gains.switching,
                           design.gains.boundary_layer, potential,
                           potential and design.potential.mode == "exact",
                           design.simulation.control_period, _relative_degree(design))


def _relative_degree(design) -> int:
    return 1 if design.actuation.velocity else 2


@cache
def _level_residual(size: int, gains, switching: str, boundary_layer: float, potential: bool,
                    exact_rate: bool, period: float, relative_degree: int = 2) -> Outcome:
    """Part 3's residual. Relative degree two (torque): ṡ_k + K_k σ_k, with ë_k = G_k − Z̈_kd
    (super-twisting: ṡ_k − u_k, σ standing for the reaching term u_k);
    the robust mode's claim adds dF_pot/dt. Relative degree one (velocity commands): with
    s_k = e_k − F_pot,k/λ_k and ė_k = G_k − Ż_kd, ṡ_k + (λ_k s_k + K_k σ_k)/c + (dF_pot,k/dt)/λ_k,
    c = 1 + λ_k T for the implicit law and 1 otherwise (the potential's rate is left to the
    reaching margin: that law's only mode)."""
    import sympy as sp

    velocity = relative_degree == 1
    e, edot, zref, F, Fdot, sigma = (ca.SX.sym(n, size) for n in
                                     ("e", "edot", "zref", "F", "Fdot", "sigma"))
    surface, partial = sliding_mode_level(
        e, edot, zref, gains, switching, boundary_layer, F if potential else 0.0,
        Fdot if exact_rate else 0.0, switching_value=sigma, control_period=period,
        relative_degree=relative_degree)
    law = ca.Function("level", [e, edot, zref, F, Fdot, sigma], [surface, partial])
    t = sp.Symbol("t", real=True)
    ef = [sp.Function(f"e{i}")(t) for i in range(size)]
    Ff = [sp.Function(f"F{i}")(t) for i in range(size)]
    zd = sp.symbols(f"{'zdot' if velocity else 'zdd'}0:{size}", real=True)
    sg = sp.symbols(f"sigma0:{size}", real=True)
    s_k, g_k = _sympy(law, [ef, [x.diff(t) for x in ef], zd, Ff, [x.diff(t) for x in Ff], sg])
    K, lam = sp.Rational(gains.reaching_rate), sp.Rational(gains.lam)
    # c as the law has it: 1 + λT rounded once in floating point (a float constant of the SX)
    c = sp.Rational(1 + gains.lam * period) if velocity and switching == "implicit" else 1
    residual = []
    for i in range(size):
        # the dynamics (parts 1 and 2): e's derivative of the law's degree is G_k − the
        # reference's (ë_k = G_k − Z̈_kd; velocity: ė_k = G_k − Ż_kd)
        rate = s_k[i].diff(t).subs(ef[i].diff(t, relative_degree), g_k[i] - zd[i])
        if velocity:
            restoring = (lam * s_k[i] + K * sg[i]) / c
            left_out = Ff[i].diff(t) / lam if potential else 0
        elif switching in SUPER_TWISTING:   # σ is the reaching term u itself: ṡ = u
            restoring = -sg[i]
            left_out = Ff[i].diff(t) if potential and not exact_rate else 0
        else:   # the robust mode's claim: ṡ = −K sw(s) − dF_pot/dt (the rate left to the margin)
            restoring = K * sg[i]
            left_out = Ff[i].diff(t) if potential and not exact_rate else 0
        residual.append(sp.simplify(sp.expand(rate + restoring + left_out)))
    label = ("(λ s_{i} + K σ_{i})/c" if velocity else "−u_{i}" if switching in SUPER_TWISTING
             else "K σ_{i}")
    shown = [f"ṡ_{i} + {label.format(i=i)} = {sp.sstr(r)}"
             for i, r in enumerate(residual) if r != 0]
    return Outcome(tuple(residual), "; ".join(shown))


def plant_ratio(design, plant_robots) -> tuple[float, ...]:
    """The plant's parameters over the model's, one ratio each (the same for every robot,
    or the largest departure from 1 over the robots: one mismatched robot falsifies)."""
    if plant_robots is None:
        return (1.0,) * 5
    ratios = np.array([[getattr(p, n) / getattr(m, n) for n in PARAMETER_NAMES]
                       for p, m in zip(plant_robots, design.robots, strict=True)])
    worst = np.argmax(np.max(np.abs(ratios - 1), axis=1))
    return tuple(float(x) for x in ratios[worst])


def witness(outcome: Outcome) -> str:
    """A state where a non-zero robot residual is non-zero (its value there)."""
    import sympy as sp

    rng = np.random.default_rng(0)
    for expr in outcome.residual:
        if expr == 0:
            continue
        values = {s: sp.Rational(float(rng.uniform(0.2, 1.5))) for s in expr.free_symbols}
        value = float(expr.xreplace(values))
        where = ", ".join(f"{s} = {float(v):.4g}" for s, v in sorted(
            values.items(), key=lambda kv: kv[0].name))
        return f"{value:.4g} at {where}"
    return ""


def symbolic_certificates(design, plant_robots=None) -> list[dict]:
    """``symbolic-<level>`` for every level: ``proved`` with its assumptions, or
    ``falsified`` with the residual; ``untested`` above :data:`MAX_ROBOTS` robots."""
    levels = [lv for lv in design.topology.levels if lv.size]
    if design.n_robots > MAX_ROBOTS:
        return [{"name": f"symbolic-{lv.name}", "verdict": "untested", "assumptions": [],
                 "note": f"more than {MAX_ROBOTS} robots"} for lv in levels]
    ratio = plant_ratio(design, plant_robots)
    velocity = design.actuation.velocity
    robot = (velocity_robot_residual(design.actuation.interface, ratio) if velocity
             else robot_residual(ratio))
    transform = transform_residual(design)
    model = ("the unicycle with the model's offset (axle and wheel radius for wheel speeds), "
             "its command achieved at once" if velocity else
             "eq. (1) with the model's parameters, as derived from the robot's Lagrangian "
             "with its rolling constraint")
    common = [f"the plant is the controller's model: {model}"
              if plant_robots is None else "the plant given (a model mismatch)",
              f"Φ_M⁻¹ is the inverse of Φ_M (in floating point max|Φ_M Φ_M⁻¹ − I| = "
              f"{transform:.2g})"]
    common += _not_covered(design)
    out = []
    for index, lv in enumerate(design.topology.levels):
        if not lv.size:
            continue
        part = level_residual(design, index)
        assumptions = list(common)
        if (design.potential is not None and lv.name in design.potential.levels
                and not velocity):
            assumptions.append("dF_pot/dt is the exact rate of F_pot along the motion "
                               "(forward AD of a function of X)")
        entry = {"name": f"symbolic-{lv.name}", "assumptions": assumptions,
                 "claim": _claim(design, index, lv.name)}
        if robot.zero and part.zero:
            entry["verdict"] = "proved"
        else:
            entry["verdict"] = "falsified"
            text = "; ".join(x for x in (robot.text if not robot.zero else "",
                                         part.text) if x)
            entry["residual"] = text[:SHOWN] + ("…" if len(text) > SHOWN else "")
            if not robot.zero:
                entry["witness"] = witness(robot)
        out.append(entry)
    return out


def lv_gain(design, index: int) -> float:
    return design.level_gains()[index].reaching_rate


def _claim(design, index: int, name: str) -> str:
    """The identity level ``name`` is proved to obey (torque: relative degree two; velocity
    commands: one, its implicit law's step divided by c = 1 + λT)."""
    potential = design.potential is not None and name in design.potential.levels
    gains = design.level_gains()[index]
    if design.actuation.velocity:
        implicit = design.gains.switching == "implicit"
        c = f"(1 + λT), λT = {gains.lam * design.simulation.control_period:g}" if implicit else ""
        return (f"ṡ_{name} = −(λ s_{name} + K sw(s_{name}))" + ("/c" if implicit else "")
                + (" − (dF_pot/dt)/λ (the rate is left to the reaching margin)"
                   if potential else "")
                + f", λ = {gains.lam:g}, K = {gains.reaching_rate:g}"
                + (f", c = {c}" if implicit else ""))
    robust = potential and design.potential.mode == "robust"
    if design.gains.super_twisting:
        return (f"ṡ_{name} = u_{name}, the super-twisting reaching term "
                f"(−k1|s|^½ sgn s + v; implicit: its backward-Euler step), k1 = {gains.k1:g}, "
                f"k2 = {gains.k2:g}" + (" − dF_pot/dt (robust mode)" if robust else ""))
    return (f"ṡ_{name} = −K sw(s_{name})"
            + (" − dF_pot/dt (robust mode: the rate is left to the reaching "
               "margin, potential-rate-margin)" if robust else "")
            + f", K = {lv_gain(design, index):g}")


def _not_covered(design) -> list[str]:
    """What of the design's loop the identity does not cover, said as assumptions."""
    out = ["the law is evaluated continuously"
           + (f" (this design samples it every {design.simulation.control_period:g} s, "
              "which the certificate does not cover)"
              if design.simulation.control_period > 0 else "")]
    if design.gains.super_twisting:
        out.append("the super-twisting law's convergence (the identity is ṡ = u, the law's "
                   "own reaching term; the default gains meet Levant's sufficient condition "
                   "for gains.lipschitz, which is not proved here)")
    if design.actuation.velocity and design.actuation.limited:
        out.append("no velocity limit active (the controller scales a command onto "
                   "robot.max_speed, max_turn_rate or max_wheel_speed: while it does the "
                   "identity does not hold)")
    if design.actuation.velocity and design.actuation.wheel_loop is not None:
        out.append("the command is achieved at once (robot.wheel_loop is a PI loop here, "
                   "which the certificate does not cover)")
    if any(limit is not None for limit in design.torque_limits):
        out.append("no torque saturation (robot.max_torque is set: while a wheel saturates "
                   "the identity does not hold)")
    if design.safety.active:
        out.append("the safety filter leaves the nominal acceleration unchanged (where it "
                   "acts the identity does not hold)")
    if design.plant_errors:
        out.append("(this design's simulated plant is off the model by its [simulation.plant] "
                   "errors, which the identity does not cover)")
    return out

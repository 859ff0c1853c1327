"""The differential-drive robot derived from physics: an independent plant for verification.

Why this module exists
----------------------
The controller is built from the model of paper eq. (1) (:mod:`petal.model.robot`). If verification
simulated a plant read from the same matrices, a sign or factor error in A, B or C would cancel
out and verification would pass a wrong controller. This module derives the robot's equations of
motion a second, independent way, from the Lagrangian of a rigid body rolling without side slip,
with SymPy, and hands them to the verification plant as CasADi expressions. It does not import
:mod:`petal.model.robot`; the test suite checks that eq. (1) follows from it.

The derivation (paper notation)
-------------------------------
Generalized coordinates ``q = (x0, y0, θ)``: the midpoint of the wheel axis and the heading;
``e = [cθ, sθ]`` is the heading direction, ``n = [−sθ, cθ]`` the lateral (leftward) one. The
centre of mass sits at the axle midpoint, with inertia ``J = I − m d²`` about it::

    T = ½ m (ẋ0² + ẏ0²) + ½ J θ̇²                        (kinetic energy, the Lagrangian L = T)
    a(q) q̇ = −sθ ẋ0 + cθ ẏ0 = 0,   a = [−sθ, cθ, 0]     (rolling: no side slip)

The wheel traction forces ``F_r = τ_r/r`` and ``F_l = τ_l/r`` act along ``e`` at the contact
points ``(x0, y0) ∓ R n`` (right wheel at ``−R n``); their virtual work gives the generalized
force ``Q = [(F_r + F_l) cθ, (F_r + F_l) sθ, R (F_r − F_l)]``. With a multiplier λ (the lateral
ground force along ``n``), the Euler–Lagrange equations and the differentiated constraint read::

    d/dt ∂L/∂q̇ − ∂L/∂q = M q̈ = Q + aᵀ λ,   M = diag(m, m, J),      ȧ q̇ + a q̈ = 0

and solve (SymPy, symbolically) to, with ``v = e·q̇`` the forward speed::

    [ẍ0, ÿ0] = (τ_r + τ_l)/(m r) e + θ̇ v n,   J θ̈ = (R/r)(τ_r − τ_l),   λ = m θ̇ v

The controlled point ``p = (x0, y0) + d e`` follows by the chain rule,
``ṗ = q̇ + d θ̇ n`` and ``p̈ = q̈ + d θ̈ n − d θ̇² e``. Since ``e·ṗ = v`` and ``A = θ̇ n eᵀ``, this is
exactly eq. (1): ``p̈ = A(θ, θ̇) ṗ + B(θ) u + C(θ, θ̇)`` with the columns of B equal to
``e/(m r) ± d R n/(J r)`` and ``C = −d θ̇² e``.

Modelling findings (what eq. (1) assumes)
-----------------------------------------
* **R is each wheel's lateral distance from the axle midpoint (half the track).** Eq. (1)'s yaw
  equation ``J θ̈ = (R/r)(τ_r − τ_l)`` is the moment ``R (F_r − F_l)`` of two wheels each at
  distance R from the midpoint. The paper calls R "the distance between left and right wheels":
  for a robot whose wheels are a distance L apart the moment is ``(L/2)(F_r − F_l)``, so eq. (1)
  holds with ``R = L/2``. Enter half the track width as ``axle``; the wheel-to-wheel distance
  would overstate the yaw authority twofold. Plant and controller here share R's meaning.
* **The centre of mass sits on the axle midpoint.** The paper calls d "the distance from wheel
  axis to the center of mass". Were the centre of mass at ``p`` (d ahead of the axle, inertia
  ``I_c`` about it), the same derivation gives ``(I_c + m d²) θ̈ = (R/r)(τ_r − τ_l) − m d θ̇ v``
  and ``v̇ = (τ_r + τ_l)/(m r) + d θ̇²``: the coupling terms are absent from eq. (1), which
  therefore describes a body with its centre of mass on the axle and the point p a geometric
  offset. Then J (inertia about the centre of mass) is the physical inertia and ``I = J + m d²``
  (parallel-axis theorem) is the inertia about p.

Interface
---------
:func:`wheel_axis_model` (SymPy, derived once per process), :func:`acceleration_model` (its
accelerations, kept in the build cache so that a new process skips SymPy),
:func:`casadi_dynamics` and :func:`casadi_point_acceleration` (CasADi SX, parameters may be
symbols: they are runtime inputs of the compiled plant), :func:`numpy_point_acceleration`
(floats and arrays, for tests and reports). Parameters are ordered as :data:`PARAMETER_NAMES`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from ..errors import DesignError, PetalError
from .sympy_store import casadi_from_tree

if TYPE_CHECKING:   # SymPy is imported where it is used: a new process needs only the trees
    import sympy as sp

PARAMETER_NAMES = ("mass", "inertia", "offset", "axle", "wheel_radius")
"""Order of the plant parameters [m, I, d, R, r] in every ``params`` argument."""


@dataclass(frozen=True)
class WheelAxisModel:
    """Result of the Lagrangian derivation (SymPy), in the notation of the module docstring.

    Symbols: ``theta`` θ, ``thetadot`` θ̇, ``x0dot`` ẋ0, ``y0dot`` ẏ0, ``tau_r``, ``tau_l``
    (wheel torques) and the parameters ``mass`` m, ``inertia`` I, ``offset`` d, ``axle`` R,
    ``wheel_radius`` r (``parameters`` holds them in :data:`PARAMETER_NAMES` order).

    Expressions: ``axis_acceleration`` (ẍ0, ÿ0, θ̈), ``multiplier`` λ (lateral ground force
    along n = [−sθ, cθ]), ``point_acceleration`` p̈ of p = (x0, y0) + d[cθ, sθ]; and, for the
    record, ``kinetic_energy`` T, ``constraint`` a(q) q̇ and ``generalized_force`` Q.
    """

    theta: sp.Symbol
    thetadot: sp.Symbol
    x0dot: sp.Symbol
    y0dot: sp.Symbol
    tau_r: sp.Symbol
    tau_l: sp.Symbol
    mass: sp.Symbol
    inertia: sp.Symbol
    offset: sp.Symbol
    axle: sp.Symbol
    wheel_radius: sp.Symbol
    kinetic_energy: sp.Expr
    constraint: sp.Expr
    generalized_force: tuple[sp.Expr, sp.Expr, sp.Expr]
    axis_acceleration: tuple[sp.Expr, sp.Expr, sp.Expr]
    multiplier: sp.Expr
    point_acceleration: tuple[sp.Expr, sp.Expr]

    @property
    def parameters(self) -> tuple[sp.Symbol, ...]:
        """(m, I, d, R, r), the order of :data:`PARAMETER_NAMES`."""
        return tuple(getattr(self, name) for name in PARAMETER_NAMES)

    @property
    def state(self) -> tuple[sp.Symbol, ...]:
        """(θ, θ̇, ẋ0, ẏ0, τ_r, τ_l): the arguments the accelerations depend on."""
        return (self.theta, self.thetadot, self.x0dot, self.y0dot, self.tau_r, self.tau_l)


def _symbols() -> dict[str, sp.Symbol]:
    """The model's symbols by name, with their assumptions (one place for the derivation and
    for reading a stored model back)."""
    import sympy as sp

    out = {name: sp.Symbol(name, positive=True) for name in ("m", "I", "r", "R")}
    out["d"] = sp.Symbol("d", real=True, nonzero=True)
    for name in ("tau_r", "tau_l", "lambda", "theta", "theta_dot", "x0_dot", "y0_dot"):
        out[name] = sp.Symbol(name, real=True)
    return out


@cache
def wheel_axis_model() -> WheelAxisModel:
    """Derive the dynamics from the Lagrangian with the rolling constraint (cached: SymPy runs
    once per process, in about a second and a half; :func:`acceleration_model` keeps the
    accelerations in the build cache)."""
    import sympy as sp

    t = sp.Symbol("t", real=True)
    sym = _symbols()
    m, inertia, r, axle, d = (sym[k] for k in ("m", "I", "r", "R", "d"))
    tau_r, tau_l, lam = sym["tau_r"], sym["tau_l"], sym["lambda"]
    x0, y0, th = (sp.Function(name, real=True)(t) for name in ("x0", "y0", "theta"))
    q = sp.Matrix([x0, y0, th])
    qd, qdd = q.diff(t), q.diff(t, 2)
    heading = sp.Matrix([sp.cos(th), sp.sin(th)])                       # e
    lateral = sp.Matrix([-sp.sin(th), sp.cos(th)])                      # n
    J = inertia - m * d**2

    # Lagrangian (planar motion, no potential): L = T.
    T = sp.Rational(1, 2) * m * (qd[0] ** 2 + qd[1] ** 2) + sp.Rational(1, 2) * J * qd[2] ** 2
    # Generalized force by virtual work of F_r e at (x0, y0) − R n and F_l e at (x0, y0) + R n.
    Q = sp.zeros(3, 1)
    axis_point = sp.Matrix([x0, y0])
    for force, contact in ((tau_r / r, axis_point - axle * lateral),
                           (tau_l / r, axis_point + axle * lateral)):
        Q += contact.jacobian(q).T * (force * heading)
    Q = Q.applyfunc(sp.trigsimp)                                        # small: R (s² + c²) → R
    a = sp.Matrix([[-sp.sin(th), sp.cos(th), 0]])                      # a(q) q̇ = 0
    euler_lagrange = sp.Matrix([T.diff(qd[k]).diff(t) - T.diff(q[k]) for k in range(3)])
    equations = list(euler_lagrange - Q - a.T * lam) + [(a * qd)[0].diff(t)]

    # Plain symbols for the solve: accelerations and λ are the unknowns.
    theta, thetadot, x0dot, y0dot = (sym[k] for k in ("theta", "theta_dot", "x0_dot", "y0_dot"))
    accel = sp.symbols("x0_ddot y0_ddot theta_ddot", real=True)
    plain = {qdd[0]: accel[0], qdd[1]: accel[1], qdd[2]: accel[2],
             qd[0]: x0dot, qd[1]: y0dot, qd[2]: thetadot, th: theta}
    system = [eq.xreplace(plain) for eq in equations]
    unknowns = [*accel, lam]
    lhs, rhs = sp.linear_eq_to_matrix(system, unknowns)
    solution = [_simplify(s, theta, (tau_r, tau_l)) for s in lhs.LUsolve(rhs)]
    solved = dict(zip(unknowns, solution, strict=True))

    # Controlled point p = (x0, y0) + d e: p̈ by the chain rule, then the solved accelerations.
    point = axis_point + d * heading
    point_acc = point.diff(t, 2).xreplace(plain).xreplace(solved)
    point_acc = tuple(_simplify(c, theta, (tau_r, tau_l)) for c in point_acc)

    def plain_expr(expr: sp.Expr) -> sp.Expr:
        return sp.factor_terms(sp.expand(expr.xreplace(plain)))

    return WheelAxisModel(
        theta=theta, thetadot=thetadot, x0dot=x0dot, y0dot=y0dot, tau_r=tau_r, tau_l=tau_l,
        mass=m, inertia=inertia, offset=d, axle=axle, wheel_radius=r,
        kinetic_energy=plain_expr(T), constraint=plain_expr((a * qd)[0]),
        generalized_force=tuple(plain_expr(c) for c in Q),
        axis_acceleration=(solved[accel[0]], solved[accel[1]], solved[accel[2]]),
        multiplier=solved[lam], point_acceleration=point_acc)


PARAMETER_SYMBOLS = ("m", "I", "d", "R", "r")
"""The symbols' names of :data:`PARAMETER_NAMES`, in that order."""
STATE_SYMBOLS = ("theta", "theta_dot", "x0_dot", "y0_dot", "tau_r", "tau_l")
"""The names of (θ, θ̇, ẋ0, ẏ0, τ_r, τ_l), the arguments of the accelerations."""


@dataclass(frozen=True)
class AccelerationModel:
    """What the plant needs of :class:`WheelAxisModel`: ``axis`` (ẍ0, ÿ0, θ̈) and ``point``
    (p̈) as :mod:`petal.model.sympy_store` trees over the symbols named in :data:`PARAMETER_SYMBOLS`
    and :data:`STATE_SYMBOLS`; CasADi expressions are built from the trees directly (no
    SymPy), SymPy ones on demand."""

    axis: tuple
    point: tuple

    @property
    def point_acceleration(self) -> tuple[sp.Expr, ...]:
        from .sympy_store import from_tree

        return tuple(from_tree(t, _symbols()) for t in self.point)

    @property
    def axis_acceleration(self) -> tuple[sp.Expr, ...]:
        from .sympy_store import from_tree

        return tuple(from_tree(t, _symbols()) for t in self.axis)


@cache
def acceleration_model() -> AccelerationModel:
    """The accelerations of :func:`wheel_axis_model`, read from the build cache when a
    previous process stored them (:mod:`petal.model.sympy_store`, keyed by this module's source and
    SymPy's version; the entry's sha256 is checked), else derived and stored. A cache that
    cannot be used (unsafe, read-only, corrupt) only means deriving them here."""
    import hashlib
    import json
    from importlib.metadata import version

    from ..cache import cached_build
    from . import sympy_store

    key = hashlib.sha256(b"\0".join([Path(__file__).read_bytes(),
                                      Path(sympy_store.__file__).read_bytes(),
                                      version("sympy").encode()])).hexdigest()[:32]

    def derived() -> dict:
        model = wheel_axis_model()
        return {"axis": [sympy_store.to_tree(e) for e in model.axis_acceleration],
                "point": [sympy_store.to_tree(e) for e in model.point_acceleration]}

    def store(folder: Path) -> Path:
        (folder / "wheel_axis.json").write_text(json.dumps(derived()))
        return folder / "wheel_axis.json"

    try:
        trees = json.loads(cached_build(key, {}, store).read_text())
        names = set(PARAMETER_SYMBOLS + STATE_SYMBOLS)
        for tree in trees["axis"] + trees["point"]:
            sympy_store.check_tree(tree, names)
        if len(trees["axis"]) != 3 or len(trees["point"]) != 2:
            raise sympy_store.TreeError("wrong number of accelerations")
    except (PetalError, OSError, ValueError, KeyError, TypeError):
        trees = derived()
    return AccelerationModel(tuple(trees["axis"]), tuple(trees["point"]))


def _simplify(expr: sp.Expr, theta: sp.Symbol, torque: Sequence[sp.Symbol]) -> sp.Expr:
    """Cheap, sufficient simplification: one fraction with sin²θ + cos²θ = 1 (the only identity
    the solve leaves behind; SymPy's trigsimp gets there too but takes seconds), then the
    coefficient of each torque and the torque-free rest as single fractions."""
    import sympy as sp

    pythagoras = {sp.sin(theta) ** 2 + sp.cos(theta) ** 2: sp.Integer(1)}
    expanded = sp.expand(sp.together(expr).xreplace(pythagoras))
    parts = sp.collect(expanded, list(torque), evaluate=False)
    return sp.Add(*(sp.factor(sp.cancel(coefficient)) * key for key, coefficient in parts.items()))


def _casadi_vector(value: Any, length: int, name: str) -> Any:
    """``value`` as a CasADi column (SX unless MX is given) of ``length`` entries."""
    if isinstance(value, list | tuple) and any(isinstance(v, ca.SX | ca.MX) for v in value):
        value = ca.vertcat(*value)
    if not isinstance(value, ca.SX | ca.MX):
        if isinstance(value, ca.DM):
            value = np.asarray(value, dtype=float)
        value = ca.SX(np.asarray(value, dtype=float).reshape(-1, 1))
    if value.numel() != length:
        raise DesignError(f"lagrangian: {name} must have {length} entries, got {value.numel()}")
    return ca.reshape(value, length, 1)


def _casadi_env(params: Any, theta: Any, thetadot: Any, x0dot: Any, y0dot: Any,
                torque: Any) -> dict[str, Any]:
    inputs = [params[k] for k in range(5)] + [theta, thetadot, x0dot, y0dot,
                                               torque[0], torque[1]]
    return dict(zip(PARAMETER_SYMBOLS + STATE_SYMBOLS, inputs, strict=True))


def casadi_dynamics(params: Any, theta: Any, thetadot: Any, qdot: Any,
                    torque: Any) -> tuple[Any, Any]:
    """Accelerations of the wheel-axis point and the heading, from the Lagrangian derivation.

    Parameters
    ----------
    params : length-5 CasADi SX/MX or numbers, [m, I, d, R, r] (:data:`PARAMETER_NAMES`).
    theta, thetadot : heading θ and turn rate θ̇ (scalars).
    qdot : velocity (ẋ0, ẏ0) of the axle midpoint (2-vector).
    torque : u = [τ_r, τ_l] (2-vector).

    Returns
    -------
    (q̈, θ̈) : the 2-vector (ẍ0, ÿ0) and θ̈ as CasADi expressions (SX unless MX is given).
    """
    params, qdot, torque = (_casadi_vector(params, 5, "params"), _casadi_vector(qdot, 2, "qdot"),
                            _casadi_vector(torque, 2, "torque"))
    theta, thetadot = _casadi_vector(theta, 1, "theta"), _casadi_vector(thetadot, 1, "thetadot")
    env = _casadi_env(params, theta, thetadot, qdot[0], qdot[1], torque)
    memo: dict[tuple, Any] = {}
    xdd, ydd, thdd = (casadi_from_tree(c, env, memo) for c in _frozen_trees().axis)
    return ca.vertcat(xdd, ydd), thdd


def casadi_point_acceleration(params: Any, theta: Any, thetadot: Any, pdot: Any,
                              torque: Any) -> Any:
    """p̈ of the controlled point p = (x0, y0) + d[cθ, sθ] from the Lagrangian derivation.

    Same arguments as :func:`casadi_dynamics`, but with the point velocity ``pdot`` = ṗ; the
    axle-midpoint velocity is q̇ = ṗ − d θ̇ [−sθ, cθ]. Returns a CasADi 2-vector.
    """
    params, pdot, torque = (_casadi_vector(params, 5, "params"), _casadi_vector(pdot, 2, "pdot"),
                            _casadi_vector(torque, 2, "torque"))
    theta, thetadot = _casadi_vector(theta, 1, "theta"), _casadi_vector(thetadot, 1, "thetadot")
    d = params[2]
    x0dot = pdot[0] + d * thetadot * ca.sin(theta)
    y0dot = pdot[1] - d * thetadot * ca.cos(theta)
    env = _casadi_env(params, theta, thetadot, x0dot, y0dot, torque)
    memo: dict[tuple, Any] = {}
    return ca.vertcat(*(casadi_from_tree(c, env, memo) for c in _frozen_trees().point))


@cache
def _frozen_trees() -> AccelerationModel:
    """:func:`acceleration_model` with its trees as nested tuples, converted once."""
    from .sympy_store import frozen

    model = acceleration_model()
    return AccelerationModel(tuple(frozen(t) for t in model.axis),
                             tuple(frozen(t) for t in model.point))


@cache
def _numpy_point_acceleration() -> Callable[..., list[Any]]:
    import sympy as sp

    sym = _symbols()
    return sp.lambdify([sym[k] for k in PARAMETER_SYMBOLS + STATE_SYMBOLS],
                       list(acceleration_model().point_acceleration),
                       modules="numpy")


def numpy_point_acceleration(params: Sequence[Any] | np.ndarray, theta: Any, thetadot: Any,
                             pdot: Any, torque: Any) -> np.ndarray:
    """:func:`casadi_point_acceleration` on floats and arrays (SymPy lambdified to numpy).

    ``params`` has shape (5,) or (5, ...), ``pdot`` and ``torque`` (2,) or (2, ...); everything
    broadcasts against ``theta`` and ``thetadot``. Returns p̈ of shape (2, ...).
    """
    p = np.asarray(params, dtype=float)
    pdot, torque = np.asarray(pdot, dtype=float), np.asarray(torque, dtype=float)
    for name, value, length in (("params", p, 5), ("pdot", pdot, 2), ("torque", torque, 2)):
        if value.ndim == 0 or value.shape[0] != length:
            raise DesignError(f"lagrangian: {name} must have {length} entries along its first "
                              f"axis, got shape {value.shape}")
    theta, thetadot = np.asarray(theta, dtype=float), np.asarray(thetadot, dtype=float)
    d = p[2]
    x0dot = pdot[0] + d * thetadot * np.sin(theta)
    y0dot = pdot[1] - d * thetadot * np.cos(theta)
    out = _numpy_point_acceleration()(*p, theta, thetadot, x0dot, y0dot, torque[0], torque[1])
    return np.stack(np.broadcast_arrays(*out))

"""The signals a requirement may name, checked against the design, and their values on a run
by two roads: from a recorded run with numpy (:func:`recorded_signals`), and as one CasADi
function of a sample's outputs and probe column (:func:`signal_function`) that the compiled
measuring loop evaluates at every sample (``runtime/petal_measure.c``), so that a measured run
keeps only these few reals per sample (docs/verdicts.md lists the vocabulary).

=========================  ========  ==================================================
signal                     unit      value at a sample
=========================  ========  ==================================================
``error(L)``               m         ‖e_L‖∞, level L's error (Z coordinates)
``surface(L)``             m/s       ‖s_L‖∞, level L's sliding variable
``distance(i, j)``         m         ‖p_i − p_j‖ (robots numbered from 1)
``clearance(i, j)``        m         ‖p_i − p_j‖ − r_i − r_j (the ``collision`` margin)
``barrier(i, j)``          m/s       the braking barrier h_ij of ``[safety]`` (docs/safety.md)
``torque(i)``              N m       max |τ| of robot i's wheels, applied (saturated)
``command(i)``             N m       the same, commanded by the controller
``speed(i)``               m/s       ‖ṗ_i‖
``formation_error``        m         max over the shape levels (all but the centroid) of error
``centroid_tracking_error`` m        ‖mean_i p_i − z_cd(t)‖₂ in the world frame
=========================  ========  ==================================================

A per-robot or per-pair signal without arguments is aggregated by a prefix: ``max_speed``,
``min_torque`` (over robots), ``min_pair_distance``, ``max_pair_barrier`` (over pairs), and
``max_error``, ``max_surface`` (over levels).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import DesignError
from .formula import Formula, Signal

#: name -> (argument kind, unit): "level", "pair", "robot" or "" (none)
KINDS = {"error": ("level", "m"), "surface": ("level", "m/s"), "distance": ("pair", "m"),
         "clearance": ("pair", "m"), "barrier": ("pair", "m/s"), "torque": ("robot", "N m"),
         "command": ("robot", "N m"), "speed": ("robot", "m/s"),
         "formation_error": ("", "m"), "centroid_tracking_error": ("", "m")}
MAX_PAIR_ROBOTS = 1_000
"""Largest team whose pair aggregates (``min_pair_distance``, …) a requirement may name: they
cost n(n−1)/2 operations per sample."""


@dataclass(frozen=True)
class Resolved:
    """A signal checked against a design: its base ``kind``, the aggregate (``""``, ``"min"``
    or ``"max"``), the indices it reads (levels, robots or pairs, 0-based) and its unit."""

    signal: Signal
    kind: str
    aggregate: str
    members: tuple
    unit: str


def resolve(signal: Signal, design, where: str) -> Resolved:
    """Check ``signal`` against ``design``: a known name, arguments that exist (a one-line
    :class:`DesignError` naming ``where`` otherwise)."""
    name, args = signal.name, signal.args
    aggregate, base = "", name
    for prefix in ("min_pair_", "max_pair_", "min_", "max_"):
        rest = name[len(prefix):]
        if name.startswith(prefix) and rest in KINDS and KINDS[rest][0]:
            if (KINDS[rest][0] == "pair") != prefix.endswith("pair_"):
                continue
            aggregate, base = prefix[:3], rest
            break
    if base not in KINDS:
        known = ", ".join(sorted(KINDS))
        raise DesignError(f"{where}: unknown signal {name[:60]!r} (signals: {known}; "
                          "min_/max_ over robots, min_pair_/max_pair_ over pairs)")
    kind, unit = KINDS[base]
    if aggregate and args:
        raise DesignError(f"{where}: {name} aggregates over every member and takes no "
                          "arguments")
    levels = [lv for lv in design.topology.levels if lv.size]
    n = design.n_robots
    if kind == "level":
        names = [lv.name for lv in levels]
        if aggregate:
            members = tuple(range(len(levels)))
        else:
            if len(args) != 1 or args[0] not in names:
                raise DesignError(f"{where}: {signal} needs one level name "
                                  f"({', '.join(names)})")
            members = (names.index(args[0]),)
    elif kind == "robot":
        members = tuple(range(n)) if aggregate else (_robot(args, 1, n, signal, where)[0],)
    elif kind == "pair":
        if aggregate:
            if n < 2:
                raise DesignError(f"{where}: {name} needs at least two robots")
            if n > MAX_PAIR_ROBOTS:
                raise DesignError(f"{where}: {name} over {n} robots is more than "
                                  f"MAX_PAIR_ROBOTS = {MAX_PAIR_ROBOTS}; name pairs instead")
            members = tuple((i, j) for i in range(n) for j in range(i + 1, n))
        else:
            i, j = _robot(args, 2, n, signal, where)
            if i == j:
                raise DesignError(f"{where}: {signal} names one robot twice")
            members = (tuple(sorted((i, j))),)
        if base == "barrier" and not design.safety.active:
            raise DesignError(f"{where}: {signal} is the [safety] filter's barrier; the design "
                              "has no [safety] method = \"cbf\" (clearance is the distance "
                              "margin)")
    else:
        if args:
            raise DesignError(f"{where}: {name} takes no arguments")
        members = ()
    return Resolved(signal, base, aggregate, members, unit)


def _robot(args: tuple, count: int, n: int, signal: Signal, where: str) -> tuple[int, ...]:
    if len(args) != count or not all(a.isdigit() and 1 <= int(a) <= n for a in args):
        what = "one robot number" if count == 1 else "two robot numbers"
        raise DesignError(f"{where}: {signal} needs {what} from 1 to {n}")
    return tuple(int(a) - 1 for a in args)


def resolve_formula(formula: Formula, design, where: str) -> tuple[Resolved, ...]:
    """Every signal of ``formula`` resolved against ``design``; an atom comparing signals of
    different units is refused."""
    from .formula import Atom, walk

    resolved = {sig: resolve(sig, design, where) for sig in formula.signals()}
    for node in walk(formula.tree):
        if isinstance(node, Atom):
            units = {resolved[sig].unit for sig, _ in node.terms}
            if len(units) > 1:
                raise DesignError(f"{where}: {node.text!r} compares signals of different "
                                  f"units ({', '.join(sorted(units))})")
    return tuple(resolved.values())


def unit_of(formula: Formula, design) -> str:
    """The unit of the formula's robustness: its signals' when they share one, else
    ``"mixed"`` (then only its sign is meaningful)."""
    units = {resolve(s, design, "requirement").unit for s in formula.signals()}
    return units.pop() if len(units) == 1 else "mixed"


# -- the recorded road ---------------------------------------------------------------------

def recorded_signals(design, run, wanted) -> dict[Signal, np.ndarray]:
    """The values of the :class:`Resolved` signals ``wanted`` at every sample of the recorded
    ``run`` (:class:`petal.simulation.SimulationResult`), with numpy."""
    from ..expr import centroid_at
    from ..model.plant import applied_torque

    levels = [lv for lv in design.topology.levels if lv.size]
    out = {}
    P = run.X.reshape(len(run.t), -1, 2)
    V = run.Xdot.reshape(len(run.t), -1, 2)
    for r in wanted:
        if r.kind in ("error", "surface"):
            source = run.e if r.kind == "error" else run.s
            per = [np.max(np.abs(source[:, levels[k].slice()]), axis=1) for k in r.members]
        elif r.kind == "formation_error":
            shape = [lv for lv in levels if lv.depth is not None]
            per = [np.max(np.abs(run.e[:, lv.slice()]), axis=1) for lv in shape] or [
                np.zeros(len(run.t))]
        elif r.kind == "centroid_tracking_error":
            d = P.mean(axis=1) - centroid_at(design.trajectory, run.t)
            per = [np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])]
        elif r.kind in ("torque", "command"):
            U = run.U if r.kind == "command" else applied_torque(run.U, run.torque_limits)
            per = [np.maximum(np.abs(U[:, 2 * i]), np.abs(U[:, 2 * i + 1])) for i in r.members]
        elif r.kind == "speed":
            per = [np.sqrt(V[:, i, 0] * V[:, i, 0] + V[:, i, 1] * V[:, i, 1])
                   for i in r.members]
        else:
            per = [_pair_value(design, r.kind, P, V, i, j) for i, j in r.members]
        out[r.signal] = _aggregate(per, r.aggregate)
    return out


def _pair_value(design, kind: str, P, V, i: int, j: int) -> np.ndarray:
    dp = P[:, j] - P[:, i]
    distance = np.sqrt(dp[:, 0] * dp[:, 0] + dp[:, 1] * dp[:, 1])
    if kind == "distance":
        return distance
    if kind == "clearance":
        return distance - design.robots[i].radius - design.robots[j].radius
    from ..law.barrier import pair_barrier
    from ..law.filtered_law import barrier_spec_of

    spec = barrier_spec_of(design)
    h, _, _ = pair_barrier(dp, V[:, j] - V[:, i], spec.pair_distance(i, j),
                           spec.max_acceleration, 1.0)
    return h


def _aggregate(per: list[np.ndarray], aggregate: str) -> np.ndarray:
    if aggregate == "min":
        return np.minimum.reduce(per)
    if aggregate == "max" or len(per) > 1:
        return np.maximum.reduce(per)
    return per[0]


# -- the measured road ---------------------------------------------------------------------

def signal_function(design, wanted, probe_size: int):
    """signals(t, Y, P) -> the values of ``wanted`` (a CasADi SX function): Y = (X, Ẋ, θ, θ̇)
    of a sample and P the measuring probe's column there (``runtime/petal_measure.h``: U, s,
    e first). The same definitions as :func:`recorded_signals`; barrier is not measured (runs
    with a safety filter are recorded)."""
    import casadi as ca

    from ..law.derive import desired_centroid

    n = design.n_robots
    t, Y, Pc = ca.SX.sym("t"), ca.SX.sym("Y", 6 * n), ca.SX.sym("P", probe_size)
    X, Xdot = Y[:2 * n], Y[2 * n:4 * n]
    U, s, e = Pc[:2 * n], Pc[2 * n:4 * n], Pc[4 * n:6 * n]
    limits = design.torque_limits
    levels = [lv for lv in design.topology.levels if lv.size]

    def inf_norm(v, sl):
        return _tree(ca.fmax, [ca.fabs(v[i]) for i in range(sl.start, sl.stop)])

    def applied(i):
        limit = limits[i // 2] if limits else None
        return U[i] if limit is None else ca.fmin(ca.fmax(U[i], -limit), limit)

    def pair(kind, i, j):
        dx, dy = X[2 * j] - X[2 * i], X[2 * j + 1] - X[2 * i + 1]
        distance = ca.sqrt(dx * dx + dy * dy)
        if kind == "distance":
            return distance
        if kind == "clearance":
            return distance - design.robots[i].radius - design.robots[j].radius
        raise DesignError("barrier is not measured: runs with a [safety] filter are recorded")

    outputs = []
    for r in wanted:
        if r.kind in ("error", "surface"):
            per = [inf_norm(e if r.kind == "error" else s, levels[k].slice())
                   for k in r.members]
        elif r.kind == "formation_error":
            shape = [lv for lv in levels if lv.depth is not None]
            per = [inf_norm(e, lv.slice()) for lv in shape] or [ca.SX(0)]
        elif r.kind == "centroid_tracking_error":
            z = desired_centroid(design, t)[0]
            mx = _sum([X[2 * i] for i in range(n)]) / n - z[0]
            my = _sum([X[2 * i + 1] for i in range(n)]) / n - z[1]
            per = [ca.sqrt(mx * mx + my * my)]
        elif r.kind in ("torque", "command"):
            value = (lambda i: U[i]) if r.kind == "command" else applied
            per = [ca.fmax(ca.fabs(value(2 * i)), ca.fabs(value(2 * i + 1)))
                   for i in r.members]
        elif r.kind == "speed":
            per = [ca.sqrt(Xdot[2 * i] * Xdot[2 * i] + Xdot[2 * i + 1] * Xdot[2 * i + 1])
                   for i in r.members]
        else:
            per = [pair(r.kind, i, j) for i, j in r.members]
        outputs.append(_tree(ca.fmin if r.aggregate == "min" else ca.fmax, per))
    return ca.Function("signals", [t, Y, Pc], [ca.vertcat(*outputs)] if outputs
                       else [ca.SX.zeros(0)])


def _tree(op, values: list):
    """op over ``values`` as a balanced tree (depth log n; min and max are exact in any
    order)."""
    while len(values) > 1:
        values = [op(values[k], values[k + 1]) if k + 1 < len(values) else values[k]
                  for k in range(0, len(values), 2)]
    return values[0]


def _sum(values: list):
    """Σ values left to right (numpy's mean sums pairwise: the two roads agree to rounding)."""
    total = values[0]
    for v in values[1:]:
        total = total + v
    return total

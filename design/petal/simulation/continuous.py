"""Closed-loop simulation: fixed-step RK4 of the plant of eq. (1) under the derived controller.

The Python backend evaluates one RK4 step as a CasADi function (plant and controller called as
SX functions inside an MX graph) and runs it with ``mapaccum`` over chunks of steps; the C
backend (``backend="c"``) runs the same plant and controller, compiled, in ``runtime/``'s
stepper with the same operation order. Time is t_k = k·dt in both, never accumulated.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from .._escape import one_line
from ..design import Design
from ..errors import DesignError
from ..law.derive import loop_controller
from ..limits import MAX_STEPS
from ..model.plant import Plant
from ..native.abi import OK
from ..progress import Phase, Progress
from .result import (
    FIELDS,
    SimulationResult,
    first_bad_row,
    sliding_surfaces,
    with_command_rates,
)
from .rk4 import rk4_update

if TYPE_CHECKING:
    from .loop import Continuous

CHUNK = 2000


def rk4_step(controller: ca.Function, plant: Plant, dt: float) -> ca.Function:
    """step(x, t) -> (x_next, X, Xdot, theta, thetadot, U): one RK4 step; outputs at (x, t)."""
    x, t = ca.MX.sym("x", plant.n_states), ca.MX.sym("t")

    def f(xs, ts):
        outs = plant.output(xs)
        u = controller(ts, *outs)
        return plant.rhs(xs, u), outs, u

    k1, outs, u = f(x, t)
    x_next = rk4_update(lambda xs, ts: f(xs, ts)[0], x, t, dt, k1)
    return ca.Function("rk4_step", [x, t], [x_next, *outs, u], ["x", "t"],
                       ["x_next", "X", "Xdot", "theta", "thetadot", "U"])


def run_continuous(design: Design, plant: Plant, x: np.ndarray, loop: Continuous, *,
                   n_steps: int, record_every: int, backend: str, robots: tuple,
                   progress: bool) -> SimulationResult:
    """The continuous loop of ``design`` (the controller at every RK4 stage) from the plant
    state ``x``: ``n_steps`` steps of ``loop.dt`` on ``backend`` (``"casadi"`` or ``"c"``),
    every ``record_every``-th recorded (:func:`petal.simulation.simulate` calls it)."""
    dt, spec = loop.dt, design.simulation
    bar = Progress(n_steps * dt, f"simulate {design.name}", progress)
    started = time.perf_counter()
    if backend == "casadi":
        chunks, x = _run_casadi(design, plant, x, dt, n_steps, record_every, bar)
        control = loop_controller(design)
    elif backend == "c":
        from ..codegen.host import build

        with Phase(f"simulate {one_line(design.name)}: C backend (generate, compile or cached)",
                   progress):
            lib = build(design, plant_robots=robots, state=spec.state)
        start = x
        chunks, x = lib.run(x, dt, n_steps, record_every, progress=bar, stop_on_nonfinite=True)
        if not sum(len(c["X"]) for c in chunks):   # its torque at the start is not finite
            chunks = [_refused_start(plant, start)]

        def control(t, X, Xdot, theta, thetadot):   # the compiled law (a safety design's
            # CasADi one is costly); a velocity design's reads positions and headings only
            inputs = (X, theta) if design.actuation.velocity else (X, Xdot, theta, thetadot)
            rc, U = lib.control_raw(t, *inputs)
            return U if rc == OK else np.full_like(U, np.nan)
    else:
        raise DesignError(f"backend: {one_line(repr(backend))} is not casadi or c")
    wall = time.perf_counter() - started
    samples = len(range(0, n_steps, record_every)) + 1
    with Phase(f"simulate {design.name}: sliding surfaces at {samples} samples", progress):
        return _result(design, plant, chunks, x, n_steps, loop, record_every, backend, robots,
                       wall, control)


def _result(design, plant, chunks, x, n_steps, loop, record_every, backend, robots, wall,
            control):
    """The :class:`SimulationResult` of recorded chunks: the final sample appended (its torque
    from ``control``, the backend's law), the surfaces evaluated at every sample."""
    spec, dt = design.simulation, loop.dt
    rec = {k: np.concatenate([c[k] for c in chunks]) for k in chunks[0]}
    diverged = _diverged_rows(rec, n_steps, record_every)
    if diverged is not None:   # ended early (result.DIVERGENCE_LIMIT): keep the rest
        rec = {k: v[:diverged] for k, v in rec.items()}
        times = np.arange(0, diverged) * record_every * dt
    else:   # the final sample, so that records span [0, t_final]
        outs = [np.array(v).ravel() for v in plant.output(x)]
        u_final = np.array(control(n_steps * dt, *outs)).ravel()
        times = np.concatenate([np.arange(0, n_steps, record_every) * dt, [n_steps * dt]])
        fields_ = dict(zip(FIELDS, outs, strict=True))
        for key, last in {**fields_, "U": u_final}.items():
            rec[key] = np.vstack([rec[key], last[None, :]])
    rec = with_command_rates(plant, rec)
    e, edot, s, fpot, fpot_dot = sliding_surfaces(design, times, rec["X"], rec["Xdot"])
    return SimulationResult(design, times, rec["X"], rec["Xdot"], rec["theta"], rec["thetadot"],
                            rec["U"], e, edot, s, x, dt, spec.state, backend, robots, wall,
                            potential=fpot, potential_rate=fpot_dot, loop=loop,
                            torque_limits=design.torque_limits,
                            diverged_at=None if diverged is None
                            else float(diverged * record_every * dt))


def _refused_start(plant: Plant, x: np.ndarray) -> dict[str, np.ndarray]:
    """The one record of a run whose compiled controller refused its initial state (a torque
    that is not finite, ``P_ERR_NONFINITE_OUTPUT``): the start, with U NaN, as the CasADi
    backend records it (the run has then diverged at its first step)."""
    outs = [np.array(v, float).reshape(1, -1) for v in plant.output(x)]
    return {**dict(zip(FIELDS, outs, strict=True)),
            "U": np.full((1, outs[0].shape[1]), np.nan)}


def _diverged_rows(rec: dict, n_steps: int, record_every: int) -> int | None:
    """Rows before the first bad record (result.first_bad_row), or before the end of
    a run that stopped short; None for a complete, bounded run."""
    bad = first_bad_row(rec)
    expected = len(range(0, n_steps, record_every))
    if bad is None and len(rec["X"]) == expected:
        return None
    return max(1, len(rec["X"]) if bad is None else bad)


def step_count(t_final: float, dt: float) -> int:
    """Number of RK4 steps of a run, refusing one shorter than a step or beyond MAX_STEPS."""
    if not (math.isfinite(t_final) and t_final > 0):
        raise DesignError(f"t_final: expected a finite time > 0 s, got {t_final!r}")
    ratio = t_final / dt
    if not ratio <= MAX_STEPS:
        raise DesignError(f"t_final: {t_final:g} s is {ratio:.3g} steps of dt = {dt:g} s, "
                          f"more than MAX_STEPS = {MAX_STEPS:.3g}")
    n_steps = int(round(ratio))
    if n_steps < 1:
        raise DesignError(f"t_final: {t_final:g} s is shorter than one step (dt = {dt:g} s)")
    return n_steps


def _run_casadi(design, plant, x, dt, n_steps, record_every, bar):
    step = rk4_step(loop_controller(design), plant, dt)
    chunk_fns: dict[int, ca.Function] = {}
    chunks, k = [], 0
    names = ("X", "Xdot", "theta", "thetadot", "U")
    while k < n_steps:
        n = min(CHUNK, n_steps - k)
        if n not in chunk_fns:
            chunk_fns[n] = step.mapaccum("rk4_chunk", n)
        out = chunk_fns[n](x, dt * np.arange(k, k + n, dtype=float)[None, :])
        x_all = np.array(out[0])
        keep = np.arange((-k) % record_every, n, record_every)
        chunks.append({name: np.array(v).T[keep] for name, v in zip(names, out[1:],
                                                                    strict=True)})
        x = x_all[:, -1]
        k += n
        bar.update(k * dt)
        if first_bad_row(chunks[-1]) is not None:   # diverged: stop here
            break
    return chunks, x



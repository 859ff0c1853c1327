"""The compiled sweep kernel: one closed-loop run with the figures of ``petal verify`` measured
while integrating, in C (``kernel.c``), with the plant's robot parameters as a run-time input.

Per design the kernel is generated from two CasADi functions, each emitted by
:func:`petal.codegen.emit_body` after common-subexpression elimination:

* ``stage(t, x, P) -> ẋ``: plant output, controller and plant right-hand side fused, so
  sin θ and cos θ are computed once per RK4 stage instead of once per use;
* ``sample(t, x, P) -> (ẋ, U, X, e, s, F_pot, dF_pot/dt, τ per level, constraint drift)``,
  evaluated at the observed steps.

P holds the simulated robots' parameters as the plant uses them: where the plant does Python
arithmetic on parameters (``1/(m r)``, ``J = I − m d²``) P holds its result, computed per run
by the same Python operations (:mod:`petal.sweeps.parameters`), so the compiled plant rounds
as the numeric one CasADi folds into constants: the trajectory is bit for bit the one
:func:`petal.simulate.simulate` integrates (a test checks it), and one compiled kernel serves
every plant error a sweep draws. Only what changes the generated text (topology, formation,
trajectory, gains, the controller's robot model, potential, integrated state) compiles a new
kernel; builds are cached by the sha256 of that text (:func:`petal.cache.cached_build`).
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np

from ..errors import BuildError, DesignError
from .parameters import ParameterTracer

TEMPLATE = Path(__file__).with_name("kernel.c")
N_GLOBAL = 16
LEVEL_FIELDS = ("last_above", "violation_at", "slack_at", "flips_at", "flips", "violation",
                "slack", "settle_last", "decay_total", "decay_n", "decay_t0", "decay_t1",
                "decay_slope", "torque", "rate", "vector_max", "vector_at_closest", "e_final",
                "potential_final")
LIMIT_FIELDS = ("band", "floor", "settle_tol", "shift", "K_env", "lam")
GLOBAL_FIELDS = ("samples", "min_distance", "pair_i", "pair_j", "k_close", "peak_torque",
                 "drift", "status", "step")
# Sections (and simulation keys) whose values do not enter the generated text.
_NOT_CODE = ("name", "description", "verify", "sweep", "simulation")


def measured_levels(design) -> list:
    """The levels the kernel measures (those with a surface: size > 0), in design order."""
    return [lv for lv in design.topology.levels if lv.size > 0]


def kernel_functions(design) -> tuple[ca.Function, ca.Function, ParameterTracer]:
    """(stage, sample, the tracer of their parameter input P) of ``design`` (see the module
    docstring)."""
    from ..plant import plant_expressions

    tracer = ParameterTracer()
    robots = tracer.robots(design.n_robots)
    x, U_in, outs, xdot_expr = plant_expressions(robots, design.simulation.state)
    drift_terms = [r.offset * outs[3][i] for i, r in enumerate(robots)]   # d θ̇, numpy's order
    P = tracer.vector()
    output = ca.Function("plant_output", [x, P], outs)
    rhs = ca.Function("plant_rhs", [x, U_in, P], [xdot_expr])
    d_theta = ca.Function("d_theta", [x, P], [ca.vertcat(*drift_terms)])
    t = ca.SX.sym("t")
    X, Xdot, theta, thetadot = output(x, P)
    U = design.controller(t, X, Xdot, theta, thetadot)
    xdot = rhs(x, U, P)
    stage = ca.Function("stage", [t, x, P], ca.cse([xdot]))
    e, _, s, _, _, _, fpot, fpot_dot = design.symbolic.surfaces(t, X, Xdot)
    tau = level_torque_expressions(design, t, X, Xdot, theta, thetadot)
    vx, vy = Xdot[0::2], Xdot[1::2]
    drift = ca.fabs(d_theta(x, P) - ((-ca.sin(theta)) * vx + ca.cos(theta) * vy))
    sample = ca.Function("sample", [t, x, P],
                         ca.cse([xdot, U, X, e, s, fpot, fpot_dot, tau, drift]))
    return stage, sample, tracer


def level_torque_expressions(design, t, X, Xdot, theta, thetadot) -> ca.SX:
    """Each measured level's share of the wheel torques, U_k = B⁻¹ Φ_M⁻¹ F_k (F restricted to
    the level), 2n per level: what :func:`petal.verify.level_torques` computes from samples."""
    F = design.symbolic.virtual_input(t, X, Xdot, theta, thetadot)
    inv = design.cbt.inverse_coefficients()
    out = []
    for lv in measured_levels(design):
        cols = range(lv.offset, lv.offset + lv.size)
        for i, p in enumerate(design.robots):
            ax = sum(inv[i, c] * F[2 * c] for c in cols if inv[i, c] != 0)
            ay = sum(inv[i, c] * F[2 * c + 1] for c in cols if inv[i, c] != 0)
            s, c = ca.sin(theta[i]), ca.cos(theta[i])
            k = p.J / (p.offset * p.axle)
            out.append(0.5 * p.wheel_radius * ((p.mass * c - k * s) * ax
                                               + (p.mass * s + k * c) * ay))
            out.append(0.5 * p.wheel_radius * ((p.mass * c + k * s) * ax
                                               + (p.mass * s - k * c) * ay))
    return ca.vertcat(*out)


def kernel_source(design) -> tuple[str, ParameterTracer]:
    """The C text of the kernel of ``design``, and the tracer of its parameter input."""
    from ..codegen import emit_body

    stage, sample, tracer = kernel_functions(design)
    levels = measured_levels(design)
    fields = {
        "NR": str(design.n_robots),
        "NS": str(stage.nnz_in(1)),
        "NL": str(len(levels)),
        "HAS_POTENTIAL": "1" if design.potential is not None else "0",
        "LEVEL_LO": ", ".join(str(2 * lv.offset) for lv in levels),
        "LEVEL_HI": ", ".join(str(2 * (lv.offset + lv.size)) for lv in levels),
        "STAGE_BODY": "\n".join(emit_body(stage, "double", "double", ["t_in", "x", "P"],
                                          ["xdot"])),
        "SAMPLE_BODY": "\n".join(emit_body(
            sample, "double", "double", ["t_in", "x", "P"],
            ["xdot", "U", "X", "e", "s", "fpot", "fpotd", "tau", "drift"])),
    }
    text = TEMPLATE.read_text(encoding="utf-8")
    for key, value in fields.items():
        text = text.replace(f"@{key}@", value)
    return text, tracer


def code_identity(design) -> str:
    """What the kernel's text depends on, as canonical JSON (a cheap in-process cache key)."""
    source = {k: v for k, v in design.source.items() if k not in _NOT_CODE}
    source["simulation.state"] = design.simulation.state
    return json.dumps(source, sort_keys=True, default=str)


def _compile(source_name: str, folder: Path) -> Path:
    from ..build import HOST_FLAGS, WARNINGS

    lib = folder / "libpetal_sweep.so"
    cmd = ["cc", *WARNINGS, *HOST_FLAGS, "-shared", "-o", str(lib), str(folder / source_name),
           "-lm"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True)
    except OSError as exc:
        raise BuildError(f"sweep kernel: cannot run the C compiler cc: {exc.strerror}") from None
    if proc.returncode != 0:
        first = (proc.stderr.strip().splitlines() or ["(no output)"])[0]
        raise BuildError(f"sweep kernel: C build failed: {first}")
    return lib


class Kernel:
    """A loaded sweep kernel of one design: :meth:`run` integrates one run."""

    def __init__(self, design, library: Path, tracer: ParameterTracer):
        self.design, self.tracer = design, tracer
        self.levels = measured_levels(design)
        self.n_out = N_GLOBAL + len(self.levels) * len(LEVEL_FIELDS) + 4 * design.n_robots
        self.lib = ctypes.CDLL(str(library))
        fn = self.lib.petal_sweep_run
        fn.restype = ctypes.c_int
        ptr = ctypes.c_void_p
        fn.argtypes = [ptr, ptr, ctypes.c_double, ctypes.c_long, ctypes.c_long, ptr, ptr]
        self._run = fn

    def run(self, robots, x0: np.ndarray, dt: float, n_steps: int, record_every: int,
            limits: np.ndarray) -> dict:
        """Raw measurements of one run of the simulated ``robots`` (:class:`RobotParams`) from
        state ``x0``: ``global`` (name -> value), ``levels`` (one dict per measured level),
        ``component_last`` (last sample above the band, per Z component), ``s0`` and the
        final state ``x``. ``limits`` has one row of :data:`LIMIT_FIELDS` per level."""
        P = self.tracer.values(robots)
        x = np.array(x0, dtype=np.float64)
        limits = np.ascontiguousarray(limits, dtype=np.float64)
        if limits.shape != (len(self.levels), len(LIMIT_FIELDS)):
            raise ValueError(f"limits: expected shape {(len(self.levels), len(LIMIT_FIELDS))}")
        out = np.zeros(self.n_out)
        self._run(P.ctypes.data, x.ctypes.data, float(dt), int(n_steps), int(record_every),
                  limits.ctypes.data, out.ctypes.data)
        nz = 2 * self.design.n_robots
        glob = dict(zip(GLOBAL_FIELDS, out[:len(GLOBAL_FIELDS)], strict=True))
        per = out[N_GLOBAL:N_GLOBAL + len(self.levels) * len(LEVEL_FIELDS)]
        levels = [dict(zip(LEVEL_FIELDS, row, strict=True))
                  for row in per.reshape(len(self.levels), len(LEVEL_FIELDS))]
        tail = out[N_GLOBAL + len(self.levels) * len(LEVEL_FIELDS):]
        return {"global": glob, "levels": levels, "component_last": tail[:nz],
                "s0": tail[nz:2 * nz], "x": x}


_LOADED: dict[str, Kernel] = {}
MAX_LOADED = 16


def kernel_for(design) -> Kernel:
    """The compiled kernel of ``design``: from this process's memo, the build cache, or a new
    build (a few seconds for the paper's nine robots)."""
    identity = code_identity(design)
    found = _LOADED.get(identity)
    if found is not None:
        return found
    from ..build import HOST_FLAGS, WARNINGS
    from ..cache import cached_build

    text, tracer = kernel_source(design)

    key = hashlib.sha256("\0".join(["petal-sweep-kernel", text, *WARNINGS, *HOST_FLAGS])
                         .encode()).hexdigest()[:32]
    library = cached_build(key, {"petal_sweep.c": text},
                           lambda folder: _compile("petal_sweep.c", folder))
    kernel = Kernel(design, library, tracer)
    if len(_LOADED) >= MAX_LOADED:          # a sweep over gains: keep the latest few
        _LOADED.pop(next(iter(_LOADED)))
    _LOADED[identity] = kernel
    return kernel


def check_supported(design) -> None:
    """Refuse (DesignError) what the kernel does not model, so the caller falls back to
    :func:`petal.verify.verify`."""
    if design.potential is not None and design.potential.mode == "robust":
        raise DesignError("sweep kernel: the robust potential mode is measured by petal verify")
    for key in UNMODELLED:
        section, _, last = key.rpartition(".")
        table = design.source
        for part in section.split("."):
            table = table.get(part, {}) if isinstance(table, dict) else {}
        if isinstance(table, dict) and table.get(last) not in (None, 0, 0.0, False):
            raise DesignError(f"sweep kernel: {key} is simulated by petal verify")


# Design keys other branches add to the simulation (sampled-data control, torque limits,
# sensing noise): the kernel does not model them, runs of such designs go through verify.
UNMODELLED = ("simulation.control_period", "robot.max_torque", "simulation.sensing",
              "simulation.implicit")

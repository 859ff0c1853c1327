"""The measuring library of a run: the design's controller, plant, stepper, measuring loop
and probe compiled together (cached by design key, then by content), for
:mod:`petal.simulation.measured`.

The *probe* of a design at the plant state x and time t is one CasADi graph with its common
subexpressions once: the outputs Y = (X, Ẋ, θ, θ̇), the column the C loop reduces

    probe(t, X, Ẋ, θ, θ̇) = [U, s, e, F_pot, dF_pot/dt (with a potential), τ_1 … τ_L, drift,
                           Z, Ż, τ_drift, ρ]

(``runtime/petal_measure.h`` documents the layout) and the plant's right-hand side at the
controller's U, which is the step's first RK4 stage. A sweep's library also carries the stage
and the probe on lanes (:mod:`petal.codegen.lanes`: four runs at once). From
:data:`STRUCTURED_FROM` robots the library is the structured form's (:mod:`.structured_c`) with
the same column from :mod:`.structured_probe`, where both carry the design.
"""

from __future__ import annotations

import ctypes
import json

import casadi as ca

from ..design import Design
from ..law.level_torques import level_torques_function
from ..model.plant import build_plant, saturate
from ..model.traction import wheel_ratios
from ..native.compiler import cached_library, keyed_library
from ..native.runtime_files import MEASURE_SOURCES, RUNTIME_SOURCES
from . import CodegenOptions, generate
from .build_key import design_key
from .c_printer import CPrinter
from .host import HOST_STRUCTURED_FROM, host_sources
from .lanes import LanePrinter
from .lifted_plant import lifted_for
from .stage import stage_function
from .structured_c import carries
from .structured_probe import carries_probe, check_structured_probe, structured_probe_source

#: The measuring loop's lane loops are ``omp simd`` loops (``runtime/petal_measure.c``): vector
#: loops of independent lanes, no other effect (no OpenMP runtime, no threads).
SIMD_FLAGS = ("-fopenmp-simd", "-DPETAL_OPENMP_SIMD")


def probe_function(design: Design, plant) -> ca.Function:
    """probe(t, x) -> (Y, the column the C loop reduces (module docstring), xdot): the column at
    the outputs Y = (X, Xdot, theta, thetadot) of the plant state x, drift with the offsets d
    of the ``plant``'s robots, and xdot = rhs(x, U), the step's first RK4 stage; common
    subexpressions (sin θ_i and cos θ_i among them) are evaluated once (``casadi.cse``)."""
    n = design.n_robots
    t, x = ca.SX.sym("t"), ca.SX.sym("x", plant.n_states)
    X, Xdot, theta, thetadot = plant.output(x)
    surf = design.symbolic.surfaces(t, X, Xdot)
    U = design.controller(t, X, Xdot, theta, thetadot)
    parts = [U, surf[2], surf[0]]
    parts += [surf[6], surf[7]] if design.potential is not None else []
    # each level's law alone, as verify's level_torques splits it (the drift share unused)
    *laws, drift_torque = level_torques_function(design)(t, X, Xdot, theta, thetadot)
    parts += laws
    sin = [ca.sin(theta[i]) for i in range(n)]
    cos = [ca.cos(theta[i]) for i in range(n)]
    parts.append(ca.vertcat(*[d * thetadot[i] - (-sin[i] * Xdot[2 * i]
                                                 + cos[i] * Xdot[2 * i + 1])
                              for i, d in enumerate(plant.offsets(x))]))
    # the scale of the predicted band (λ‖Z_k‖∞ + ‖Ż_k‖∞) and the drift share's peak torque
    parts += [ca.vertcat(*design.cbt.forward([v[2 * i:2 * i + 2] for i in range(n)]))
              for v in (X, Xdot)]
    parts.append(drift_torque)
    # each wheel's traction ratio at the applied torque (petal.verification.traction)
    applied = saturate(U, design.torque_limits)
    parts += [ratio for i, scales in enumerate(plant.traction_scales(x))
              for ratio in wheel_ratios(scales, applied[2 * i:2 * i + 2], theta[i], thetadot[i],
                                        Xdot[2 * i], Xdot[2 * i + 1], ops=ca)]
    outputs = [ca.vertcat(X, Xdot, theta, thetadot), ca.vertcat(*parts), plant.rhs(x, U)]
    return ca.Function("probe", [t, x], ca.cse(outputs))


def probe_source(design: Design, prefix: str, plant) -> str:
    """C (double) of the probe with the signature of ``petal_probe_fn``."""
    f = probe_function(design, plant)
    lines = ["/* The measuring probe of a sweep run (written by petal). */", "#include <math.h>",
             '#include "petal_measure.h"', ""]
    lines += CPrinter("double").function(
        [f"void {prefix}_probe(petal_real t, const petal_real x[], petal_real Y[],",
         "    petal_real out[], petal_real xdot[]) {"], f, "petal_real", ["t_in", "x"],
        ["Y", "out", "xdot"], before=["  const petal_real t_in[1] = {t};"])
    return "\n".join(lines)


def signals_source(design: Design, prefix: str, plant) -> str:
    """C (double) of the requirements' signals (:func:`petal.requirements.signals.
    signal_function`) with the signature of ``petal_signals_fn``: the loop evaluates it at
    every sample, so a measured run keeps only these reals per sample."""
    from ..requirements.signals import signal_function
    from ..requirements.spec import all_signals

    size = probe_function(design, plant).numel_out(1)
    f = signal_function(design, all_signals(design.requirements), size)
    lines = ["/* The requirements' signals of a measured run (written by petal). */",
             "#include <math.h>", '#include "petal_measure.h"', ""]
    lines += CPrinter("double").function(
        [f"void {prefix}_signals(petal_real t, const petal_real Y[], const petal_real P[],",
         "    petal_real out[]) {"], f, "petal_real", ["t_in", "Y", "P"], ["out"],
        before=["  const petal_real t_in[1] = {t};"])
    return "\n".join(lines)


STRUCTURED_FROM = HOST_STRUCTURED_FROM
"""Robots from which a measuring library is built in the structured form (where
:func:`.structured_c.carries` and :func:`.structured_probe.carries_probe` accept the design):
the host builds' threshold (:data:`.host.HOST_STRUCTURED_FROM`), so a measured run and the
recorded run of the same design step the same form's C; the one-graph probe and stage with
a potential took minutes to compile at 40 robots."""


def measuring_form(design: Design, plant, form: str = "auto") -> str:
    """``"structured"`` or ``"straight"``: ``form`` itself, or for ``"auto"`` the structured
    form from :data:`STRUCTURED_FROM` robots where it carries the design with ``plant``."""
    if form != "auto":
        return form
    return ("structured" if design.n_robots >= STRUCTURED_FROM and carries(design, plant)
            and carries_probe(design, plant) else "straight")


_LOADED: dict[str, ctypes.CDLL] = {}


def measuring_library(design: Design, plant_robots=None, tuned: bool = False, lanes: bool = False,
                      lifted: bool = False, form: str = "auto"
                      ) -> tuple[ctypes.CDLL, str, object]:
    """Build (cached by design key, :mod:`.build_key`, then by content) and load the
    controller, plant, stepper, measuring loop and probe of ``design`` with the plant's
    ``plant_robots`` (``lifted``: the design's lifted plant at the model's constants,
    :mod:`petal.codegen.lifted_plant`, where the model has one): (library, prefix, plant).
    A library built before from the same design, Petal and inputs is loaded without deriving
    the law or generating C (the plant is built all the same: the caller steps it).
    ``tuned`` compiles for this CPU (:func:`petal.native.compiler.native_flags`: the same bits,
    a longer compile, a faster run), as a sweep does; ``lanes`` adds the lane-parallel stage
    and probe (:mod:`petal.codegen.lanes`) when their operations allow it (:func:`has_lanes`
    then finds them); ``form`` (:func:`measuring_form`): the structured controller, plant and
    probe (:mod:`.structured_probe`; host model without the one-graph stage, no lanes) or the
    straight-line ones (a design the structured form does not carry is refused in one line)."""
    robots, state = tuple(plant_robots or design.robots), design.simulation.state
    plant = ((lifted_for(design.robots, state, design.torque_limits, design.robots) if lifted
              else None) or build_plant(robots, state, design.torque_limits))
    form = measuring_form(design, plant, form)
    structured = form == "structured"
    if structured:
        check_structured_probe(design, plant)
    options = CodegenOptions(precision="double", form=form)
    prefix = options.resolved_prefix(design)

    def compiled():
        code = generate(design, options, plant=plant)
        probe = (structured_probe_source if structured else probe_source)(design, code.prefix,
                                                                           plant)
        extra = {**host_sources(design, plant, code.prefix, "double", fused=not structured),
                 f"{code.prefix}_probe.c": probe}
        if design.requirements:
            extra[f"{code.prefix}_signals.c"] = signals_source(design, code.prefix, plant)
        if lanes and not structured:
            functions = {"stage": stage_function(design, plant),
                         "probe": probe_function(design, plant)}
            printer = LanePrinter()
            if all(printer.supported(f) for f in functions.values()):
                extra[f"{code.prefix}_lanes.c"] = printer.source(
                    code.prefix, functions, 2 * design.n_robots, "petal_measure.h")
        return cached_library(code.files, extra, [f"{code.prefix}.c", f"{code.prefix}_model.c",
                                                  *extra], f"lib{code.prefix}.so", "double",
                              (*RUNTIME_SOURCES, *MEASURE_SOURCES), salt=b"petal-measure\0",
                              tuned=tuned, flags=SIMD_FLAGS)

    key = design_key("measuring", design, tuned=tuned, robots=plant.robots, state=state,
                     lanes=lanes, lifted=plant.constants != (), flags=SIMD_FLAGS, form=form)
    path = str(keyed_library(key, compiled))
    if path not in _LOADED:
        _LOADED[path] = ctypes.CDLL(path)
    return _LOADED[path], prefix, plant


_BUILDS: dict[str, tuple] = {}


def library_for(design: Design, robots: tuple, tuned: bool = False, lanes: bool = False
                ) -> tuple:
    """:func:`measuring_library`, remembered in this process per design and plant. The
    ``[verify]`` and ``[sweep]`` sections change no compiled byte (the bands are inputs of the
    loop), so a sweep that varies ``verify.*`` keys generates its code once. A plant other
    than the design's model runs on the design's lifted plant (:mod:`petal.codegen.lifted_plant`,
    compiled once) with its own constants, the same bits as its own compiled plant; only a
    plant whose constants fold to another structure is compiled itself. ``tuned``: the build
    for this CPU (:func:`petal.native.compiler.native_flags`); ``lanes``: with the lane-parallel
    loop."""
    robots = tuple(robots)
    if robots == tuple(design.robots):
        return _remembered(design, "model", robots, tuned, lanes)
    lifted = lifted_for(design.robots, design.simulation.state, design.torque_limits, robots)
    if lifted is None:
        return _remembered(design, [repr(r) for r in robots], robots, tuned, lanes)
    lib, prefix, _ = lifted_library(design, tuned, lanes)
    return lib, prefix, lifted


def lifted_library(design: Design, tuned: bool = False, lanes: bool = False) -> tuple:
    """The measuring library of ``design``'s lifted plant at the model's constants, remembered
    in this process (built before a ``plant.*`` sweep forks its workers)."""
    return _remembered(design, "lifted", tuple(design.robots), tuned, lanes)


def library_source(design: Design) -> dict:
    """The part of ``design``'s source its measuring library depends on: all but the
    ``[verify]`` and ``[sweep]`` sections (the bands are inputs of the loop)."""
    return {k: v for k, v in design.source.items() if k not in ("verify", "sweep")}


def _remembered(design: Design, which, robots: tuple, tuned: bool, lanes: bool) -> tuple:
    key = json.dumps([library_source(design), which, tuned, lanes], sort_keys=True,
                     default=str)
    if key not in _BUILDS:
        _BUILDS[key] = measuring_library(design, robots, tuned=tuned, lanes=lanes,
                                         lifted=which == "lifted")
    return _BUILDS[key]

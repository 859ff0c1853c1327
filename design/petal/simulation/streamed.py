"""A measured run: the compiled closed loop with verify's reductions computed while it
integrates (``runtime/petal_measure.c``), for sweeps (issue 16).

:func:`measure_run` runs the RK4 steps of the C backend (the same arithmetic as
``petal_rk4_step``, stages fused as :mod:`petal.stage`: the same states bit for bit) and, at
every recorded sample t_j (every ``record_every``-th step and t_final), evaluates the design's
*probe* compiled from CasADi,

    probe(t, X, Ẋ, θ, θ̇) = [U, s, e, F_pot, dF_pot/dt (with a potential), τ_1 … τ_L, drift,
                           Z, Ż, τ_drift]

(U the controller's torque, from the same operations as the generated controller, so the
step's first stage uses it and saves one controller call; the probe is evaluated at the plant
state together with the outputs and the first stage's rhs, one graph with its common
subexpressions once, :func:`probe_function`; s, e in Z order, levels owning
their slices; τ_l the wheel torques of level l's law alone (F_l with the drift compensation
taken out) through B⁻¹ Φ_M⁻¹, as :func:`petal.verification.metrics.level_torques` splits
them; drift_i the plant's constraint residual d_i θ̇_i − (−sθ_i ẋ_i + cθ_i ẏ_i); Z, Ż
the team in Z coordinates; τ_drift the torques that cancel the robots' own dynamics), and
keeps no sample but a trace of a few reals per level and sample (:data:`TRACE_FIELDS`),
per-component last exits from the reaching band, per-pair closest approaches and peaks. What
verify derives from them is in :mod:`petal.verification.measured`.

Sampled-data runs (``simulation.control_period`` > 0) are not measured here
(:func:`supported`): their rows come from :func:`petal.verification.verify`.
"""

from __future__ import annotations

import ctypes
import json
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..codegen import CodegenOptions, emit_body, generate
from ..design import Design
from ..host import cached_library, host_sources
from ..lifted_plant import lifted_for
from ..plant import build_plant
from ..runtime_files import MEASURE_SOURCES, RUNTIME_SOURCES
from ..verification.metrics import level_torques_function
from .initial import default_initial
from .result import DIVERGENCE_LIMIT

#: Per level, the trace's columns (petal_measure.h), then ``TRACE_GLOBAL`` once per sample.
TRACE_FIELDS = ("s_max", "s_min", "V", "r_max", "r_norm", "flips", "e_pair_max")
TRACE_GLOBAL = ("torque_change", "saturated")
PETAL_OK, MEASURE_DIVERGED = 0, 4


def supported(design: Design) -> bool:
    """Whether a run of ``design`` can be measured here: continuous evaluation, and no safety
    filter (its barrier and deadlock figures need the whole run; such runs use verify)."""
    return design.simulation.control_period <= 0 and not design.safety.active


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
    outputs = [ca.vertcat(X, Xdot, theta, thetadot), ca.vertcat(*parts), plant.rhs(x, U)]
    return ca.Function("probe", [t, x], ca.cse(outputs))


def probe_source(design: Design, prefix: str, plant) -> str:
    """C (double) of the probe with the signature of ``petal_probe_fn``."""
    f = probe_function(design, plant)
    lines = ["/* The measuring probe of a sweep run (written by petal). */", "#include <math.h>",
             '#include "petal_measure.h"', "",
             f"void {prefix}_probe(petal_real t, const petal_real x[], petal_real Y[],",
             "    petal_real out[], petal_real xdot[]) {",
             "  const petal_real t_in[1] = {t};"]
    lines += emit_body(f, "double", "petal_real", ["t_in", "x"], ["Y", "out", "xdot"])
    return "\n".join(lines + ["}", ""])


class _Probe(ctypes.Structure):
    _fields_ = [("probe", ctypes.c_void_p), ("n_levels", ctypes.c_int),
                ("first", ctypes.c_void_p), ("band", ctypes.c_void_p), ("lam", ctypes.c_void_p),
                ("potential", ctypes.c_int), ("torque_limit", ctypes.c_void_p),
                ("divergence_limit", ctypes.c_double)]


class _Measures(ctypes.Structure):
    _fields_ = [("trace", ctypes.c_void_p), ("trace_rows", ctypes.c_long),
                *((name, ctypes.c_void_p) for name in (
                    "probe_first", "probe_last", "outputs_first", "outputs_last",
                    "outputs_mid")), ("mid_sample", ctypes.c_long),
                *((name, ctypes.c_void_p) for name in (
                    "level_peaks", "peaks", "scale_peaks", "pair_min", "pair_at",
                    "last_above")),
                ("samples", ctypes.c_long)]


@dataclass(eq=False)
class Measures:
    """What a measured run returns (arrays over samples along axis 0).

    ``t`` (S,) sample times; ``trace`` (S, L, 7) the :data:`TRACE_FIELDS` per level;
    ``torque_change``/``saturated`` (S,); ``probe_first``/``probe_last`` the probe's column at
    t_0 and t_final; ``outputs_first``/``outputs_last`` (X, Ẋ, θ, θ̇) there;
    ``rate_max``/``torque_peak`` (L,) max|dF_pot/dt| and max|τ_l|; ``peak_applied``,
    ``peak_commanded``, ``drift`` (max |U| applied and commanded, max constraint drift);
    ``outputs_mid`` (X, Ẋ, θ, θ̇) at sample ``len(t) // 2`` (verify's linearisation point);
    ``z_peak``/``zdot_peak`` (L,) max |Z_k|, max |Ż_k| per level; ``drift_torque_peak`` the
    max |τ_drift| (:func:`~petal.verification.metrics.level_torques`' ``"drift"``);
    ``pair_min`` (n, n) per-pair minimum distances (symmetric, inf on the diagonal),
    ``pair_at`` their first sample; ``last_above`` (2n,) each component's last sample above
    its band (−1: never); ``x_final`` the integrated plant state (without a lifted plant's
    constants); ``dt``, ``state``."""

    t: np.ndarray
    trace: np.ndarray
    torque_change: np.ndarray
    saturated: np.ndarray
    probe_first: np.ndarray
    probe_last: np.ndarray
    outputs_first: np.ndarray
    outputs_last: np.ndarray
    outputs_mid: np.ndarray
    z_peak: np.ndarray
    zdot_peak: np.ndarray
    drift_torque_peak: float
    rate_max: np.ndarray
    torque_peak: np.ndarray
    peak_applied: float
    peak_commanded: float
    drift: float
    pair_min: np.ndarray
    pair_at: np.ndarray
    last_above: np.ndarray
    x_final: np.ndarray
    dt: float
    state: str

    def probe_part(self, which: str, index: int) -> np.ndarray:
        """Part ``index`` (0 s, 1 e, 2 F_pot, 3 dF_pot/dt) of the probe at ``which`` sample
        (``"first"`` or ``"last"``), a 2n vector in Z order."""
        column = self.probe_first if which == "first" else self.probe_last
        m = self.pair_min.shape[0] * 2   # U comes first
        return column[(index + 1) * m:(index + 2) * m]


_LOADED: dict[str, ctypes.CDLL] = {}


def measuring_library(design: Design, plant_robots=None, plant=None, tuned: bool = False
                      ) -> tuple[ctypes.CDLL, str, object]:
    """Build (cached by content) and load the controller, plant, stepper, measuring loop and
    probe of ``design`` with the plant's ``plant_robots`` (or the given ``plant``, e.g. a
    lifted one): (library, prefix, plant). ``tuned`` compiles for this CPU
    (:func:`petal.host.native_flags`: the same bits, a longer compile, a faster run), as a
    sweep does."""
    if plant is None:
        plant = build_plant(tuple(plant_robots), design.simulation.state,
                            design.torque_limits)
    code = generate(design, CodegenOptions(precision="double"), plant=plant)
    extra = {**host_sources(design, plant, code.prefix, "double"),
             f"{code.prefix}_probe.c": probe_source(design, code.prefix, plant)}
    path = cached_library(code, "double", extra, (*RUNTIME_SOURCES, *MEASURE_SOURCES),
                          salt=b"petal-measure\0", tuned=tuned)
    key = str(path)
    if key not in _LOADED:
        _LOADED[key] = ctypes.CDLL(key)
    return _LOADED[key], code.prefix, plant


_BUILDS: dict[str, tuple] = {}


def library_for(design: Design, robots: tuple, tuned: bool = False) -> tuple:
    """:func:`measuring_library`, remembered in this process per design and plant. The
    ``[verify]`` and ``[sweep]`` sections change no compiled byte (the bands are inputs of the
    loop), so a sweep that varies ``verify.*`` keys generates its code once. A plant other
    than the design's model runs on the design's lifted plant (:mod:`petal.lifted_plant`,
    compiled once) with its own constants, the same bits as its own compiled plant; only a
    plant whose constants fold to another structure is compiled itself. ``tuned``: the build
    for this CPU (:func:`petal.host.native_flags`)."""
    robots = tuple(robots)
    if robots == tuple(design.robots):
        return _remembered(design, "model", lambda: None, robots, tuned)
    lifted = lifted_for(design.robots, design.simulation.state, design.torque_limits, robots)
    if lifted is None:
        return _remembered(design, [repr(r) for r in robots], lambda: None, robots, tuned)
    lib, prefix, _ = lifted_library(design, tuned)
    return lib, prefix, lifted


def lifted_library(design: Design, tuned: bool = False) -> tuple:
    """The measuring library of ``design``'s lifted plant at the model's constants, remembered
    in this process (built before a ``plant.*`` sweep forks its workers)."""
    return _remembered(design, "lifted", lambda: lifted_for(
        design.robots, design.simulation.state, design.torque_limits, design.robots),
        tuple(design.robots), tuned)


def _remembered(design: Design, which, plant, robots: tuple, tuned: bool) -> tuple:
    source = {k: v for k, v in design.source.items() if k not in ("verify", "sweep")}
    key = json.dumps([source, which, tuned], sort_keys=True, default=str)
    if key not in _BUILDS:
        _BUILDS[key] = measuring_library(design, robots, plant=plant(), tuned=tuned)
    return _BUILDS[key]


def sample_times(n_steps: int, dt: float, record_every: int) -> np.ndarray:
    """t_j of the samples: every ``record_every``-th step, then t_final (as simulate)."""
    return np.concatenate([np.arange(0, n_steps, record_every) * dt, [n_steps * dt]])


def measure_run(design: Design, plant_robots=None, initial=None,
                t_final: float | None = None, remembered: bool = True,
                tuned: bool = False) -> Measures | None:
    """Measure one run of ``design`` (module docstring) to ``t_final`` (default the
    design's); ``None`` when the run diverged or the controller refused a non-finite value
    (the caller then runs verify, which reports it). ``remembered=False`` generates the code
    again rather than reuse this process's build of the same design (:func:`library_for`),
    as verify does: the library is then the one of the code generated now. ``tuned``: on
    the build for this CPU (a sweep's; the same bits)."""
    from .closed_loop import step_count

    spec = design.simulation
    robots = tuple(plant_robots or design.robots)
    lib, prefix, plant = (library_for(design, robots, tuned) if remembered
                          else measuring_library(design, robots, tuned=tuned))
    initial = initial or spec.initial or default_initial(design)
    x = np.ascontiguousarray(plant.initial_state(initial.positions, initial.headings,
                                                 initial.speeds, initial.turn_rates), float)
    n_steps = step_count(spec.t_final if t_final is None else t_final, spec.dt)   # as simulate
    every = spec.record_every
    n, L = design.n_robots, len(design.topology.levels)
    levels, gains = design.topology.levels, design.level_gains()
    first = np.array([lv.slice().start for lv in levels] + [2 * n], np.intc)
    band = np.array([design.verify.reaching_band * g.reaching_rate * spec.dt for g in gains])
    lam = np.array([g.lam for g in gains])
    limits = None if not design.torque_limits else np.repeat(
        [np.inf if v is None else float(v) for v in design.torque_limits], 2)
    probe_fn = ctypes.cast(getattr(lib, f"{prefix}_probe"), ctypes.c_void_p)
    probe = _Probe(probe_fn.value, L, first.ctypes.data, band.ctypes.data, lam.ctypes.data,
                   int(design.potential is not None),
                   None if limits is None else limits.ctypes.data, DIVERGENCE_LIMIT)
    model = ctypes.c_void_p.in_dll(lib, f"{prefix}_host_model")
    model_addr = ctypes.addressof(model)
    for name, res in (("petal_measure_work_size", ctypes.c_size_t),
                      ("petal_probe_size", ctypes.c_size_t), ("petal_measure", ctypes.c_int)):
        getattr(lib, name).restype = res
    lib.petal_measure_work_size.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
    lib.petal_probe_size.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
    lib.petal_measure.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_double,
                                  ctypes.c_long, ctypes.c_long, ctypes.c_void_p,
                                  ctypes.c_void_p, ctypes.c_void_p]
    work = np.zeros(lib.petal_measure_work_size(model_addr, ctypes.byref(probe)))
    size = lib.petal_probe_size(model_addr, ctypes.byref(probe))
    t = sample_times(n_steps, spec.dt, every)
    width = len(TRACE_FIELDS) * L + len(TRACE_GLOBAL)
    buf = {"trace": np.zeros((width, len(t))), "probe_first": np.zeros(size),   # by column
           "probe_last": np.zeros(size), "outputs_first": np.zeros(6 * n),
           "outputs_last": np.zeros(6 * n), "outputs_mid": np.zeros(6 * n),
           "level_peaks": np.zeros(2 * L), "peaks": np.zeros(3),
           "scale_peaks": np.zeros(2 * L + 1), "pair_min": np.full((n, n), np.inf),
           "pair_at": np.zeros((n, n), np.int_), "last_above": np.zeros(2 * n, np.int_)}
    out = _Measures(buf["trace"].ctypes.data, len(t),
                    *(buf[k].ctypes.data for k in ("probe_first", "probe_last", "outputs_first",
                                                   "outputs_last", "outputs_mid")), len(t) // 2,
                    *(buf[k].ctypes.data for k in ("level_peaks", "peaks", "scale_peaks",
                                                   "pair_min", "pair_at", "last_above")), 0)
    rc = lib.petal_measure(model_addr, ctypes.byref(probe), spec.dt, n_steps, every,
                           x.ctypes.data, work.ctypes.data, ctypes.byref(out))
    if rc != PETAL_OK:
        return None
    iu = np.triu_indices(n, 1)
    pair_min = np.full((n, n), np.inf)
    pair_min[iu] = np.sqrt(buf["pair_min"][iu])
    pair_min.T[iu] = pair_min[iu]
    pair_at = buf["pair_at"].copy()
    pair_at.T[iu] = pair_at[iu]
    trace = buf["trace"]   # (S, L, 7) and (S,) views, each field contiguous over samples
    return Measures(t, trace[:len(TRACE_FIELDS) * L].reshape(L, len(TRACE_FIELDS), len(t))
                    .transpose(2, 0, 1), trace[-2], trace[-1], buf["probe_first"],
                    buf["probe_last"], buf["outputs_first"], buf["outputs_last"],
                    buf["outputs_mid"], buf["scale_peaks"][0:2 * L:2].copy(),
                    buf["scale_peaks"][1:2 * L:2].copy(), float(buf["scale_peaks"][-1]),
                    buf["level_peaks"][0::2].copy(), buf["level_peaks"][1::2].copy(),
                    float(buf["peaks"][0]), float(buf["peaks"][1]), float(buf["peaks"][2]),
                    pair_min, pair_at, buf["last_above"], x[:plant.core_states], spec.dt,
                    spec.state)

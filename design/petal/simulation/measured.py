"""A measured run: the compiled closed loop with verify's reductions computed while it
integrates (``runtime/petal_measure.c``), for sweeps (issue 16).

:func:`measure_run` runs the RK4 steps of the C backend (the same arithmetic as
``petal_rk4_step``, stages fused as :mod:`petal.codegen.stage`: the same states bit for bit) and, at
every recorded sample t_j (every ``record_every``-th step and t_final), evaluates the design's
*probe* compiled from CasADi,

    probe(t, X, Ẋ, θ, θ̇) = [U, s, e, F_pot, dF_pot/dt (with a potential), τ_1 … τ_L, drift,
                           Z, Ż, τ_drift, ρ]

(U the controller's torque, from the same operations as the generated controller, so the
step's first stage uses it and saves one controller call; the probe is evaluated at the
plant state together with the outputs and the first stage's rhs, one graph with its common
subexpressions once, :func:`petal.codegen.measuring.probe_function`; s, e in Z
order, levels owning their slices; τ_l the wheel torques of level l's law alone (F_l with
the drift compensation taken out) through B⁻¹ Φ_M⁻¹, as
:func:`petal.verification.metrics.level_torques` splits them; drift_i the plant's constraint
residual d_i θ̇_i − (−sθ_i ẋ_i + cθ_i ẏ_i); Z, Ż the team in Z coordinates; τ_drift the
torques that cancel the robots' own dynamics; ρ each wheel's traction ratio,
:mod:`petal.verification.traction`), and keeps no sample but a trace of a few
reals per level and sample (:data:`petal.native.abi.TRACE_FIELDS`), per-component last exits from
the reaching band, peaks, and the close pairs: each pair that came within the run's radius R
(:func:`petal.simulation.pairs.design_pair_radius` of its start), its closest approach and first
sample, found per sample by a grid, kept in a table of O(pairs) (a run whose table fills is
measured again with a table four times larger; none is cut short). What verify derives from
them is in :class:`petal.verification.facts.MeasuredFacts`.

:func:`measure_runs` measures several runs of one design at once on the lanes of one loop
(:mod:`petal.codegen.lanes`, ``petal_measure_lanes``): each lane the bits of its run measured alone.

Sampled-data runs (``simulation.control_period`` > 0) are not measured here
(:func:`supported`): their rows come from :func:`petal.verification.verify`.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from ..codegen.measuring import library_for, measuring_library
from ..design import Design
from ..native.abi import LANES, PAIRS_FULL, TRACE_FIELDS, ProbeLayout
from ..native.measuring import MeasuringLoop, PairTableFull, default_pairs, has_lanes
from .initial import default_initial
from .loop import control_loop
from .pairs import PairMinima, design_pair_radius
from .result import DIVERGENCE_LIMIT


def supported(design: Design) -> bool:
    """Whether a run of ``design`` can be measured here: continuous evaluation, no safety
    filter (its barrier and deadlock figures need the whole run; such runs use verify), a
    torque design (the measuring loop's probe splits torques), and Petal's own plant
    (``verify.plant = "mujoco"`` runs on the engine, :mod:`petal.engine`)."""
    return (control_loop(design).measurable and not design.safety.active
            and design.verify.plant == "lagrangian" and not design.actuation.velocity)


@dataclass(eq=False)
class Measures:
    """What a measured run returns (arrays over samples along axis 0).

    ``t`` (S,) sample times; ``trace`` (S, L, 7) the :data:`~petal.native.abi.TRACE_FIELDS` per
    level;
    ``torque_change``/``saturated``/``traction`` (S,) (the largest traction ratio ρ of a wheel
    at each sample); ``probe_first``/``probe_last`` the probe's column at
    t_0 and t_final; ``outputs_first``/``outputs_last`` (X, Ẋ, θ, θ̇) there;
    ``rate_max``/``torque_peak`` (L,) max|dF_pot/dt| and max|τ_l|; ``peak_applied``,
    ``peak_commanded``, ``drift``, ``traction_peak`` (max |U| applied and commanded, max
    constraint drift, max ρ);
    ``outputs_mid`` (X, Ẋ, θ, θ̇) at sample ``len(t) // 2`` (verify's linearisation point);
    ``z_peak``/``zdot_peak`` (L,) max |Z_k|, max |Ż_k| per level; ``drift_torque_peak`` the
    max |τ_drift| (:func:`~petal.verification.metrics.level_torques`' ``"drift"``);
    ``pairs`` the :class:`~petal.simulation.pairs.PairMinima` of the pairs within R (their
    least distances and first samples; the others beyond R); ``last_above`` (2n,) each
    component's last sample above its band (−1: never); ``x_final`` the integrated plant
    state (without a lifted plant's constants); ``dt``, ``state``; ``signals`` (S, F) the
    design's requirement signals at every sample (:func:`petal.requirements.spec.all_signals`
    order; None without requirements)."""

    t: np.ndarray
    trace: np.ndarray
    torque_change: np.ndarray
    saturated: np.ndarray
    traction: np.ndarray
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
    traction_peak: float
    pairs: PairMinima
    last_above: np.ndarray
    x_final: np.ndarray
    dt: float
    state: str
    signals: np.ndarray | None = None   # (S, F) the requirements' signals (signal_names order)
    layout: ProbeLayout | None = None   # where each part of probe_first and probe_last lies

    def probe_part(self, which: str, part: str) -> np.ndarray:
        """Part ``part`` of the probe's column (:class:`petal.native.abi.ProbeLayout`: ``"s"``,
        ``"e"``, ``"F_pot"``…) at the ``which`` sample (``"first"`` or ``"last"``)."""
        column = self.probe_first if which == "first" else self.probe_last
        return column[self.layout.slice(part)]


def signal_count(design: Design) -> int:
    """How many requirement signals the measuring loop of ``design`` evaluates per sample."""
    from ..requirements.spec import all_signals

    return len(all_signals(design.requirements))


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
    robots = tuple(plant_robots or design.robots)
    lib, prefix, plant = (library_for(design, robots, tuned) if remembered
                          else measuring_library(design, robots, tuned=tuned))
    return _measure_one(_Loop(design, lib, prefix, t_final), plant, initial)


#: The fewest runs worth the lanes (the rest pad the vector): fewer are measured one by one.
MIN_LANE_RUNS = 3


def measure_runs(design: Design, runs, t_final: float | None = None, tuned: bool = False,
                 lanes: bool = False) -> Iterator[tuple[int, Measures | None]]:
    """:func:`measure_run` of each ``(plant_robots, initial)`` of ``runs`` (None: the model,
    the design's initial state): ``(position in runs, what measure_run returns)`` as each is
    measured (a run's trace is large: use it and let it go). With ``lanes``, runs on one
    library (the model's, or the lifted plant's for every plant it can carry) are measured
    :data:`petal.native.abi.LANES` at once (``petal_measure_lanes``: each lane's results the bits
    of its run measured alone), a remainder of fewer than :data:`MIN_LANE_RUNS` one by one;
    without, every run one by one (no lane code compiled)."""
    groups: dict[int, tuple[object, str, list]] = {}
    for index, (plant_robots, initial) in enumerate(runs):
        robots = tuple(plant_robots or design.robots)
        lib, prefix, plant = library_for(design, robots, tuned, lanes)
        # one loaded library per build (measuring_library), so its identity is the build's
        groups.setdefault(id(lib), (lib, prefix, []))[2].append((index, plant, initial))
    for lib, prefix, members in groups.values():
        loop = _Loop(design, lib, prefix, t_final)
        for start in range(0, len(members), LANES):
            chunk = members[start:start + LANES]
            if len(chunk) < MIN_LANE_RUNS or not has_lanes(lib, prefix):
                for index, plant, initial in chunk:
                    yield index, _measure_one(loop, plant, initial)
                continue
            for (index, _, _), m in zip(chunk, _measure_lanes(loop, chunk), strict=True):
                yield index, m


#: How much larger a run's pair table is when measured again after it filled.
PAIRS_GROWTH = 4


def _measure_one(loop: _Loop, plant, initial, pairs: int | None = None) -> Measures | None:
    """One run on the scalar loop (``petal_measure``), its pair table of ``pairs`` (None:
    :func:`~petal.native.measuring.default_pairs`) grown while it fills."""
    x0, radius = loop.start(plant, initial)
    pairs = pairs or default_pairs(loop.n)
    while True:
        x = x0.copy()
        try:
            buf = loop.c.measure(x, radius, pairs)
        except PairTableFull:
            pairs *= PAIRS_GROWTH   # at most n (n - 1) / 2 pairs: it ends
            continue
        return None if buf is None else loop.measures(buf, x, plant)


def _measure_lanes(loop: _Loop, chunk) -> list[Measures | None]:
    """The runs of ``chunk`` ((index, plant, initial), at most LANES) on the lanes loop; a
    short chunk is padded with copies of its last run, whose results are dropped; a lane whose
    pair table filled is measured again alone (the same bits) with a larger one."""
    padded = list(chunk) + [chunk[-1]] * (LANES - len(chunk))
    starts = [loop.start(plant, initial) for _, plant, initial in padded]
    x = np.ascontiguousarray([x0 for x0, _ in starts])
    pairs = default_pairs(loop.n)
    results = loop.c.measure_lanes(x, [radius for _, radius in starts], pairs)
    # each lane's results: the Measures views take their own buffers; the state is copied out
    return [_measure_one(loop, plant, initial, pairs * PAIRS_GROWTH) if code == PAIRS_FULL
            else None if buf is None else loop.measures(buf, x[lane].copy(), plant)
            for lane, ((_, plant, initial), (buf, code)) in enumerate(
                zip(chunk, results[:len(chunk)], strict=True))]


def loop_parameters(design: Design, t_final: float | None = None) -> dict:
    """What the measuring loop of ``design`` reads besides its compiled code: the step, the
    step count to ``t_final`` (default the design's), the sampling, the state layout, each
    level's first component, reaching band and λ, the torque limits (2n, or None) and whether
    there is a potential."""
    from .continuous import step_count

    spec, n = design.simulation, design.n_robots
    gains = design.level_gains()
    return {"dt": spec.dt, "state": spec.state, "record_every": spec.record_every,
            "n_steps": step_count(spec.t_final if t_final is None else t_final, spec.dt),
            "first": [lv.slice().start for lv in design.topology.levels] + [2 * n],
            "band": [design.verify.reaching_band * g.reaching_rate * spec.dt for g in gains],
            "lam": [g.lam for g in gains],
            "limits": None if not design.torque_limits else np.repeat(
                [np.inf if v is None else float(v) for v in design.torque_limits], 2).tolist(),
            "potential": design.potential is not None}


class _Loop:
    """What the measuring loop of ``design`` on one library needs: the loop's C binding with
    the probe's parameters (:func:`loop_parameters`), the sample times and the conversion of
    a run's buffers (shared by :func:`measure_run` and the lanes)."""

    def __init__(self, design: Design, lib, prefix: str, t_final: float | None):
        loop = loop_parameters(design, t_final)
        self.design, self.prefix = design, prefix
        self.dt, self.every, self.state = loop["dt"], loop["record_every"], loop["state"]
        self.n_steps = loop["n_steps"]
        self.n, self.L = design.n_robots, len(loop["lam"])
        self.n_signals = signal_count(design)
        self.c = MeasuringLoop(lib, prefix, self.n, first=loop["first"], band=loop["band"],
                               lam=loop["lam"], limits=loop["limits"],
                               potential=loop["potential"], n_signals=self.n_signals,
                               dt=self.dt, n_steps=self.n_steps, every=self.every,
                               divergence_limit=DIVERGENCE_LIMIT)
        self.t = sample_times(self.n_steps, self.dt, self.every)

    def start(self, plant, initial) -> tuple[np.ndarray, float]:
        """The run's plant state at t = 0 (``initial`` None: the design's initial state) and
        its radius R of close pairs (:func:`~petal.simulation.pairs.design_pair_radius` of
        the positions at t = 0)."""
        initial = initial or self.design.simulation.initial or default_initial(self.design)
        x = np.ascontiguousarray(plant.initial_state(
            initial.positions, initial.headings, initial.speeds, initial.turn_rates), float)
        # R from the plant's output at t = 0, as the recorded road takes it from its first
        # sample (a wheel-axis state's p = q + d·heading need not give back the same bits)
        start = np.asarray(plant.output(x)[0], float).ravel()
        return x, design_pair_radius(self.design, start)

    def measures(self, buf: dict, x: np.ndarray, plant) -> Measures:
        """The :class:`Measures` of a run that ended well, from its buffers and final state."""
        n, L, t = self.n, self.L, self.t
        pairs = PairMinima.from_squares(n, buf["structure"].pair_radius,
                                        *MeasuringLoop.pair_rows(buf))
        trace = buf["trace"]   # (S, L, 7) and (S,) views, each field contiguous over samples
        return Measures(t, trace[:len(TRACE_FIELDS) * L].reshape(L, len(TRACE_FIELDS), len(t))
                        .transpose(2, 0, 1), trace[-3], trace[-2], trace[-1], buf["probe_first"],
                        buf["probe_last"], buf["outputs_first"], buf["outputs_last"],
                        buf["outputs_mid"], buf["scale_peaks"][0:2 * L:2].copy(),
                        buf["scale_peaks"][1:2 * L:2].copy(), float(buf["scale_peaks"][-1]),
                        buf["level_peaks"][0::2].copy(), buf["level_peaks"][1::2].copy(),
                        float(buf["peaks"][0]), float(buf["peaks"][1]),
                        float(buf["peaks"][2]), float(buf["peaks"][3]), pairs,
                        buf["last_above"], x[:plant.core_states], self.dt, self.state,
                        buf["signals"].T if self.n_signals else None,
                        ProbeLayout(n, L, self.design.potential is not None))

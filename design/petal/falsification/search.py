"""``petal falsify``: search the declared uncertainty for a run that violates a requirement
(docs/verdicts.md, "Falsification").

The search minimises the guide ρ̃ (:mod:`.guide`: the robustness ρ with pair distances
refined between samples to their closest approach) over the unit cube of :mod:`.space`, and
stops at the first run with ρ < 0. Every method starts with a **random start**, a sixth of the
budget (at least 8 points) uniform in the cube, as one batch. Then, by ``method``:

* ``"portfolio"`` (the default): the random start's second half has the parameters (the
  ``[sweep]`` keys and plant errors) at corners of their box; then, in turn, a generation of 8
  runs each (two batches of four lanes): a *local* CMA-ES (Hansen's covariance matrix
  adaptation, the ``cma`` package), restarted at every new least robust run with a first
  step that would reach the threshold at the local slope; a *wide* CMA-ES, first step 0.3;
  and, where there are parameters, 8 new starts at the least robust run's parameters;
* ``"cma"``: the local CMA-ES alone, first step 0.05;
* ``"de"``: SciPy's differential evolution, its population the best of the random start;
* ``"random"``: uniform random search of the same budget (the benchmark's baseline).

Why this portfolio. Each member answers one way a failure hides (docs/verdicts.md):

* a failure at the end of a slope (the time between two levels' reaching; the distance of a
  pass) is found by narrowing on it: CMA-ES adapts its step, takes a given mean, asks for a
  whole generation at once (the lanes and the workers want batches; dual annealing's local
  searches are sequential), works in the bounded cube and needs no gradient, which a min/max
  robustness does not have; it is the optimiser of the falsification tools (S-TaLiRo,
  Breach). A near miss of millimetres in a box of metres needs steps of 1e-4 of the cube:
  the local search is restarted from each new best run with the step ρ̃/L, L the steepest
  slope |Δρ̃|/‖Δu‖ to its nearest evaluated runs (a first-order step to ρ̃ = 0, as a Newton
  step would take), and from the best run with a fresh estimate after 4 generations
  without a new one (a CMA-ES's mean moves by recombination, not to a lone lucky sample);
* a failure without a slope (a divergence that only some starts reach, behind a flat
  robustness) is found only by sampling: broadly (the wide search), and where the design is
  worst, at the extremes of its declared ranges (Breach's corner samples: the longest
  control period, the largest mass error) and at the parameters of the least robust run,
  with new starts.

``scripts/falsify_benchmark.py`` compares the methods with uniform random search on designs
it generates from seeds.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import DesignError
from ..requirements.spec import select
from ..sweeps.sampling import RunInputs
from .evaluate import objective, robustness_of_runs
from .space import SearchSpace, search_space

MIN_START = 8
METHODS = ("portfolio", "hybrid", "cma", "de", "random")
START_SHARE = 6      # the random start is 1/START_SHARE of the budget (at least MIN_START)
MAX_POPULATION = 24  # differential evolution's population: at most this, and 2 D
SIGMA0 = 0.05        # CMA-ES: the first step, in cube units (the box's width is 1)
POPULATION = 8       # CMA-ES: runs per generation (two batches of lanes)


@dataclass
class Evaluation:
    """One simulated run: its cube point, inputs, each requirement's ρ, the objective (the
    least ρ: a counterexample when negative) and the guide the search minimises
    (:mod:`.guide`)."""

    u: np.ndarray
    inputs: RunInputs
    values: dict
    value: float
    guide: float


@dataclass
class FalsifyResult:
    """The search's outcome: ``best`` the least robust run, ``simulations`` run,
    ``first_counterexample`` the number of simulations up to and including the first run with
    ρ < 0 (None: none found), ``wall_time`` [s]."""

    design: object
    requirements: tuple[str, ...]
    best: Evaluation
    simulations: int
    first_counterexample: int | None
    wall_time: float
    method: str
    history: list[float] = field(default_factory=list)

    @property
    def falsified(self) -> bool:
        return self.first_counterexample is not None


class _Evaluator:
    """Evaluates batches of cube points (in this process, on a process pool or on Dask),
    keeps every evaluation and stops the search at the first counterexample or the budget."""

    def __init__(self, design, names, space: SearchSpace, budget: int, pool, progress: bool):
        self.design, self.names, self.space, self.budget = design, names, space, budget
        self.pool, self.progress = pool, progress
        self.evaluations: list[Evaluation] = []
        self.seen: dict[bytes, float] = {}
        self.first: int | None = None
        self.started = time.perf_counter()

    @property
    def left(self) -> int:
        return self.budget - len(self.evaluations)

    def batch(self, points: np.ndarray) -> np.ndarray:
        """The guide at ``points`` (rows); a point evaluated before is not simulated
        again, and points past the budget are not evaluated (the result is shorter)."""
        points = np.atleast_2d(points)
        new = [k for k, u in enumerate(points) if u.tobytes() not in self.seen]
        new = new[:max(self.left, 0)]
        base = len(self.evaluations)
        runs = [self.space.decode(points[k], base + j) for j, k in enumerate(new)]
        values = (self.pool.evaluate(runs) if self.pool else robustness_of_runs(
            self.design, self.names, runs)) if runs else []
        for k, r, v in zip(new, runs, values, strict=True):
            e = Evaluation(np.array(points[k]), r, v.values, objective(v.values), v.guide)
            self.evaluations.append(e)
            self.seen[points[k].tobytes()] = e.guide
            if self.first is None and e.value < 0:
                self.first = len(self.evaluations)
        out = []
        for u in points:
            if u.tobytes() not in self.seen:
                break
            out.append(self.seen[u.tobytes()])
        if self.progress:
            best = min(e.value for e in self.evaluations)
            print(f"falsify {self.design.name}: {len(self.evaluations)} of {self.budget} "
                  f"simulations, least robustness {best:.6g}"
                  + (f", counterexample at simulation {self.first}" if self.first else "")
                  + f" ({time.perf_counter() - self.started:.1f} s)", file=sys.stderr)
        return np.array(out)

    @property
    def done(self) -> bool:
        return self.first is not None or self.left <= 0


class _Stop(Exception):
    pass


def falsify(design, *, requirement: str | None = None, budget: int = 300, seed: int = 0,
            workers: int = 1, dask: str | None = None, method: str = "portfolio",
            progress: bool = False) -> FalsifyResult:
    """Search ``design``'s declared uncertainty for a run violating ``requirement`` (default:
    any of its requirements) within ``budget`` simulations; ``seed`` seeds the random start and
    the optimiser. ``method``: ``"portfolio"``, ``"cma"``, ``"de"``, ``"hybrid"`` (differential
    evolution, then the local CMA-ES) or ``"random"`` (module docstring)."""
    if not design.requirements:
        raise DesignError(f"{design.name}: no [requirements] to falsify")
    if isinstance(budget, bool) or not isinstance(budget, int) or budget < 1:
        raise DesignError(f"--budget: expected an integer ≥ 1, got {budget!r}")
    if method not in METHODS:
        raise DesignError(f"falsify: method {method!r} is not one of {', '.join(METHODS)}")
    chosen = select(design.requirements, requirement)
    monitored = [r for r in chosen if r.horizon is None
                 or r.horizon <= design.simulation.t_final * (1 + 1e-12)]
    if not monitored:
        raise DesignError(f"requirements.{chosen[0].name}: its horizon {chosen[0].horizon:g} s "
                          f"is longer than the run ({design.simulation.t_final:g} s)")
    names = tuple(r.name for r in chosen)
    space = search_space(design)
    rng = np.random.default_rng(seed)
    from .workers import make_pool

    with make_pool(design, names, workers, dask) as pool:
        ev = _Evaluator(design, names, space, budget, pool, progress)
        if method == "random":
            while not ev.done:
                ev.batch(rng.random((min(ev.left, max(8, 4 * (workers or 1))),
                                     space.dimension)))
        elif method == "cma":
            _cma_es(ev, space, rng, budget)
        elif method == "de":
            _differential_evolution(ev, space, rng, budget)
        elif method == "portfolio":
            _portfolio(ev, space, rng, budget)
        else:
            _hybrid(ev, space, rng, budget)
    best = min(ev.evaluations, key=lambda e: e.value)
    return FalsifyResult(design, names, best, len(ev.evaluations), ev.first,
                         time.perf_counter() - ev.started, method,
                         [e.value for e in ev.evaluations])


def _cma(mean: np.ndarray, step: float, rng, population: int):
    """A CMA-ES in the unit cube from ``mean`` with first step ``step``, stopping only when
    its steps fall below 1e-12 (the budget ends a search, not a stagnation rule)."""
    import cma

    return cma.CMAEvolutionStrategy(mean, step, {
        "bounds": [0.0, 1.0], "seed": int(rng.integers(1, 2**31 - 1)), "verbose": -9,
        "popsize": population, "tolx": 1e-12, "tolfun": 0.0, "tolfunhist": 0.0,
        "tolflatfitness": 10**9, "tolstagnation": 10**9})


def _cma_es(ev: _Evaluator, space: SearchSpace, rng, budget: int, sigma: float | None = None,
            start: bool = True) -> None:

    if start:
        ev.batch(rng.random((min(budget, max(MIN_START, budget // START_SHARE)),
                             space.dimension)))
    step = SIGMA0 if sigma is None else sigma
    while not ev.done:
        best = min(ev.evaluations, key=lambda e: e.guide).u
        es = _cma(best, step, rng, max(4, min(POPULATION, ev.left)))
        while not ev.done and not es.stop():
            points = np.array(es.ask())
            out = ev.batch(points)
            if len(out) < len(points):
                return
            es.tell(list(points), [float(np.clip(v, -1e300, 1e300)) for v in out])
        # it stopped (its steps fell below tolx): search wider from the least robust run
        step = min(2 * step, MAX_SIGMA)


def _portfolio(ev: _Evaluator, space: SearchSpace, rng, budget: int) -> None:
    """The random start (:func:`_start`), then in turn, a generation of
    :data:`POPULATION` runs each: a local CMA-ES (its first step the step to the threshold,
    :func:`_step_to_threshold`, at most :data:`LOCAL_SIGMA`), a wide one
    (:data:`WIDE_SIGMA`: a failure without a slope to follow needs the box sampled broadly),
    and, where the space has parameters, new starts at the worst parameters
    (:func:`_new_starts`), which also take the local search's turn where its step is beyond
    the cube. Each CMA-ES starts from the least robust run found by any of them."""
    _start(ev, space, rng, budget)
    searches = [None, None]
    started_at = math.inf    # the guide where the local CMA-ES was last started
    generations = 0          # the local CMA-ES's generations since
    with_parameters = space.parameters.stop > space.parameters.start
    while not ev.done:
        for k, step in SCHEDULE:
            if ev.done:
                return
            es = searches[k]
            best = min(ev.evaluations, key=lambda e: e.guide)
            reach = _step_to_threshold(ev, best) if k == 0 else 0.0
            if with_parameters and reach > math.sqrt(space.dimension):
                # the threshold is beyond the cube at the local slope (a flat robustness):
                # narrowing cannot reach it, sampling starts at the worst parameters can
                _new_starts(ev, space, rng, POPULATION)
                continue
            # a CMA-ES restarts from the least robust run when it stops, and the local one
            # also at every new least robust run (its own or another search's), with a step
            # to match: it narrows on the best near miss known (a CMA-ES's mean moves by
            # recombination, away from a lone lucky sample)
            stalled = k == 0 and (best.guide < started_at or generations >= STALL)
            if es is None or es.stop() or stalled:
                if k == 0:
                    step = float(np.clip(reach, MIN_SIGMA, step))
                    started_at = best.guide
                    generations = 0
                es = searches[k] = _cma(best.u, step, rng, POPULATION)
            points = np.array(es.ask())
            out = ev.batch(points)
            if len(out) < len(points):
                return
            es.tell(list(points), [float(np.clip(v, -1e300, 1e300)) for v in out])
            generations += k == 0
        if with_parameters and not ev.done:
            _new_starts(ev, space, rng, POPULATION)


def _step_to_threshold(ev: _Evaluator, best: Evaluation) -> float:
    """The local CMA-ES's first step from ``best``: :data:`STEP_REACH` × ρ̃/L, L the steepest
    slope |Δρ̃|/‖Δu‖ to its :data:`NEIGHBOURS` nearest evaluated runs (the slope along a
    random direction understates the gradient by about √D; the steepest of a few less so): a
    first-order estimate of how far the threshold ρ̃ = 0 is (+∞ where it cannot be
    estimated). A near miss of millimetres in a box of metres needs steps of 1e-4 of the
    cube, which a search that starts at ``widest`` reaches only after dozens of
    generations."""
    # a guide below 0 and a robustness above it (a closest approach under the threshold
    # between samples, none on a sample): the samples' phase is what is left to move
    gap = best.guide if best.guide > 0 else best.value
    if not (0 < gap < math.inf) or len(ev.evaluations) < 2:
        return math.inf
    others = [e for e in ev.evaluations if e is not best and math.isfinite(e.guide)]
    gaps = np.array([float(np.linalg.norm(e.u - best.u)) for e in others])
    nearest = np.argsort(gaps)[:NEIGHBOURS]
    slopes = [abs(others[i].guide - best.guide) / gaps[i] for i in nearest if gaps[i] > 0]
    if not slopes or max(slopes) <= 0:
        return math.inf
    return STEP_REACH * gap / max(slopes)


NEIGHBOURS = 8
STEP_REACH = 1.0
STALL = 4
MIN_SIGMA = 1e-6


def _start(ev: _Evaluator, space: SearchSpace, rng, budget: int) -> None:
    """The random start: 1/:data:`START_SHARE` of the budget (at least :data:`MIN_START`)
    uniform in the cube, one batch; where the space has parameters, the second half of it
    with the parameters at corners of their box (every corner once before any twice, in
    random order): the extremes of declared ranges are where a design is usually worst (the
    longest control period, the largest mass error), and a failure only they reach is found
    there at once (Breach's corner samples)."""
    size = min(budget, max(MIN_START, budget // START_SHARE))
    points = rng.random((size, space.dimension))
    p = space.parameters
    if p.stop > p.start:
        points[size // 2:, p] = corners(rng, size - size // 2, p.stop - p.start)
    ev.batch(points)


def corners(rng, count: int, width: int) -> np.ndarray:
    """``count`` corners of [0, 1]^width: all 2^width in a random order, repeated, when they
    are at most :data:`MAX_LISTED_CORNERS`; else each coordinate 0 or 1 at random."""
    if 2**width > MAX_LISTED_CORNERS:
        return rng.integers(0, 2, (count, width)).astype(float)
    every = ((np.arange(2**width)[:, None] >> np.arange(width)) & 1).astype(float)
    order = np.concatenate([rng.permutation(len(every))
                            for _ in range(-(-count // len(every)))])[:count]
    return every[order]


def _new_starts(ev: _Evaluator, space: SearchSpace, rng, count: int) -> None:
    """``count`` runs at the parameters of the least robust run so far, each with an initial
    state (and sensing seed) drawn uniformly: a failure that only some starts reach at the
    worst parameters (a divergence at the longest control period) is a matter of sampling
    the starts there, which a search narrowing on one start stops doing."""
    points = rng.random((min(count, ev.left), space.dimension))
    p = space.parameters
    points[:, p] = min(ev.evaluations, key=lambda e: e.guide).u[p]
    ev.batch(points)


MAX_LISTED_CORNERS = 1024
LOCAL_SIGMA = 0.02
WIDE_SIGMA = 0.3
#: one round of the portfolio: (search, first step), in turn
SCHEDULE = ((0, LOCAL_SIGMA), (1, WIDE_SIGMA))


MAX_SIGMA = 0.5


def _hybrid(ev: _Evaluator, space: SearchSpace, rng, budget: int) -> None:
    """Random start and differential evolution (global) for :data:`GLOBAL_SHARE` of the
    budget, then CMA-ES (local, adaptive steps) from the least robust run so far."""
    _differential_evolution(ev, space, rng, int(budget * GLOBAL_SHARE))
    if not ev.done:
        ev.budget = budget
        _cma_es(ev, space, rng, budget, sigma=REFINE_SIGMA, start=False)


GLOBAL_SHARE = 0.6
REFINE_SIGMA = 0.02


def _differential_evolution(ev: _Evaluator, space: SearchSpace, rng, budget: int) -> None:
    from scipy.optimize import differential_evolution

    full, ev.budget = ev.budget, min(ev.budget, budget)
    try:
        _de(ev, space, rng, budget, differential_evolution)
    finally:
        ev.budget = full


def _de(ev: _Evaluator, space: SearchSpace, rng, budget: int, differential_evolution) -> None:
    start = min(budget, max(MIN_START, budget // START_SHARE))
    first = rng.random((start, space.dimension))
    values = ev.batch(first)
    if ev.done:
        return
    size = max(5, min(start, 2 * space.dimension, MAX_POPULATION))
    population = first[np.argsort(values, kind="stable")[:size]]

    def batch(points: np.ndarray) -> np.ndarray:   # (D, S) from SciPy's vectorized call
        if ev.done:
            raise _Stop
        out = ev.batch(points.T)
        if len(out) < points.shape[1]:   # the budget ended inside the generation
            out = np.concatenate([out, np.full(points.shape[1] - len(out), math.inf)])
        if ev.done:
            raise _Stop
        return np.where(np.isfinite(out), out, np.where(out < 0, -1e300, 1e300))

    generations = max(1, (budget - start) // size)
    try:
        differential_evolution(batch, [(0.0, 1.0)] * space.dimension, init=population,
                               maxiter=generations, tol=0.0, atol=0.0, polish=False,
                               updating="deferred", vectorized=True,
                               seed=int(rng.integers(0, 2**32 - 1)), mutation=(0.5, 1.0),
                               recombination=0.7)
    except _Stop:
        return

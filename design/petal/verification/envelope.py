"""The deployment envelope of a design (``petal envelope``): for the design's law, the largest
control period, the smallest torque limit and the largest position noise at which
:func:`petal.verification.verify` still passes, each found by bisection on the simulated loop.

* control period T: over whole multiples k·dt (dt must divide T), from the design's period (or
  dt when it has none), doubled until verify fails, then bisected on k until the failing and
  passing k are adjacent or within ``rtol`` of each other;
* torque limit (``robot.max_torque``, every robot, at the design's period): from the peak
  commanded torque of the nominal run (a limit that never binds), halved until verify fails,
  then bisected geometrically until hi/lo ≤ 1 + ``rtol``; the smallest passing limit is
  reported;
* position noise (``simulation.sensing.position_noise``; needs a control period): from 1 mm,
  doubled (or halved) to bracket, bisected geometrically like the torque;
* friction (``robot.friction``, the whole team's μ; only when asked, ``--friction``): the
  smallest μ at which verify passes *on the engine* (``verify.plant = "mujoco"``,
  :mod:`petal.engine`; the baseline runs there too): from the design's μ, halved while verify
  passes or doubled while it fails (up to :data:`petal.design.schema.MAX_FRICTION`), then bisected
  geometrically like the torque.

* the network (``--network``: :data:`NETWORK_QUANTITIES`, one at a time, the others ideal;
  the baseline is the onboard team over the ideal network, :mod:`petal.simulation.onboard`):
  the largest ``network.loss`` (from 0.05, doubled to bracket up to 1, which is tried too,
  bisected geometrically), the largest ``network.delay`` (from one control period, doubled up
  to t_final or halved down to T/1000, bisected geometrically) and the smallest
  ``network.rate`` (from half the control rate, halved down to one message per t_final,
  bisected geometrically); the design's ``max_age`` and ``seed`` are kept.

Each trial is one full verify run (the design's t_final unless overridden) and prints one
progress line. Tolerance: the reported value passes; the next value tried beyond it failed, and
it is within ``rtol`` (relative) of the reported one, or one dt for the period. Every reported
value is then re-derived from the trials and replayed through verify once more
(:func:`replay_limits`); a contradiction fails the envelope.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from .._io import atomic_write_text, dumps_json
from ..design import Design
from ..design.schema import MAX_FRICTION
from ..errors import DesignError
from ..simulation.backend import resolve_backend
from .bisection import bracket, check_rtol, geometric, largest_passing, smallest_passing

QUANTITIES = ("control_period", "torque", "noise")
NETWORK_QUANTITIES = ("loss", "delay", "rate")
"""What ``petal envelope --network`` searches (the module doc)."""
LOSS_START = 0.05
FRICTION = "friction"   # searched only when asked: every trial runs on the engine
FRICTION_RANGE = (1e-3, MAX_FRICTION)
NOISE_START = 1e-3          # m
NOISE_RANGE = (1e-6, 10.0)  # m


@dataclass(frozen=True)
class Trial:
    quantity: str
    value: float
    passed: bool
    failed: tuple[str, ...]
    wall_time: float


@dataclass
class Envelope:
    """The envelope of one design; ``None`` where no tried value passed (or, for the noise,
    where the design has no control period)."""

    design: str
    law: str
    control_period: float
    baseline_passed: bool
    max_control_period: float | None = None
    min_torque_limit: float | None = None
    max_position_noise: float | None = None
    min_friction: float | None = None
    max_loss: float | None = None      # network.loss (--network)
    max_delay: float | None = None     # s, network.delay
    min_rate: float | None = None      # Hz, network.rate
    peak_commanded_torque: float | None = None
    rtol: float = 0.05
    searched: tuple[str, ...] = QUANTITIES
    notes: list[str] = field(default_factory=list)
    trials: list[Trial] = field(default_factory=list)
    contradictions: list[str] = field(default_factory=list)
    """What the replay of the reported limits (:func:`replay_limits`) found against them:
    empty when every reported value passes again and is the best its trials passed."""

    @property
    def passed(self) -> bool:
        """``petal envelope`` exits 0: the baseline passed; for the friction search alone, some
        μ passed."""
        if self.contradictions:
            return False
        if self.searched == (FRICTION,):
            return self.min_friction is not None
        return self.baseline_passed

    def to_dict(self) -> dict:
        out = asdict(self)
        out["tolerance"] = {"relative": self.rtol, "control_period": "one dt or rtol",
                            "network": "loss, delay and rate: rtol (relative)"}
        return out

    def write_json(self, path: str | Path) -> None:
        atomic_write_text(path, dumps_json(self.to_dict()))

    def __str__(self) -> str:
        def fmt(v, unit, quantity):
            if quantity not in self.searched:
                return "not searched"
            if v is None and not self.baseline_passed and quantity != FRICTION:
                return "not searched (the baseline failed)"
            return "none passed" if v is None else f"{v:.4g} {unit}".rstrip()

        return "\n".join([
            f"petal envelope {self.design} ({self.law}, design period "
            f"{self.control_period:g} s): baseline "
            f"{'passed' if self.baseline_passed else 'FAILED'}",
            f"  max control period   {fmt(self.max_control_period, 's', 'control_period')}",
            f"  min torque limit     {fmt(self.min_torque_limit, 'N m', 'torque')}"
            + (f" (peak commanded {self.peak_commanded_torque:.4g} N m)"
               if self.peak_commanded_torque is not None else ""),
            f"  max position noise   {fmt(self.max_position_noise, 'm', 'noise')}",
            *([f"  min friction μ       {fmt(self.min_friction, '', FRICTION)} (on the "
               "MuJoCo plant)"] if FRICTION in self.searched else []),
            *([f"  max message loss     {fmt(self.max_loss, '', 'loss')}",
               f"  max message delay    {fmt(self.max_delay, 's', 'delay')}",
               f"  min message rate     {fmt(self.min_rate, 'Hz', 'rate')} (the others ideal)"]
              if set(NETWORK_QUANTITIES) & set(self.searched) else []),
            f"  {len(self.trials)} verify runs, bisection tolerance {self.rtol:g} (relative)",
            *(f"  note: {n}" for n in self.notes),
            *(f"  CONTRADICTION: {c}" for c in self.contradictions)])


class _Search:
    """Runs trials (verify on a modified design) and reports a line per trial."""

    def __init__(self, design: Design, backend: str, t_final: float | None, progress: bool,
                 result: Envelope):
        self.design, self.backend, self.t_final = design, backend, t_final
        self.progress, self.result = progress, result

    def trial(self, quantity: str, value: float, variant: Design):
        from .verifier import verify

        started = time.perf_counter()
        report = verify(variant, backend=self.backend, t_final=self.t_final)
        wall = time.perf_counter() - started
        failed = tuple(c.name for c in report.failed())
        self.result.trials.append(Trial(quantity, value, report.passed, failed, wall))
        if self.progress:
            why = "" if report.passed else f" ({', '.join(failed[:3])}" + (
                ", …)" if len(failed) > 3 else ")")
            print(f"envelope {self.design.name}: {quantity} = {value:.4g}: "
                  f"{'pass' if report.passed else 'FAIL'}{why} [{wall:.1f} s]",
                  file=sys.stderr, flush=True)
        return report


LIMITS = {"control_period": ("max_control_period", max),
          "max_torque": ("min_torque_limit", min),
          "position_noise": ("max_position_noise", max), "friction": ("min_friction", min),
          "loss": ("max_loss", max), "delay": ("max_delay", max), "rate": ("min_rate", min)}
"""Per trial quantity: the Envelope field that reports it and which end of the passing
trials it must be."""


def variant(design: Design, quantity: str, value: float) -> Design:
    """``design`` with the trial ``quantity`` set to ``value`` (one place for the search and
    its replay)."""
    if quantity == "control_period":
        return design.replace_source("simulation", control_period=value)
    if quantity == "max_torque":
        return design.replace_source("robot", max_torque=value)
    if quantity == "position_noise":
        return design.replace_source("simulation.sensing", position_noise=value)
    if quantity in NETWORK_QUANTITIES:   # one network key, the others ideal
        return ideal_network(design, **{quantity: value})
    return design.replace_source("robot", friction=value)


def ideal_network(design: Design, **changes: float) -> Design:
    """``design`` over the ideal network (its ``[network]`` reduced to ``max_age`` and
    ``seed``; the ideal network when it has none) with ``changes`` to it."""
    source = dict(design.source)
    kept = {k: v for k, v in source.get("network", {}).items() if k in ("max_age", "seed")}
    source["network"] = {**kept, **changes}
    return design.rebuild(source)


def replay_limits(search: _Search, design: Design, result: Envelope) -> None:
    """Re-derive every reported limit from the trial table and replay it through verify:
    the reported value must be the best value its trials passed (the largest period and
    noise, the smallest torque and μ), and pass again; each contradiction is recorded in
    ``result.contradictions`` (the envelope then fails, exit 1)."""
    base = next((t for t in result.trials if t.quantity == "baseline"), None)
    at_design = {"control_period": design.simulation.control_period,
                 "friction": design.robots[0].friction}
    for quantity, (name, best) in LIMITS.items():
        reported = getattr(result, name)
        tried = [t for t in result.trials if t.quantity == quantity]
        if base is not None and quantity in at_design:   # the baseline is a trial of it
            tried.append(replace(base, quantity=quantity, value=at_design[quantity]))
        if reported is None or not tried:
            continue
        passing = [t.value for t in tried if t.passed]
        if not passing or not math.isclose(best(passing), reported, rel_tol=1e-12):
            result.contradictions.append(
                f"{name} = {reported:.6g}, but the best value its trials passed is "
                f"{best(passing) if passing else None}")
        if any(not t.passed and math.isclose(t.value, reported, rel_tol=1e-12) for t in tried):
            result.contradictions.append(f"{name} = {reported:.6g} failed in its own trials")
        if not search.trial(f"replay {quantity}", reported,
                            variant(design, quantity, reported)).passed:
            result.contradictions.append(f"{name} = {reported:.6g} fails verify when replayed")


def envelope(design: Design, *, rtol: float = 0.05, backend: str = "auto",
             t_final: float | None = None, progress: bool = True,
             quantities: tuple[str, ...] = QUANTITIES) -> Envelope:
    """Search the envelope of ``design`` (module docstring)."""
    rtol = check_rtol(rtol)
    backend = resolve_backend(backend)
    spec = design.simulation
    if FRICTION in quantities:
        design = _on_the_engine(design)
    network = [q for q in quantities if q in NETWORK_QUANTITIES]
    skipped = []
    if design.network is not None and tuple(quantities) == QUANTITIES:
        # the default search: the onboard team measures each robot exactly, so no noise
        quantities, skipped = tuple(q for q in QUANTITIES if q != "noise"), ["noise"]
    _check_network_scope(design, quantities, network)
    if network:   # the onboard team over the ideal network is the baseline
        design = ideal_network(design)
    result = Envelope(design.name, design.gains.switching, spec.control_period, False, rtol=rtol,
                      searched=tuple(quantities))
    if skipped:
        result.notes.append("position noise not searched: over [network] the onboard team "
                            "measures each robot exactly (no sensing errors yet)")
    search = _Search(design, backend, t_final, progress, result)
    base = search.trial("baseline", spec.control_period, design)
    result.baseline_passed = base.passed
    result.peak_commanded_torque = base.peak_commanded_torque
    if not base.passed:
        if FRICTION in quantities:   # the least μ above the design's at which it passes
            result.min_friction = _friction_search(search, design, rtol)
        else:
            result.notes.append("the design fails verify as it is (the baseline): no "
                                "envelope, nothing searched")
        replay_limits(search, design, result)
        return result
    if "control_period" in quantities:
        result.max_control_period = _period_search(search, design, rtol)
    if "torque" in quantities:
        def torque_ok(tau):
            return search.trial("max_torque", tau, variant(design, "max_torque", tau)).passed
        peak = base.peak_commanded_torque
        result.min_torque_limit = smallest_passing(torque_ok, peak, peak * 1e-3, rtol)
    if "noise" in quantities:
        if spec.control_period <= 0:
            result.notes.append("position noise needs simulation.control_period > 0")
        else:
            result.max_position_noise = _noise_search(search, design, rtol)
    if FRICTION in quantities:
        result.min_friction = _friction_search(search, design, rtol)
    for quantity in network:
        setattr(result, LIMITS[quantity][0], _network_search(search, design, quantity, rtol))
    replay_limits(search, design, result)
    return result


def requested_quantities(only: str | None, network: bool, friction: bool) -> tuple[str, ...]:
    """The quantities of ``petal envelope``'s ``--only LIST`` (default all of
    :data:`QUANTITIES`, or with ``--network`` of :data:`NETWORK_QUANTITIES`), one line naming
    the flag for a quantity it does not know or ``--network`` with ``--friction``."""
    known = NETWORK_QUANTITIES if network else QUANTITIES
    asked = tuple(q.strip() for q in only.split(",")) if only else known
    unknown = [q for q in asked if q not in known]
    if unknown:
        raise DesignError(f"--only: {unknown[0]!r} is not one of {', '.join(known)}")
    if network and friction:
        raise DesignError("--network: the friction envelope runs on the engine, which runs "
                          "the central controller; leave out --friction")
    return asked


def _check_network_scope(design: Design, quantities, network: list[str]) -> None:
    """Refuse, in one line, a search the onboard team cannot make."""
    if network and design.simulation.control_period <= 0:
        raise DesignError("--network: the onboard team steps once per control period; set "
                          "simulation.control_period > 0")
    if design.network is not None or network:
        if "noise" in quantities:
            raise DesignError("--only noise: the onboard team over [network] measures each "
                              "robot exactly (no sensing errors yet); leave out noise")
        if FRICTION in quantities:
            raise DesignError("--friction: the friction envelope runs on the engine, which "
                              "runs the central controller, not the onboard team")


def _network_search(search: _Search, design: Design, quantity: str,
                    rtol: float) -> float | None:
    """The module doc's search of one network quantity from the ideal network ``design``."""
    T = design.simulation.control_period
    t_end = search.t_final or design.simulation.t_final

    def ok(value: float) -> bool:
        return search.trial(quantity, value, variant(design, quantity, value)).passed

    if quantity == "rate":   # the smallest passing rate below the control rate
        return smallest_passing(ok, 1.0 / T, 1.0 / t_end, rtol)
    start, low, high = (LOSS_START, 1e-3, 1.0) if quantity == "loss" else (T, T / 1000, t_end)
    return largest_passing(ok, start, low, high, rtol, try_high=True)

def _period_search(search: _Search, design: Design, rtol: float) -> float | None:
    dt = design.simulation.dt
    t_end = search.t_final or design.simulation.t_final
    k_max = max(1, int(t_end / dt / 4))

    def ok(k: int) -> bool:
        return search.trial("control_period", k * dt,
                            variant(design, "control_period", k * dt)).passed

    start = max(1, design.simulation.steps_per_period)
    if start == 1 and design.simulation.control_period <= 0 and not ok(1):
        return None
    lo, hi = start, None
    while hi is None:
        k = min(lo * 2, k_max)
        if k == lo:
            return lo * dt
        if ok(k):
            lo = k
        else:
            hi = k
    while hi - lo > max(1, int(rtol * lo)):
        mid = (lo + hi) // 2
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo * dt


def _noise_search(search: _Search, design: Design, rtol: float) -> float | None:
    def ok(sigma: float) -> bool:
        return search.trial("position_noise", sigma,
                            variant(design, "position_noise", sigma)).passed

    return largest_passing(ok, NOISE_START, *NOISE_RANGE, rtol)


def _on_the_engine(design: Design) -> Design:
    """The design with ``verify.plant = "mujoco"``, refusing per-robot μ (one μ is searched)."""
    for key, table in design.source.get("robot", {}).get("overrides", {}).items():
        if "friction" in table:
            raise DesignError(f"robot.overrides.{key}.friction: the friction envelope searches "
                              "one μ for the whole team; leave robot.friction to it")
    return design.replace_source("verify", plant="mujoco")


def _friction_search(search: _Search, design: Design, rtol: float) -> float | None:
    """The least μ at which verify on the engine passes (module docstring); the baseline at
    the design's μ is the search's first trial."""
    def ok(mu: float) -> bool:
        return search.trial("friction", mu, variant(design, "friction", mu)).passed

    mu = design.robots[0].friction
    if search.result.baseline_passed:
        return smallest_passing(ok, mu, FRICTION_RANGE[0], rtol)
    bad, good = bracket(lambda v: not ok(v), mu, 2.0, FRICTION_RANGE[1])
    if good is None:
        search.result.notes.append(f"verify on the engine fails up to μ = {bad:.4g}")
        return None
    return geometric(ok, bad, good, rtol)

"""The verification report: per-level figures, checks, and the run's summary figures
(the JSON fields of ``petal verify --json``, docs/verification.md), and who decides which
checks are required: every check that applies is, except the informational ones; a design's
``verify.checks`` can only add to them (:func:`require_listed`), and only the command line
narrows them (:func:`narrow`), never below :data:`SAFETY_CHECKS`."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING

from .._io import atomic_write_text, dumps_json, jsonable
from ..errors import DesignError
from .renderers import html_report, junit_xml, text_report

if TYPE_CHECKING:
    from ..simulation.result import SimulationResult

# Report fields left out of the JSON: the run (arrays, for plots) always; the sections of
# optional features when they are off, so that a report without them reads as before
NOT_IN_JSON = ("run",)
OMITTED_WHEN_NONE = ("separation", "starts", "narrowed", "wheel_loop", "network")

#: Checks that stay required whatever the design file or the command line asks: a run whose
#: robots collide, diverge, break the barrier, come closer than asked or saturate fails.
SAFETY_CHECKS = ("collision", "diverged", "barrier", "min-distance", "saturation")

#: How a check's ``value`` is compared with its ``limit``, ``passed`` being that comparison:
#: ``at_most`` value ≤ limit, ``at_least`` value ≥ limit, ``above`` value > limit (a missing
#: value, a level that never reached or settled, fails); ``never`` passes when the event the
#: value dates never happened (value None); ``none`` has nothing to compare (one robot: no
#: pair) and passes.
DIRECTIONS = ("at_most", "at_least", "above", "never", "none")


@dataclass
class Check:
    """One check: ``value`` is the quantity tested and ``limit`` its bound, in the same unit,
    and ``passed`` is ``value <direction> limit`` (:data:`DIRECTIONS`)."""

    name: str
    passed: bool
    value: float | None
    limit: float | None
    detail: str = ""
    required: bool = True
    direction: str = "at_most"

    def make_informational(self, reason: str) -> None:
        """No longer required, its detail ending in " (informational: ``reason``)": what the
        check assumes does not hold for this run (a law, a plant, a loop it was not made for)."""
        self.required = False
        self.detail += f" (informational: {reason})"


@dataclass
class LevelReport:
    name: str
    epsilon: float
    lam: float
    delta: float
    reaching_rate: float
    reaching_band: float
    reaching_time: float | None
    reaching_closed_form: float
    reaching_bound: float
    reaching_error_dt: float | None
    settling_time: float | None
    decay_rate: float | None
    lyapunov_worst_violation: float
    lyapunov_margin: float | None
    chattering_hz: float | None
    torque_peak: float
    lyapunov_slack_violation: float = 0.0   # V − envelope delayed by reaching_slack·dt
    eigenvalues_slow: float | None = None
    eigenvalues_fast: float | None = None
    potential_rate_max: float | None = None      # max_t ‖dF_pot,k/dt‖∞
    reaching_rate_effective: float | None = None  # K, or K − max‖dF_pot,k/dt‖∞ (robust)
    reaching_law: str = "ε|s_i(0)|/δ"  # the closed form (petal.verification.reaching)
    reaching_drift_allowance: float | None = None  # sampled: max_i Σ|D_i,j|/K, in periods
    reaching_error_excess: float | None = None    # sampled: max_i (|Δt_i| − allowance_i)/T
    reaching_drift_relative: float | None = None  # sampled: max_i |Δt_i| / (ε‖s(0)‖∞/δ)
    quasi_sliding_band: float = 0.0  # measured max|s_k,i| (petal.verification.bands)
    predicted_band: float = 0.0                   # the theory's, for the law and period
    band_window: str = ""                         # "after reaching" or "last quarter …"
    fixed_time_bound: float | None = None         # T_max of the fixed-time law, in s
    fixed_time_allowance: float = 0.0             # sampled: what the held torque may add, s
    fixed_time_modelled: bool = True              # False: sensing delay or noise (sampled)


@dataclass
class Report:
    design: str
    passed: bool
    levels: list[LevelReport]
    checks: list[Check]
    min_distance: float
    min_distance_pair: tuple[int, int] | None   # robots numbered from 1; None for one robot
    peak_torque: float
    constraint_drift: float
    ratios: list[dict]
    eigen: dict
    summary: list[str]
    uncertainty: dict | None = None
    potential: dict | None = None
    closest_pairs: list[dict] = field(default_factory=list)
    simulation: dict = field(default_factory=dict)
    centroid_tracking_error: float | None = None   # m, world frame, at t_final (world_checks)
    world: dict | None = None                      # world-frame figures (petal.verification.world)
    peak_commanded_torque: float = 0.0     # the controller's; peak_torque is the applied one
    torque_chatter: float = 0.0            # max |U(t_j) − U(t_j−1)| after reaching, N m
    saturated_fraction: float = 0.0        # control samples with a wheel saturated (0..1)
    saturated_fraction_after_reaching: float = 0.0
    diverged_at: float | None = None       # the run ended early at this time
    separation: dict | None = None         # verify.separation: measured ratios (separation.py)
    drift_torque_peak: float | None = None  # N m: the share of U cancelling A Ẋ + C (metrics)
    starts: dict | None = None             # verify.initial_states > 1: per start (starts.py)
    run: SimulationResult | None = field(default=None, repr=False, compare=False)
    min_barrier: float | None = None       # min over pairs and time of h_ij (m/s), with [safety]
    deadlock: bool = False                 # robots stalled by the safety filter
    safety: dict | None = None             # the filter's figures (petal.verification.safety_checks)
    narrowed: dict | None = None           # checks made informational on the command line
    petal_version: str = ""                # the Petal that verified (set by verify)
    design_sha256: str = ""                # Design.fingerprint() of the design verified
    # docs/verdicts.md: {name, formula, verdict, robustness, …} per [requirements] entry,
    # {name, verdict, assumptions, …} per certificate, and the verdict of every check
    requirements: list[dict] = field(default_factory=list)
    certificates: list[dict] = field(default_factory=list)
    verdicts: list[dict] = field(default_factory=list)
    # robot.wheel_loop a PI: the formation error it adds against the ideal loop (world.py)
    wheel_loop: dict | None = None
    # [network]: the onboard team's ages, safe policy and added formation error (docs/c-abi.md)
    network: dict | None = None

    def to_dict(self) -> dict:
        return {f.name: jsonable(getattr(self, f.name)) for f in fields(self)
                if f.name not in NOT_IN_JSON
                and not (f.name in OMITTED_WHEN_NONE and getattr(self, f.name) is None)}

    def failed(self) -> list[Check]:
        return [c for c in self.checks if c.required and not c.passed]

    def __repr__(self) -> str:
        failed = self.failed()
        return (f"<Report {self.design!r}: {'passed' if self.passed else 'FAILED'}, "
                f"{len(self.checks)} checks" + (f", failed: {', '.join(c.name for c in failed)}"
                                                 if failed else "") + ">")

    def write_json(self, path: str | Path) -> None:
        """Strict JSON (non-finite figures are written as ``null``)."""
        atomic_write_text(path, dumps_json(self.to_dict()))

    def write_junit(self, path: str | Path) -> None:
        """JUnit XML: one test case per check, failures carry value, limit and detail."""
        atomic_write_text(path, junit_xml(self))

    def __str__(self) -> str:
        return text_report(self)

    def _repr_html_(self) -> str:
        return html_report(self)


def require_listed(checks: list[Check], names: tuple[str, ...] | None) -> list[str]:
    """``verify.checks``: the listed checks are required on top of every check that already is
    (an informational one such as ``potential-push-margin`` becomes required; an unknown name
    is a :class:`DesignError`). A design file can add requirements, never remove one: narrowing
    is the command line's (:func:`narrow`). Returns the summary line naming what was added."""
    if names is None:
        return []
    _known(checks, names, "verify.checks")
    added = [c.name for c in checks if c.name in names and not c.required]
    for c in checks:
        c.required = c.required or c.name in names
    return [f"Required by verify.checks besides every check that applies: "
            f"{', '.join(added)}."] if added else []


def narrow(report: Report, only: tuple[str, ...] | None = None,
           skip: tuple[str, ...] = ()) -> Report:
    """The command line's narrowing (``petal verify --only-checks A,B`` / ``--skip-check A``):
    the checks outside ``only`` and those in ``skip`` become informational, except
    :data:`SAFETY_CHECKS`, which stay required (skipping one is a :class:`DesignError`). The
    report's verdict is recomputed, the summary says what was narrowed and ``report.narrowed``
    records it (JSON, JUnit properties). Returns ``report``."""
    if only is None and not skip:
        return report
    for names, flag in ((only or (), "--only-checks"), (skip, "--skip-check")):
        _known(report.checks, names, flag)
    kept = [name for name in skip if name in SAFETY_CHECKS]
    if kept:
        raise DesignError(f"--skip-check {kept[0]}: a safety check, always required "
                          f"({', '.join(SAFETY_CHECKS)})")
    informational = []
    for c in report.checks:
        dropped = (only is not None and c.name not in only) or c.name in skip
        if c.required and dropped and c.name not in SAFETY_CHECKS:
            c.required = False
            informational.append(c.name)
    report.narrowed = {"only": None if only is None else list(only), "skip": list(skip),
                       "not_required": informational,
                       "safety_checks_required": [c.name for c in report.checks
                                                  if c.name in SAFETY_CHECKS]}
    report.passed = all(c.passed for c in report.checks if c.required)
    # said loudly: these checks ran but cannot fail the verdict
    flags = ((f" --only-checks {','.join(only)}" if only is not None else "")
             + "".join(f" --skip-check {name}" for name in skip))
    report.summary.append(f"Narrowed on the command line ({flags.strip()}): "
                          f"{len(informational)} of {len(report.checks)} checks informational "
                          f"only: {', '.join(informational) or 'none'}; the safety checks "
                          f"stay required.")
    return report


def check_names(text: str | None, flag: str) -> tuple[str, ...] | None:
    """The comma-separated check names given to ``flag`` (None when it was not given)."""
    if text is None:
        return None
    names = tuple(name.strip() for name in text.split(","))
    if not all(names):
        raise DesignError(f"{flag} {text!r}: expected check names separated by commas")
    return names


def _known(checks: list[Check], names: tuple[str, ...], where: str) -> None:
    """A :class:`DesignError` naming the first of ``names`` that is no check of this run."""
    known = {c.name for c in checks}
    unknown = [name for name in names if name not in known]
    if unknown:
        raise DesignError(f"{where}: unknown check {unknown[0]!r} "
                          f"(known: {', '.join(sorted(known))})")

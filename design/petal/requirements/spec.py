"""``[requirements]`` of a design file: named formulas (:mod:`.formula`) over the signals of
:mod:`.signals`, checked when the design loads, and their robustness on a run."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from .._escape import one_line
from ..errors import DesignError
from ..limits import MAX_RECORDED_VALUES
from .formula import Formula, parse
from .monitor import robustness
from .signals import Resolved, resolve_formula

MAX_REQUIREMENTS = 64
"""Most requirements of one design."""
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_.-]{0,63}")


@dataclass(frozen=True)
class Requirement:
    """One requirement: its ``name``, parsed ``formula``, resolved ``signals`` and the
    robustness ``unit``."""

    name: str
    formula: Formula
    signals: tuple[Resolved, ...]
    unit: str

    @property
    def horizon(self) -> float | None:
        return self.formula.horizon()


def parse_requirements(table, design) -> tuple[Requirement, ...]:
    """The requirements of ``[requirements]`` (``None``: none), checked against ``design``."""
    if table is None:
        return ()
    if not isinstance(table, dict):
        raise DesignError("requirements: expected a table of name = \"formula\"")
    if len(table) > MAX_REQUIREMENTS:
        raise DesignError(f"requirements: {len(table)} requirements, more than "
                          f"MAX_REQUIREMENTS = {MAX_REQUIREMENTS}")
    from .monitor import check_samples

    spec = design.simulation   # the run's samples: every record_every-th step, and t_final
    check_samples(int(round(spec.t_final / spec.dt)) // spec.record_every + 2, "requirements")
    out = []
    for name, text in table.items():
        if not _NAME.fullmatch(name):
            raise DesignError(f"requirements.{one_line(name)[:64]}: a requirement name is a "
                              "letter then up to 63 letters, digits, '_', '.' or '-'")
        where = f"requirements.{name}"
        formula = parse(text, where)
        signals = resolve_formula(formula, design, where)
        units = {r.unit for r in signals}
        out.append(Requirement(name, formula, signals, units.pop() if len(units) == 1
                               else "mixed"))
    samples = int(round(spec.t_final / spec.dt)) // spec.record_every + 2
    if samples * len(all_signals(out)) > MAX_RECORDED_VALUES:
        raise DesignError(f"requirements: {len(all_signals(out))} signals over {samples} "
                          f"samples are more than MAX_RECORDED_VALUES = "
                          f"{MAX_RECORDED_VALUES:.3g} values (raise simulation.record_every)")
    return tuple(out)


def all_signals(requirements) -> tuple[Resolved, ...]:
    """The signals the requirements name, once each, in a fixed order (by their text)."""
    seen = {r.signal: r for req in requirements for r in req.signals}
    return tuple(seen[s] for s in sorted(seen, key=str))


def select(requirements, name: str | None) -> tuple[Requirement, ...]:
    """The requirement called ``name`` (all when None); an unknown name is a DesignError."""
    if name is None:
        return tuple(requirements)
    chosen = tuple(r for r in requirements if r.name == name)
    if not chosen:
        known = ", ".join(r.name for r in requirements) or "none"
        raise DesignError(f"--requirement: no requirement {one_line(name)[:64]!r} "
                          f"(requirements: {known})")
    return chosen


@dataclass(frozen=True)
class Outcome:
    """A requirement's robustness on one run: ``value`` (−∞ for a run that diverged within
    the horizon), or ``None`` when not monitored, with the reason in ``note``."""

    name: str
    value: float | None
    note: str = ""


def monitor(requirements, t: np.ndarray, values: dict, t_final: float,
            diverged_at: float | None = None) -> list[Outcome]:
    """Each requirement's robustness at t = 0 on samples ``t`` of ``values`` (signal ->
    array). A horizon beyond ``t_final`` is not monitored; a run that diverged at
    ``diverged_at`` has robustness −∞ for every requirement whose horizon reaches it (its
    signals are undefined there: the state left every bound)."""
    out = []
    for req in requirements:
        horizon = req.horizon
        if diverged_at is not None and (horizon is None or horizon >= diverged_at):
            out.append(Outcome(req.name, -math.inf, f"the run diverged at t = {diverged_at:g} s"))
            continue
        if horizon is not None and horizon > t_final * (1 + 1e-12):
            out.append(Outcome(req.name, None, f"its horizon {horizon:g} s is longer than "
                                               f"the run ({t_final:g} s)"))
            continue
        out.append(Outcome(req.name, robustness(req.formula, t, values,
                                                f"requirements.{req.name}")))
    return out

"""The verdicts of a verify report (docs/verdicts.md): each requirement's robustness on the
run, recorded or measured, and the verdict class of every check, requirement and
certificate over the starts verified."""

from __future__ import annotations

import math

from ..design import Design
from ..requirements.signals import recorded_signals
from ..requirements.spec import all_signals, monitor
from . import verdicts


def recorded_requirements(design: Design, run) -> list[dict]:
    """Each requirement's robustness on a recorded run (numpy signals)."""
    if not design.requirements:
        return []
    values = recorded_signals(design, run, all_signals(design.requirements))
    return _entries(design, monitor(design.requirements, run.t, values, float(run.t[-1]),
                                    run.diverged_at))


def measured_requirements(design: Design, m) -> list[dict]:
    """The same from a measured run's signals (the compiled loop's, per sample)."""
    if not design.requirements:
        return []
    values = {r.signal: m.signals[:, k] for k, r in enumerate(all_signals(design.requirements))}
    return _entries(design, monitor(design.requirements, m.t, values, float(m.t[-1])))


def _entries(design: Design, outcomes) -> list[dict]:
    by_name = {r.name: r for r in design.requirements}
    out = []
    for o in outcomes:
        req = by_name[o.name]
        entry = {"name": o.name, "formula": req.formula.text, "robustness": o.value,
                 "unit": req.unit, "horizon": req.horizon}
        if o.note:
            entry["note"] = o.note
        out.append(entry)
    return out


def merge_requirements(per_start: list[list[dict]], seeds: list, replays: list[str]
                       ) -> list[dict]:
    """One entry per requirement over the starts (``seeds[k]`` and ``replays[k]``, the
    command replaying start k): the least robustness, and the verdict (tested over the
    starts monitored, falsified with the first failing start's replay and seed)."""
    if not per_start or not per_start[0]:
        return []
    out = []
    for k, first in enumerate(per_start[0]):
        values = [entries[k]["robustness"] for entries in per_start]
        monitored = [(v, i) for i, v in enumerate(values) if v is not None]
        failing = [i for v, i in monitored if v < 0]
        entry = {key: first[key] for key in ("name", "formula", "unit", "horizon")}
        entry["robustness"] = min((v for v, _ in monitored), default=None)
        at = failing[0] if failing else None
        entry.update(verdicts.from_runs(len(monitored), len(failing),
                                        None if at is None else replays[at],
                                        None if at is None else seeds[at]))
        notes = {e["note"] for entries in per_start for e in [entries[k]] if "note" in e}
        if notes:
            entry["note"] = "; ".join(sorted(notes))
        out.append(entry)
    return out


def check_verdicts(checks, starts: dict | None, seeds: list, replays: list[str]
                   ) -> list[dict]:
    """The verdict of each check over the starts verified: tested when it held from every
    start, falsified (replay of the first start that failed it) otherwise. A start's failed
    list names its failed required checks; an informational check failed where it failed
    on the worst start."""
    per_start = (starts or {}).get("per_start")
    out = []
    for c in checks:
        if per_start and c.required:
            failing = [k for k, p in enumerate(per_start) if c.name in p["failed"]]
        else:
            failing = [] if c.passed else [0]
        at = failing[0] if failing else None
        entry = {"name": c.name, "kind": "check", "required": c.required}
        entry.update(verdicts.from_runs(len(seeds), len(failing),
                                        None if at is None else replays[at],
                                        None if at is None else seeds[at]))
        out.append(entry)
    return out


def is_falsified(entry: dict) -> bool:
    return entry["verdict"] == "falsified"


def finite_or_none(value):
    """Robustness for JSON: −∞ (a diverged run) as None, with the verdict saying falsified."""
    return value if value is None or math.isfinite(value) else None

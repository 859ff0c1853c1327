"""The robustness of candidate runs, as ``petal verify`` of the counterexample file would
compute it: measured on the compiled loop while it integrates (on lanes, four runs at once:
each lane the bits of its run alone) where verify measures, recorded with the C backend where
verify records (sampled-data runs, a safety filter, a run the measuring loop stops); and the
guide the search follows (:mod:`.guide`), from the same samples."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass

from ..requirements.spec import all_signals, monitor
from ..simulation.measured import measure_runs, supported
from ..sweeps.sampling import RunInputs
from ..sweeps.worker import apply_design_overrides
from .guide import guided

_DESIGNS: dict[tuple, object] = {}
MAX_REMEMBERED = 64


def run_design(design, inputs: RunInputs):
    """(the run's design with its keys set, its plant robots, its initial state). The designs
    of the last :data:`MAX_REMEMBERED` key settings are remembered in this process, so that a
    search revisiting a setting (a choice, a grid) derives its controller once."""
    overrides = inputs.overrides(design)
    key = (id(design), json.dumps(overrides, sort_keys=True, default=str))
    if key not in _DESIGNS:
        if len(_DESIGNS) >= MAX_REMEMBERED:
            _DESIGNS.pop(next(iter(_DESIGNS)))
        _DESIGNS[key] = (design, apply_design_overrides(design, overrides))
    return _DESIGNS[key][1], inputs.plant_robots(design), inputs.initial_state()


@dataclass(frozen=True)
class Scores:
    """One run's ``values`` (each named requirement's robustness: −∞ when the run diverged
    within its horizon, None when its horizon exceeds the run) and ``guide``, the objective
    of the guided robustness (:func:`.guide.guided`; −∞ for a diverged run)."""

    values: dict
    guide: float


def robustness_of_runs(design, names: Sequence[str], runs: Sequence[RunInputs]
                       ) -> list[Scores]:
    """The :class:`Scores` of each run."""
    out: list[Scores | None] = [None] * len(runs)
    groups: dict[str, list[int]] = {}
    prepared = [run_design(design, r) for r in runs]
    for k, r in enumerate(runs):
        groups.setdefault(json.dumps(r.overrides(design), sort_keys=True, default=str),
                          []).append(k)
    for members in groups.values():
        run_design_k = prepared[members[0]][0]
        if supported(run_design_k):
            measured = dict(measure_runs(run_design_k, [prepared[k][1:] for k in members],
                                         lanes=len(members) >= 3))
            for position, k in enumerate(members):
                m = measured[position]
                out[k] = (_measured(run_design_k, names, m) if m is not None
                          else _recorded(*prepared[k], names))
        else:
            for k in members:
                out[k] = _recorded(*prepared[k], names)
    return out


def _selected(design, names):
    return [r for r in design.requirements if r.name in names]


def _measured(design, names, m) -> Scores:
    signals = all_signals(design.requirements)
    values = {r.signal: m.signals[:, k] for k, r in enumerate(signals)}
    return _scores(design, names, m.t, values, None)


def _recorded(design, plant_robots, initial, names) -> Scores:
    from ..requirements.signals import recorded_signals
    from ..simulation import simulate

    run = simulate(design, backend="c", plant_robots=plant_robots, initial=initial)
    values = recorded_signals(design, run, all_signals(_selected(design, names)))
    return _scores(design, names, run.t, values, run.diverged_at)


def _scores(design, names, t, values: dict, diverged_at: float | None) -> Scores:
    chosen = _selected(design, names)
    exact = {o.name: o.value for o in monitor(chosen, t, values, float(t[-1]), diverged_at)}
    if objective(exact) == -math.inf:
        return Scores(exact, -math.inf)
    return Scores(exact, objective(guided(design, chosen, t, values, float(t[-1]))))


def objective(values: dict) -> float:
    """What the search minimises: the least robustness over the requirements (−∞ stays −∞;
    a requirement not monitored does not count)."""
    known = [v for v in values.values() if v is not None]
    return min(known) if known else math.inf

"""The row of a measured run (:mod:`petal.simulation.measured`): the report of
:func:`petal.verification.verifier.report_of` on its :class:`~petal.verification.facts.
MeasuredFacts` (verify's figures and checks from the loop's reductions instead of every
recorded sample), as a table row.

The tests (``tests/sweeps/test_measured_rows.py``) compare every column with ``petal verify``
recording the same run.
"""

from __future__ import annotations

import json

from ..codegen.measuring import library_source
from ..verification.facts import MeasuredFacts
from ..verification.verifier import report_of
from .measure import RunOutcome, outcome_from_report


def outcome_of_measures(design, m) -> RunOutcome:
    """The run's row, as ``petal verify`` of the same run gives it."""
    return outcome_from_report(report_of(design, MeasuredFacts(design, m), eigen=False))


def run_measured(design, plant_robots, initial, tuned: bool = False, lanes: bool = False
                 ) -> RunOutcome:
    """A sweep run's row: measured while integrating when the design allows it
    (:func:`petal.simulation.measured.supported`; ``tuned``: on the build tuned to this CPU;
    ``lanes``: on the library with lanes, alone), else, and for a run that diverged, by
    :func:`petal.sweeps.measure.run_checks` (verify recording the run)."""
    return run_measured_many([(design, plant_robots, initial)], tuned, lanes)[0]


def run_measured_many(runs, tuned: bool = False, lanes: bool = False) -> list[RunOutcome]:
    """:func:`run_measured` of each ``(design, plant_robots, initial)`` of ``runs``, in order.
    Runs whose loops are the same are measured together
    (:func:`petal.simulation.measured.measure_runs`; ``lanes``: several at once on the lanes
    of one compiled loop, each with the bits of its run alone), and each is checked with its
    own design."""
    from ..simulation.measured import measure_runs, supported
    from .measure import run_checks, run_design

    outcomes: list[RunOutcome | None] = [None] * len(runs)
    groups: dict[str, list[int]] = {}
    for k, (design, _, _) in enumerate(runs):
        groups.setdefault(loop_key(design), []).append(k)
    for members in groups.values():
        # the loop records the close pairs within one radius R, which grows with
        # verify.min_distance (a key the loop key leaves out): the largest of the group's
        # covers every run's checks
        loop_design = run_design(max((runs[k][0] for k in members),
                                     key=lambda d: d.verify.min_distance))
        measured = (measure_runs(loop_design, [runs[k][1:] for k in members], tuned=tuned,
                                 lanes=lanes)
                    if supported(loop_design) else enumerate([None] * len(members)))
        for position, m in measured:   # each run's figures as soon as it is measured
            k = members[position]
            outcomes[k] = (outcome_of_measures(run_design(runs[k][0]), m) if m is not None
                           else run_checks(*runs[k]))
    return outcomes


def loop_key(design) -> str:
    """What the measuring loop of ``design`` depends on: its compiled code
    (:func:`petal.codegen.measuring.library_source`) and the parameters the loop
    reads (:func:`petal.simulation.measured.loop_parameters`), not the ``[verify]``
    thresholds applied to the figures afterwards, so runs that vary only those measure
    together."""
    from ..simulation.measured import loop_parameters

    return json.dumps([library_source(design), loop_parameters(design)], sort_keys=True,
                      default=str)

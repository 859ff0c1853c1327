"""The row of a measured run (:mod:`petal.simulation.streamed`): the report of
:func:`petal.verification.measured.measured_report` (verify's figures and checks from the
streamed reductions instead of every recorded sample), as a table row.

The tests (``tests/sweeps/test_streamed.py``) compare every column with ``petal verify``
recording the same run.
"""

from __future__ import annotations

from ..verification.measured import measured_report
from .measure import RunOutcome, outcome_from_report


def outcome_of_measures(design, m) -> RunOutcome:
    """The run's row, as ``petal verify`` of the same run gives it."""
    return outcome_from_report(measured_report(design, m, eigen=False))


def run_streamed(design, plant_robots, initial, tuned: bool = False) -> RunOutcome:
    """A sweep run's row: measured while integrating when the design allows it
    (:func:`petal.simulation.streamed.supported`; ``tuned``: on the build tuned to this CPU),
    else, and for a run that diverged, by :func:`petal.sweeps.measure.run_checks` (verify
    recording the run)."""
    from ..simulation.streamed import measure_run, supported
    from .measure import run_checks, run_design

    checked = run_design(design)
    if supported(checked):
        m = measure_run(checked, plant_robots, initial, tuned=tuned)
        if m is not None:
            return outcome_of_measures(checked, m)
    return run_checks(design, plant_robots, initial)

"""The work of one sweep task: a batch of run indices in, one :class:`RunRecord` per run out.

The same function runs in the parent (one worker), in a process pool and on Dask workers, so
every executor produces the same records. A task carries only its run indices; the design, the
sweep spec and the run function travel once per worker as a :class:`SweepContext`.
"""

from __future__ import annotations

import math
import os
import pickle
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from ..design.sweep import SweepSpec
from ..errors import DesignError, PetalError
from .sampling import RunInputs, draw_run_inputs

RunFunction = Callable[[Any, tuple, Any], Any]
Progress = Callable[[int], Any]
PROGRESS_RUNS = 8
"""Runs measured together between two progress reports in this process (two groups of lanes,
:data:`petal.native.abi.LANES`), so that one worker's bar moves within a batch."""


def default_run_function(design, plant_robots, initial, tuned: bool = False,
                         lanes: bool = False):
    """Simulate and check one run with the compiled C closed loop, measured while it
    integrates (:func:`petal.sweeps.measured_rows.run_measured`); ``tuned``: on the
    library compiled for this CPU; ``lanes``: on the library with lanes (the one the sweep
    prepared, measuring this run alone)."""
    from .measured_rows import run_measured

    return run_measured(design, plant_robots, initial, tuned=tuned, lanes=lanes)


def apply_design_overrides(design, overrides: dict[str, Any]):
    """A validated copy of ``design`` with dotted ``key: value`` pairs set (as ``--set``); the
    design itself when there is nothing to set."""
    if not overrides:
        return design
    import json

    from ..design import from_dict, section_table

    source = json.loads(json.dumps(design.source))
    for key, value in overrides.items():
        section, _, last = key.rpartition(".")
        section_table(source, section, f"sweep.vary.{key}")[last] = value
    return from_dict(source)


@dataclass(frozen=True)
class RunRecord:
    """One run's row: its input columns (``RunInputs.columns``), the verdict, the figures
    (NaN for None) and the checks."""

    columns: dict[str, Any]
    passed: bool
    figures: dict[str, float]
    checks: dict[str, bool]


@dataclass(frozen=True, eq=False)
class SweepContext:
    """What every task of a sweep shares. ``run_function`` and ``override_function`` must be
    module-level functions (picklable) when the runs leave this process; None means the
    defaults (:func:`default_run_function`, :func:`apply_design_overrides`)."""

    design: Any
    spec: SweepSpec
    run_function: RunFunction | None = None
    override_function: Callable[[Any, dict], Any] | None = None
    tuned: bool = False
    """The default run function measures on a build tuned to the CPU (the same bits)."""
    lanes: bool = False
    """The default run function measures a task's runs four at a time
    (:mod:`petal.codegen.lanes`)."""

    def prepare(self, inputs: RunInputs) -> tuple[Any, tuple, Any]:
        """(design with the run's overrides, plant robots, initial state) for one run."""
        apply = self.override_function or apply_design_overrides
        overrides = inputs.overrides(self.design)
        try:
            design = apply(self.design, overrides) if overrides else self.design
        except DesignError as exc:
            raise DesignError(f"sweep run {inputs.run} ({_describe(overrides)}): {exc}") from None
        return design, inputs.plant_robots(self.design), inputs.initial_state()

    def run_many(self, indices: Sequence[int], progress: Progress | None = None
                 ) -> list[RunRecord]:
        """The records of runs ``indices``, in order. With the default run function and
        ``lanes``, runs of one design are measured together
        (:func:`petal.sweeps.measured_rows.run_measured_many`: several at once on the lanes of
        one compiled loop,
        each with the bits of its run alone); a design or build error is raised again by the
        run that fails, run alone. ``progress(count)`` is told of every run done (of every
        :data:`PROGRESS_RUNS` runs measured together: the same bits in smaller groups)."""
        if self.run_function is not None or not self.lanes or len(indices) < 2:
            records = []
            for i in indices:
                records.append(self.run(i))
                if progress is not None:
                    progress(1)
            return records
        if progress is not None and len(indices) > PROGRESS_RUNS:
            return [r for k in range(0, len(indices), PROGRESS_RUNS)
                    for r in self.run_many(indices[k:k + PROGRESS_RUNS], progress)]
        records = self._run_together(indices)
        if progress is not None:
            progress(len(records))
        return records

    def _run_together(self, indices: Sequence[int]) -> list[RunRecord]:
        from .measured_rows import run_measured_many

        prepared = [(inputs, *self.prepare(inputs)) for inputs in
                    (draw_run_inputs(self.design, self.spec, int(i)) for i in indices)]
        try:
            outcomes = run_measured_many([run for _, *run in prepared], self.tuned, lanes=True)
        except PetalError:
            return [self.run(i) for i in indices]   # the failing run names itself
        except Exception as exc:
            exc.add_note(f"in sweep runs {list(indices)} measured together; replay one alone "
                         "with petal.sweeps.replay_design(DIR, run)")
            raise
        return [record(inputs, outcome)
                for (inputs, *_), outcome in zip(prepared, outcomes, strict=True)]

    def run(self, index: int) -> RunRecord:
        """Run ``index``: draw its inputs, run it, record it."""
        inputs = draw_run_inputs(self.design, self.spec, index)
        design, robots, initial = self.prepare(inputs)
        try:
            outcome = (self.run_function(design, robots, initial) if self.run_function
                       else default_run_function(design, robots, initial, self.tuned,
                                                 self.lanes))
        except PetalError as exc:
            raise type(exc)(f"sweep run {index}: {exc}") from exc
        except Exception as exc:
            exc.add_note(f"in sweep run {index} (seed {inputs.seed}); replay it alone with "
                         "petal.sweeps.replay_design(DIR, run)")
            raise
        return record(inputs, outcome)

    def pickled(self) -> bytes:
        """The context as bytes for other processes; a DesignError when it does not pickle."""
        try:
            return pickle.dumps(self, protocol=pickle.HIGHEST_PROTOCOL)
        except (pickle.PicklingError, AttributeError, TypeError) as exc:
            raise DesignError("sweep: the design and the run function must be picklable to run "
                              f"on several workers (use a module-level function): {exc}") from None


def record(inputs: RunInputs, outcome) -> RunRecord:
    """A :class:`RunRecord` from a run's inputs and its ``outcome`` (``.passed``, ``.figures``,
    ``.checks``)."""
    columns = inputs.columns()
    figures = {}
    for name, value in dict(outcome.figures).items():
        column = str(name)
        if column in columns or column == "passed" or column.startswith("check:"):
            column = f"figure:{column}"
        figures[column] = math.nan if value is None else float(value)
    checks = {str(name): bool(ok) for name, ok in dict(outcome.checks).items()}
    return RunRecord(columns, bool(outcome.passed), figures, checks)


def run_batch(context: SweepContext, runs: Sequence[int],
              progress: Progress | None = None) -> list[RunRecord]:
    """One task: the records of ``runs``, in the order given (``progress``: see
    :meth:`SweepContext.run_many`)."""
    return context.run_many([int(i) for i in runs], progress)


_INSTALLED: SweepContext | None = None


def install_context(blob: bytes, inherited_lock: tuple[int, int, int] | None = None) -> None:
    """Process-pool initializer: unpickle the sweep's context once per worker process, and
    close a forked copy of the sweep folder's lock (``(fd, st_dev, st_ino)``; checked, so an
    unrelated descriptor of the same number is left alone)."""
    global _INSTALLED
    if inherited_lock is not None:
        fd, dev, ino = inherited_lock
        try:
            st = os.fstat(fd)
        except OSError:
            st = None
        if st is not None and (st.st_dev, st.st_ino) == (dev, ino):
            os.close(fd)
    _INSTALLED = pickle.loads(blob)


def run_installed_batch(runs: Sequence[int]) -> list[RunRecord]:
    """A process-pool task: :func:`run_batch` on the context :func:`install_context` set."""
    if _INSTALLED is None:
        raise RuntimeError("sweep worker used before install_context")
    return run_batch(_INSTALLED, runs)


def _describe(overrides: dict[str, Any]) -> str:
    return ", ".join(f"{k} = {v!r}" for k, v in overrides.items())

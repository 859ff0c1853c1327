"""``petal.sweep``: how often does a design fail, over initial states, plant errors, sample
periods and noise?

>>> result = petal.sweep(design, runs=1000, out="sweeps/paper")      # doctest: +SKIP
>>> result.summary["checks"]["min_distance"]["wilson95"]              # doctest: +SKIP
[0.0, 0.0038...]

Run i draws its inputs from child i of one SeedSequence (:mod:`petal.sweeps.sampling`), runs the
closed loop and checks, and becomes row i of ``DIR/runs.parquet`` (:mod:`petal.sweeps.store`).
Finished batches are on disk at once, so an interrupted sweep resumes where it stopped and ends
with the same table as an uninterrupted one.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from .._escape import one_line
from .._io import atomic_write_text
from ..design.sweep import MAX_RUNS, Choice, Grid, Normal, SweepSpec, Uniform, check_count
from ..errors import DesignError
from .executors import check_dask_address, check_workers, dask_distributed, make_executor
from .sampling import draw_run_inputs
from .store import SweepStore, input_columns, manifest_for, pyarrow_modules
from .summary import exit_code, rederive, summarize
from .worker import SweepContext, apply_design_overrides

SUMMARY = "summary.json"
PLOTS = "plots"
TUNED_RUNS = 200
"""A sweep computing at least this many runs compiles its measuring library for the CPU
(:func:`petal.native.compiler.native_flags`; the same bits, about 1.5 × the compile, ~10-20 % faster
runs)."""
LANES_RUNS = 8
"""A sweep computing at least this many runs measures them four at a time on the lanes of its
compiled loop (:mod:`petal.codegen.lanes`; the same bits, about 1.2 × the compile, about 1.7 ×
faster runs: on the paper's case, eight runs pay for the longer compile)."""
MAX_CHECKED_VALUES = 50


@dataclass(frozen=True, eq=False)
class SweepResult:
    """A finished sweep: ``table`` (pyarrow Table, one row per run, sorted by run),
    ``summary`` (what ``summary.json`` holds), ``exit_code`` (0, or 1 when a requirement
    failed) and ``computed``, the runs this call ran (0 when the folder was complete)."""

    directory: Path
    table: Any
    summary: dict
    exit_code: int
    computed: int
    spec: SweepSpec

    def plot(self, kind: str = "cdf", figure: str | list[str] | None = None):
        """A matplotlib Figure: ``"cdf"`` (empirical CDFs of the figures, or of the named
        ones) or ``"worst"`` (a figure against each sampled parameter, failed runs marked)."""
        from .plotting import cdf_figure, worst_figure

        if kind == "cdf":
            names = None if figure is None else [figure] if isinstance(figure, str) else figure
            return cdf_figure(self.table, names)
        if kind == "worst":
            return worst_figure(self.table, self.spec, figure)
        raise DesignError(f"plot: kind must be 'cdf' or 'worst', got {kind!r}")

    def failed_runs(self, check: str | None = None) -> list[int]:
        """Runs that failed (their verdict, or the named check), e.g. to replay them."""
        column = "passed" if check is None else f"check:{check}"
        if column not in self.table.column_names:
            raise DesignError(f"failed_runs: no run reported the check {check!r}")
        return [r for r, ok in zip(self.table["run"].to_pylist(), self.table[column].to_pylist(),
                                   strict=True) if ok is False]

    def to_pandas(self):
        """The table as a pandas DataFrame (needs pandas)."""
        return self.table.to_pandas()

    def __repr__(self) -> str:
        s = self.summary
        return (f"<SweepResult {s['design']!r}: {s['passed']} of {s['runs']} runs passed, "
                f"verdict {s['verdict']}, {self.directory}>")


def run_sweep(design, *, runs: int | None = None, out: str | Path, workers: int | None = None,
              dask: str | None = None, resume: bool = True, quiet: bool = False,
              junit: str | Path | None = None, run_function=None,
              spec: SweepSpec | None = None, override_function=None,
              plots: bool = True) -> SweepResult:
    """Run (or finish) a sweep of ``design`` into the folder ``out``.

    Parameters
    ----------
    design : Design
        The design; its ``[sweep]`` section (``design.sweep``) says what varies, unless
        ``spec`` is given. Without either, runs differ only in their random initial state.
    runs : int, optional
        N, overriding ``sweep.runs``.
    out : path
        The sweep folder: ``sweep.json``, ``runs.parquet``, ``summary.json``, ``plots/``.
        Runs already there are not run again (``resume``); a folder of another sweep is refused.
    workers : int, optional
        Worker processes (default ``os.cpu_count()``; 1 runs in this process).
    dask : str, optional
        ``"local"`` for a new Dask ``LocalCluster`` of ``workers`` processes, or a scheduler
        address (``tcp://host:8786``). Needs ``petal[dask]``.
    resume : bool
        False refuses a folder that already holds a sweep instead of finishing it.
    quiet : bool
        No progress bar and no messages.
    junit : path, optional
        Write JUnit XML, one test case per required check.
    run_function : callable, optional
        ``run_function(design, plant_robots, initial) -> outcome`` (``.passed``, ``.figures``,
        ``.checks``); a module-level function when it runs in other processes. Default: the
        compiled closed loop measured while it integrates
        (:func:`petal.sweeps.measured_rows.run_measured`).
    spec : SweepSpec, optional
        What varies, instead of the design's ``[sweep]`` section.
    plots : bool
        Write ``DIR/plots/`` (False: leave it to :meth:`SweepResult.plot`, e.g. in notebooks).
    override_function : callable, optional
        ``override_function(design, {key: value}) -> design``; default
        :func:`petal.sweeps.worker.apply_design_overrides`.

    Returns
    -------
    SweepResult
        ``exit_code`` is 1 when the upper end of a required check's 95 % Wilson interval
        exceeds its limit, else 0 (failed runs are data, not errors).

    Raises
    ------
    DesignError
        Bad arguments, a folder of another sweep, a requirement naming a check no run
        reported.
    """
    spec = spec or getattr(design, "sweep", None) or SweepSpec()
    n = check_count(spec.runs if runs is None else runs, "--runs", MAX_RUNS)
    workers = check_workers(workers)
    dask = check_dask_address(dask)
    check_extras(dask)
    context = SweepContext(design, spec, run_function, override_function)
    check_values(context)
    check_requirements(context)
    store = SweepStore(out)
    try:
        store.open(manifest_for(design, spec, n), resume=resume,
                   inputs=input_columns(draw_run_inputs(design, spec, 0).columns()))
        done = store.done_runs()
        missing = [i for i in range(n) if i not in done]
        if missing and run_function is None:
            from .measure import prepare

            # a CPU-tuned build, and lanes, pay their longer compile back only over many runs
            context = replace(context, tuned=len(missing) >= TUNED_RUNS,
                              lanes=len(missing) >= LANES_RUNS)
            prepare(design, lifted=bool(spec.plant_keys), tuned=context.tuned,
                    lanes=context.lanes)
        if missing:
            _run_batches(context, store, missing, n - len(missing), n, workers, dask, quiet)
        elif not quiet:
            print(f"petal sweep: {out}: all {n} runs are done, nothing to do", file=sys.stderr)
        fresh = bool(store.parts())
        table = store.merge()
        summary = summarize(table, dict(spec.require), design=str(design.name))
        contradictions = rederive(summary, table, dict(spec.require))
        if contradictions:   # a summary its own table contradicts fails the sweep
            summary = {**summary, "verdict": "failed", "contradictions": contradictions}
        _write_reports(Path(out), table, summary, spec, junit, plots=fresh if plots else None)
    finally:
        store.close()
    return SweepResult(Path(out), table, summary, exit_code(summary), len(missing), spec)


def _write_reports(directory: Path, table, summary: dict, spec: SweepSpec,
                   junit: str | Path | None, *, plots: bool | None) -> None:
    """``summary.json``, the JUnit XML if asked, and ``plots/`` when the table changed or the
    plots are missing (never with ``plots=None``)."""
    atomic_write_text(directory / SUMMARY, json.dumps(_json_safe(summary), indent=2) + "\n")
    if junit is not None:
        from .junit import write_junit

        write_junit(summary, junit)
    if plots or (plots is not None and not (directory / PLOTS / "cdf.png").exists()):
        from .plotting import write_plots

        write_plots(table, spec, directory / PLOTS)


def tail_split(runs: list[int], size: int, workers: int) -> list[list[int]]:
    """``runs`` in batches of at most ``size``, shrinking towards the end (guided
    self-scheduling: a batch takes at most a (2 × workers)-th of the runs left), so the last
    batches finish together instead of leaving workers idle for a whole batch."""
    if workers <= 1:
        return [runs[k:k + size] for k in range(0, len(runs), size)]
    batches, k = [], 0
    while k < len(runs):
        take = min(size, max(1, -(-(len(runs) - k) // (2 * workers))))
        batches.append(runs[k:k + take])
        k += take
    return batches


def _run_batches(context: SweepContext, store: SweepStore, missing: list[int], done: int,
                 n: int, workers: int, dask: str | None, quiet: bool) -> None:
    tqdm = _progress_bar_class()
    batches = tail_split(missing, context.spec.batch, 2 if dask else workers)
    executor = make_executor(context, batches, workers=workers, dask=dask,
                             inherited_lock=store.lock_identity(),
                             warn=lambda line: tqdm.write(line, file=sys.stderr))
    label = f"sweep {one_line(str(context.design.name))}"
    aborted = True
    try:
        executor.start()
        with tqdm(total=n, initial=done, unit="run", desc=label, file=sys.stderr,
                  disable=quiet, dynamic_ncols=True, smoothing=0.05) as bar:
            executor.progress = bar.update   # per run in this process, else per batch
            for records in executor.results():
                store.write_batch(records)
        aborted = False
    finally:
        executor.close(abort=aborted)


def check_extras(dask: str | None) -> None:
    """Import every optional module a sweep uses before any work, so that a partial install
    (pyarrow without tqdm, say) is one line naming the extra, not a traceback mid-run."""
    pyarrow_modules()
    try:
        import tqdm  # noqa: F401
    except ImportError:
        raise DesignError("petal sweep needs tqdm (its progress bar): pip install "
                          "'petal[sweep]'") from None
    if dask is not None:
        dask_distributed()


def _progress_bar_class():
    """tqdm's notebook bar where Jupyter widgets are installed, else its text bar (which
    notebooks show too)."""
    try:
        import ipywidgets  # noqa: F401
        from tqdm.auto import tqdm
    except ImportError:
        from tqdm import tqdm
    return tqdm


def check_values(context: SweepContext) -> None:
    """Refuse, before any run, varied values the design refuses: each value of a choice or
    grid (up to :data:`MAX_CHECKED_VALUES`), both ends of a uniform, a normal's mean."""
    apply = context.override_function or apply_design_overrides
    for key in context.spec.design_keys:
        dist = context.spec.distribution(key)
        if isinstance(dist, Choice | Grid):
            values = list(dict.fromkeys(dist.values))[:MAX_CHECKED_VALUES]
        elif isinstance(dist, Uniform):
            values = [dist.lo, dist.hi]
        else:
            assert isinstance(dist, Normal)
            values = [dist.mean]
        for value in values:
            try:
                apply(context.design, {key: value})
            except DesignError as exc:
                raise DesignError(f"sweep.vary.{key}: {value!r} is refused: {exc}") from None


def check_requirements(context: SweepContext) -> None:
    """Refuse, before any run, a ``[sweep] require`` naming a check that no run can report
    (with the default run function, verify's: :mod:`petal.verification.catalogue`); another
    run function's checks are known only from its runs (:func:`summarize` checks them)."""
    if context.run_function is not None:
        return
    import difflib

    from ..verification.catalogue import check_names

    known = check_names(lv.name for lv in context.design.topology.levels)
    for name, _ in context.spec.require:
        if name not in known:
            close = difflib.get_close_matches(name, sorted(known), n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise DesignError(f"sweep.require.{one_line(name)}: no run of this design can "
                              f"report this check ({hint}the checks are listed in "
                              "docs/verification.md)")


def _json_safe(value: Any) -> Any:
    """NaN and infinities as null (JSON has neither)."""
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value

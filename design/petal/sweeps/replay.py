"""Replaying one run of a sweep: what it used, and the design, plant and initial state to
simulate it again (``petal verify DESIGN --sweep-run DIR i``)."""

from __future__ import annotations

import operator
import sys
from pathlib import Path
from typing import Any

from ..design import from_dict
from ..design.sweep import SweepSpec, parse_sweep
from ..errors import DesignError
from .sampling import RunInputs, draw_run_inputs
from .store import MANIFEST, SweepStore, check_same_sweep, manifest_for
from .worker import SweepContext


def spec_of(design, sweep: SweepSpec | str | Path | None) -> SweepSpec:
    """The sweep spec to draw from: given, read from a sweep folder, the design's own
    ``[sweep]``, or the defaults."""
    if isinstance(sweep, SweepSpec):
        return sweep
    if sweep is None:
        return getattr(design, "sweep", None) or SweepSpec()
    manifest = read_manifest(sweep)
    spec = stored_spec(manifest)
    check_same_sweep(manifest, manifest_for(design, spec, manifest["runs"]), Path(sweep))
    return spec


def read_manifest(directory: str | Path) -> dict:
    """The ``sweep.json`` of a sweep folder (a DesignError when there is none)."""
    manifest = SweepStore(directory).read_manifest()
    if manifest is None:
        raise DesignError(f"{directory}: not a sweep folder (no {MANIFEST})")
    return manifest


def stored_spec(manifest: dict) -> SweepSpec:
    """The :class:`SweepSpec` a sweep folder was made with."""
    return parse_sweep(manifest["spec"], manifest["source"], lambda key: True)


def run_inputs(design, sweep: SweepSpec | str | Path | None, run: int) -> RunInputs:
    """What run ``run`` of a sweep of ``design`` uses: its seed, sampled values, plant errors,
    initial state and sensing seed.

    ``sweep`` is a :class:`SweepSpec`, a sweep folder (whose design must be ``design``), or None
    for the design's own ``[sweep]`` section (defaults without one).
    """
    spec = spec_of(design, sweep)
    if isinstance(sweep, str | Path):
        runs = read_manifest(sweep)["runs"]
        try:
            index = operator.index(run)
        except TypeError:
            index = -1
        if isinstance(run, bool) or not 0 <= index < runs:
            raise DesignError(f"sweep run {run!r}: {sweep} has runs 0..{runs - 1}")
    return draw_run_inputs(design, spec, run)


def replay_design(directory: str | Path, run: int, design=None, *,
                  override_function=None) -> tuple[Any, tuple, Any]:
    """(design, plant_robots, initial) of run ``run`` of the sweep in ``directory``, ready for
    ``petal.verify(design, plant_robots=…, initial=…)``: the figures the sweep recorded. The
    design is the run's (its sampled keys set, ``[verify.uncertainty]`` dropped:
    :func:`petal.sweeps.measure.run_design`).

    ``design`` defaults to the one stored in the folder; when given it must be the swept design.
    """
    if design is None:
        design = from_dict(read_manifest(directory)["source"])
    inputs = run_inputs(design, directory, run)
    context = SweepContext(design, spec_of(design, directory),
                           override_function=override_function)
    design, robots, initial = context.prepare(inputs)
    from .measure import run_design

    return run_design(design), robots, initial


def replay_run(design, folder: str, run: str, *, quiet: bool):
    """``petal verify --sweep-run DIR I``: (design, plant robots, initial state) of run ``run``
    (text, from the command line) of the sweep in ``folder``."""
    try:
        index = int(run)
    except ValueError:
        raise DesignError(f"--sweep-run: the run must be an integer, got {run!r}") from None
    replay = replay_design(folder, index, design)
    if not quiet:
        print(f"petal verify: run {index} of the sweep in {folder} "
              f"(seed {run_inputs(design, folder, index).seed})", file=sys.stderr)
    return replay

"""Sweeps: how often does a design fail, over initial states, plant-parameter errors, sample
periods and sensor noise?

* :func:`run_sweep` (exposed as ``petal.sweep``) runs N closed loops and writes ``runs.parquet``,
  ``summary.json`` (failure rates with 95 % Wilson intervals, figure quantiles, the verdict) and
  ``plots/`` into a folder it can resume;
* the design file's ``[sweep]`` section is :mod:`petal.design.sweep`;
* :func:`run_inputs` and :func:`replay_design`: what run i used, to replay it alone;
* :func:`wilson_interval`: the interval the rates are reported with.
"""

from ..verification.verdicts import wilson_interval
from .replay import replay_design, run_inputs
from .runner import SweepResult, run_sweep
from .sampling import RunInputs

__all__ = ["RunInputs", "SweepResult", "replay_design", "run_inputs", "run_sweep",
           "wilson_interval"]

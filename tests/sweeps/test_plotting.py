"""Sweep plots: PNG files, one panel per figure and per sampled parameter."""

import numpy as np
import pyarrow as pa

from petal.sweeps import plotting
from petal.sweeps.plotting import cdf_figure, sampled_parameters, worst_figure, write_plots

from .fakes import reference_spec as spec


def test_plots_are_pngs(reference, tmp_path):
    paths = write_plots(reference.table, spec(), tmp_path / "plots")
    assert [p.name for p in paths] == ["cdf.png", "worst.png"]
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in paths)


def test_panels(reference):
    figures = plotting.main_figures(reference.table)
    assert figures[:2] == ["min_distance", "peak_torque"]
    assert len(cdf_figure(reference.table).axes) == len(figures)
    params = sampled_parameters(reference.table, spec())
    assert list(params) == ["gains.delta", "gains.switching (sat, sign, tanh)",
                            "max |plant.mass error|", "initial.min_distance"]
    assert set(params["gains.switching (sat, sign, tanh)"]) == {0.0, 1.0, 2.0}
    assert len(worst_figure(reference.table, spec()).axes) == 4


def test_large_sweeps_draw_every_failed_run_and_a_sample_of_the_rest(monkeypatch):
    monkeypatch.setattr(plotting, "MAX_POINTS", 50)
    failed = np.zeros(500, dtype=bool)
    failed[::25] = True
    shown = plotting._subsample(failed)
    assert shown.sum() == 50 and shown[failed].all()
    t = pa.table({"run": np.arange(3), "passed": [True, False, True],
                  "x": [np.nan] * 3})
    assert plotting.main_figures(t) == []
    assert worst_figure(t, spec(vary={})).axes

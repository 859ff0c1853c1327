"""Pictures of a sweep (matplotlib, no pyplot: safe on headless machines and in notebooks).

* :func:`cdf_figure`: the empirical CDF of each figure over the runs;
* :func:`worst_figure`: the primary figure (``min_distance`` when there is one) against each
  sampled parameter, failed runs marked: where in parameter space the bad runs live.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from .._io import atomic_write_bytes
from ..design.sweep import SweepSpec
from .summary import figure_columns

MAX_PANELS = 12
MAX_POINTS = 20_000
PREFERRED = ("min_distance", "peak_torque")


def main_figures(table) -> list[str]:
    """Figure columns with at least one finite value, ``min_distance`` and ``peak_torque``
    first, at most :data:`MAX_PANELS`."""
    names = [n for n in figure_columns(table)
             if np.isfinite(table[n].to_numpy(zero_copy_only=False)).any()]
    ordered = [n for n in PREFERRED if n in names] + [n for n in names if n not in PREFERRED]
    return ordered[:MAX_PANELS]


def cdf_figure(table, figures: list[str] | None = None):
    """A matplotlib Figure with one empirical-CDF panel per figure."""
    from matplotlib.figure import Figure

    names = main_figures(table) if figures is None else figures
    fig = _grid(Figure, len(names))
    for ax, name in zip(fig.axes, names, strict=False):
        values = np.sort(_finite(table[name]))
        ax.step(values, np.arange(1, len(values) + 1) / max(len(values), 1), where="post")
        ax.set_xlabel(name)
        ax.set_ylabel("fraction of runs ≤ x")
        ax.locator_params(axis="x", nbins=5)
        ax.grid(alpha=0.3)
    fig.suptitle(f"{table.num_rows} runs: empirical CDFs")
    return fig


def sampled_parameters(table, spec: SweepSpec) -> dict[str, np.ndarray]:
    """x values per run: each varied design key (categories as indices), each plant parameter
    as the largest |relative error| over the robots, and ``initial.min_distance``."""
    out: dict[str, np.ndarray] = {}
    for key in spec.design_keys:
        values = table[key].to_pylist()
        if all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
            out[key] = np.asarray(values, dtype=float)
        else:
            labels = sorted({str(v) for v in values})
            out[f"{key} ({', '.join(labels)})"] = np.array([labels.index(str(v)) for v in values],
                                                         dtype=float)
    for key in spec.plant_keys:
        columns = [n for n in table.column_names if n.startswith(f"{key}[")]
        if columns:
            errors = np.column_stack([table[c].to_numpy() for c in columns])
            out[f"max |{key} error|"] = np.abs(errors).max(axis=1)
    if "initial.min_distance" in table.column_names:
        out["initial.min_distance"] = table["initial.min_distance"].to_numpy()
    return out


def worst_figure(table, spec: SweepSpec, figure: str | None = None):
    """The primary figure against each sampled parameter; failed runs in red (at most
    :data:`MAX_POINTS` runs drawn: every failed one first)."""
    from matplotlib.figure import Figure

    names = main_figures(table)
    figure = figure or (names[0] if names else None)
    params = sampled_parameters(table, spec)
    fig = _grid(Figure, max(len(params), 1))
    if figure is None or not params:
        fig.axes[0].text(0.5, 0.5, "nothing to plot", ha="center", va="center")
        return fig
    y = table[figure].to_numpy(zero_copy_only=False).astype(float)
    failed = ~table["passed"].to_numpy(zero_copy_only=False).astype(bool)
    shown = _subsample(failed)
    for ax, (label, x) in zip(fig.axes, params.items(), strict=False):
        ok = shown & ~failed
        bad = shown & failed
        ax.scatter(x[ok], y[ok], s=6, color="0.6", label="passed", rasterized=True)
        ax.scatter(x[bad], y[bad], s=14, color="tab:red", marker="x", label="failed")
        ax.set_xlabel(label)
        ax.set_ylabel(figure)
        ax.grid(alpha=0.3)
    fig.axes[0].legend(loc="best", fontsize="small")
    fig.suptitle(f"{int(failed.sum())} of {table.num_rows} runs failed: {figure} against the "
                 "sampled parameters")
    return fig


def write_plots(table, spec: SweepSpec, directory: str | Path) -> list[Path]:
    """``cdf.png`` and ``worst.png`` in ``directory`` (created), each written atomically."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    written = []
    for name, fig in (("cdf.png", cdf_figure(table)), ("worst.png", worst_figure(table, spec))):
        buffer = io.BytesIO()
        fig.savefig(buffer, format="png", dpi=110)
        written.append(atomic_write_bytes(directory / name, buffer.getvalue()))
    return written


def _grid(Figure, panels: int):
    cols = min(3, max(panels, 1))
    rows = -(-max(panels, 1) // cols)
    width, height = max(4.2 * cols, 7.0), 3.2 * rows + 0.4
    fig = Figure(figsize=(width, height))
    # fixed margins in inches: a constrained layout costs about a second per figure
    fig.subplots_adjust(left=0.75 / width, right=1 - 0.2 / width, bottom=0.6 / height,
                        top=1 - 0.65 / height, wspace=0.75 * cols / width,
                        hspace=0.9 * rows / height)
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax in axes[panels:]:
        fig.delaxes(ax)
    return fig


def _finite(column) -> np.ndarray:
    values = column.to_numpy(zero_copy_only=False).astype(float)
    return values[np.isfinite(values)]


def _subsample(failed: np.ndarray) -> np.ndarray:
    shown = np.ones(len(failed), dtype=bool)
    if len(failed) <= MAX_POINTS:
        return shown
    rng = np.random.default_rng(0)
    budget = max(MAX_POINTS - int(failed.sum()), 0)
    passed = np.flatnonzero(~failed)
    shown[:] = False
    shown[failed] = True
    shown[rng.choice(passed, size=min(budget, len(passed)), replace=False)] = True
    return shown

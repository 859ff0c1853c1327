"""Figures of a cross-check (:class:`petal.crosscheck.agreement.Agreement`), matplotlib: the two
plants' paths, their formation errors per level, and the engine's wheel slip beside the
traction ratio Petal's plant asks of the floor. ``petal crosscheck --plot DIR`` writes them."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from .._escape import safe_file_stem
from ..apps.plots import save
from ..verification.traction import run_traction
from .agreement import Agreement

ENGINE, PETAL = "MuJoCo", "Petal's plant"


def paths(agreement: Agreement):
    """Every robot's path on both plants (engine solid, Petal's plant dashed)."""
    fig, ax = plt.subplots(figsize=(7, 6))
    cmap = plt.get_cmap("tab10")
    e, p = agreement.engine.run, agreement.lagrangian.run
    group = e.design.topology.group_of_robot()
    for i in range(e.design.n_robots):
        colour = cmap(group[i] % 10)
        ax.plot(e.X[:, 2 * i], e.X[:, 2 * i + 1], color=colour, lw=1.2,
                label=ENGINE if i == 0 else None)
        ax.plot(p.X[:, 2 * i], p.X[:, 2 * i + 1], "--", color="k", lw=0.6,
                label=PETAL if i == 0 else None)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"paths (largest difference {agreement.max_position_difference:.3g} m)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def formation_errors(agreement: Agreement):
    """‖e_k(t)‖ per level on both plants (log scale)."""
    fig, ax = plt.subplots(figsize=(8, 4))
    cmap = plt.get_cmap("tab10")
    for k, lv in enumerate(agreement.levels):
        for run, style, who in ((agreement.engine.run, "-", ENGINE),
                                (agreement.lagrangian.run, "--", PETAL)):
            norm = np.linalg.norm(run.level(lv.name)["e"], axis=1)
            ax.semilogy(run.t, np.maximum(norm, 1e-12), style, color=cmap(k), lw=1,
                        label=f"{lv.name}, {who}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("‖e_k‖ [m]")
    ax.set_title("formation error per level")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    return fig


def slip_and_traction(agreement: Agreement):
    """Above, the engine's largest wheel slip at each sample; below, the largest traction ratio
    Petal's plant asks of a wheel (1: all the floor gives)."""
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    e, p = agreement.engine.run, agreement.lagrangian.run
    slip = e.meta["engine"]["per_sample"]
    top.semilogy(e.t[:len(slip)], np.maximum(slip, 1e-9), lw=0.8)
    top.axhline(agreement.wheel_slip["threshold"], color="crimson", ls="--", lw=0.8,
                label="slipping")
    top.set_ylabel("wheel slip [m/s]")
    top.set_title(f"{ENGINE}'s wheel slip, {PETAL}'s traction")
    top.legend(fontsize=8)
    bottom.semilogy(p.t, run_traction(p), lw=0.8)
    bottom.axhline(1.0, color="crimson", ls="--", lw=0.8, label="μ m g/2")
    bottom.set_ylabel("traction ratio ρ")
    bottom.set_xlabel("t [s]")
    bottom.legend(fontsize=8)
    for ax in (top, bottom):
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    return fig


def write_figures(agreement: Agreement, folder: str | Path) -> list[Path]:
    """Save every figure as PNG in ``folder``; returns the paths."""
    stem = safe_file_stem(agreement.design)
    return [save(fn(agreement), Path(folder) / f"{stem}-crosscheck-{name}.png")
            for name, fn in (("paths", paths), ("errors", formation_errors),
                             ("slip", slip_and_traction))]

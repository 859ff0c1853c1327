"""Figures of a run (matplotlib, headless): the paper's Figs. 3 and 5, V_k with its envelope,
torques. Every function returns a ``matplotlib.figure.Figure``; :func:`write_all` saves PNGs.

A run holds up to 10⁸ samples and a figure is a thousand pixels wide, so what is drawn is
reduced first: a time series to the minimum and maximum of every column per bucket of
:data:`BUCKETS` (uniform in the axis' own scale, log t on a log axis: :func:`drawn`), so a
one-sample spike stays visible; a path in the plane to at most :data:`PATH_POINTS` points.
"""

from __future__ import annotations

import math
from pathlib import Path

# No matplotlib.use() here: the caller's backend (Jupyter's inline, MPLBACKEND=Agg in scripts,
# matplotlib's own headless fallback) is respected.
import matplotlib.pyplot as plt
import numpy as np

from .._escape import one_line, safe_file_stem
from .._io import atomic_path
from ..simulation import SimulationResult

BUCKETS = 1500
"""Buckets of a drawn time series: about two per pixel of a figure's width."""
PATH_POINTS = 5000
"""Points of a drawn path in the plane."""


def drawn(t: np.ndarray, y: np.ndarray, log: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(t, y) reduced for drawing (module docstring): per bucket the minimum and the maximum
    of every column of ``y`` at the bucket's first time, and the last sample; unchanged when
    it is short. ``log``: buckets uniform in log t (t > 0)."""
    if len(t) <= 2 * BUCKETS:
        return t, y
    x = np.log(t) if log else t
    edges = np.linspace(x[0], x[-1], BUCKETS + 1)[:-1]
    starts = np.unique(np.searchsorted(x, edges, "left"))
    low = np.minimum.reduceat(y, starts, axis=0)
    high = np.maximum.reduceat(y, starts, axis=0)
    values = np.empty((2 * len(starts),) + y.shape[1:])
    values[0::2], values[1::2] = low, high
    return (np.concatenate([np.repeat(t[starts], 2), t[-1:]]),
            np.concatenate([values, y[-1:]]))


def _path(p: np.ndarray) -> np.ndarray:
    """The points of a path (rows of ``p``) drawn: a uniform stride and the last point."""
    stride = max(1, -(-len(p) // PATH_POINTS))
    return p[::stride] if (len(p) - 1) % stride == 0 else np.vstack([p[::stride], p[-1:]])


def _label(text: str) -> str:
    """Design text for a figure title: one line, and ``$`` escaped so matplotlib does not read
    it as mathtext (an unbalanced ``$`` would raise)."""
    return one_line(text).replace("$", r"\$")


def trajectories(run: SimulationResult, snapshots: int = 5):
    """Robot paths in the plane, a colour per group, a marker per robot, formation snapshots
    along the path (cf. the paper's Fig. 3)."""
    d = run.design
    fig, ax = plt.subplots(figsize=(8, 6))
    group = d.topology.group_of_robot()
    cmap = plt.get_cmap("tab10")
    markers = "o^sDv<>ph*"
    n = d.n_robots
    idx = np.linspace(0, len(run.t) - 1, snapshots).astype(int)
    for i in range(n):
        colour = cmap(group[i] % 10)
        path = _path(run.X[:, 2 * i:2 * i + 2])
        ax.plot(path[:, 0], path[:, 1], color=colour, lw=0.8, alpha=0.7)
        member = i - d.topology.groups[group[i]].first_robot
        ax.plot(run.X[idx, 2 * i], run.X[idx, 2 * i + 1], markers[member % len(markers)],
                color=colour, ms=5)
    for k in idx:
        for g, node in enumerate(d.topology.groups):
            pts = run.X[k].reshape(n, 2)[node.first_robot:node.first_robot + node.n_robots]
            if len(pts) > 2:
                ring = np.vstack([pts, pts[:1]])
                ax.plot(ring[:, 0], ring[:, 1], color=cmap(g % 10), lw=0.6, alpha=0.5)
    zc = np.array([np.broadcast_to(e.evaluate(run.t, "numpy"), run.t.shape)
                   for e in d.trajectory]).T
    zc = _path(zc)
    ax.plot(zc[:, 0], zc[:, 1], "k--", lw=1, label="desired centroid $z_{cd}(t)$")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{_label(d.name)}: trajectories, snapshots at t = "
                 + ", ".join(f"{run.t[k]:.3g}" for k in idx) + " s")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return fig


def shape_errors(run: SimulationResult):
    """‖e_k‖ of every level against time on a log time axis (cf. the paper's Fig. 5)."""
    fig, axes = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    t = np.maximum(run.t, run.dt)
    for lv in run.design.topology.levels:
        data = run.level(lv.name)
        if data["e"].shape[1] == 0:
            continue
        axes[0].semilogx(*drawn(t, np.linalg.norm(data["e"], axis=1), log=True),
                         label=f"‖e‖ {lv.name}")
        axes[1].loglog(*drawn(t, np.abs(data["s"]).max(axis=1) + 1e-16, log=True),
                       label=f"max|s| {lv.name}")
    axes[0].set_ylabel("‖e_k‖ [m]")
    axes[1].set_ylabel("max_i |s_k,i| [m/s]")
    axes[1].set_xlabel("t [s] (log)")
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_title(f"{_label(run.design.name)}: errors and sliding variables per level")
    fig.tight_layout()
    return fig


def lyapunov(run: SimulationResult):
    """V_k(t) = ½‖s_k‖² with the comparison envelope (√V_k(0) − δ_k t/(√2 ε_k))²."""
    fig, ax = plt.subplots(figsize=(8, 5))
    t = np.maximum(run.t, run.dt)
    for lv, g in zip(run.design.topology.levels, run.design.level_gains(), strict=True):
        V = run.level(lv.name)["V"]
        line, = ax.loglog(*drawn(t, V + 1e-16, log=True), label=f"V {lv.name}")
        env = np.clip(math.sqrt(V[0]) - g.reaching_rate * run.t / math.sqrt(2), 0, None) ** 2
        ax.loglog(*drawn(t, env + 1e-16, log=True), "--", color=line.get_color(), lw=1,
                  label=f"envelope {lv.name}, T* = {math.sqrt(2 * V[0]) / g.reaching_rate:.3g} s")
    ax.set_ylim(1e-10, None)
    ax.set_xlabel("t [s] (log)")
    ax.set_ylabel("V_k")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{_label(run.design.name)}: Lyapunov functions and finite-time envelopes")
    fig.tight_layout()
    return fig


def torques(run: SimulationResult):
    """Wheel torques of every robot against time; a velocity design's commands U (the twist
    (v, ω) or the wheel speeds) in their place."""
    fig, ax = plt.subplots(figsize=(8, 4))
    t = np.maximum(run.t, run.dt)
    ax.semilogx(*drawn(t, run.U, log=True), lw=0.5)
    ax.set_xlabel("t [s] (log)")
    peak = np.abs(run.U).max()
    interface = run.design.actuation.interface
    if interface == "twist":
        ax.set_ylabel("v [m/s], ω [rad/s]")
        title = f"twist commands (v, ω) (peak |U| {peak:.3g})"
    elif interface == "wheel_speed":
        ax.set_ylabel("ω_r, ω_l [rad/s]")
        title = f"wheel-speed commands (peak {peak:.3g} rad/s)"
    else:
        ax.set_ylabel("τ [N m]")
        title = f"wheel torques (peak {peak:.3g} N m)"
    ax.set_title(f"{_label(run.design.name)}: {title}")
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    return fig


def compare_runs(runs: dict[str, SimulationResult], min_distance: float | None = None):
    """Paths of each run side by side (closest pair highlighted) and, below, the distance of
    every run's closest pair against time: e.g. a crossing with and without the potential."""
    from ..verification import min_pair_distance

    fig = plt.figure(figsize=(4.5 * len(runs), 7.5))
    grid = fig.add_gridspec(2, len(runs), height_ratios=[2.2, 1])
    dist_ax = fig.add_subplot(grid[1, :])
    cmap = plt.get_cmap("tab10")
    for col, (label, run) in enumerate(runs.items()):
        d, n = run.design, run.design.n_robots
        ax = fig.add_subplot(grid[0, col])
        group = d.topology.group_of_robot()
        dmin, (i, j), _ = min_pair_distance(run.X)
        p = run.X.reshape(len(run.t), n, 2)
        k = int(np.argmin(np.linalg.norm(p[:, i] - p[:, j], axis=1)))
        for r in range(n):
            path = _path(p[:, r])
            ax.plot(path[:, 0], path[:, 1], color=cmap(group[r] % 10), lw=0.9)
            ax.plot(*p[0, r], "o", color=cmap(group[r] % 10), ms=4)
            ax.plot(*p[-1, r], "s", color=cmap(group[r] % 10), ms=4)
        for r in (i, j):
            ax.add_patch(plt.Circle(p[k, r], dmin / 2, fill=False, color="crimson", lw=1.2))
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"{label}: min distance {dmin:.3g} m\n(robots {i + 1}, {j + 1} at "
                     f"t = {run.t[k]:.3g} s)", fontsize=9)
        ax.set_xlabel("x [m]")
        if col == 0:
            ax.set_ylabel("y [m]")
        dist_ax.plot(*drawn(run.t, np.linalg.norm(p[:, i] - p[:, j], axis=1)), color=cmap(col),
                     label=f"{label}: robots {i + 1}-{j + 1}")
    fig.suptitle("● start, ■ end, red circles: the closest approach", fontsize=9)
    if min_distance:
        dist_ax.axhline(min_distance, color="k", ls="--", lw=0.8, label="verify.min_distance")
    dist_ax.set_yscale("log")
    dist_ax.set_xlabel("t [s]")
    dist_ax.set_ylabel("closest pair distance [m]")
    dist_ax.grid(True, which="both", alpha=0.3)
    dist_ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def save(fig, path: str | Path) -> Path:
    """Save ``fig`` as PNG (written whole, then renamed) and close it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110, format="png")
    finally:
        plt.close(fig)
    return path


DRAWN_LIMIT = 1e100
"""Values beyond ±this (or not finite) are left out of the figures: a run that diverged or
overflowed would otherwise overflow the axes' limits; its lines stop where it leaves them."""


def drawable(run: SimulationResult) -> SimulationResult:
    """A copy of ``run`` with every recorded value beyond ±:data:`DRAWN_LIMIT` or not finite
    replaced by NaN (which matplotlib leaves out)."""
    import dataclasses

    def clean(values):
        return None if values is None else np.where(np.abs(values) <= DRAWN_LIMIT, values,
                                                    np.nan)

    names = ("X", "Xdot", "theta", "thetadot", "U", "e", "edot", "s", "potential",
             "potential_rate", "U_samples")
    with np.errstate(invalid="ignore"):
        return dataclasses.replace(run, **{k: clean(getattr(run, k)) for k in names})


def write_all(run: SimulationResult, folder: str | Path, progress: bool = False) -> list[Path]:
    """Save every figure as PNG in ``folder`` (``progress``: a line per figure on stderr);
    returns the paths."""
    from ..progress import Phase

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    run = drawable(run)
    out = []
    for name, fn in (("trajectories", trajectories), ("shape_errors", shape_errors),
                     ("lyapunov", lyapunov), ("torques", torques)):
        path = folder / f"{safe_file_stem(run.design.name)}-{name}.png"
        with Phase(f"plot {run.design.name}: drawing {name}", progress):
            out.append(save(fn(run), path))
    return out

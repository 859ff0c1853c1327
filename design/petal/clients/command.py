"""``petal robotarium DESIGN``: run a design on the Robotarium simulator (docs/robotarium.md).

Progress lines on stderr every 10 simulated seconds, the simulator's error counts and the final
world-frame formation error on stdout, ``--plot DIR`` a figure (the controlled points' paths,
their discs at the end, the slots, the arena; the formation error over time), ``--json FILE``
the figures. Exit 0 when the simulator reports no boundary, collision or actuator error and the
final formation error is below 1 cm, 1 otherwise, 2 for bad input (a torque design, a missing
simulator, a bad seed).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from .._escape import safe_file_stem
from .._io import atomic_write_bytes
from ..errors import DesignError
from . import robotarium as rc


def figure(run: rc.RobotariumRun, design):
    """The run's figure: paths and final discs of the controlled points with their slots in
    the arena (left), the world-frame formation error over time (right, log scale)."""
    import matplotlib.pyplot as plt  # the caller's backend (no matplotlib.use: see apps.plots)

    from ..verification.world import slots as formation_slots

    fig, (ax, err_ax) = plt.subplots(1, 2, figsize=(12, 4.6),
                                     gridspec_kw={"width_ratios": [1.6, 1]})
    x_min, x_max, y_min, y_max = rc.ARENA
    ax.add_patch(plt.Rectangle((x_min, y_min), x_max - x_min, y_max - y_min, fill=False,
                               lw=1.2))
    slots = formation_slots(design, run.t[-1:])[0]
    group = np.zeros(design.n_robots, int)
    for k, node in enumerate(design.topology.groups):
        group[node.first_robot:node.first_robot + node.n_robots] = k
    colours = plt.cm.tab10(group % 10)
    for i in range(design.n_robots):
        ax.plot(run.points[:, i, 0], run.points[:, i, 1], color=colours[i], lw=0.7)
        ax.add_patch(plt.Circle(run.points[-1, i], design.robots[i].radius, color=colours[i],
                                alpha=0.35))
        ax.plot(*slots[i], "x", color=colours[i], ms=5)
    ax.set(xlim=(x_min - 0.1, x_max + 0.1), ylim=(y_min - 0.1, y_max + 0.1), aspect="equal",
           xlabel="x [m]", ylabel="y [m]",
           title=f"{run.design_name} on the Robotarium simulator: "
                 + ", ".join(f"{k} {run.errors[k]}" for k in rc.ERROR_KINDS))
    err_ax.semilogy(run.t, np.maximum(run.formation_error, 1e-9))
    err_ax.axhline(run.tolerance, color="k", ls="--", lw=0.8, label=f"{run.tolerance:g} m")
    err_ax.set(xlabel="t [s]", ylabel="formation error [m]",
               title="max over robots of ‖p_i − slot_i‖ (world frame)")
    err_ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def write_figure(run: rc.RobotariumRun, design, folder: str | Path) -> Path:
    from ..apps.plots import save

    return save(figure(run, design), Path(folder) / f"{safe_file_stem(design.name)}-robotarium.png")


def run_command(args: argparse.Namespace, load) -> int:
    design = load(args.design, args.set)
    if args.seed is not None and not 0 <= args.seed < 2**32:
        raise DesignError(f"--seed: must be in [0, 2^32), got {args.seed}")
    rc.check_design(design)
    rc.simulator()                    # a missing extra is refused before anything is built
    poses = None if args.seed is None else rc.arena_start(design, args.seed)

    def progress(line: str) -> None:
        if not args.quiet:
            print(line, file=sys.stderr, flush=True)

    run = rc.run(design, poses=poses, t_final=args.t_final, progress=progress)
    print(run.summary())
    if args.json:
        atomic_write_bytes(Path(args.json), json.dumps(run.to_dict(), indent=2).encode())
    if args.plot:
        from ..progress import Phase

        with Phase(f"robotarium {design.name}: drawing the figure", not args.quiet):
            path = write_figure(run, design, args.plot)
        print(f"figure: {path}")
    return 0 if run.passed else 1


def add_parser(sub, command, load) -> None:
    """``petal robotarium``, registered through the CLI's ``command(sub, func, name, …)``."""
    p = command(sub, lambda args: run_command(args, load), "robotarium",
                help="run a velocity design (robot.interface twist) on the Robotarium "
                     "simulator; exit 1 on a simulator error or a final formation error ≥ 1 cm")
    p.add_argument("design", help="preset name or path to a TOML design file")
    p.add_argument("--seed", type=int, help="start from seeded random poses in the arena "
                   "(default: the design's [simulation.initial])")
    p.add_argument("--t-final", type=float, help="override simulation.t_final")
    p.add_argument("--plot", metavar="DIR", help="write <name>-robotarium.png into DIR")
    p.add_argument("--json", metavar="FILE", help="write the run's figures as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a design-file key first (as for verify); repeatable")

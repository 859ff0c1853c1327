"""The engine's command line: ``petal crosscheck DESIGN --engine mujoco`` and the ``--friction``
option of ``petal envelope`` (docs/cli.md).

Exit codes of ``crosscheck``: 0 the plants agree and every required check on the engine
passed, 1 they disagree or a check failed, 2 bad input or MuJoCo missing (one line saying how
to install it).
"""

from __future__ import annotations

import argparse
import functools
import sys
from collections.abc import Callable

from ..errors import DesignError


def add_parser(subparsers, load: Callable) -> argparse.ArgumentParser:
    """Register ``crosscheck`` on the ``petal`` command's subparsers; ``load(name, overrides)``
    reads the design with its ``--set`` overrides (:func:`petal.apps.cli.load_with_overrides`)."""
    p = subparsers.add_parser(
        "crosscheck", help="run the design on a physics engine (MuJoCo: wheel contact and "
                           "friction) and on Petal's own plant, and compare; exit 1 if they "
                           "disagree or a check fails on the engine")
    p.add_argument("design", help="preset name or path to a TOML design file")
    p.add_argument("--engine", choices=["mujoco"], default="mujoco",
                   help="the physics engine (pip install 'petal[mujoco]')")
    p.add_argument("--t-final", type=float, help="override simulation.t_final [s]")
    p.add_argument("--json", metavar="FILE", help="write the agreement report as JSON")
    p.add_argument("--plot", metavar="DIR", help="write PNG figures into DIR")
    p.add_argument("--quiet", action="store_true", help="no progress report")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a design-file key first (as for verify); repeatable")
    p.set_defaults(func=functools.partial(run_command, load=load))
    return p


def run_command(args: argparse.Namespace, load: Callable) -> int:
    """``petal crosscheck``: the agreement report (:mod:`petal.crosscheck.agreement`)."""
    from ..engine.dependency import mujoco_module
    from .agreement import crosscheck

    mujoco_module()   # the optional extra, or one line saying how to install it
    design = load(args.design, args.set)
    if args.t_final is not None and not args.t_final > 0:
        raise DesignError(f"--t-final: must be > 0, got {args.t_final}")
    result = crosscheck(design, t_final=args.t_final, progress=not args.quiet)
    print(result)
    if args.json:
        result.write_json(args.json)
    if args.plot:
        from .figures import write_figures

        for path in write_figures(result, args.plot):
            print(f"wrote {path}", file=sys.stderr)
    if not result.passed:
        print(f"petal crosscheck: FAILED: {', '.join(result.failed())}", file=sys.stderr)
    return 0 if result.passed else 1


def add_friction_option(p: argparse.ArgumentParser) -> None:
    """``petal envelope --friction``."""
    p.add_argument("--friction", action="store_true",
                   help="instead, the smallest robot.friction μ at which verify passes on the "
                        "MuJoCo plant (petal[mujoco]); exit 1 if none does")


def friction_quantities(args: argparse.Namespace, quantities: tuple[str, ...]
                        ) -> tuple[str, ...]:
    """The envelope's quantities: friction alone with ``--friction`` (not with ``--only``)."""
    from ..verification.envelope import FRICTION

    if not args.friction:
        return quantities
    if args.only:
        raise DesignError("--friction: the friction envelope searches μ alone; leave out --only")
    return (FRICTION,)

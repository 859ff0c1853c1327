"""The Cortex-M4F target's command line: ``petal target-check`` and ``petal resources``
(docs/cli.md). Exit codes of ``target-check``: 0 every check passed, 1 one failed, 2 bad
input."""

from __future__ import annotations

import argparse
import sys

from ..codegen.options import FORMS


def target_check_command(args: argparse.Namespace) -> int:
    from ..design import load
    from . import target_check

    design = load(args.design)
    report = target_check(design, n_trajectory=args.trajectory_states,
                          n_random=args.random_states, folder=args.keep, force=args.force,
                          progress=not args.quiet, onboard=args.onboard, form=args.form)
    print(report)
    if args.json:
        report.write_json(args.json)
    if not report.passed:
        failed = ", ".join(c["name"] for c in report.failed())
        print(f"petal target-check: FAILED: {failed}", file=sys.stderr)
    return 0 if report.passed else 1


def resources_command(args: argparse.Namespace) -> int:
    from .._io import atomic_write_text, dumps_json
    from ..design import load
    from ..errors import DesignError
    from . import markdown_table, resources
    from .report import flash_table

    if args.onboard and args.form:
        raise DesignError("--form: the central controller's firmware; --onboard builds the "
                          "per-robot step")
    designs = [load(name) for name in args.designs]
    if args.onboard:
        from .onboard_resources import onboard_resources, onboard_table

        rows = [onboard_resources(design, progress=not args.quiet) for design in designs]
        print(onboard_table(rows))
    else:
        rows = [resources(design, progress=not args.quiet, form=args.form or "straight")
                for design in designs]
        print(markdown_table(rows))
        if args.form:   # the flash of each form's parts, and the fit on the board
            print()
            print(flash_table(rows))
    if args.json:
        atomic_write_text(args.json, dumps_json(rows))
    return 0


def add_parsers(sub, design_command, command) -> None:
    """Register ``target-check`` and ``resources`` on the ``petal`` command's subparsers
    (``design_command`` and ``command`` are :mod:`petal.apps.cli`'s sub-command makers)."""
    p = design_command(sub, target_check_command, "target-check",
                 help="run the float controller on an emulated Cortex-M4F and compare with the "
                      "host; exit 1 if a check fails")
    p.add_argument("--json", metavar="FILE", help="write the report as JSON")
    p.add_argument("--trajectory-states", type=int, default=150,
                   help="states sampled from a simulated run (default 150)")
    p.add_argument("--random-states", type=int, default=100,
                   help="random states around the formation (default 100)")
    p.add_argument("--keep", metavar="DIR", help="keep the firmware build in DIR")
    p.add_argument("--onboard", action="store_true",
                   help="also run the per-robot step (petal generate --onboard) on the same "
                        "states, every robot, its inbox filled with the host's packets")
    p.add_argument("--force", action="store_true",
                   help="write into a non-empty --keep DIR that is not a previous firmware "
                        "output (never over a file Petal did not write)")
    p.add_argument("--form", choices=FORMS, default="straight",
                   help="the controller's C in the firmware: the CasADi law unrolled "
                        "(straight, the default), loops over constant tables around small "
                        "kernels (structured) or structured from "
                        "petal.codegen.structured_c.CROSSOVER robots (auto)")
    p.add_argument("--quiet", action="store_true", help="no progress report")
    p = command(sub, resources_command, "resources",
                 help="flash, RAM, stack, heap and instructions per control call on the "
                      "Cortex-M4F, as a Markdown table")
    p.add_argument("designs", nargs="+", metavar="DESIGN",
                   help="preset names or paths to TOML design files")
    p.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    p.add_argument("--onboard", action="store_true",
                   help="the per-robot step instead: flash (code, tables), RAM, stack and "
                        "instructions per step for the design and teams of 9, 50 and 200")
    p.add_argument("--form", choices=FORMS,
                   help="build the controller's C in this form (straight, structured, auto; "
                        "default straight) and add a table of its flash: the controller's "
                        "code, its tables, the rest, instructions per robot and the fit on "
                        "the board")
    p.add_argument("--quiet", action="store_true", help="no progress report")

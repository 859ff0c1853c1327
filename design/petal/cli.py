"""The ``petal`` command line: check, derive, simulate, verify, generate, build.

Exit codes: 0 success (every required check holds), 1 a verification check failed, 2 bad input
(one line on stderr naming the problem, no traceback).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from .errors import DesignError

LATEX_MAX_ROBOTS = 12


def _cmd_check(args: argparse.Namespace) -> int:
    from .design import load

    design = load(args.design)
    print(summary(design))
    return 0


def summary(design) -> str:
    """The text `petal check` prints."""
    topo = design.topology
    lines = [f"design      {design.name}" + (f"  ({design.description})"
                                              if design.description else ""),
             f"robots      {design.n_robots}",
             f"groups      {len(topo.groups)} (sizes {[g.n_robots for g in topo.groups]})",
             f"levels      {len(topo.levels)} (tree depth {topo.depth})",
             f"transform   {design.source.get('topology', {}).get('transform', 'jacobi')}, "
             f"cond(Phi_M) = {design.cbt.condition_number():.6g}"]
    for level, g in zip(topo.levels, design.level_gains(), strict=True):
        label = {"intra": "Z_s", "inter": "Z_r", "centroid": "z_c"}.get(level.name, "Z")
        lines.append(f"  {level.name:<10} {label} size {2 * level.size:<5} "
                     f"lambda {g.lam:<8.4g} delta {g.delta:<8.4g} eps {g.epsilon:<8.4g} "
                     f"K=delta/eps {g.reaching_rate:.4g}")
    lines.append(f"switching   {design.gains.switching}"
                 + (f" (boundary layer {design.gains.boundary_layer})"
                    if design.gains.switching != "sign" else ""))
    lines.append(f"controller  {design.symbolic.n_operations} operations (CasADi SX "
                 "instructions)")
    return "\n".join(lines)


def _cmd_derive(args: argparse.Namespace) -> int:
    from .design import load

    design = load(args.design)
    if args.latex:
        if design.n_robots > LATEX_MAX_ROBOTS:
            raise DesignError(f"{args.design}: --latex is for small designs "
                              f"(≤ {LATEX_MAX_ROBOTS} robots), this one has {design.n_robots}")
        from .symbolic import latex_blocks

        print(latex_blocks(design))
    else:
        print(design.controller)
        print(f"{design.symbolic.n_operations} operations")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="petal", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("check", help="load a design and print its summary")
    p.add_argument("design", help="preset name or path to a TOML design file")
    p.set_defaults(func=_cmd_check)
    p = sub.add_parser("derive", help="derive the controller; --latex prints P and R")
    p.add_argument("design")
    p.add_argument("--latex", action="store_true", help="print the P and R blocks as LaTeX")
    p.set_defaults(func=_cmd_derive)
    for register in _EXTRA_COMMANDS:
        register(sub)
    return parser


_EXTRA_COMMANDS: list = []


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except DesignError as exc:
        print(f"petal: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `petal derive ... | head`
        return 0
    except KeyboardInterrupt:
        print("petal: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

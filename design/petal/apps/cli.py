"""The ``petal`` command line: check, derive, simulate, verify, envelope, crosscheck, sweep,
generate, build, target-check, resources, robotarium, presets.

Exit codes: 0 success (every required check holds), 1 a verification check failed, 2 bad input
(one line on stderr naming the problem, no traceback), 3 an internal error (one line naming the
command; ``petal --debug …`` prints the traceback too).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from .._escape import one_line
from ..errors import DesignError, PetalError

LATEX_MAX_ROBOTS = 12
DESIGN_HELP = "preset name or path to a TOML design file"
GENERATED_KIND = "generated-c"
"""The kind recorded in the marker of a ``petal generate -o DIR`` folder."""
DESCRIPTION = ("Petal derives sliding-mode formation controllers for teams of wheeled robots "
               "organised in groups, emits heap-free C99, compiles it with its C runtime, "
               "simulates the closed loop and verifies what the theory promises.")
EPILOG = ("Exit codes: 0 success, 1 a verification check failed, 2 bad input (one line on "
          "stderr), 3 an internal error (one line; --debug shows the traceback). "
          "`petal presets` lists the built-in designs; `petal COMMAND --help` tells "
          "more.")


def _cmd_check(args: argparse.Namespace) -> int:
    from ..codegen.measuring import measuring_form
    from ..design import check_warnings, load
    from ..target.budget import budget_warning

    design = load(args.design)
    print(design.summary())
    warning, structured = budget_warning(design), measuring_form(design, None) == "structured"
    for line in [*check_warnings(design, structured), *([warning] if warning else [])]:
        print(f"petal check: warning: {one_line(line)}", file=sys.stderr)
    return 0


def _cmd_presets(args: argparse.Namespace) -> int:
    from ..design import load, preset_names

    names = preset_names()
    width = max(map(len, names))
    for name in names:
        print(f"{name:<{width}}  {load(name).description}")
    return 0


def _cmd_derive(args: argparse.Namespace) -> int:
    from ..design import load

    design = load(args.design)
    if args.latex:
        if design.n_robots > LATEX_MAX_ROBOTS:
            raise DesignError(f"{args.design}: --latex is for small designs "
                              f"(≤ {LATEX_MAX_ROBOTS} robots), this one has {design.n_robots}")
        from ..law.symbolic import latex_blocks

        print(latex_blocks(design))
    else:
        print(design.controller)
        print(f"{design.symbolic.n_operations} operations")
    return 0


def _backend_argument(p: argparse.ArgumentParser, more: str = "") -> None:
    p.add_argument("--backend", choices=["auto", "casadi", "c"], default="auto",
                   help="auto (default): c when a C compiler (cc) is on PATH, else casadi with "
                        "a one-line notice; c (compiled runtime); casadi (Python, slower)" + more)


def _simulation_args(p: argparse.ArgumentParser, backend_more: str = "") -> None:
    p.add_argument("design", help=DESIGN_HELP)
    p.add_argument("--t-final", type=float, help="override simulation.t_final [s]")
    _backend_argument(p, backend_more)
    p.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    p.add_argument("--plot", metavar="DIR", help="write PNG figures into DIR")
    p.add_argument("--quiet", action="store_true", help="no progress report")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a design-file key, e.g. --set potential.enabled=false "
                        "(VALUE is read as a TOML value, else as a string); repeatable")


def load_with_overrides(name: str, overrides: Sequence[str]):
    """:func:`petal.design.loader.load_with_overrides` (``--set``), for scripts and notebooks."""
    from ..design.loader import load_with_overrides as load

    return load(name, overrides)


def _positive(value: float | None, what: str) -> None:
    if value is not None and not value > 0:
        raise DesignError(f"{what}: must be > 0, got {value}")


def _cmd_simulate(args: argparse.Namespace) -> int:

    import numpy as np

    from .._io import atomic_write_text, dumps_json
    from ..simulation import simulate
    from ..verification import min_pair_distance, robot_pair

    design = load_with_overrides(args.design, args.set)
    _positive(args.t_final, "--t-final")
    _positive(args.record_every, "--record-every")
    if design.network is not None:   # the onboard team over the network (docs/c-abi.md)
        from ..simulation.network_report import network_figures

        if args.npz:   # the onboard run, recorded as the sampled loop's
            simulate(design, t_final=args.t_final, record_every=args.record_every).save(
                args.npz, np.float32 if args.npz_float32 else np.float64, not args.quiet)
        text = dumps_json(network_figures(design, args.t_final))
        print(text)
        if args.json:
            atomic_write_text(args.json, text)
        return 0
    run = simulate(design, t_final=args.t_final, backend=args.backend, progress=not args.quiet,
                   record_every=args.record_every)
    dmin, pair, _ = min_pair_distance(run.X)
    robots = robot_pair(design, pair)   # None for one robot: no distance to report
    figures = {"design": design.name, "t_final": float(run.t[-1]), "dt": run.dt,
               "backend": run.backend, "state": run.state, "wall_time": run.wall_time,
               "min_distance": dmin if robots else None,
               "min_distance_pair": list(robots) if robots else None,
               "peak_torque": float(np.abs(run.applied_samples()).max()),
               "peak_commanded_torque": float(np.abs(run.control_samples()[1]).max()),
               "control_period": run.control_period, "diverged_at": run.diverged_at,
               "constraint_drift": float(run.constraint_drift().max()),
               "final_error_inf": {lv.name: float(np.abs(run.level(lv.name)["e"][-1]).max())
                                   for lv in design.topology.levels if lv.size}}
    text = dumps_json(figures)   # strict JSON: a non-finite figure is null
    print(text)
    if args.json:
        atomic_write_text(args.json, text)
    if args.npz:
        run.save(args.npz, np.float32 if args.npz_float32 else np.float64, not args.quiet)
    if args.plot:
        from .plots import write_all

        for path in write_all(run, args.plot, not args.quiet):
            print(f"wrote {path}", file=sys.stderr)
    return 0


def _cmd_verify(args: argparse.Namespace) -> int:
    from ..sweeps.replay import replay_run
    from ..verification import check_names, verify
    from ..verification.verdicts import verify_command

    design = load_with_overrides(args.design, args.set)
    _positive(args.t_final, "--t-final")
    robots = initial = None
    if args.sweep_run:
        design, robots, initial = replay_run(design, *args.sweep_run, quiet=args.quiet)
    report = verify(design, backend=args.backend, progress=not args.quiet, t_final=args.t_final,
                    plant_robots=robots, initial=initial, record=bool(args.plot),
                    only_checks=check_names(args.only_checks, "--only-checks"),
                    skip_checks=check_names(",".join(args.skip_check) or None, "--skip-check"),
                    replay=verify_command(args))
    print(report)
    if args.json:
        report.write_json(args.json)
    if args.junit:
        report.write_junit(args.junit)
    if args.plot:
        from .plots import write_all

        for path in write_all(report.run, args.plot, not args.quiet):
            print(f"wrote {path}", file=sys.stderr)
    if not report.passed:
        failed = ", ".join(c.name for c in report.failed())
        print(f"petal verify: FAILED: {failed}", file=sys.stderr)
    return 0 if report.passed else 1


def _cmd_envelope(args: argparse.Namespace) -> int:
    from ..crosscheck.command import friction_quantities
    from ..verification.envelope import check_rtol, envelope, requested_quantities

    check_rtol(args.rtol, "--rtol")
    design = load_with_overrides(args.design, args.set)
    _positive(args.t_final, "--t-final")
    only = friction_quantities(args, requested_quantities(args.only, args.network,
                                                          args.friction))
    result = envelope(design, rtol=args.rtol, backend=args.backend, t_final=args.t_final,
                      progress=not args.quiet, quantities=only)
    print(result)
    if args.json:
        result.write_json(args.json)
    return 0 if result.passed else 1
def _cmd_generate(args: argparse.Namespace) -> int:
    from .._io import prepare_output_folder, publish_files
    from .._version import __version__
    from ..codegen import CodegenOptions, generate
    from ..design import load

    design = load(args.design)
    options = CodegenOptions(precision=args.precision, prefix=args.prefix, form=args.form)
    if args.onboard:   # the central folder and one step per robot (docs/c-abi.md)
        from ..codegen.onboard_c import generate_onboard

        code = generate_onboard(design, options,
                                age=None if design.network is None else design.network.max_age)
    else:
        code = generate(design, options)
    folder = prepare_output_folder(args.output, GENERATED_KIND, force=args.force,
                                   label=f"-o {args.output}")
    for path in publish_files(folder, GENERATED_KIND, code.folder(), __version__):
        print(path)
    return 0


def _cmd_build(args: argparse.Namespace) -> int:
    from ..codegen.host import build
    from ..design import load

    design = load(args.design)
    if args.target == "host":
        if args.onboard:
            raise DesignError("--onboard: the per-robot step is built for --target cortex-m4 "
                              "(on the host, `petal generate --onboard` and its CMake target)")
        lib = build(design, precision=args.precision or "double", out_dir=args.output,
                    force=args.force, form=None if args.form == "auto" else args.form)
        print(lib.path)
        return 0
    from ..target import build_library

    if args.precision == "double":
        raise DesignError("--precision: the cortex-m4 library is the float build "
                          "(the M4F FPU is single precision); drop --precision double")
    library = build_library(design, args.output, force=args.force, label=f"-o {args.output}",
                            onboard=args.onboard, form=args.form or "straight")
    print(library.archive)
    return 0


def _output_arguments(p: argparse.ArgumentParser, output: str, precision: str | None,
                      precision_help: str, previous: str) -> None:
    """The design, ``-o DIR``, ``--precision`` and ``--force`` of a command that writes code."""
    p.add_argument("design", help=DESIGN_HELP)
    p.add_argument("-o", "--output", required=True, metavar="DIR", help=output)
    p.add_argument("--precision", choices=["double", "float"], default=precision,
                   help=precision_help)
    p.add_argument("--force", action="store_true",
                   help=f"write into a non-empty DIR that is not a {previous} (never over a "
                        "file Petal did not write)")


def _command(sub: argparse._SubParsersAction, func, name: str,
             **kwargs) -> argparse.ArgumentParser:
    """A sub-command ``name`` run by ``func(args)``."""
    p = sub.add_parser(name, **kwargs)
    p.set_defaults(func=func)
    return p


def _design_command(sub: argparse._SubParsersAction, func, name: str,
                    **kwargs) -> argparse.ArgumentParser:
    """A sub-command whose first argument is a design."""
    p = _command(sub, func, name, **kwargs)
    p.add_argument("design", help=DESIGN_HELP)
    return p


def build_parser() -> argparse.ArgumentParser:
    from .._version import __version__

    parser = argparse.ArgumentParser(prog="petal", description=DESCRIPTION, epilog=EPILOG)
    parser.add_argument("--version", action="version", version=f"petal {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="print the traceback of an internal error (exit 3) and of every "
                             "other error")
    sub = parser.add_subparsers(title="commands", dest="command", required=True,
                                metavar="COMMAND")
    p = _design_command(sub, _cmd_check, "check", help="load a design and print its summary")
    p = _design_command(sub, _cmd_derive, "derive",
                        help="derive the controller; --latex prints P and R")
    p.add_argument("--latex", action="store_true", help="print the P and R blocks as LaTeX")
    p = _command(sub, _cmd_simulate, "simulate", help="simulate the closed loop (RK4)")
    _simulation_args(p)
    p.add_argument("--npz", metavar="FILE", help="save the recorded arrays (the size is said)")
    p.add_argument("--npz-float32", action="store_true", help="--npz in float32 (half the size)")
    p.add_argument("--record-every", type=int, metavar="N",
                   help="keep every N-th step (overrides simulation.record_every)")
    p = _command(sub, _cmd_verify, "verify",
                 help="simulate and check the bounds; exit 1 if one fails")
    _simulation_args(p, "; c measures the run as it integrates unless --plot records it")
    p.add_argument("--junit", metavar="FILE", help="write JUnit XML, one case per check")
    p.add_argument("--only-checks", metavar="LIST", help="only these checks (comma-separated) "
                   "and the safety checks are required, the others informational (recorded)")
    p.add_argument("--skip-check", action="append", default=[], metavar="NAME", help="make "
                   "this check informational (repeatable; not a safety check)")
    p.add_argument("--sweep-run", nargs=2, metavar=("DIR", "I"),
                   help="replay run I of the sweep in DIR (its sampled keys, plant errors and "
                        "initial state): the figures its row of DIR/runs.parquet holds")
    p = _design_command(sub, _cmd_envelope, "envelope",
                 help="largest control period, smallest torque limit and largest position "
                      "noise at which verify still passes (bisection)")
    p.add_argument("--json", metavar="FILE", help="write max_control_period, min_torque_limit, "
                   "max_position_noise and every trial as JSON")
    p.add_argument("--rtol", type=float, default=0.05,
                   help="relative bisection tolerance, at least 1e-6 (default 0.05; the period "
                        "also stops at one dt)")
    p.add_argument("--only", metavar="LIST", help="comma-separated subset of "
                   "control_period,torque,noise (with --network: of loss,delay,rate)")
    p.add_argument("--network", action="store_true",
                   help="the onboard team's network instead: the largest network.loss, the "
                        "largest network.delay and the smallest network.rate at which verify "
                        "passes, one at a time with the others ideal (JSON max_loss, "
                        "max_delay, min_rate)")
    from ..crosscheck.command import add_friction_option
    from ..crosscheck.command import add_parser as add_crosscheck_parser
    add_friction_option(p)
    p.add_argument("--t-final", type=float, help="override simulation.t_final of every trial")
    _backend_argument(p)
    p.add_argument("--quiet", action="store_true", help="no progress line per trial")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a design-file key first (as for verify); repeatable")
    from ..sweeps.command import add_parser as add_sweep_parser

    add_crosscheck_parser(sub, load_with_overrides)
    add_sweep_parser(sub)
    from ..falsification.command import add_parser as add_falsify_parser

    add_falsify_parser(sub)
    p = _command(sub, _cmd_generate, "generate", help="emit C99 for the controller and plant model")
    _output_arguments(p, "folder for <prefix>.h/.c and <prefix>_model.h/.c", "double",
                      "the C real type", "previous `petal generate` output")
    from ..codegen.command import add_generate_arguments
    add_generate_arguments(p)
    p = _command(sub, _cmd_build, "build",
                 help="compile generated code and runtime into a host library, or into a "
                      "Cortex-M4F static library for a firmware project")
    _output_arguments(p, "output folder (host: the shared library; cortex-m4: lib<prefix>.a "
                      "and its headers)", None, "host: double (default) or float; cortex-m4: "
                      "float", "previous Petal build of the same kind")
    p.add_argument("--target", choices=["host", "cortex-m4"], default="host",
                   help="host shared library, or Cortex-M4F static library (the QEMU test "
                        "image is `petal target-check --keep DIR`)")
    p.add_argument("--onboard", action="store_true",
                   help="cortex-m4: also compile the per-robot step <prefix>_robot.c into the "
                        "library (see `petal generate --onboard`)")
    from ..codegen.command import add_build_form_argument
    add_build_form_argument(p)
    from ..target.command import add_parsers as add_target_parsers

    add_target_parsers(sub, _design_command, _command)
    from ..clients.command import add_parser as add_robotarium_parser

    add_robotarium_parser(sub, _command, load_with_overrides)
    p = _command(sub, _cmd_presets, "presets", help="list the built-in designs, one line each")
    return parser


INTERNAL_ERROR = 3
"""Exit code of an internal error, an exception that is not a refusal of the input (1 is kept
for a failed verdict, so CI can tell a crash from a failing design)."""


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except BrokenPipeError:  # `petal derive ... | head`
        return 0
    except KeyboardInterrupt:
        print("petal: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        return _failure(args, exc)


def _failure(args: argparse.Namespace, exc: Exception) -> int:
    """One line on stderr and the exit code: 2 for a refusal (a PetalError, or an OSError: an
    output path that cannot be written, a full disk), else 3, a bug; ``--debug`` adds the
    traceback."""
    if args.debug:
        import traceback

        traceback.print_exception(exc, file=sys.stderr)
    if isinstance(exc, PetalError | OSError):
        where = f" ({exc.filename})" if isinstance(exc, OSError) and exc.filename else ""
        text = str(exc) if isinstance(exc, PetalError) else f"{exc.strerror or exc}{where}"
        print(f"petal: error: {one_line(text)}", file=sys.stderr)
        return 2
    what = " ".join(" ".join([str(exc), *getattr(exc, "__notes__", ())]).split())
    hint = "" if args.debug else " (petal --debug ... prints the traceback)"
    print(f"petal: internal error: petal {args.command}: {type(exc).__name__}: "
          f"{one_line(what)[:500]}{hint}", file=sys.stderr)
    return INTERNAL_ERROR


if __name__ == "__main__":
    sys.exit(main())

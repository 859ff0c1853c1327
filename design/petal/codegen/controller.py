"""The generated C of a design's controller and plant model, in Petal's ABI (docs/c-abi.md).

:func:`generate` writes ``<prefix>.h`` (sizes, return codes, what the caller must honour,
the three functions), ``<prefix>.c`` (the controller with its finite-input and finite-output
guards, and the plant model of eq. (1)) and ``<prefix>_model.h``/``.c`` (the descriptor the
runtime steps), each from its template (:mod:`.templating`), the bodies printed by
:class:`.c_printer.CPrinter` from CasADi's instruction list. The controller's
``<prefix>_control_eval`` is the CasADi law, or, with ``potential.cutoff``, the pair loop and
the law given its result (:mod:`.potential_c`), or, with ``[safety]``, the filter between
nominal and torque map (:mod:`.filtered_c`). Generated files are deterministic (no dates: the
banner names the Petal version and the design's hash), heap-free and reentrant (work vectors
live on the caller's stack; the only statics are ``const`` descriptors).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .._escape import c_comment
from .._io import atomic_write_bytes
from .._version import __version__
from ..design import Design
from ..model.plant import Plant, build_plant
from ..native import abi
from .c_contract import call_contract
from .c_contract import header_lines as contract_lines
from .c_folder import CodeInfo, folder_files
from .c_printer import CPrinter
from .differentiator_c import differentiator_files
from .finite_guard import GuardTerms, elements, guard_terms, nonfinite, nonfinite_exact
from .options import CodegenOptions
from .templating import render


@dataclass(frozen=True)
class GeneratedCode:
    """The text of the generated files, by file name, and what the folder around them says
    (``info``; see :mod:`petal.codegen.c_folder`)."""

    prefix: str
    files: dict[str, str]
    info: CodeInfo | None = None

    def folder(self) -> dict[str, bytes]:
        """Every file of the standalone folder (generated C, runtime copies, petal_config.h,
        CMakeLists.txt, README.md), by name; just the generated C without ``info``."""
        if self.info is None:
            return {name: text.encode() for name, text in self.files.items()}
        return folder_files(self.prefix, self.files, self.info)

    def write(self, folder: str | Path) -> list[Path]:
        """Write the folder's files (each written whole, then renamed into place)."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        return [atomic_write_bytes(folder / name, data) for name, data in self.folder().items()]


def generate(design: Design, options: CodegenOptions | None = None,
             plant: Plant | None = None) -> GeneratedCode:
    """Emit the controller and the plant model of ``design`` as C99 (see the module doc), with
    ``options`` (default :class:`CodegenOptions`: double, the design's prefix), in the
    straight-line form (:func:`petal.codegen.forms.generate` picks the form)."""
    options = (options or CodegenOptions()).checked()
    prefix = options.resolved_prefix(design)
    real = f"{prefix}_real"
    printer = CPrinter(options.precision)
    plant = plant or build_plant(design.robots, design.simulation.state, design.torque_limits,
                                 design.actuation)
    n = design.n_robots
    contract = call_contract(design, prefix, options.precision)
    banner = banner_text(design, options.precision)
    values = {"banner": banner, "prefix": prefix, "P": prefix.upper(), "real": real,
              "precision": options.precision, "n": n, "n2": 2 * n, "ns": plant.n_states,
              "state": plant.state, "ok": abi.OK, "err_nonfinite": abi.ERR_NONFINITE,
              "err_nonfinite_output": abi.ERR_NONFINITE_OUTPUT,
              "contract": _lines(contract_lines(contract)), "safety_filter": "",
              **control_interface(design, prefix, real)}
    # the law's evaluation one straight-line program (no loop): the guard's terms inside it
    straight_line = not design.safety.active and (design.potential is None
                                                  or design.potential.cutoff is None)
    terms = guard_terms(design.controller) if straight_line else None
    if design.safety.active:   # filter ∘ nominal, the filter from its own C (docs/safety.md)
        from .filtered_c import control_eval_lines, header_lines

        if not design.actuation.velocity:   # the torque filter is exported on its own too
            values["safety_filter"] = _lines(header_lines(prefix, real))
        control_eval = control_eval_lines(design, printer, real, prefix)
    elif design.potential is not None and design.potential.cutoff is not None:
        # the potential by the grid pair loop within r_c, O(n·k) (petal.codegen.potential_c)
        from .potential_c import control_eval_lines as pair_loop_lines

        control_eval = pair_loop_lines(design, printer, real, prefix)
    elif design.actuation.velocity:
        control_eval = _eval_lines(design, printer, prefix, [
            f"{real} t, const {real} X[], const {real} theta[], {real} U[]) {{"],
            ["X", "theta"], ["U"], terms)
    elif design.gains.super_twisting:   # (…, v) -> (U, v_next), docs/c-abi.md
        control_eval = _eval_lines(design, printer, prefix, [
            f"{real} t, const {real} X[], const {real} Xdot[],",
            f"    const {real} theta[], const {real} thetadot[], const {real} v[],",
            f"    {real} U[], {real} v_next[]) {{"],
            ["X", "Xdot", "theta", "thetadot", "v"], ["U", "v_next"], terms)
    else:
        control_eval = _eval_lines(design, printer, prefix, [
            f"{real} t, const {real} X[], const {real} Xdot[],",
            f"    const {real} theta[], const {real} thetadot[], {real} U[]) {{"],
            ["X", "Xdot", "theta", "thetadot"], ["U"], terms)
    values.update(control_guards(design, values, terms))
    # A motor driver must never get a non-finite torque with OK: the template's _control
    # evaluates the law into a local buffer and writes U only when every component is finite
    # (and the safety filter, if any, evaluated every barrier row: _control_eval returns
    # non-zero if not); control_guards says which reals it tests, and when.
    values["control_eval"] = _lines(control_eval)
    values["plant_output"] = _lines(printer.body(plant.output, real, ["x"],
                                                 ["X", "Xdot", "theta", "thetadot"]))
    values["plant_rhs"] = _lines(printer.body(plant.rhs, real, ["x", "U"], ["xdot"]))
    files = {f"{prefix}.h": render("controller.h.in", values),
             f"{prefix}.c": render("controller.c.in", values),
             f"{prefix}_model.c": render("model.c.in", values),
             f"{prefix}_model.h": render("model.h.in", values),
             **differentiator_files(design, values, options.precision)}
    info = CodeInfo(__version__, design.name, design.fingerprint(), options.precision, n,
                    plant.n_states, plant.state, contract, design.actuation.interface,
                    design.gains.super_twisting,
                    differentiator=design.simulation.sensing.velocities == "differentiator")
    return GeneratedCode(prefix, files, info)


def banner_text(design: Design, precision: str) -> str:
    """The first lines of every generated file: the Petal version, the design and its hash."""
    # The design's name is text from a file: c_comment() makes it inert inside the comment.
    return (f"/* Generated by Petal {__version__} from design '{c_comment(design.name)}' "
            f"(design sha256 {design.fingerprint()[:16]}), {precision} precision.\n"
            " * Do not edit: regenerate with `petal generate`. */\n")


VELOCITY_OUTPUTS = {"twist": "(v, omega) in m/s and rad/s",
                    "wheel_speed": "(omega_r, omega_l) in rad/s"}


def control_interface(design: Design, prefix: str, real: str) -> dict[str, str]:
    """The template values that differ between a torque and a velocity design: the controller's
    parameters, its finite-input guard, the doc comment, and for a velocity design the
    ``<prefix>_loop_control`` the runtime's stepper calls (``petal_control_fn``, rates unread)."""
    n, n2 = design.n_robots, 2 * design.n_robots
    act = design.actuation
    if design.gains.super_twisting:
        return super_twisting_interface(design, prefix, real)
    if not act.velocity:
        return {"control_params": _state_params(real) + f"{real} U[]",
                "guarded_inputs": _state_arrays(n), "guarded_outputs": _output_arrays(n),
                "eval_args": "t, X, Xdot, theta, thetadot",
                "control_doc": "/* Controller (docs/concepts.md): U = B^-1 Phi_M^-1 F, per robot "
                               f"[tau_r, tau_l].\n * Sizes: X, Xdot {prefix.upper()}_X_LEN; "
                               f"theta, thetadot {prefix.upper()}_THETA_LEN; U "
                               f"{prefix.upper()}_U_LEN.",
                "loop_control": "", "loop_control_decl": "",
                "model_control": f"{prefix}_control", "output_kind": "torque",
                "plant_doc": "Plant model, eq. (1)", **STATELESS}
    P = prefix.upper()
    loop_params = _state_params(real) + f"{real} U[]"
    return {"control_params": f"{real} t, const {real} X[], const {real} theta[], {real} U[]",
            "guarded_inputs": (("X", n2), ("theta", n)), "guarded_outputs": _output_arrays(n),
            "eval_args": "t, X, theta",
            "control_doc": "/* Controller for robots that take velocity commands "
                           f"(robot.interface = {act.interface}; docs/concepts.md):\n"
                           f" * U = per robot {VELOCITY_OUTPUTS[act.interface]}, from positions "
                           "and headings only,\n * within the robots' limits (docs/c-abi.md). "
                           f"Sizes: X {P}_X_LEN; theta {P}_THETA_LEN; U {P}_U_LEN.",
            "loop_control": f"\nint {prefix}_loop_control({loop_params}) {{\n"
                            "  (void)Xdot;\n  (void)thetadot;\n"
                            f"  return {prefix}_control(t, X, theta, U);\n}}\n",
            "loop_control_decl": "/* The controller as the runtime's stepper calls it "
                                 "(petal_control_fn): Xdot, thetadot unread. */\n"
                                 f"int {prefix}_loop_control({loop_params});\n",
            "model_control": f"{prefix}_loop_control", "output_kind": "command",
            "plant_doc": "Plant model, the ideal robot (a unicycle achieving the command at once)",
            **STATELESS}


def _eval_lines(design: Design, printer: CPrinter, prefix: str, params: list[str],
                inputs: list[str], outputs: list[str], terms: GuardTerms) -> list[str]:
    """``static int <prefix>_control_eval(params…`` with the law's body (t as ``t_in``, then
    ``inputs``, into ``outputs``; the values of ``terms.taps`` into ``tapped``, a last
    parameter when there are any) and ``return 0;`` (the template closes it)."""
    real = f"{prefix}_real"
    if terms.taps:
        params = [*params[:-1], params[-1].replace(") {", f", {real} tapped[]) {{")]
    taps = {k: (f"tapped[{j}]", slot) for j, (k, slot) in enumerate(terms.taps)}
    return [f"static int {prefix}_control_eval({params[0]}", *params[1:],
            f"  const {real} t_in[1] = {{t}};",
            *printer.body(design.controller, real, ["t_in", *inputs], outputs, taps,
                          calls_first=True),
            "  return 0;"]


def _state_params(real: str) -> str:
    """The C parameters t, X, Xdot, theta, thetadot (each comma-ended) of a controller that
    reads the whole measured state, as the runtime's ``petal_control_fn`` does."""
    return (f"{real} t, const {real} X[], const {real} Xdot[],\n"
            f"    const {real} theta[], const {real} thetadot[], ")


def _state_arrays(n: int, *more: str) -> tuple[tuple[str, int], ...]:
    """(name, length) of :func:`_state_params`' arrays for n robots (after t), and of the
    arrays ``more`` (2n reals each): the law's inputs after t, in its order."""
    return (("X", 2 * n), ("Xdot", 2 * n), ("theta", n), ("thetadot", n),
            *((name, 2 * n) for name in more))


def _output_arrays(n: int, *more: str) -> tuple[tuple[str, int], ...]:
    """(name, length) of the evaluated U_new (2n reals) and the arrays ``more`` (2n each)."""
    return tuple((name, 2 * n) for name in ("U_new", *more))


def control_guards(design: Design, interface: dict,
                   terms: GuardTerms | None) -> dict[str, str]:
    """The template values of ``<prefix>_control``'s guards (:mod:`.finite_guard`), given the
    ``interface``'s values (:func:`control_interface`: the guarded arrays).

    A law evaluated by one straight-line program (``terms``: its :func:`.guard_terms`) is
    evaluated first, even on a non-finite input (IEEE arithmetic, no loop or index to go
    wrong), and one guard tests the outputs and the terms that cover the inputs whose
    non-finiteness may not reach them (values the law computes, copied into ``tapped``, and
    inputs); only when it fails does the exact input test choose ``ERR_NONFINITE`` over
    ``ERR_NONFINITE_OUTPUT``. A law with loops (``terms`` None: the pair loop, the safety
    filter) tests its inputs before it runs, and its outputs after."""
    P = interface["P"]
    # written only with OK, one store per real: no loop counter, nothing to repack
    copy_out = "".join(f"  {name.removesuffix('_new')}[{i}] = {name}[{i}];\n"
                       for name, length in interface["guarded_outputs"] for i in range(length))
    names = ["t", *(name for name, _ in interface["guarded_inputs"])]
    inputs = ["t", *(term for name, length in interface["guarded_inputs"]
                     for term in elements(name, length))]
    outputs = [term for name, length in interface["guarded_outputs"]
               for term in elements(name, length)]
    if terms is None:
        return {"copy_out": copy_out, "tap_buffer": "", "tap_out": "",
                "input_guard": f"  if ({nonfinite(inputs)}) {{\n"
                               f"    return {P}_ERR_NONFINITE;\n  }}\n",
                "nonfinite_outputs": nonfinite(outputs),
                "failure_code": f"{P}_ERR_NONFINITE_OUTPUT"}
    tapped = elements("tapped", len(terms.taps))
    unreached = ["t" if i == 0 else f"{names[i]}[{k}]" for i, k in terms.inputs]
    buffer = f"  {interface['real']} tapped[{len(tapped)}];\n" if tapped else ""
    return {"copy_out": copy_out, "tap_buffer": buffer, "tap_out": ", tapped" if tapped else "",
            "input_guard": "", "nonfinite_outputs": nonfinite(outputs + tapped + unreached),
            "failure_code": f"{nonfinite_exact(inputs, indent='        ')} ?\n"
                            f"        {P}_ERR_NONFINITE : {P}_ERR_NONFINITE_OUTPUT"}


#: The template values a stateless law leaves empty (its C is the same bytes as before
#: super-twisting existed).
STATELESS = {"state_buffer": "", "state_out": ""}

ERR_STATEFUL = 4
"""``<PREFIX>_ERR_STATEFUL``: a super-twisting design's ``<prefix>_loop_control`` refuses the
runtime's stateless steppers (they cannot carry its integral state)."""


def super_twisting_interface(design: Design, prefix: str, real: str) -> dict[str, str]:
    """A super-twisting design's controller (docs/c-abi.md, "Super-twisting designs"): the
    integral state ``v`` (2n reals, Z order) is the caller's, read and replaced by each call
    (written only with OK, as U), zeroed before the first; ``<prefix>_loop_control`` (the
    model's ``petal_control_fn``) returns ``<PREFIX>_ERR_STATEFUL`` without writing U, so that
    no stateless stepper runs the law with a forgotten state."""
    n, n2, P = design.n_robots, 2 * design.n_robots, prefix.upper()
    params = _state_params(real)
    return {"control_params": params + f"{real} v[], {real} U[]",
            "guarded_inputs": _state_arrays(n, "v"),
            "guarded_outputs": _output_arrays(n, "v_new"),
            "eval_args": "t, X, Xdot, theta, thetadot, v",
            "control_doc": "/* Controller (docs/concepts.md, super-twisting): U = B^-1 Phi_M^-1 "
                           "F, per robot [tau_r, tau_l].\n"
                           f" * v: the law's integral state ({P}_V_LEN reals, Z order), the "
                           "caller's: zero it before\n * the first call and pass the same "
                           "array every period; each call replaces it\n * (written only with "
                           f"OK, as U). Sizes: X, Xdot {P}_X_LEN; theta, thetadot "
                           f"{P}_THETA_LEN;\n * v {P}_V_LEN; U {P}_U_LEN.",
            "loop_control": f"\nint {prefix}_loop_control({params}{real} U[]) {{\n"
                            "  (void)t;\n  (void)X;\n  (void)Xdot;\n  (void)theta;\n"
                            "  (void)thetadot;\n  (void)U;\n"
                            f"  return {P}_ERR_STATEFUL;\n}}\n",
            "loop_control_decl": f"#define {P}_V_LEN {n2}   /* the integral state v */\n"
                                 f"#define {P}_ERR_STATEFUL {ERR_STATEFUL}   /* "
                                 f"{prefix}_loop_control: the law needs its state */\n"
                                 "/* The runtime's steppers (petal_control_fn) carry no "
                                 "controller state: this one returns\n"
                                 f" * {P}_ERR_STATEFUL and writes nothing. Step the loop with "
                                 f"{prefix}_control and the plant. */\n"
                                 f"int {prefix}_loop_control({params}{real} U[]);\n",
            "model_control": f"{prefix}_loop_control", "output_kind": "torque",
            "plant_doc": "Plant model, eq. (1)",
            "state_buffer": f"  {real} v_new[{n2}];\n", "state_out": ", v_new"}


def _lines(lines: list[str]) -> str:
    """Lines of C as the text a template takes for them (each line ended)."""
    return "".join(line + "\n" for line in lines)

"""The target check's report (text, HTML, JSON) and the resource table."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

from .._escape import html_text, one_line
from .._io import atomic_write_text, dumps_json, jsonable

CLOCK_HZ = 168e6        # an STM32F4-class Cortex-M4F: target.clock_hz's default


def cpu_load(instructions_per_call: float, period: float, clock_hz: float = CLOCK_HZ) -> float:
    """Fraction of a ``clock_hz`` core one control call per ``period`` takes, counting one cycle
    per instruction (QEMU -icount counts instructions; the M4's single-cycle FPU and ALU ops make
    this a lower bound: divides, flash wait states and loads cost more)."""
    return instructions_per_call / (period * clock_hz)


@dataclass
class TargetReport:
    design: str
    passed: bool
    n_vectors: int
    n_trajectory: int
    n_random: int
    worst_bound_ratio: float            # max over states of error / bound
    max_error: float                    # N m
    max_relative_error: float           # error / (‖U_eq‖∞ + ‖U_sw‖∞)
    switching_flips: int                # components where sgn(s) differs target vs double
    states_with_flips: int
    loop_steps: int
    loop_error: float
    loop_tolerance: float
    stack_bytes: int
    instructions_per_call: float
    instructions_max: float
    checks: list = field(default_factory=list)
    bound: str = ""
    error_per_state: list = field(default_factory=list, repr=False)   # ‖ΔU‖∞ per state
    bound_per_state: list = field(default_factory=list, repr=False)
    control_period: float = 0.0          # the closed loop was sampled at T (0: continuous)
    petal_version: str = ""              # the Petal that checked
    design_sha256: str = ""              # Design.fingerprint(), as in verify's report
    velocity: bool = False               # U are velocity commands (m/s, rad/s), not torques
    onboard: dict | None = None          # the per-robot step's figures (target-check --onboard)
    integral_words: int = 0              # super-twisting: v's reals read and written per call
    integral_error: float = 0.0          # max |v_{j+1,target} − v_{j+1,ref}|
    integral_bound_ratio: float = 0.0    # max over states and components of error / bound
    velocities: str = "measured"         # simulation.sensing.velocities the closed loop used
    estimator: dict | None = None        # the differentiator's step: its figures
    form: str = "straight"               # the controller's C: straight or structured

    @property
    def _outputs(self) -> tuple[str, str, str]:
        """(what U is, its unit, what the loop holds) for the text."""
        if self.velocity:
            return "commands", "(m/s, rad/s)", "command"
        return "torques", "N m", "torque"

    def __repr__(self) -> str:
        return (f"<TargetReport {self.design!r}: {'passed' if self.passed else 'FAILED'}, "
                f"{self.n_vectors} states, worst error/bound {self.worst_bound_ratio:.3g}>")

    def _repr_html_(self) -> str:
        rows = "".join(f"<tr><td>{c['name']}</td><td>{'✔' if c['passed'] else '✘'}</td>"
                       f"<td>{c['value']:.4g}</td><td>{c['limit']:.4g}</td></tr>"
                       for c in self.checks)
        return (f"<b>petal target-check {html_text(self.design)}: "
                f"{'passed' if self.passed else 'FAILED'}</b><br>{self.n_vectors} states; "
                f"max ‖ΔU‖∞ {self.max_error:.3g} {self._outputs[1]} (worst error/bound "
                f"{self.worst_bound_ratio:.3g}); closed loop ‖Δx‖∞ {self.loop_error:.3g} "
                f"(tolerance {self.loop_tolerance:.3g}); {self.instructions_per_call:.0f} "
                f"instructions and {self.stack_bytes} B of stack per control call"
                "<table><tr><th>check</th><th></th><th>value</th><th>limit</th></tr>"
                f"{rows}</table>")

    def to_dict(self) -> dict:
        return jsonable(asdict(self))

    def write_json(self, path: str | Path) -> None:
        atomic_write_text(path, dumps_json(self.to_dict()))

    def __str__(self) -> str:
        lines = [f"petal target-check {one_line(self.design)}: "
                 f"{'PASSED' if self.passed else 'FAILED'}"
                 + (f" ({self.form} C)" if self.form != "straight" else ""),
                 f"  petal {self.petal_version or '?'}, design sha256 "
                 f"{self.design_sha256 or '?'}",
                 f"  {self.n_vectors} states ({self.n_trajectory} from a simulated trajectory, "
                 f"{self.n_random} random), bound {self.bound}",
                 f"  {self._outputs[0]}: max error {self.max_error:.3g} {self._outputs[1]}, "
                 f"relative "
                 f"{self.max_relative_error:.3g}, worst error/bound {self.worst_bound_ratio:.3g}",
                 *([f"  integral state: v of {self.integral_words} floats read and "
                    f"written per call, max error {self.integral_error:.3g}, worst error/bound "
                    f"{self.integral_bound_ratio:.3g}; the closed loop carries it"]
                   if self.integral_words else []),
                 *([f"  velocities: {self.velocities}, estimated every period from the "
                    "measured positions and headings in the closed loop (both sides)"]
                   if self.velocities != "measured" else []),
                 *(f"  differentiator step: {e['estimator_calls']} steps of one robot, max "
                   f"error {e['estimator_error']:.3g} (rates {e['estimator_rate_error']:.3g}), "
                   f"worst error/bound {e['estimator_bound_ratio']:.3g}; "
                   f"{e['estimator_instructions_per_call']:.0f} instructions per step (max "
                   f"{e['estimator_instructions_max']:.0f}), stack {e['estimator_stack_bytes']} B"
                   for e in ([self.estimator] if self.estimator else [])),
                 f"  switching: sgn(s) differs in {self.switching_flips} components of "
                 f"{self.states_with_flips} states (compared with the target's own σ)",
                 f"  closed loop: {self.loop_steps} RK4 steps"
                 + (f" (sampled at T = {self.control_period:g} s, {self._outputs[2]} held)"
                    if self.control_period else "")
                 + ", ‖x_target − x_host‖∞ "
                 f"{self.loop_error:.3g} (tolerance {self.loop_tolerance:.3g})",
                 f"  stack {self.stack_bytes} B per control call, "
                 f"{self.instructions_per_call:.0f} instructions per control call (mean; max "
                 f"{self.instructions_max:.0f})"]
        if self.onboard:
            o = self.onboard
            lines.append(f"  onboard: {o['steps']} steps of {o['robots_stepped']} robots, "
                         f"max error {o['max_error']:.3g} {self._outputs[1]}, worst "
                         f"error/bound {o['worst_bound_ratio']:.3g} ({o['bound']}); "
                         f"{o['instructions_per_step']:.0f} instructions per step (max "
                         f"{o['instructions_max']:.0f}), stack {o['stack_bytes']} B, state "
                         f"{o['robot_state_bytes']} B, message {o['wire_bytes']} B")
        for c in self.checks:
            mark = "ok  " if c["passed"] else "FAIL" if c.get("required", True) else "info"
            lines.append(f"  [{mark}] {c['name']}: value {c['value']:.4g} limit "
                         f"{c['limit']:.4g}" + (f" ({c['detail']})" if c.get("detail") else ""))
        return "\n".join(lines)

    def failed(self) -> list[dict]:
        """The required checks that failed (an informational one never fails the report)."""
        return [c for c in self.checks if c.get("required", True) and not c["passed"]]


def markdown_table(rows: list[dict]) -> str:
    """The README's resource table."""
    head = ("| design | robots | flash (text+rodata+data) | RAM (data+bss) | controller object "
            "text | stack per control call (measured / static frame) | instructions per "
            "control call (mean / max) | CPU load (clock, period) | heap |\n"
            "|---|---|---|---|---|---|---|---|---|")
    body = [f"| `{r['design']}` | {r['robots']} | {r['flash_bytes']:,} B | {r['ram_bytes']:,} B "
            f"| {r['controller_object']['text']:,} B | {r['stack_bytes_measured']:,} B / "
            f"{r['stack_frame_static']['bytes']:,} B ({r['stack_frame_static']['kind']}) | "
            f"{r['instructions_per_call']:,.0f} / {r['instructions_max']:,.0f} | "
            f"{100 * r['cpu_load']['load']:.2g} % ({r['cpu_load']['clock_hz'] / 1e6:g} MHz, "
            f"{1e3 * r['cpu_load']['period']:g} ms{'' if r['control_period'] else ', if sampled'}"
            ") | "
            f"{'none' if not r['heap_symbols'] else ', '.join(r['heap_symbols'])} |"
            for r in rows]
    # a super-twisting controller's call also reads and writes the caller's integral state
    notes = [f"`{r['design']}` ({r['switching']}): v: {r['controller_state_words']} floats "
             "read and written per call (the integral state the caller keeps, docs/c-abi.md; "
             f"its {4 * r['controller_state_words']} B are in RAM)"
             for r in rows if r.get("controller_state_words")]
    # an estimated design's estimator runs beside the controller, its state the caller's too
    notes += [estimator_note(r["design"], r["estimator"]) for r in rows if r.get("estimator")]
    return "\n".join([head, *body, *([""] + notes if notes else [])])


def estimator_note(design: str, e: dict) -> str:
    """The resource table's line of a design's velocity estimator (``resources()["estimator"]``)."""
    state = (f"its state {e['state_words']} floats ({e['state_words_per_robot']} per robot, "
             f"{e['ram_bytes']} B of RAM) the caller keeps")
    if "instructions_per_call" not in e:
        return f"`{design}` (velocities {e['velocities']}): the caller's quotient; {state}"
    return (f"`{design}` (velocities {e['velocities']}): the step {e['instructions_per_call']:,.0f}"
            f" / {e['instructions_max']:,.0f} instructions per robot and period "
            f"({e['instructions_per_period']:,.0f} for the team), stack "
            f"{e['stack_bytes_measured']} B measured / {e['stack_frame_static']['bytes']} B "
            f"static frame, flash {e['flash_bytes']:,} B (its object), {state}")


def flash_table(rows: list[dict]) -> str:
    """The flash of each :func:`.resource_use.resources` row in its parts
    (:func:`.resource_use.flash_split`: the controller's code, its tables, the rest of its
    object, the library routines it calls, the harness), its stack and instructions per call
    and per robot, and whether it fits the board (``board``: the link script's memory)."""
    head = ("| design | form | robots | code | tables | plant + constants | library | harness "
            "| flash | stack per call (measured / static frame) | instructions per call / per "
            "robot | fits the board (flash, RAM, stack) |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|---|")
    body = []
    for r in rows:
        f, b = r["flash_split"], r["board"]
        body.append(
            f"| `{one_line(r['design'])}` | {r['form']} | {r['robots']} | {f['code']:,} B | "
            f"{f['tables']:,} B | {f['plant_and_constants']:,} B | {f['library']:,} B | "
            f"{f['harness']:,} B | {r['flash_bytes']:,} B | {r['stack_bytes_measured']:,} B / "
            f"{r['stack_frame_static']['bytes']:,} B | {r['instructions_per_call']:,.0f} / "
            f"{r['instructions_per_call'] / r['robots']:,.0f} | "
            f"{'yes' if b['fits'] else 'NO'} ({100 * b['flash']:.2g} % of "
            f"{b['flash_bytes'] >> 20} MiB, {100 * b['ram']:.2g} % of {b['ram_bytes'] >> 20} "
            f"MiB, {100 * b['stack']:.2g} % of {b['stack_bytes'] >> 10} KiB) |")
    return "\n".join([head, *body])

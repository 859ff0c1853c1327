"""The control-period budget: how many instructions one control call may take on the target.

A sampled design (``simulation.control_period`` = T > 0) is verified with the law called once
every T, so the call must finish within T on the microcontroller, with room for the rest of
the firmware: the budget is ``target.max_load · T · target.clock_hz`` instructions (one cycle
per instruction; QEMU's instruction count is a lower bound of the cycles, since flash wait
states, divides, square roots and libm calls cost more, hence a load limit well below 1; the
default 0.5 leaves half the core, and at least a factor 2 for cycles per instruction).

``petal target-check`` compares the largest measured count with it (check
``control-period-budget``); ``petal check`` warns, in one line, when a lower-bound estimate
from the operation count of the emitted code already exceeds it. A continuous design has no
period of its own: its budget is quoted at :data:`REFERENCE_PERIOD` and is informational.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from .report import cpu_load

if TYPE_CHECKING:
    from ..design import Design

REFERENCE_PERIOD = 1e-3
"""s: the period a continuous design's budget is quoted at (informational)."""

# Lower bounds of M4F instructions (gcc -O2, float), below every design measured with `petal
# resources` (docs/verification.md): per CasADi SX instruction of the emitted code (measured
# 2.95 to 4.13), per barrier row of the safety filter (its set-up; measured with the sweeps
# about 1,100 to 1,270 with 16 Hildreth sweeps) and per row and Hildreth sweep (the
# acceleration filter's exact solve passes over its rows once at least: one "sweep").
INSTRUCTIONS_PER_OPERATION = 2.0
INSTRUCTIONS_PER_ROW = 100.0
INSTRUCTIONS_PER_ROW_SWEEP = 40.0


@dataclass(frozen=True)
class Budget:
    """``instructions`` one control call may take per ``period`` [s] at ``clock_hz`` with
    ``max_load``; ``informational`` for a continuous design (period :data:`REFERENCE_PERIOD`)."""

    period: float
    clock_hz: float
    max_load: float
    informational: bool

    @property
    def instructions(self) -> float:
        return self.max_load * self.period * self.clock_hz

    def load(self, instructions: float) -> float:
        """The share of the period ``instructions`` take (one cycle per instruction)."""
        return cpu_load(instructions, self.period, self.clock_hz)

    def describe(self) -> str:
        return (f"{self.max_load:g} × {self.period * 1e3:g} ms × {self.clock_hz / 1e6:g} MHz = "
                f"{self.instructions:,.0f} instructions"
                + (" (continuous design: at the 1 ms reference period, informational)"
                   if self.informational else ""))


def budget_of(design: Design) -> Budget:
    """The design's budget (``[target]`` and its control period, or the reference period)."""
    period = design.simulation.control_period
    return Budget(period or REFERENCE_PERIOD, design.target.clock_hz, design.target.max_load,
                  informational=period == 0)


def budget_check(design: Design, instructions_max: float) -> dict:
    """target-check's ``control-period-budget``: the largest measured instruction count of a
    control call against the budget (informational for a continuous design)."""
    budget = budget_of(design)
    return {"name": "control-period-budget", "passed": instructions_max <= budget.instructions,
            "value": float(instructions_max), "limit": budget.instructions,
            "required": not budget.informational, "detail": budget.describe()}


def emitted_operations(design: Design) -> tuple[int, int]:
    """(CasADi SX instructions of the emitted law, barrier rows the safety filter evaluates at
    least) of the generated ``<prefix>_control``: with ``potential.cutoff`` the pair loop's
    pairs are not counted (there may be none within r_c), nor the rows of a filter whose
    neighbours are those within a radius."""
    from ..codegen.instructions import operation_count
    from ..law.derive import law_given_potential

    given = law_given_potential(design)
    if design.safety.active:
        law = design.symbolic.safety
        output_map = law.command_map if design.actuation.velocity else law.torque_map
        ops = operation_count(given or law.nominal) + operation_count(output_map)
        spec = law.spec
        n = design.n_robots
        rows = 0 if spec.by_radius else n * min(int(spec.neighbors), n - 1)
        return int(ops), rows
    return operation_count(given or design.controller), 0


def estimated_instructions(design: Design) -> float:
    """A lower bound of the M4F instructions of one control call, from the operation count
    (:func:`emitted_operations`) and the constants above."""
    ops, rows = emitted_operations(design)
    sweeps = 0
    if rows:   # the velocity filter's Hildreth sweeps; the acceleration filter's exact solve
        per_robot = rows // design.n_robots       # tests every row at least once
        velocity = design.actuation.velocity
        sweeps = design.symbolic.safety.spec.iterations if per_robot > 1 and velocity else 1
    return (INSTRUCTIONS_PER_OPERATION * ops
            + rows * (INSTRUCTIONS_PER_ROW + sweeps * INSTRUCTIONS_PER_ROW_SWEEP))


def budget_warning(design: Design) -> str | None:
    """One line when a sampled design's estimated control call exceeds its budget, else None
    (no warning for a continuous design: it has no period of its own; none above
    DENSE_SUMMARY_MAX_ROBOTS robots, where ``petal check`` does not derive the law either)."""
    from ..limits import DENSE_SUMMARY_MAX_ROBOTS

    if design.simulation.control_period == 0 or design.n_robots > DENSE_SUMMARY_MAX_ROBOTS:
        return None
    budget = budget_of(design)
    estimate = estimated_instructions(design)
    if estimate <= budget.instructions:
        return None
    return (f"simulation.control_period: the control call needs at least about "
            f"{estimate:,.0f} instructions (estimated from its operation count), more than "
            f"the budget {budget.describe()} (target.max_load × T × target.clock_hz): it "
            "cannot meet its period on that MCU (petal target-check measures it)")

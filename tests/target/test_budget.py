"""The control-period budget (issue 25, 7): target.clock_hz and target.max_load in the schema,
target-check's `control-period-budget` on the measured instruction count, and `petal check`'s
one-line warning from the operation count (a lower bound of the measured count)."""

from __future__ import annotations

import pytest

import petal
from petal.apps.cli import main
from petal.target import build_firmware, compare, firmware_inputs, resources, run_firmware
from petal.target.budget import REFERENCE_PERIOD, budget_of, estimated_instructions

from ..conftest import make_design

# Twelve robots in three groups with the CBF filter (11 neighbours each, the exact solve),
# sampled at 1 ms: 52,760 to 57,640 instructions per call on the M4F (petal resources), over
# the budget 0.5 × 1 ms × 80 MHz = 40,000 of an 80 MHz core (target.clock_hz below).
SLOW_CLOCK = 80e6
CBF_TWELVE = dict(
    basis=[[0, 0], [2, 0], [0, 2], [2, 2], [10, 0], [12, 0], [10, 2], [12, 2], [20, 0],
           [22, 0], [20, 2], [22, 2]],
    simulation={"control_period": 1e-3, "t_final": 2.0, "dt": 1e-4},
    safety={"method": "cbf"})


def cbf_twelve(**target):
    target = {"clock_hz": SLOW_CLOCK, **target}
    return make_design([4, 4, 4], **CBF_TWELVE, **({"target": target} if target else {}))


def test_schema_defaults_and_ranges():
    design = petal.load("sarkar-kar-3x3")
    assert (design.target.clock_hz, design.target.max_load) == (168e6, 0.5)
    budget = budget_of(design)
    assert budget.informational and budget.period == REFERENCE_PERIOD
    assert budget.instructions == pytest.approx(84_000)
    mine = design.replace_source("target", clock_hz=80e6, max_load=0.25)
    assert budget_of(mine).instructions == pytest.approx(0.25 * 1e-3 * 80e6)
    for key, value in (("max_load", 1.5), ("max_load", 0.0), ("clock_hz", -1.0)):
        with pytest.raises(petal.DesignError, match=f"^target.{key}: "):
            design.replace_source("target", **{key: value})


def _measured(design, tmp_path, states=4):
    """The firmware of ``design`` run on a few random states: (vectors, output, x0, steps)."""
    vectors, x0, steps = firmware_inputs(design, 0, states, loop_time=2e-3)
    fw = build_firmware(design, tmp_path / "fw", vectors, x0, design.simulation.dt, steps)
    return vectors, run_firmware(fw), x0, steps


def _budget(report):
    return next(c for c in report.checks if c["name"] == "control-period-budget")


@pytest.mark.embedded
def test_a_design_that_cannot_meet_its_period_fails_target_check(toolchain, tmp_path):
    """The seeded design: the measured count exceeds 0.5 × 1 ms × 80 MHz, so the required
    check fails (and the report with it); at 400 MHz it fits, and the same count passes."""
    design = cbf_twelve()
    vectors, out, x0, steps = _measured(design, tmp_path)
    report = compare(design, vectors, out, x0, steps, len(vectors))
    check = _budget(report)
    assert check["required"] and not check["passed"] and not report.passed
    assert check["value"] == out.instructions.max() > check["limit"] == pytest.approx(40_000)
    assert check in report.failed() and "[FAIL] control-period-budget" in str(report)
    # the operation-count estimate is a lower bound of the measured count
    assert estimated_instructions(design) <= out.instructions.min()
    faster = cbf_twelve(clock_hz=400e6)
    check = _budget(compare(faster, vectors, out, x0, steps, len(vectors)))
    assert check["passed"] and check["limit"] == pytest.approx(200_000)


@pytest.mark.embedded
def test_continuous_designs_are_informational(toolchain, tmp_path):
    """A continuous design is budgeted at the 1 ms reference period, and never fails on it."""
    design = petal.load("sarkar-kar-3x3").replace_source("target", clock_hz=1e6)
    vectors, out, x0, steps = _measured(design, tmp_path, states=2)
    report = compare(design, vectors, out, x0, steps, len(vectors))
    check = _budget(report)
    assert not check["passed"] and not check["required"]       # 3,400 > 500 instructions
    assert check not in report.failed() and "[info] control-period-budget" in str(report)
    assert "informational" in check["detail"]


@pytest.mark.embedded
@pytest.mark.parametrize("preset", ["sarkar-kar-3x3", "sarkar-kar-3x3-avoid", "head-on"])
def test_the_estimate_is_a_lower_bound(toolchain, preset):
    """petal check's estimate never exceeds what the firmware measures (no false warning)."""
    design = petal.load(preset)
    measured = resources(design, n_states=4)
    assert 0.3 * measured["instructions_per_call"] <= estimated_instructions(design)
    assert estimated_instructions(design) <= measured["instructions_max"]
    assert measured["cpu_load"]["budget_instructions"] == pytest.approx(84_000)


def test_check_warns_in_one_line(tmp_path, capsys):
    path = tmp_path / "twelve.toml"
    # the estimate (21,124 instructions) is a lower bound: it warns against a 30 MHz budget
    path.write_text(cbf_twelve(clock_hz=30e6).to_toml())
    assert main(["check", str(path)]) == 0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("petal check: warning: simulation.control_period")
    assert "15,000 instructions" in err[0]
    # a generous clock, the paper's sampled design, a continuous one: silent
    path.write_text(cbf_twelve(clock_hz=400e6).to_toml())
    assert main(["check", str(path)]) == 0
    path.write_text(petal.load("sarkar-kar-3x3").replace_source(
        "simulation", control_period=1e-3).to_toml())
    assert main(["check", str(path)]) == 0
    path.write_text(cbf_twelve().replace_source("simulation", control_period=0.0).to_toml())
    assert main(["check", str(path)]) == 0
    assert capsys.readouterr().err == ""

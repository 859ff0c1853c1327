"""Super-twisting on the Cortex-M4F (QEMU mps2-an386): the calls read a sampled integral state
v and write v_{j+1}, both compared with the host's double law within the float bound, and the
closed loop carries v from call to call on both sides (docs/verification.md, "petal
target-check"). Seeded faults: a harness that forgets v in the loop, one that perturbs it, and
a reference evaluated at another v."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import petal
from petal.design.loader import load_with_overrides
from petal.target import (
    build_firmware,
    compare,
    firmware_inputs,
    markdown_table,
    resources,
    run_firmware,
    target_check,
)
from petal.target.float_bound import integral_range, integrals_of

from .harness_faults import CARRIED_CALL, harness_with

pytestmark = pytest.mark.embedded
LAWS = ("super-twisting", "implicit-super-twisting")


def paper_case(law: str):
    """The paper's case with a super-twisting law sampled at T = 1 ms."""
    return load_with_overrides("sarkar-kar-3x3", [f'gains.switching="{law}"',
                                                  "simulation.control_period=0.001"])


VERIFICATION_DOC = Path(__file__).resolve().parents[2] / "docs" / "verification.md"


def doc_row(law: str, report) -> str:
    """The row of docs/verification.md's super-twisting table that ``report`` measures."""
    return (f"| `{law}` | {report.max_error:.3g} N m ({report.worst_bound_ratio:.3g}) | "
            f"{report.integral_error:.3g} ({report.integral_bound_ratio:.3g}) | "
            f"{report.loop_error:.3g} ({report.loop_tolerance:.3g}) | "
            f"{report.instructions_per_call:,.0f} ({report.instructions_max:,.0f}) |")


@pytest.mark.parametrize("law", LAWS)
def test_super_twisting_passes_the_target_check(toolchain, law):
    design = paper_case(law)
    report = target_check(design)
    assert report.passed, str(report)
    names = [c["name"] for c in report.checks]
    assert "integrals-within-float-bound" in names and "closed-loop-final-state" in names
    assert report.integral_words == 2 * design.n_robots
    assert report.max_error > 0 and report.integral_error > 0   # it really ran in float
    assert report.integral_bound_ratio <= 1.0 and report.worst_bound_ratio <= 1.0
    assert report.loop_error <= report.loop_tolerance
    assert "integral state: v of 18 floats" in str(report)
    assert report.n_vectors == 250 and report.loop_steps == 500
    # docs/verification.md quotes this run
    assert doc_row(law, report) in VERIFICATION_DOC.read_text(), doc_row(law, report)


def test_vectors_carry_the_runs_integral_state():
    """The trajectory rows carry the v the host run's controller read in their period; the
    random ones a v within the stated range R_k."""
    design = paper_case("super-twisting")
    vectors, _, _ = firmware_inputs(design, 150, 100)
    n = design.n_robots
    assert vectors.shape[1] == 1 + 8 * n
    assert np.all(vectors == vectors.astype(np.float32))
    v = integrals_of(vectors, n)
    run = petal.simulate(design, backend="c")
    traj = len(vectors) - 100
    # the rows lie on the period grid (t rounded to float: the nearest period is theirs)
    period = np.round(vectors[:traj, 0] / design.simulation.control_period).astype(int)
    expected = run.integral_samples[np.minimum(period, len(run.integral_samples) - 1)]
    assert np.array_equal(v[:traj], expected.astype(np.float32))
    assert np.abs(v[:traj]).max() > 1.0           # the run's v is not all zero
    reach = integral_range(design, run.integral_samples)
    assert np.all(np.abs(v[traj:]) <= reach) and np.abs(v[traj:]).max() > 0.5 * reach.max()


FORGETS = "  { int i; for (i = 0; i < PETAL_TARGET_V_LEN; ++i) carried_v[i] = 0; }"
PERTURBS = "  { int i; for (i = 0; i < PETAL_TARGET_V_LEN; ++i) carried_v[i] += 0.01f; }"


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("fault", [FORGETS, PERTURBS], ids=["forgets-v", "perturbs-v"])
def test_a_loop_that_does_not_carry_v_fails(toolchain, tmp_path, monkeypatch, law, fault):
    """Seeded fault: the firmware's loop resets v to 0 before each call, or adds 0.01 to it;
    the calls on the test vectors are untouched (they pass), the closed loop fails."""
    harness_with(tmp_path, monkeypatch, CARRIED_CALL, fault)
    report = target_check(paper_case(law))
    failed = [c["name"] for c in report.failed()]
    assert failed == ["closed-loop-final-state"], str(report)
    assert report.loop_error > 10 * report.loop_tolerance if fault == FORGETS else \
        report.loop_error > report.loop_tolerance


@pytest.mark.parametrize("law", LAWS)
def test_a_reference_at_another_v_fails(toolchain, tmp_path, law):
    """The comparison sees v: the same firmware's output against the reference evaluated with
    every integral state 0.1 larger fails the integral check, and the explicit law's torque
    check (the implicit u is −s/T wherever |s + T v| ≤ k2 T², whatever v, and its bound
    allows the controller's float s /T: the torques alone barely see v there)."""
    design = paper_case(law)
    vectors, x0, steps = firmware_inputs(design, 110, 100, loop_time=0.01)
    fw = build_firmware(design, tmp_path / "fw", vectors, x0, design.simulation.dt, steps)
    out = run_firmware(fw)
    assert compare(design, vectors, out, x0, steps, 100).passed
    shifted = vectors.copy()
    shifted[:, 1 + 6 * design.n_robots:] += 0.1
    report = compare(design, shifted, out, x0, steps, 100)
    failed = {c["name"] for c in report.failed()}
    expected = {"integrals-within-float-bound"} | (
        {"torques-within-float-bound"} if law == "super-twisting" else set())
    assert expected <= failed, str(report)


def test_resources_of_a_super_twisting_design(toolchain):
    rows = [resources(paper_case(law)) for law in LAWS]
    for r in rows:
        assert r["controller_state_words"] == 18
        assert r["instructions_per_call"] > 1000 and r["flash_bytes"] > 1000
        assert r["stack_bytes_measured"] > 0
        assert not r["heap_symbols"] and r["double_routines_reachable"] == []
    # the implicit form's square root and projections cost more than the explicit one's
    assert rows[1]["instructions_per_call"] > rows[0]["instructions_per_call"]
    table = markdown_table(rows)
    for law in LAWS:
        assert f"`sarkar-kar-3x3` ({law}): v: 18 floats read and written per call" in table
    assert "its 72 B are in RAM" in table and all(r["ram_bytes"] >= 72 for r in rows)


def test_onboard_still_refuses_in_one_line(tmp_path):
    path = tmp_path / "st.toml"
    path.write_text(paper_case("super-twisting").to_toml())
    proc = subprocess.run([sys.executable, "-m", "petal.apps.cli", "target-check", str(path),
                           "--onboard", "--quiet"], capture_output=True, text=True)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert "gains.switching" in proc.stderr and "integral state" in proc.stderr

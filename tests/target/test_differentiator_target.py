"""Velocities from positions on the Cortex-M4F (QEMU mps2-an386): the float
P_differentiator_step against the host's double step on the replayed states of a host run and on
random ones, within the float bound (differentiator-within-float-bound); the closed loop steps
the estimator every period on both sides and feeds its estimates to P_control
(docs/verification.md, "The differentiator on the target"). Seeded faults: a harness loop that
holds the first estimate, one that restarts the estimator every period (both estimators), and a
reference with another L."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from petal.apps.cli import main
from petal.design import to_toml
from petal.design.loader import load_with_overrides
from petal.law.differentiator import sensing_gains
from petal.target import build_firmware, compare, markdown_table, resources, run_firmware
from petal.target.check import firmware_inputs
from petal.target.differentiator import (
    CHECK,
    estimator_rows,
    firmware_estimator_rows,
    reference_step,
    replayed_states,
    step_bound,
)
from petal.target.float_bound import trajectory_run
from petal.verification.differentiator import numpy_differentiator

from .harness_faults import CARRIED_CALL, ESTIMATOR_STEP, harness_with

pytestmark = pytest.mark.embedded

PAPER = ["simulation.control_period=0.001", 'gains.switching="implicit"',
         "simulation.sensing.position_noise=0.001"]
DIFFERENTIATOR = ['simulation.sensing.velocities="differentiator"',
                  "simulation.sensing.differentiator.lipschitz=300",
                  "simulation.sensing.differentiator.heading_lipschitz=5000"]
DIFFERENCE = ['simulation.sensing.velocities="difference"']
VERIFICATION_DOC = Path(__file__).resolve().parents[2] / "docs" / "verification.md"


def paper_case(estimator=DIFFERENTIATOR, *more):
    """The paper's case sampled at T = 1 ms with noisy positions and estimated velocities."""
    return load_with_overrides("sarkar-kar-3x3", [*PAPER, *estimator, *more])


def doc_row(report) -> str:
    """The row of docs/verification.md's differentiator table that ``report`` measures."""
    e = report.estimator or {}
    step = (f"{e['estimator_rate_error']:.3g} m/s ({e['estimator_bound_ratio']:.3g}) | "
            f"{e['estimator_instructions_per_call']:,.0f} ({e['estimator_instructions_max']:,.0f})"
            f" | {e['estimator_stack_bytes']} B" if e else "— | — | —")
    return (f"| `{report.velocities}` | {step} | {report.loop_error:.3g} "
            f"({report.loop_tolerance:.3g}) | {report.instructions_per_call:,.0f} "
            f"({report.instructions_max:,.0f}) |")


@pytest.fixture(scope="module")
def paper_report(toolchain, tmp_path_factory):
    """petal target-check of the paper's case through the command line (exit 0), its JSON."""
    import json

    folder = tmp_path_factory.mktemp("differentiator")
    path, out = folder / "d.toml", folder / "report.json"
    path.write_text(to_toml(paper_case().source))
    assert main(["target-check", str(path), "--json", str(out), "--quiet"]) == 0
    return json.loads(out.read_text())


def test_the_papers_case_passes_the_target_check(paper_report):
    names = [c["name"] for c in paper_report["checks"]]
    assert paper_report["passed"] and paper_report["velocities"] == "differentiator"
    assert CHECK in names and "closed-loop-final-state" in names
    e = paper_report["estimator"]
    assert e["estimator_calls"] == 9 * 250                 # every robot of every state
    assert 0 < e["estimator_error"] and e["estimator_bound_ratio"] <= 1.0   # ran in float
    assert e["estimator_instructions_per_call"] > 100 and e["estimator_stack_bytes"] > 0
    assert paper_report["loop_error"] <= paper_report["loop_tolerance"]


def test_docs_quote_the_measured_figures(toolchain, paper_report):
    """docs/verification.md's table: the paper's case (the command-line run) and the
    difference quotient's."""
    from types import SimpleNamespace

    from petal.target import target_check

    rows = [doc_row(SimpleNamespace(**paper_report)),
            doc_row(target_check(paper_case(DIFFERENCE), n_trajectory=0, n_random=200))]
    text = VERIFICATION_DOC.read_text()
    for row in rows:
        assert row in text, row


@pytest.fixture(scope="module")
def run():
    return trajectory_run(paper_case())


def test_rows_replay_the_runs_estimator_and_cover_the_band(run):
    """The trajectory rows are the host run's estimator (its recorded estimates are the
    replayed z1, and verify's numpy form steps them the same), the random ones lie in the
    stated ranges and meet both sides of the band |w| ≤ k2 T²."""
    design = paper_case()
    n, T = design.n_robots, design.simulation.control_period
    states, p = replayed_states(design, run)
    assert np.array_equal(states[1:, 3 * n:], run.velocity_estimates[:-1])
    position, heading = sensing_gains(design.simulation.sensing)
    k1 = np.array([position.k1] * 2 * n + [heading.k1] * n)
    k2 = np.array([position.k2] * 2 * n + [heading.k2] * n)
    numpy_z1 = numpy_differentiator(p, k1, k2, T)
    assert np.allclose(numpy_z1[:-1], states[1:, 3 * n:], rtol=1e-9, atol=1e-9)
    random = np.random.default_rng(5).normal(size=(40, 3 * n))
    rows = estimator_rows(design, run, 30, random)
    assert rows.shape == (70 * n, 9) and np.all(rows == rows.astype(np.float32))
    w = rows[:, :3] - rows[:, 6:] + np.float32(T) * rows[:, 3:6]
    band = np.array([position.k2, position.k2, heading.k2]) * T * T
    tail = np.abs(w[30 * n:]) / band
    assert (tail <= 1).any() and (tail > 1).any()
    r1 = 2 * np.abs(states[:, 3 * n:3 * n + 2 * n]).max()
    assert np.abs(rows[30 * n:, 3:5]).max() <= max(r1, position.k2 * T)


def test_the_bound_is_not_vacuous(run):
    """The bound is small against what a wrong L moves: z1⁺ changes by T Δk2 outside the
    band, far above the bound there."""
    design = paper_case()
    n = design.n_robots
    rows = estimator_rows(design, run, 50, np.zeros((0, 3 * n)))
    bound = step_bound(design, rows)
    other = reference_step(paper_case(DIFFERENTIATOR,
                                      "simulation.sensing.differentiator.lipschitz=150"), rows)
    moved = np.abs(other - reference_step(design, rows))[:, 3:]
    assert (moved > 10 * bound[:, 3:]).any()
    assert bound[:, 3:].max() < 0.01        # m/s: well below the estimate's own scale


def _firmware(tmp_path, design, n_random=200):
    vectors, x0, steps = firmware_inputs(design, 0, n_random, loop_time=0.01)
    rows = firmware_estimator_rows(design, vectors, n_random, None, 0)
    fw = build_firmware(design, tmp_path / "fw", vectors, x0, design.simulation.dt, steps,
                        estimator_rows=rows)
    return vectors, x0, steps, rows, run_firmware(fw)


def test_a_reference_with_another_lipschitz_fails(toolchain, tmp_path):
    """The same firmware output against the reference of L = 150 (the firmware's is 300)
    fails the new check; against its own it passes."""
    design = paper_case()
    vectors, x0, steps, rows, out = _firmware(tmp_path, design)
    assert compare(design, vectors, out, x0, steps, 200, rows).passed
    other = paper_case(DIFFERENTIATOR, "simulation.sensing.differentiator.lipschitz=150")
    report = compare(other, vectors, out, x0, steps, 200, rows)
    failed = {c["name"] for c in report.failed()}
    assert CHECK in failed, str(report)
    assert report.estimator["estimator_bound_ratio"] > 100


HOLDS = """  {
    static petal_real held[3 * N];
    static int kept;
    int i;
    if (!kept) {
      for (i = 0; i < 2 * N; ++i) held[i] = Xdot[i];
      for (i = 0; i < N; ++i) held[2 * N + i] = thetadot[i];
      kept = 1;
    }
    Xdot = held;
    thetadot = held + 2 * N;
  }"""
RESETS = "  estimator_started = 0;"


@pytest.mark.parametrize("estimator", [DIFFERENTIATOR, DIFFERENCE],
                         ids=["differentiator", "difference"])
@pytest.mark.parametrize("anchor, fault", [(CARRIED_CALL, HOLDS), (ESTIMATOR_STEP, RESETS)],
                         ids=["holds-first-estimate", "resets-every-period"])
def test_a_loop_that_does_not_step_the_estimator_fails(toolchain, tmp_path, monkeypatch,
                                                       estimator, anchor, fault):
    """Seeded fault: the firmware's loop feeds P_control its first estimate forever, or
    restarts the estimator every period (its estimate is then 0); the test rows are
    untouched (they pass), the closed loop fails."""
    from petal.target import target_check

    harness_with(tmp_path, monkeypatch, anchor, fault)
    report = target_check(paper_case(estimator), n_trajectory=0, n_random=200)
    assert [c["name"] for c in report.failed()] == ["closed-loop-final-state"], str(report)
    assert report.loop_error > 10 * report.loop_tolerance


def resources_sentence(e: dict) -> str:
    """docs/verification.md's sentence of the step's resources (``resources()["estimator"]``)."""
    return (f"{e['instructions_per_call']:,.0f} instructions per step, the mean over the "
            f"random rows ({e['instructions_max']:,.0f} at most, "
            f"{e['instructions_per_period']:,.0f} per period for the 9 robots), "
            f"{e['stack_bytes_measured']} B of stack measured "
            f"({e['stack_frame_static']['bytes']} B static frame), {e['flash_bytes']} B of "
            f"flash (its object) and {e['ram_bytes']} B of RAM for the team's state "
            f"({e['state_words_per_robot']} floats per robot).")


def test_resources_report_the_estimator_beside_the_controller(toolchain):
    rows = [resources(paper_case()), resources(paper_case(DIFFERENCE), n_states=10)]
    e = rows[0]["estimator"]
    assert e["state_words"] == 54 and e["ram_bytes"] == 216 and e["state_words_per_robot"] == 6
    assert 100 < e["instructions_per_call"] < rows[0]["instructions_per_call"]
    assert e["instructions_per_period"] == 9 * e["instructions_max"]
    assert e["flash_bytes"] > 0 and e["stack_bytes_measured"] > 0
    assert e["double_routines_reachable"] == [] and "sqrtf" in e["reachable_from_step"]
    assert rows[1]["estimator"] == {"velocities": "difference", "state_words": 27,
                                    "state_words_per_robot": 3, "ram_bytes": 108}
    table = markdown_table(rows)
    assert "(velocities differentiator): the step" in table
    assert "(velocities difference): the caller's quotient" in table
    # docs/verification.md quotes the paper's case (petal resources, its default 20 states)
    assert resources_sentence(e) in " ".join(VERIFICATION_DOC.read_text().split())

"""The per-robot step on an emulated Cortex-M4F (QEMU mps2-an386): target-check --onboard
against the host's double reference, seeded faults in the firmware's tables, and resources
--onboard's figures for teams of 9, 50 and 200 (one message ≤ 30 bytes, the code's size
±5 %, instructions per step linear in the teammates heard)."""

from __future__ import annotations

import json
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import petal
from petal.apps.cli import main
from petal.codegen.onboard_c import WIRE_BYTES
from petal.target import onboard as onboard_target
from petal.target import target_check
from petal.target.float_bound import onboard_rho, sample_states
from petal.target.onboard import (
    MESSAGE_LIMIT,
    build_robot_firmware,
    onboard_compare,
    packets,
    run_robot_firmware,
    wrong_packets,
)
from petal.target.onboard_resources import growth, onboard_resources, scaled_team

pytestmark = pytest.mark.embedded
QUOTED = json.loads((Path(__file__).resolve().parents[2] / "docs" / "onboard-resources.json")
                    .read_text())
EXACT = ("robots", "code_bytes", "table_bytes", "rodata_bytes", "flash_bytes", "ram_bytes",
         "inbox_bytes", "stack_bytes_measured", "message_bytes", "return_codes", "heap_symbols")
TICK = 40   # instructions: SysTick's resolution under QEMU -icount (the counts are its multiples)


def test_target_check_onboard_steps_every_robot_within_the_bound(toolchain):
    """The paper's team: 250 states × 9 robots, each from an empty inbox and its teammates'
    packets, within ρ = (64 + 9 D k_max) u = 118 u (D = 2 levels, k_max = 3); measured worst
    error/bound 0.028."""
    design = petal.load("sarkar-kar-3x3")
    report = target_check(design, onboard=True)
    assert report.passed, str(report)
    names = {c["name"]: c for c in report.checks}
    for name in ("onboard-commands-within-float-bound", "onboard-return-codes",
                 "onboard-messages-sent", "onboard-message-bytes"):
        assert names[name]["passed"], name
    o = report.onboard
    assert o["steps"] == 250 * 9 and o["robots_stepped"] == 9
    assert o["rho"] == onboard_rho(design) == 118 * 2.0**-24
    assert 0 < o["max_error"] and o["worst_bound_ratio"] <= 1.0   # it ran in float
    assert o["wire_bytes"] == WIRE_BYTES <= MESSAGE_LIMIT
    assert o["message_struct_bytes"] <= MESSAGE_LIMIT
    # docs/verification.md's figures: the float results are bit-exact, counts within a tick
    assert o["max_error"] == pytest.approx(1.146e-5, rel=1e-3)
    assert o["worst_bound_ratio"] == pytest.approx(0.02757, rel=1e-3)
    assert abs(o["instructions_per_step"] - 2141) <= TICK
    assert abs(o["instructions_max"] - 2280) <= TICK
    assert (o["stack_bytes"], o["robot_state_bytes"]) == (288, 416)


def _patched(pattern: str, replacement):
    """generate_onboard whose <prefix>_robot.c has the first match of ``pattern`` replaced."""
    real = onboard_target.generate_onboard

    def generate(*args, **kwargs):
        code = real(*args, **kwargs)
        name = f"{code.prefix}_robot.c"
        text, count = re.subn(pattern, replacement, code.files[name], count=1, flags=re.S)
        assert count == 1, pattern
        return replace(code, files={**code.files, name: text})

    return generate


@pytest.mark.parametrize("fault, pattern, replacement", [
    # λ of the intra level 1.0 → 1.01 in the gains table
    ("gain", r"(_gains\[\d+\]\[2\] = \{\s*\{)1\.0f", r"\g<1>1.01f"),
    # the first Jacobi scale a_1 = 1/√2 of the paper's transform 1 % off
    ("table entry", r"(_scale\[\d+\] = \{\s*)0\.7071067690849304f", r"\g<1>0.714f"),
])
def test_a_seeded_fault_in_the_firmware_fails_the_onboard_check(toolchain, tmp_path,
                                                                 monkeypatch, fault, pattern,
                                                                 replacement):
    design = petal.load("sarkar-kar-3x3")
    vectors = sample_states(design, 0, 40)
    good = build_robot_firmware(design, tmp_path / "good", vectors)
    assert onboard_compare(design, vectors, run_robot_firmware(good),
                           good.numbers)["worst_bound_ratio"] <= 1.0
    monkeypatch.setattr(onboard_target, "generate_onboard", _patched(pattern, replacement))
    bad = build_robot_firmware(design, tmp_path / "bad", vectors)
    figures = onboard_compare(design, vectors, run_robot_firmware(bad), bad.numbers)
    check = next(c for c in figures["checks"]
                 if c["name"] == "onboard-commands-within-float-bound")
    assert not check["passed"] and check["value"] > 10, (fault, check)


@pytest.mark.parametrize("preset, section, changes", [
    ("robotarium-9", "safety", {"method": "none"}),   # twist commands within each robot's limits
    ("sarkar-kar-3x3-avoid", "potential", {}),        # every pair's repulsion summed onboard
])
def test_other_designs_on_the_target(toolchain, tmp_path, preset, section, changes):
    """A velocity design (robotarium-9 without its safety filter, which the step does not
    carry) and a design with the potential: every robot within the bound, every check."""
    design = petal.load(preset)
    design = design.replace_source(section, **changes) if changes else design
    vectors = sample_states(design, 20, 20)
    fw = build_robot_firmware(design, tmp_path / "fw", vectors)
    figures = onboard_compare(design, vectors, run_robot_firmware(fw), fw.numbers)
    assert all(c["passed"] for c in figures["checks"]), figures["checks"]
    assert figures["max_error"] > 0


def test_a_packet_that_is_not_the_robots_is_counted():
    """The message check can fail: the host's own packets pass, one with its velocity
    dropped (zeroed), its sender changed or its t a bit off counts, one each."""
    design = petal.load("sarkar-kar-3x3")
    vectors = sample_states(design, 0, 4)
    sent = packets(design, vectors)
    numbers = tuple(range(1, 10))
    assert sent.shape == (4, 9, WIRE_BYTES) and wrong_packets(design, vectors, sent, numbers) == 0
    for at, value in ((slice(15, 23), 0), (0, 7), (3, sent[1, 4, 3] ^ 1)):
        bad = sent.copy()
        bad[1, 4, at] = value
        assert wrong_packets(design, vectors, bad, numbers) == 1, at


def test_what_the_step_cannot_carry_is_refused_in_one_line(capsys):
    for command in (["target-check", "robotarium-9", "--onboard"],
                    ["resources", "robotarium-9", "--onboard"]):
        assert main(command) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "safety.method" in err, err


@pytest.fixture(scope="module")
def paper_onboard(toolchain):
    return onboard_resources(petal.load("sarkar-kar-3x3"))


def test_one_message_code_size_and_linear_instructions(paper_onboard):
    """Teams of 9, 50 and 200 in groups of 3 (the paper's): one message of 23 bytes, the
    step's .text within 5 % (measured 2,556 to 2,588 B), the tables and the state linear in n,
    and the instructions per step a line in the teammates heard (measured 147 per teammate,
    residual 0.2 %). The tolerance: the slope from 50 to 200 within 1.25 × the slope from 9 to
    50 (measured 1.02); a step quadratic in its teammates has a ratio of (50 + 200)/(9 + 50)
    ≈ 4.2, and the work Φ's and Φ⁻¹'s rows made (tests/codegen) grew faster than linear."""
    r = paper_onboard
    teams = r["teams"]
    assert [t["robots"] for t in teams] == [9, 50, 200]
    assert all(t["message_bytes"] == WIRE_BYTES <= MESSAGE_LIMIT for t in teams)
    code = [t["code_bytes"] for t in teams]
    assert max(code) <= 1.05 * min(code) and r["code_spread"] <= 0.05
    tables = np.array([t["table_bytes"] for t in teams], float)
    n = np.array([9, 50, 200], float)
    assert (tables / n).max() <= 1.2 * (tables / n)[1:].min()   # bytes per robot: constant
    g = r["growth"]
    assert 0 < g["per_teammate"] and g["slope_ratio"] <= 1.25, g
    assert g["max_relative_residual"] <= 0.05
    assert all(t["return_codes"] == [0] and not t["heap_symbols"] for t in teams)
    assert all(t["double_routines_reachable"] == [] for t in [r["robot"], *teams])
    assert any("_robot_level" in f for f in r["robot"]["reachable_from_step"])   # the walk ran
    assert r["robot"]["robots"] == 9 and r["robot"]["ram_bytes"] == teams[0]["ram_bytes"]
    # the inbox: heard (1), stamp (4), p and v (8 each) of every robot, in float
    assert all(t["inbox_bytes"] == 21 * t["robots"] < t["ram_bytes"] for t in teams)


def _compare_with_quoted(label: str, measured: dict) -> None:
    """README's onboard table (docs/onboard-resources.json) against a run: sizes, RAM and
    stack exactly, instructions within SysTick's resolution (the step's counts are multiples of
    40 and the mean over three robots moves by less than that between runs)."""
    quoted = next(e for e in QUOTED["designs"] if e["label"] == label)
    for q, m in zip([quoted["robot"], *quoted["teams"]],
                    [measured["robot"], *measured["teams"]], strict=True):
        stale = {k: (q[k], m[k]) for k in EXACT if q[k] != m[k]}
        stale |= {k: (q[k], m[k]) for k in ("instructions_per_step", "instructions_max",
                                            "inbox_instructions") if abs(q[k] - m[k]) > TICK}
        assert not stale, (label, q["robots"], stale, "re-measure: python scripts/figures.py "
                           "--onboard-resources && python scripts/docs.py")


def test_quoted_onboard_resources_are_what_the_firmware_measures(paper_onboard):
    _compare_with_quoted("sarkar-kar-3x3", paper_onboard)


@pytest.mark.parametrize("label, cutoff", [("sarkar-kar-3x3-avoid-cutoff-3", 3.0),
                                           ("sarkar-kar-3x3-avoid", None)])
def test_with_the_potential_the_pairs_set_the_growth(toolchain, label, cutoff):
    """With a cut-off the step sums the grid's radius-r_c neighbours: linear in the teammates
    (measured slope ratio 0.99; the stack holds the grid, so it grows too). Without one it sums
    all n(n−1)/2 pairs as the central law does: quadratic, and the fit says so (measured 3.76).
    The code's .text: within 5 % (measured 3.2 % and 4.0 %: larger offsets into a larger
    state; the pair loop out of line, which the inliner took in for small teams only)."""
    design = petal.load("sarkar-kar-3x3-avoid")
    design = design.replace_source("potential", cutoff=cutoff) if cutoff else design
    measured = onboard_resources(design)
    _compare_with_quoted(label, measured)
    ratio = measured["growth"]["slope_ratio"]
    assert ratio <= 1.25 if cutoff else ratio >= 3, ratio
    assert measured["code_spread"] <= 0.05
    assert measured["robot"]["double_routines_reachable"] == []   # expf, not exp
    assert {t["pair_loop"] for t in measured["teams"]} == {"grid" if cutoff else "all pairs"}
    assert [t["pairs_per_step"] for t in measured["teams"]] == ([0] * 3 if cutoff
                                                                else [36, 1225, 19900])


def test_growth_tells_quadratic_from_linear():
    """The fit's own failure: a cost quadratic in the teammates heard has slope ratio > 1.25."""
    rows = [{"teammates_heard": h, "instructions_max": 1000 + 3 * h * h} for h in (8, 49, 199)]
    assert growth(rows)["slope_ratio"] > 4
    rows = [{"teammates_heard": h, "instructions_max": 1000 + 150 * h} for h in (8, 49, 199)]
    assert growth(rows)["slope_ratio"] == pytest.approx(1.0)


def test_scaled_teams_keep_the_group_size():
    design = petal.load("sarkar-kar-3x3")
    for n in (9, 50, 200):
        team = scaled_team(design, n)
        assert team.n_robots == n
        sizes = [len(node.children) for node in team.topology.internal_nodes()
                 if all(c.is_robot for c in node.children)]
        assert max(sizes) == 3 and min(sizes) >= 2


def test_cli_resources_onboard_writes_json(toolchain, tmp_path, capsys, monkeypatch):
    """The command's table and JSON (teams kept small here: the scan is the fixture's)."""
    import petal.target.onboard_resources as res

    monkeypatch.setattr(res, "TEAM_SIZES", (9, 12))
    out = tmp_path / "r.json"
    assert main(["resources", "sarkar-kar-3x3", "--onboard", "--quiet", "--json",
                 str(out)]) == 0
    assert "team tables" in capsys.readouterr().out
    rows = json.loads(out.read_text())
    assert rows[0]["robot"]["code_bytes"] > 0 and len(rows[0]["teams"]) == 2


def test_scaled_teams_drop_what_is_given_robot_by_robot():
    """`petal resources --onboard` of a design with a listed start, per-robot plant errors and
    per-robot network lists: its teams of 50 and 200 build (they drew a 'expected 50 points'
    error before), keeping every team-wide value."""
    from petal.design.loader import load_with_overrides
    from petal.target.onboard_resources import scaled_team

    design = load_with_overrides("sarkar-kar-3x3-onboard", [
        "network.clock_offset=[0, 0, 0, 0, 0, 0, 0, 0, 0.005]",
        "simulation.plant.mass=[0.1, 0, 0, 0, 0, 0, 0, 0, 0]"])
    for n in (50, 200):
        team = scaled_team(design, n)
        assert team.n_robots == n and team.network.rate == design.network.rate
        assert team.network.max_age == design.network.max_age
        assert team.gains == design.gains

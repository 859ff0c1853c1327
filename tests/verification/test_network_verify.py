"""`petal verify`, `sweep` and `envelope` over the onboard team's network
(petal.simulation.onboard, petal.verification, docs/c-abi.md)."""

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from petal.design.loader import load_with_overrides
from petal.verification import verify
from petal.verification.envelope import NETWORK_QUANTITIES, Envelope, _network_search, variant

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="no C compiler")

PRESET = "sarkar-kar-3x3-onboard"


def _cli(*args):
    return subprocess.run([sys.executable, "-c", "import sys; from petal.apps.cli import main; "
                           "sys.exit(main(sys.argv[1:]))", *args], capture_output=True,
                          text=True)


def test_every_check_of_the_central_loop_applies_to_the_onboard_team():
    """Over the ideal network the onboard team is the central loop (1e-9): verify reports the
    same checks, each required as it is there and with the same verdict; nothing is dropped."""
    from petal.verification.envelope import ideal_network

    onboard = ideal_network(load_with_overrides(PRESET, ["simulation.t_final=6"]))
    assert onboard.network.ideal
    central = onboard.rebuild({k: v for k, v in onboard.source.items() if k != "network"})
    a, b = (verify(d, certificates=False) for d in (onboard, central))
    assert [(c.name, c.required, c.passed) for c in a.checks] == [
        (c.name, c.required, c.passed) for c in b.checks]
    assert a.min_distance == pytest.approx(b.min_distance, rel=1e-9)
    assert a.peak_torque == pytest.approx(b.peak_torque, rel=1e-8)
    assert a.network["added_formation_error_max"] == 0.0 and b.network is None
    assert "collision" in {c.name for c in a.checks if c.required}


def test_a_robot_that_hears_nothing_applies_its_safe_policy_and_collision_is_still_checked():
    """Loss 100 % for robot 9 alone: it brakes at every one of its 300 steps (it never holds
    a teammate's message: no age), the others act on the network as usual; the report's
    network object says so and `collision` is a required check of the run."""
    design = load_with_overrides(PRESET, ["simulation.t_final=3",
                                          "network.loss=[0.2, 0.2, 0.2, 0.2, 0.2, 0.2, 0.2, "
                                          "0.2, 1.0]"])
    report = verify(design, certificates=False)
    robots = report.network["robots"]
    assert [r["robot"] for r in robots] == list(range(1, 10))
    assert robots[8]["safe_policy_periods"] == 300 and robots[8]["age_mean"] is None
    assert all(r["safe_policy_periods"] < 50 and r["age_max"] < 1.0 for r in robots[:8])
    collision = next(c for c in report.checks if c.name == "collision")
    assert collision.required and collision.value is not None
    assert report.to_dict()["network"]["robots"][8]["safe_policy_periods"] == 300


def test_beyond_the_ideal_network_the_closed_forms_say_why_they_are_informational():
    report = verify(load_with_overrides(PRESET, ["simulation.t_final=6"]), certificates=False)
    by_name = {c.name: c for c in report.checks}
    for name in ("reaching-closed-form-intra", "lyapunov-envelope-centroid", "reaching-order",
                 "quasi-sliding-band-inter"):
        assert not by_name[name].required and "informational:" in by_name[name].detail
    for name in ("settled-intra", "settled-centroid", "collision", "world-shape", "diverged",
                 "plant-replay", "model-agreement"):
        assert by_name[name].required
    assert report.network["added_formation_error_max"] > 0.05   # measured 0.26 m over 20 s


def test_the_plant_replay_follows_asynchronous_steps_and_fails_on_a_shifted_command():
    """Asynchronous clocks: the plant's steps end on every robot's instant (unequal lengths);
    plant-replay replays them through the plant (to rounding). Seeded fault: each record's
    command taken from the record before fails it."""
    from petal.simulation import simulate
    from petal.verification.consistency import plant_replay_check

    design = load_with_overrides(PRESET, ["simulation.t_final=1", 'network.clock_offset='
                                          '"random"', "network.clock_drift=80"])
    run = simulate(design)
    assert not run.meta["network"]["synchronous"]
    good = plant_replay_check(run)
    assert good.passed and good.value < 1e-10
    run.U = np.vstack([run.U[:1], run.U[:-1]])
    assert not plant_replay_check(run).passed


def test_the_report_json_carries_the_network_object(tmp_path):
    done = _cli("verify", PRESET, "--set", "simulation.t_final=2", "--quiet", "--json",
                str(tmp_path / "r.json"))
    assert done.returncode in (0, 1), done.stderr
    network = json.loads((tmp_path / "r.json").read_text())["network"]
    assert network["settings"]["loss"] == 0.2 and network["settings"]["rate"] == 10.0
    assert {"age_mean", "age_max", "safe_policy_periods", "robot"} == set(network["robots"][0])
    assert {"added_formation_error_max", "added_formation_error_final"} <= set(network)
    assert 0.05 <= min(r["age_mean"] for r in network["robots"])


@pytest.mark.parametrize("setting, key", [("network.loss=1.5", "network.loss"),
                                          ("network.delay=-0.1", "network.delay"),
                                          ("network.rate=0", "network.rate"),
                                          ('network.clock_offset="soon"', "network.clock_offset"),
                                          ("network.clock_offset=[0.001]",
                                           "network.clock_offset")])
@pytest.mark.parametrize("command", ["verify", "envelope", "sweep"])
def test_bad_network_values_are_one_line_exit_2_in_every_command(command, setting, key,
                                                                 tmp_path):
    extra = ["--out", str(tmp_path / "s")] if command == "sweep" else []
    done = _cli(command, PRESET, "--set", setting, *extra, "--quiet")
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and key in done.stderr


def test_combinations_the_onboard_team_cannot_run_are_refused_in_one_line():
    for sets, key in ((["simulation.sensing.position_noise=0.01"], "simulation.sensing"),
                      (['verify.plant="mujoco"'], "verify.plant")):
        done = _cli("verify", PRESET, *(a for s in sets for a in ("--set", s)), "--quiet")
        assert done.returncode == 2 and done.stderr.count("\n") == 1 and key in done.stderr
    done = _cli("envelope", PRESET, "--only", "noise", "--quiet")
    assert done.returncode == 2 and "--only" in done.stderr   # noise is not a network quantity
    done = _cli("envelope", PRESET, "--network", "--friction", "--quiet")
    assert done.returncode == 2 and "--network" in done.stderr


class _FakeSearch:
    """Trials without verify: pass where ``rule(quantity, value)``."""

    def __init__(self, design, rule):
        self.design, self.rule, self.t_final, self.tried = design, rule, None, []
        self.result = Envelope(design.name, "sat", 0.01, True)

    def trial(self, quantity, value, variant_design):
        self.tried.append((quantity, value, variant_design.network))

        class Outcome:
            passed = self.rule(quantity, value)
        return Outcome()


@pytest.mark.parametrize("quantity, edge, best", [("loss", 0.37, max), ("delay", 0.123, max),
                                                  ("rate", 3.3, min)])
def test_the_network_search_brackets_and_bisects_to_its_tolerance(quantity, edge, best):
    """Against a known edge the search reports a passing value within rtol of it, and every
    trial varies that one network key with the others ideal."""
    design = load_with_overrides(PRESET, [])

    def passes(q, v):
        return v <= edge if best is max else v >= edge

    search = _FakeSearch(design, passes)
    found = _network_search(search, variant(design, "loss", 0.0), quantity, 0.01)
    assert passes(quantity, found) and abs(found / edge - 1) <= 0.011
    for q, value, net in search.tried:
        ideal = {"loss": 0.0, "delay": 0.0, "rate": None}
        others = {k: getattr(net, k) for k in NETWORK_QUANTITIES if k != q}
        assert getattr(net, q) == value and others == {k: ideal[k] for k in others}
        assert net.max_age == 1.0 and net.synchronous and net.jitter == 0


def test_a_loss_every_message_survives_is_reported_as_1():
    design = load_with_overrides(PRESET, [])
    search = _FakeSearch(design, lambda q, v: True)
    assert _network_search(search, design, "loss", 0.05) == 1.0
    assert search.tried[-1][1] == 1.0


def test_petal_envelope_network_reports_its_keys_and_a_line_per_trial(tmp_path):
    """The real search of the loss, 8 s of the preset: every trial a line on stderr, the JSON
    keys max_loss, max_delay, min_rate (the last two not searched here) and the tolerance
    (measured: loss up to 0.8 passes, 1.0 fails)."""
    done = _cli("envelope", PRESET, "--network", "--only", "loss", "--t-final", "8",
                "--rtol", "0.3", "--json", str(tmp_path / "e.json"))
    assert done.returncode == 0, done.stderr
    lines = [ln for ln in done.stderr.splitlines() if ln.startswith("envelope ")]
    assert any(": loss = 1: FAIL" in ln for ln in lines) and len(lines) >= 6
    out = json.loads((tmp_path / "e.json").read_text())
    assert out["max_loss"] == pytest.approx(0.8) and out["max_delay"] is None
    assert out["min_rate"] is None and "network" in out["tolerance"]
    assert not out["contradictions"]


def test_a_sweep_varies_the_network_seed_from_the_design_start(tmp_path):
    """The preset's sweep (sweep.start = "design"): every run from the same start, the
    network's seed its grid; three runs of 2 s."""
    import petal

    design = load_with_overrides(PRESET, ["simulation.t_final=2"])
    result = petal.sweep(design, runs=3, out=tmp_path / "s", workers=1, quiet=True,
                         plots=False)
    table = result.table.to_pydict()
    assert table["network.seed"] == [0, 1, 2]
    assert len(set(table["initial.min_distance"])) == 1
    assert len(set(table["peak_torque"])) == 3   # the losses differ, and so do the runs
    assert all(0.1 < a < 1.0 for a in table["network.age_max"])
    assert len(set(table["network.added_formation_error_final"])) == 3


def test_the_paper_team_onboard_passes_verify_over_its_network():
    """docs/c-abi.md's figures: `petal verify sarkar-kar-3x3-onboard` (20 s, 10 Hz messages
    50 ms late, 20 % lost) passes; mean ages 0.195–0.221 s, largest 0.44–0.64 s, 5–25 safe
    steps per robot, the network adds 0.26 m at most and 2.5e-3 m at the end."""
    report = verify(load_with_overrides(PRESET, []), certificates=False)
    assert report.passed, [c.name for c in report.failed()]
    robots, net = report.network["robots"], report.network
    assert 0.19 <= min(r["age_mean"] for r in robots) <= max(r["age_mean"] for r in robots) \
        <= 0.23
    assert 0.43 <= min(r["age_max"] for r in robots) <= max(r["age_max"] for r in robots) <= 0.65
    assert sorted({r["safe_policy_periods"] for r in robots}) == [5, 15, 25]
    assert net["added_formation_error_max"] == pytest.approx(0.261, abs=2e-3)
    assert net["added_formation_error_final"] == pytest.approx(2.52e-3, abs=1e-4)


def test_petal_simulate_saves_the_onboard_run(tmp_path):
    done = _cli("simulate", PRESET, "--set", "simulation.t_final=0.5", "--quiet", "--npz",
                str(tmp_path / "run.npz"))
    assert done.returncode == 0, done.stderr
    saved = np.load(tmp_path / "run.npz")
    assert saved["X"].shape == (501, 18) and saved["t"][-1] == pytest.approx(0.5)


def test_trials_that_differ_in_the_network_share_one_ideal_run(monkeypatch):
    """The report's ideal-network run is computed once for designs that differ only in their
    network (an envelope's trials), and again when anything else differs (here the start)."""
    from petal.simulation import network_report as nr
    from petal.simulation import simulate

    calls = []
    original = nr.run_team
    monkeypatch.setattr(nr, "run_team", lambda *a, **k: calls.append(1) or original(*a, **k))
    monkeypatch.setattr(nr, "_IDEAL_RUNS", type(nr._IDEAL_RUNS)())
    base = ["simulation.t_final=0.5"]
    reports = []
    for extra in (["network.loss=0.5"], ["network.delay=0.1"],
                  ["network.loss=0.5", "simulation.initial.speeds=[1,1,1,1,1,1,1,1,1]"]):
        design = load_with_overrides(PRESET, base + extra)
        reports.append(nr.network_report(design, simulate(design)))
    assert len(calls) == 2
    ideal = [r["ideal_formation_error_final"] for r in reports]
    assert ideal[0] == ideal[1] != ideal[2]
    assert len(nr._IDEAL_RUNS) <= nr.IDEAL_RUNS_KEPT


def test_the_default_envelope_of_a_network_design_leaves_out_noise_and_says_why():
    """`petal envelope DESIGN` (no --only) of a [network] design: the default search without
    the noise the onboard team cannot measure (a note says so), not an error naming an
    --only the user never typed; a failed baseline reads "not searched (the baseline
    failed)", not "none passed"."""
    from petal.verification.envelope import envelope

    design = load_with_overrides(PRESET, ["simulation.t_final=1"])
    result = envelope(design, t_final=1.0, progress=False)
    assert "noise" not in result.searched and result.max_position_noise is None
    assert any("position noise not searched" in note for note in result.notes)
    assert not result.baseline_passed   # 1 s is too short to settle
    assert "not searched (the baseline failed)" in str(result)
    assert "none passed" not in str(result)


def test_target_check_of_a_network_design_checks_its_central_controller(toolchain):
    """The central controller's C is the same with or without [network]: target-check runs it
    on the central loop (it refused the design before), and --onboard adds the step."""
    from petal.target.check import target_check

    design = load_with_overrides(PRESET, [])
    report = target_check(design, n_trajectory=10, n_random=5, onboard=True)
    names = {c["name"] for c in report.checks}
    assert "closed-loop-final-state" in names and "onboard-return-codes" in names
    assert all(c["passed"] for c in report.checks if c["name"] != "states-compared")

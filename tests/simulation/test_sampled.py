"""The deployed loop (docs/verification.md): sampled-data control, torque limits, sensing,
the implicit law, the bands, and a seeded fault for every new check."""

from __future__ import annotations

import json

import numpy as np
import pytest

from petal.apps.cli import load_with_overrides, main
from petal.errors import DesignError
from petal.simulation import simulate
from petal.simulation.loop import orbit_band
from petal.verification import verify
from petal.verification.bands import measured_band

from ..conftest import make_design

SMALL = {"t_final": 7.0, "dt": 1e-3, "control_period": 2e-3,
         "initial": {"seed": 9, "box": [12.0, 12.0]}}   # seed 3 comes within 5 cm


def small(switching="sign", simulation=None, **sections):
    gains = {"epsilon": [0.3, 0.3], "lambda": 2.0, "delta": [2.0, 1.0, 1.0],
             "switching": switching}
    return make_design([3, 3], gains=gains, simulation={**SMALL, **(simulation or {})},
                       **sections)


def paper(*sets):
    return load_with_overrides("sarkar-kar-3x3", list(sets))


@pytest.mark.parametrize("sets, message", [
    (["simulation.control_period=0.00105"], "not a whole multiple"),
    (['gains.switching="implicit"'], "needs simulation.control_period > 0"),
    (["simulation.sensing.position_noise=0.01"], "need simulation.control_period > 0"),
    (["simulation.control_period=0.001", "simulation.sensing.delay=1.5"], "integer"),
    (["robot.overrides.3.max_torque=-1"], "robot.overrides.3.max_torque: must be > 0"),
])
def test_bad_sampling_keys_are_refused(sets, message, capsys):
    with pytest.raises(DesignError, match=message):
        paper(*sets)
    args = ["verify", "sarkar-kar-3x3", "--quiet"] + [a for s in sets for a in ("--set", s)]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and message.split(":")[0] in err


def test_torque_limits_per_robot():
    d = paper("robot.max_torque=10", "robot.overrides.2.max_torque=5")
    assert d.torque_limits == (10.0, 5.0) + (10.0,) * 7
    assert paper().torque_limits == ()


def test_orbit_band_of_the_sampled_map():
    # sgn: orbits (a, a − KT) for a in (0, KT); sat contracts below KT = 2φ; tanh's 2-cycle
    assert orbit_band("sign", 100.0, 1e-3, 0.05) == pytest.approx(0.1)
    assert orbit_band("sat", 100.0, 1e-3, 0.04) == pytest.approx(0.06)
    assert orbit_band("sat", 10.0, 1e-3, 0.05) == 0.0
    assert orbit_band("sat", 1 / (0.1 * 0.1), 1e-3, 0.05) == pytest.approx(0.05)   # K T = 2φ
    s = orbit_band("tanh", 100.0, 1e-3, 0.02)
    assert 2 * s == pytest.approx(0.1 * np.tanh(s / 0.02), rel=1e-12) and s > 0.02
    assert orbit_band("implicit", 100.0, 1e-3, 0.05) == 0.0


@pytest.mark.parametrize("law", ["sign", "implicit"])
def test_backends_agree_on_the_sampled_run(law):
    d = small(law, {"t_final": 0.6, "sensing": {"position_noise": 0.01, "heading_noise": 0.01,
                                                 "rate_noise": 0.02, "delay": 2,
                                                 "position_quantum": 0.005, "seed": 4}},
              robot={"max_torque": 20.0})
    a, b = simulate(d), simulate(d, backend="c")
    for key in ("X", "Xdot", "theta", "thetadot", "U", "s"):
        assert np.array_equal(getattr(a, key), getattr(b, key)), key
    assert np.array_equal(a.U_samples, b.U_samples)
    assert len(a.U_samples) == 300 and a.diverged_at is None


def test_sensing_changes_what_the_controller_sees_not_the_plant():
    clean = simulate(small(simulation={"t_final": 0.2}))
    noisy = simulate(small(simulation={"t_final": 0.2, "sensing": {"rate_noise": 0.05}}))
    assert np.array_equal(clean.X[0], noisy.X[0])           # the true state starts alike
    assert not np.array_equal(clean.U_samples[0], noisy.U_samples[0])   # the torque does not
    delayed = simulate(small(simulation={"t_final": 0.2, "sensing": {"delay": 3}}))
    # the first periods see the first measurement; then the one taken 3 periods earlier
    assert np.array_equal(delayed.U_samples[:1], clean.U_samples[:1])
    assert not np.array_equal(delayed.U_samples[3], clean.U_samples[3])


def test_zero_order_hold_holds_the_torque():
    run = simulate(small(simulation={"t_final": 0.1}))
    m = 2
    assert np.array_equal(run.U[:-1:m], run.U[1::m][:len(run.U[:-1:m])])
    assert np.array_equal(run.U[:-1:m], run.U_samples)


@pytest.fixture(scope="module")
def paper_1ms():
    """The paper's case for 1 s at T = 1 ms, explicit sgn and implicit (C backend)."""
    return {law: simulate(paper("simulation.control_period=0.001", f'gains.switching="{law}"'),
                          t_final=1.0, backend="c") for law in ("sign", "implicit")}


def test_paper_intra_band_explicit_and_implicit(paper_1ms):
    design = paper_1ms["sign"].design
    K = design.level_gains()[0].reaching_rate            # δ/ε_intra = 100
    band = {}
    for law, run in paper_1ms.items():
        band[law], window = measured_band(run.t, run.level("intra")["s"], 0.5, 1e-3)
        assert window == "after reaching"
    assert 0.5 * K * 1e-3 <= band["sign"] <= 2 * K * 1e-3
    assert band["implicit"] * 100 <= band["sign"]


def test_small_design_implicit_versus_sign():
    reports = {law: verify(small(law), backend="c") for law in ("sign", "implicit")}
    sign, implicit = reports["sign"], reports["implicit"]
    assert implicit.passed, str(implicit)
    assert implicit.torque_chatter * 100 <= sign.torque_chatter
    for a, b in zip(sign.levels, implicit.levels, strict=True):
        assert b.quasi_sliding_band * 100 <= a.quasi_sliding_band
        # sgn: K T plus the held equivalent control's drift; implicit: that drift alone,
        # O(T²), far above the rounding level and below sgn's band
        assert a.reaching_rate * 2e-3 <= a.predicted_band <= 1.1 * a.reaching_rate * 2e-3
        assert 1e-12 < b.predicted_band < 1e-2 * a.predicted_band
        for lv in (a, b):
            ratio = lv.quasi_sliding_band / lv.predicted_band
            assert 0.5 <= ratio <= 2.0, (lv.name, ratio)
        assert abs(b.settling_time - a.settling_time) <= 0.1 * a.settling_time
    assert sign.passed, str(sign)
    # seeded fault for reaching-drift: 3 mm of position noise shifts the centroid's reaching
    noisy = verify(small("implicit", {"sensing": {"position_noise": 0.003}}), backend="c")
    drift = next(c for c in noisy.checks if c.name == "reaching-drift-centroid")
    assert not drift.passed and drift.value > 0.05


def test_paper_at_10ms_diverges_quickly(tmp_path, capsys):
    out = tmp_path / "r.json"
    code = main(["verify", "sarkar-kar-3x3", "--quiet", "--backend", "c", "--set",
                 "simulation.control_period=0.01", "--json", str(out)])
    assert code == 1        # quickly: the run stops at the divergence (diverged_at < 1 s below)
    assert "Traceback" not in capsys.readouterr().err
    report = json.loads(out.read_text())
    assert report["passed"] is False
    diverged = next(c for c in report["checks"] if c["name"] == "diverged")
    assert diverged["passed"] is False and 0 < diverged["value"] < 1.0
    for lv in report["levels"]:
        assert isinstance(lv["quasi_sliding_band"], float)
        assert isinstance(lv["predicted_band"], float)


def test_torque_limit_is_applied_and_checked():
    limit = 8.0
    report = verify(small("implicit", {"t_final": 3.0}, robot={"max_torque": limit}),
                    backend="c")
    run = report.run
    assert report.peak_commanded_torque > limit
    assert report.peak_torque <= limit
    assert np.abs(run.applied_samples()).max() <= limit
    assert 0 < report.saturated_fraction <= 1
    # seeded fault: at 2 N m the wheels still saturate after the levels reached
    # (from the start this seeded fault was written for: its levels reach within 3 s at 2 N m)
    start = {"t_final": 3.0, "initial": {"seed": 3, "box": [12.0, 12.0]}}
    tight = verify(small("implicit", start, robot={"max_torque": 2.0}), backend="c")
    sat = next(c for c in tight.checks if c.name == "saturation")
    assert not sat.passed and sat.value > 0
    # and it passes when the limit is never met after reaching
    loose = verify(small("implicit", {"t_final": 3.0}, robot={"max_torque": 1e4}), backend="c")
    assert next(c for c in loose.checks if c.name == "saturation").passed
    assert loose.saturated_fraction == 0.0


def test_diverged_check_passes_on_a_bounded_run():
    report = verify(small("implicit", {"t_final": 1.0}), backend="c")
    check = next(c for c in report.checks if c.name == "diverged")
    assert check.passed and report.diverged_at is None


def test_envelope_command(tmp_path, capsys):
    path = small("implicit").save(tmp_path / "small.toml")
    out = tmp_path / "env.json"
    code = main(["envelope", str(path), "--only", "control_period,noise", "--rtol", "0.5",
                 "--t-final", "6", "--json", str(out)])
    assert code == 0
    data = json.loads(out.read_text())
    assert {"max_control_period", "min_torque_limit", "max_position_noise"} <= set(data)
    assert data["max_control_period"] >= 2e-3          # the design's own period passes
    assert data["min_torque_limit"] is None             # not searched (--only)
    assert 0 < data["max_position_noise"] < 10
    failed = [t for t in data["trials"] if not t["passed"]]
    assert failed                                       # every bracket ended on a failure
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("envelope ")]
    assert len(lines) == len(data["trials"])            # one progress line per trial
    assert main(["envelope", str(path), "--only", "speed"]) == 2


@pytest.mark.embedded
def test_firmware_runs_the_sampled_loop(toolchain):
    from petal.target import cpu_load, target_check

    design = paper("simulation.control_period=0.001", 'gains.switching="implicit"',
                   "robot.max_torque=100", "simulation.sensing.delay=1",
                   "simulation.sensing.position_quantum=0.001")
    report = target_check(design, n_trajectory=100, n_random=100, loop_time=0.02)
    assert report.passed, str(report)
    assert report.control_period == 1e-3 and report.loop_steps == 200
    assert 0 < report.loop_error <= report.loop_tolerance
    assert cpu_load(report.instructions_per_call, 1e-3) == pytest.approx(
        report.instructions_per_call / 168e3)


def test_continuous_runs_end_early_when_they_diverge():
    # δ_intra = 1e6 (the largest gain a design may have) with ε 1e-3 at dt = 10 ms: the first
    # steps throw the robots beyond 1e6 m
    d = make_design([3, 3], gains={"epsilon": [1e-3, 0.3], "delta": [1e6, 1.0, 1.0]},
                    simulation={"t_final": 1.0, "dt": 1e-2,
                                "initial": {"seed": 3, "box": [12.0, 12.0]}})
    runs = [simulate(d), simulate(d, backend="c")]
    for run in runs:
        assert run.diverged_at == pytest.approx(0.01) and np.all(np.isfinite(run.X))
    assert np.array_equal(runs[0].X, runs[1].X)
    report = verify(d)
    assert not report.passed and report.diverged_at == pytest.approx(0.01)
    assert not next(c for c in report.checks if c.name == "diverged").passed


def test_continuous_run_saturates_too():
    d = make_design([3, 3], robot={"max_torque": 5.0},
                    simulation={"t_final": 0.3, "dt": 1e-3,
                                "initial": {"seed": 3, "box": [12.0, 12.0]}})
    run = simulate(d, backend="c")
    assert np.abs(run.U).max() > 5.0 >= np.abs(run.applied_samples()).max()
    assert np.array_equal(simulate(d).X, run.X)


@pytest.mark.parametrize("rtol", ["1e-17", "2e-16", "0", "-0.1", "nan", "inf", "1e-7"])
def test_an_envelope_tolerance_the_bisection_cannot_reach_is_refused(capsys, rtol):
    """Issue 25 G: below double epsilon the geometric bisection never ended."""
    assert main(["envelope", "sarkar-kar-3x3", "--rtol", rtol, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith("petal: error: --rtol: the bisection tolerance must be a finite "
                          "number ≥ 1e-06")


def test_the_geometric_bisection_ends_between_adjacent_doubles():
    from petal.verification.bisection import geometric

    calls = []

    def passes(x):
        calls.append(x)
        return x >= 1.0 + 2**-40

    found = geometric(passes, 1.0, 2.0, 1e-300)   # a tolerance no ratio of doubles reaches
    assert found == 1.0 + 2**-40 or 1.0 < found < 1.0 + 2**-39
    assert len(calls) < 200

"""The onboard team's closed loop over the network model (petal.simulation.onboard)."""

import shutil

import numpy as np
import pytest

from petal.codegen.onboard_c import SAFE_POLICY
from petal.design.loader import load_with_overrides
from petal.errors import DesignError
from petal.simulation import simulate
from petal.simulation.onboard import Network, simulate_onboard

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="no C compiler")


@pytest.fixture(scope="module")
def traction():
    """The paper's team at 1 kHz (implicit law), 5 s."""
    return load_with_overrides("sarkar-kar-3x3-traction", ["simulation.t_final=5"])


def test_ideal_network_closes_the_central_loop(traction):
    """Every robot stepping itself on every teammate's message of the same instant: the
    closed loop is the central one, 5000 periods (measured: positions within 7e-15 m, commands
    within 2e-12 N m)."""
    run = simulate_onboard(traction)
    central = simulate(traction, backend="c", record_every=1)
    assert run.X.shape == (5000, 18) and run.diverged_at is None
    assert np.abs(run.X - central.X[:5000]).max() <= 1e-9
    assert np.abs(run.U - central.U_samples[:5000]).max() <= 1e-9 * np.abs(central.U).max()
    assert (run.safe_policy_periods == 0).all() and (run.age_max == 0).all()


def test_the_ages_of_a_slow_late_network(traction):
    """10 Hz messages 50 ms late, no loss: the information a robot acts on is 50 to 149 ms old
    (mean 99.5 ms), and it brakes for the first 50 periods, before any message arrived."""
    run = simulate_onboard(traction, Network(rate=10, delay=0.05))
    assert np.allclose(run.age_max, 0.149, atol=1e-9)
    assert np.allclose(run.age_mean, 0.0995, atol=2e-3)
    assert (run.safe_policy_periods == 50).all()
    assert (run.codes[:50] == SAFE_POLICY).all() and (run.codes[50:] == 0).all()


def test_a_lossy_network_is_deterministic_in_its_seed(traction):
    design = load_with_overrides("sarkar-kar-3x3-traction", ["simulation.t_final=1"])
    lossy = Network(rate=100, delay=0.01, jitter=0.01, loss=0.2, seed=3)
    a, b = simulate_onboard(design, lossy), simulate_onboard(design, lossy)
    c = simulate_onboard(design, Network(rate=100, delay=0.01, jitter=0.01, loss=0.2, seed=4))
    assert np.array_equal(a.U, b.U) and np.array_equal(a.age_mean, b.age_mean)
    assert not np.array_equal(a.U, c.U)


def test_with_every_message_lost_every_robot_applies_the_safe_policy_every_period():
    design = load_with_overrides("sarkar-kar-3x3-traction", ["simulation.t_final=0.2"])
    run = simulate_onboard(design, Network(loss=1.0))
    assert (run.safe_policy_periods == 200).all() and np.isnan(run.age_max).all()
    assert (np.abs(run.U).max(axis=0) > 0).all()   # the brake, not nothing


def test_the_sign_law_needs_consistent_information_where_a_boundary_layer_does_not():
    """100 Hz messages, no delay, 1 kHz control, 10 s of the paper's team. With sgn the robots
    disagree on the sign of surfaces near zero, and each disagreement leaks the intra level's
    K = 100 into the slow levels: the formation error reaches 42 m (measured; 0.030 m with the
    ideal network). The same gains
    with sat (φ = 0.5) end at 9.1e-3 m, the ideal network's 5.9e-3 m order; at 10 Hz and
    50 ms late the information (up to 0.15 s old) is too old for the intra level's K/φ =
    200 1/s even with sat (7.9 m measured)."""
    base = ["simulation.control_period=0.001", "simulation.t_final=10"]
    net = Network(rate=100)
    sign = simulate_onboard(load_with_overrides("sarkar-kar-3x3", base), net)
    layer = load_with_overrides("sarkar-kar-3x3", [*base, 'gains.switching="sat"',
                                                   "gains.boundary_layer=0.5"])
    sat, sat_ideal = simulate_onboard(layer, net), simulate_onboard(layer)
    assert sign.formation_error[-1] > 1.0
    assert sat.formation_error[-1] <= 3 * sat_ideal.formation_error[-1] + 1e-3
    assert simulate_onboard(layer, Network(rate=10, delay=0.05)).formation_error[-1] > 1.0


@pytest.mark.parametrize("key, value", [("loss", 1.5), ("delay", -1.0), ("rate", 0.0),
                                        ("jitter", float("nan")), ("max_age", 0.0),
                                        ("seed", -1)])
def test_bad_network_values_name_their_key(key, value, traction):
    with pytest.raises(DesignError, match=rf"^network\.{key}: ") as err:
        simulate_onboard(traction, Network(**{key: value}))
    assert "\n" not in str(err.value)


def test_a_continuous_design_is_refused():
    with pytest.raises(DesignError, match="simulation.control_period"):
        simulate_onboard(load_with_overrides("sarkar-kar-3x3", []))


def _cli(*args):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-c", "import sys; from petal.apps.cli import main; "
                           "sys.exit(main(sys.argv[1:]))", *args], capture_output=True,
                          text=True)


def test_the_network_section_is_read_and_absent_changes_nothing():
    design = load_with_overrides("sarkar-kar-3x3-traction", ["network.rate=10",
                                                             "network.loss=0.2"])
    assert design.network == Network(rate=10.0, loss=0.2)
    assert load_with_overrides("sarkar-kar-3x3-traction", []).network is None


@pytest.mark.parametrize("setting, key", [("network.loss=1.5", "network.loss"),
                                          ("network.delay=-0.1", "network.delay"),
                                          ("network.rate=0", "network.rate"),
                                          ("network.bogus=1", "network.bogus")])
def test_bad_network_section_values_are_one_line_exit_2(setting, key):
    done = _cli("simulate", "sarkar-kar-3x3-traction", "--set", setting, "--quiet")
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and key in done.stderr


def test_petal_simulate_reports_the_network_and_verify_checks_the_onboard_team(tmp_path):
    """`petal simulate` with [network] runs the onboard team and reports, per robot, the ages
    and safe-policy periods and the formation error the network adds; `petal verify` checks
    the same onboard run (not the central loop in its place) and its JSON carries the same
    network object."""
    import json

    sets = ["--set", "simulation.t_final=0.5", "--set", "network.rate=10", "--set",
            "network.delay=0.05"]
    done = _cli("simulate", "sarkar-kar-3x3-traction", *sets, "--quiet", "--json",
                str(tmp_path / "run.json"))
    assert done.returncode == 0, done.stderr
    report = json.loads((tmp_path / "run.json").read_text())
    robots = report["network"]["robots"]
    assert [r["robot"] for r in robots] == list(range(1, 10))
    assert all(r["safe_policy_periods"] == 50 and abs(r["age_max"] - 0.149) < 1e-9
               for r in robots)
    assert report["network"]["added_formation_error_final"] > 0
    checked = _cli("verify", "sarkar-kar-3x3-traction", *sets, "--quiet", "--json",
                   str(tmp_path / "verify.json"))
    assert checked.returncode in (0, 1), checked.stderr
    verified = json.loads((tmp_path / "verify.json").read_text())
    assert verified["network"]["robots"] == robots
    assert verified["network"]["added_formation_error_final"] == pytest.approx(
        report["network"]["added_formation_error_final"], rel=1e-12)

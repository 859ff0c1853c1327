"""The onboard team's asynchronous clocks and the seeded faults of its loop
(petal.simulation.onboard, petal.design.network)."""

import shutil

import numpy as np
import pytest

from petal.codegen.onboard_c import SAFE_POLICY
from petal.design.loader import load_with_overrides
from petal.errors import DesignError
from petal.simulation import simulate
from petal.simulation.onboard import Faults, Network, sampling_instants, simulate_onboard

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="no C compiler")

T = 1e-3


@pytest.fixture(scope="module")
def short():
    """The paper's team at 1 kHz (implicit law), 0.3 s."""
    return load_with_overrides("sarkar-kar-3x3-traction", ["simulation.t_final=0.3"])


def test_each_robot_samples_at_its_own_offset_and_drift():
    net = Network(clock_offset=(0.0, 2e-4, 9e-4), clock_drift=(0.0, 100.0, -50.0))
    instants = sampling_instants(net, 3, T, 0.01)
    assert np.array_equal(instants[0], np.arange(10) * T)
    assert np.allclose(instants[1], 2e-4 + np.arange(10) * T * (1 + 1e-4), atol=1e-15)
    assert np.allclose(instants[2], 9e-4 + np.arange(10) * T * (1 - 5e-5), atol=1e-15)
    drawn = Network(clock_offset="random", seed=5).offsets(9, T)
    assert ((drawn >= 0) & (drawn < T)).all() and len(set(drawn)) == 9
    assert np.array_equal(drawn, Network(clock_offset="random", seed=5).offsets(9, T))
    assert not np.array_equal(drawn, Network(clock_offset="random", seed=6).offsets(9, T))


def test_asynchronous_clocks_are_deterministic_and_integrate_between_every_instant(short):
    """Random offsets and a drift: the same seed gives the same bits; every robot steps 300
    times, at its own instants; the plant's steps (each at most dt) end on every instant."""
    net = Network(clock_offset="random", clock_drift=(0, 0, 0, 0, 0, 0, 0, 0, 200.0), seed=2)
    a, b = simulate_onboard(short, net), simulate_onboard(short, net)
    assert np.array_equal(a.U, b.U) and np.array_equal(a.X, b.X)
    instants = sampling_instants(net, 9, T, 0.3)
    assert [len(v) for v in instants[:8]] == [300] * 8 and len(instants[8]) in (299, 300)
    assert np.array_equal(a.t, np.sort(np.concatenate(instants)))   # 9 robots, no two at once
    assert np.all(np.diff(a.t) > 0) and np.all(np.diff(a.t) <= T)
    run = simulate(short.replace_source("network", clock_offset="random", seed=2))
    assert np.all(np.diff(run.t) <= short.simulation.dt * (1 + 1e-12))
    assert np.isin(np.round(run.t_samples, 12), np.round(run.t, 12)).all()


def test_forcing_the_clocks_synchronous_is_seen_in_the_ages(short):
    """Seeded fault: with random offsets a robot acts on teammates' messages up to one period
    old (mean about T/2); forced synchronous, every age is 0: the ages of the report tell
    the two apart, and so do the commands."""
    net = Network(clock_offset="random", seed=1)
    honest = simulate_onboard(short, net)
    forced = simulate_onboard(short, net, faults=Faults(synchronous_clocks=True))
    assert (honest.age_max > 0.3 * T).all() and (honest.age_max < T).all()
    assert (honest.age_mean > 0.1 * T).all()
    assert (forced.age_max == 0).all() and (forced.age_mean == 0).all()
    assert len(forced.t) == 300 and len(honest.t) > 300


def test_a_robot_that_ignores_message_age_never_applies_its_safe_policy(short):
    """Seeded fault: messages 0.3 s late against max_age 0.2 s: an honest robot brakes at every
    step (what it holds is always too old), a robot that treats its latest messages as fresh
    brakes only before the first one arrived (300 periods against 0.3 s: none arrive before
    the end — so over 0.5 s)."""
    design = load_with_overrides("sarkar-kar-3x3-traction", ["simulation.t_final=0.5"])
    net = Network(rate=100, delay=0.3, max_age=0.2)
    honest = simulate_onboard(design, net)
    faulty = simulate_onboard(design, net, faults=Faults(ignore_age=True))
    assert (honest.safe_policy_periods == 500).all()
    assert (faulty.safe_policy_periods == 300).all()   # t < 0.3 s: nothing heard yet
    assert (faulty.codes[300:] == 0).all() and (honest.codes[300:] == SAFE_POLICY).all()
    assert np.allclose(honest.age_max, faulty.age_max)   # the ages are the network's, true


def test_messages_without_the_velocity_break_the_equivalence_with_the_central_loop(short):
    """Seeded fault: over the ideal network the team's commands are the central controller's
    (1e-9); with the velocity dropped from the messages the teammates' rates are zero and the
    commands part from it by far more."""
    central = simulate(short, backend="c", record_every=1)
    honest = simulate_onboard(short)
    faulty = simulate_onboard(short, faults=Faults(drop_velocity=True))
    scale = np.abs(central.U).max()
    assert np.abs(honest.U - central.U_samples[:300]).max() <= 1e-9 * scale
    assert np.abs(faulty.U - central.U_samples[:300]).max() > 1e-2 * scale


@pytest.mark.parametrize("setting, key", [
    ('network.clock_offset="rnd"', "network.clock_offset"),
    ("network.clock_offset=[0, 0]", "network.clock_offset"),
    ("network.clock_offset=0.001", "network.clock_offset"),        # = T: outside [0, T)
    ("network.clock_offset=[0, 0, 0, 0, 0, 0, 0, 0, -1e-4]", "network.clock_offset[8]"),
    ("network.clock_drift=2e5", "network.clock_drift"),
    ("network.clock_drift=[1, 2]", "network.clock_drift"),
    ("network.loss=[0, 0, 0, 0, 0, 0, 0, 0, 1.5]", "network.loss[8]"),
    ("network.loss=-0.1", "network.loss"),
    ("network.jitter=-1", "network.jitter"),
    ("network.max_age=0", "network.max_age")])
def test_bad_clock_and_loss_values_name_their_key(setting, key):
    with pytest.raises(DesignError, match=rf"^{key.replace('[', '.').replace(']', '.')}"
                       r"\S*: ") as err:
        load_with_overrides("sarkar-kar-3x3-traction", [setting])
    assert "\n" not in str(err.value) and key in str(err.value)


def test_without_a_network_section_and_over_the_ideal_network_nothing_changes(short):
    """No [network]: the central loop (Sampled), bit for bit what it was; an ideal [network]:
    the onboard team on the synchronous clocks, the same periods."""
    from petal.simulation.loop import Networked, Sampled, control_loop

    loop = control_loop(short)
    assert type(loop) is Sampled
    ideal = short.replace_source("network", seed=3)
    assert ideal.network.ideal and ideal.network.synchronous
    assert isinstance(control_loop(ideal), Networked)
    run = simulate(ideal)
    assert np.array_equal(run.t_samples, np.arange(300) * T)


def test_before_the_first_instant_the_plant_runs_on_no_command(short):
    """Every robot offset by 0.4 ms: the plant moves from t = 0 with U = 0 until then, and the
    records keep the team's time (the first sample at 0.4 ms, the records from 0)."""
    run = simulate(short.replace_source("network", clock_offset=4e-4))
    assert run.t[0] == 0 and run.t_samples[0] == pytest.approx(4e-4)
    assert np.all(run.U[run.t < 4e-4 - 1e-12] == 0)
    assert np.allclose(run.t_samples[:3], 4e-4 + np.arange(3) * T)
    assert np.all(np.diff(run.t) <= short.simulation.dt * (1 + 1e-12))


def test_a_clock_offset_beyond_the_period_names_the_period():
    """The one line says what T is (a user gave 0.02 s on a 10 ms design)."""
    from petal.design.loader import load_with_overrides
    from petal.errors import DesignError

    with pytest.raises(DesignError, match=r"^network\.clock_offset: .*T = "
                       r"simulation\.control_period = 0\.01 s\), got 0\.02$"):
        load_with_overrides("sarkar-kar-3x3-onboard", ["network.clock_offset=0.02"])


def test_petal_simulate_of_a_network_design_reports_the_run_end():
    """`t_final` in `petal simulate`'s JSON is where the run ended (1.0 for a 1 s run), as for
    a design without [network], not the last period's start (0.99)."""
    from petal.design.loader import load_with_overrides
    from petal.simulation.network_report import network_figures

    design = load_with_overrides("sarkar-kar-3x3-onboard", ["simulation.t_final=0.3"])
    assert network_figures(design)["t_final"] == 0.3

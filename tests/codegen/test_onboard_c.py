"""The onboard C (``petal generate --onboard``): one step per robot against the central C on
closed-loop runs and random states, the messages and their layout, stale information and the
safe policy, the guards, strictness and the code's size for teams of 9, 50 and 200."""

import shutil
import struct
import subprocess
import sys

import numpy as np
import pytest

import petal
from petal.codegen import CodegenOptions
from petal.codegen.host import build
from petal.codegen.onboard_c import SAFE_POLICY, WIRE_BYTES, generate_onboard, max_age
from petal.design.loader import load_with_overrides
from petal.design.presets import preset_names
from petal.errors import DesignError
from petal.law.onboard import brake_rate
from petal.native import abi
from petal.native.compiler import WARNINGS
from petal.simulation import simulate

from ..conftest import make_design, random_state
from .conftest import run_sanitized_harness
from .onboard_harness import OnboardTeam

CC = shutil.which("cc") or shutil.which("gcc")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler")


def per_robot_error(U_on: np.ndarray, U_c: np.ndarray) -> np.ndarray:
    """|ΔU_i|∞ / |U_i|∞ for every robot i of one period."""
    return (np.abs(U_on - U_c).reshape(-1, 2).max(axis=1)
            / np.abs(U_c).reshape(-1, 2).max(axis=1))


def closed_loop_errors(design, folder, record_every: int):
    """Per-robot relative and absolute differences, every recorded period, between the onboard
    team over an ideal network and the central C's U on the central loop's run."""
    team = OnboardTeam(design, folder)
    run = simulate(design, backend="c", record_every=record_every)
    sampled = run.U_samples is not None
    rel, absolute, scale = [], [], 0.0
    for k in range(len(run.t_samples) if sampled else len(run.t)):
        if sampled:
            assert run.t[k] == run.t_samples[k]   # the row is the period's measurement
        U_c = run.U_samples[k] if sampled else run.U[k]
        U_on, codes = team.period(run.t[k], run.X[k], run.Xdot[k], run.theta[k],
                                  run.thetadot[k])
        assert (codes == abi.OK).all(), (k, codes)
        rel.append(per_robot_error(U_on, U_c))
        absolute.append(np.abs(U_on - U_c).max())
        scale = max(scale, np.abs(U_c).max())
    return np.array(rel), np.array(absolute), scale


@pytest.mark.parametrize("preset", ["sarkar-kar-3x3", "sarkar-kar-3x3-scaled",
                                    "sarkar-kar-3x3-avoid", "crossing-groups"])
def test_ideal_network_gives_the_central_commands_every_robot_every_period(preset,
                                                                          tmp_path):
    """The paper's case (sign law, 20 s, every 10 ms), its time-scaled variant, and two
    designs with the potential (every pair's repulsion summed by each robot): the team of
    onboard steps gives the central C's U to 1e-9 relative, robot by robot (measured: 3.7e-15
    on sarkar-kar-3x3, 2.4e-15 on sarkar-kar-3x3-avoid)."""
    design = petal.load(preset)
    rel, _, _ = closed_loop_errors(design, tmp_path, record_every=100)
    assert rel.shape == (2001, design.n_robots)
    assert rel.max() <= 1e-9


def test_where_the_sign_law_disagrees_its_surface_is_at_rounding_level(tmp_path):
    """swap-pairs keeps the inter level's y-surface at ~1e-16 by mirror symmetry: there sgn of
    two evaluations that differ in rounding may differ (measured: 0 of 1501 periods with the
    tree walk's order of operations, 22 with Φ's rows). Every period where the onboard team and
    the central C differ has some |s_k| < 1e-12."""
    design = petal.load("swap-pairs")
    team = OnboardTeam(design, tmp_path)
    run = simulate(design, backend="c", record_every=100)
    disagree = 0
    for k in range(len(run.t)):
        U_on, _ = team.period(run.t[k], run.X[k], run.Xdot[k], run.theta[k], run.thetadot[k])
        if per_robot_error(U_on, run.U[k]).max() > 1e-9:
            disagree += 1
            s = np.array(design.symbolic.surfaces(run.t[k], run.X[k], run.Xdot[k])[2]).ravel()
            assert np.abs(s).min() < 1e-12, k
    assert disagree < 0.05 * len(run.t)


@pytest.mark.parametrize("potential", [{"b": 4.0, "c": 2.0, "mode": "robust"},
                                       {"b": 4.0, "c": 2.0, "cutoff": 2.5},
                                       {"b": 4.0, "c": 2.0, "cutoff": 2.5, "mode": "robust",
                                        "levels": ["intra"]}])
def test_ideal_network_with_the_potential_in_each_mode(potential, tmp_path):
    """Robots packed within a few metres (every pair's repulsion, both sides of r_c): random
    states, every robot equals the central C (with a cut-off both use the grid pair loop)."""
    design = make_design([2, 3, 4], potential=potential,
                         gains={"lambda": 1.0, "delta": 1.0, "epsilon": [0.3, 0.3],
                                "switching": "sat", "boundary_layer": 1.0})
    team, lib = OnboardTeam(design, tmp_path), build(design)
    rng = np.random.default_rng(2)
    worst = 0.0
    for t in np.sort(rng.uniform(0, 20, 200)):
        state = random_state(design.n_robots, rng, scale=1.5)
        U_on, codes = team.period(t, *state)
        assert (codes == abi.OK).all()
        worst = max(worst, per_robot_error(U_on, lib.control(t, *state)).max())
    assert worst <= 1e-9


@pytest.mark.parametrize("interface, override", [
    ("twist", None), ("wheel_speed", 'robot.overrides={"3"={max_turn_rate=2.0, offset=0.06}}')])
def test_ideal_network_gives_the_central_commands_of_a_velocity_design(interface, override,
                                                                       tmp_path):
    """robotarium-9 without its safety filter (twist, and a wheel-speed variant whose robot 3
    has its own offset and turn-rate limit; implicit law every 33 ms, limits on v, ω and the
    wheel speeds): every robot, every period, 1e-9 relative (measured 1.4e-11 for twist)."""
    design = load_with_overrides("robotarium-9", ['safety.method="none"',
                                                  f'robot.interface="{interface}"',
                                                  *([override] if override else [])])
    rel, _, _ = closed_loop_errors(design, tmp_path, record_every=10)
    assert rel.shape == (1818, 9)
    assert rel.max() <= 1e-9


def test_a_limit_only_some_robots_have_leaves_the_others_unscaled(tmp_path):
    """Robot 2 alone has max_speed (the others' table entry is the largest finite real, whose
    factor is exactly 1): random states, every robot equals the central C."""
    design = make_design([2, 3], robot={"interface": "twist", "offset": 0.1,
                                        "overrides": {"2": {"max_speed": 0.3}}},
                         gains={"lambda": 1.0, "delta": 1.0, "epsilon": [0.5, 0.5],
                                "switching": "sat", "boundary_layer": 0.5})
    team, lib = OnboardTeam(design, tmp_path), build(design)
    rng = np.random.default_rng(9)
    worst, limited = 0.0, 0
    for t in np.sort(rng.uniform(0, 20, 200)):
        X, Xdot, theta, thetadot = random_state(5, rng, scale=3.0)
        U_on, codes = team.period(t, X, Xdot, theta, thetadot)
        assert (codes == abi.OK).all()
        worst = max(worst, per_robot_error(U_on, lib.control(t, X, theta)).max())
        limited += abs(abs(U_on[2]) - 0.3 * (1 - 2.0**-20)) < 1e-15
    assert worst <= 1e-9
    assert limited > 20   # robot 2's limit acted


def test_a_velocity_robot_beyond_max_age_stops(tmp_path):
    design = load_with_overrides("robotarium-9", ['safety.method="none"'])
    team = OnboardTeam(design, tmp_path)
    deliver = np.ones((9, 9), np.uint8)
    deliver[3, 5] = 0   # robot 4 never hears robot 6
    rng = np.random.default_rng(8)
    X, Xdot, theta, thetadot = random_state(9, rng, scale=1.0)
    U, codes = team.period(1.0, X, Xdot, theta, thetadot, deliver=deliver)
    assert codes[3] == SAFE_POLICY and (np.delete(codes, 3) == abi.OK).all()
    assert (U[6:8] == 0).all() and (np.abs(np.delete(U, [6, 7])) > 0).any()


def test_ideal_network_on_the_implicit_1khz_preset_is_within_1e_9_robot_by_robot(tmp_path):
    """sarkar-kar-3x3-traction (implicit law, T = 1 ms, 20 000 periods). The implicit law
    divides s by K_k T (6e-5 m/s on the intra level), so a position's rounding (ulp 3.6e-15 m
    at 30 m) moves U by ~1e-12 N m, 7.5e-9 relative where the commands are 3e-4 N m: the
    step's Z_k by running means over the tree round less than sums over Φ's rows did
    (measured: 1.5e-13 per robot, 2.2e-16 N m absolute; 7.5e-9 with Φ's rows)."""
    design = petal.load("sarkar-kar-3x3-traction")
    rel, absolute, scale = closed_loop_errors(design, tmp_path, record_every=1)
    assert rel.shape == (20000, 9)
    assert rel.max() <= 1e-9
    assert absolute.max() <= 1e-9 * scale


@pytest.mark.parametrize("groups, transform", [([[2, 3], [4, 2]], "jacobi"),
                                               ([2, 4, 3], "jacobi-paper"),
                                               ([[3, 2], [2, 2, 2]], "jacobi"),
                                               ([[2, 3], [3, 2, 2]], "custom")])
def test_ideal_network_equals_the_central_c_on_other_trees(groups, transform, tmp_path):
    """Unequal groups, three and four levels, a custom node's rows beside Jacobi nodes: random
    states, every robot."""
    custom = {"custom": {"root": [[1, -1]], "2": [[1, -1, 0], [0.5, 0.5, -1]]}}
    topology = {"groups": groups, "transform": transform, **(custom if transform == "custom"
                                                            else {})}
    depth = 3 if isinstance(groups[0], list) else 2
    design = make_design(groups, topology=topology,
                         gains={"lambda": 1.0, "delta": 1.0, "epsilon": [0.3] * depth,
                                "switching": "sat", "boundary_layer": 0.1})
    team, lib = OnboardTeam(design, tmp_path), build(design)
    rng = np.random.default_rng(5)
    worst = 0.0
    for t in np.sort(rng.uniform(0, 20, 200)):   # the inbox keeps the newest message
        state = random_state(design.n_robots, rng)
        U_on, codes = team.period(t, *state)
        assert (codes == abi.OK).all()
        worst = max(worst, per_robot_error(U_on, lib.control(t, *state)).max())
    assert worst <= 1e-9


@pytest.fixture(scope="module")
def paper_team(tmp_path_factory):
    design = petal.load("sarkar-kar-3x3")
    return design, OnboardTeam(design, tmp_path_factory.mktemp("onboard")), build(design)


@pytest.fixture(scope="module")
def layer_team(tmp_path_factory):
    """The paper's team with a wide saturation layer: U depends on the positions (with sgn it
    does only through the signs)."""
    design = make_design([3, 3, 3], gains={"lambda": 1.0, "delta": 1.0, "epsilon": [0.5, 0.5],
                                           "switching": "sat", "boundary_layer": 10.0})
    return design, OnboardTeam(design, tmp_path_factory.mktemp("layer")), build(design)


def _extrapolated(X, Xdot, age, me):
    out = X + Xdot * age
    out[2 * me:2 * me + 2] = X[2 * me:2 * me + 2]
    return out


def test_stale_messages_are_extrapolated_by_velocity_times_age(layer_team):
    """Messages of t0 stepped at t0 + age: the command is the central law at the positions
    p + v·age (and the messages' velocities); it is not the law at the unextrapolated ones
    (a robot that ignores the age fails this)."""
    design, team, lib = layer_team
    rng = np.random.default_rng(3)
    X, Xdot, theta, thetadot = random_state(9, rng)
    me, t0, age = 4, 2.0, 0.15
    robot, rc = team.robot(me + 1)
    assert rc == abi.OK
    for j in range(9):
        team.lib.t_receive(robot, j + 1, t0, team._arr(X[2 * j:2 * j + 2]).ctypes.data,
                           team._arr(Xdot[2 * j:2 * j + 2]).ctypes.data)
    U, flags = np.zeros(2), np.zeros(1, np.intc)
    assert team.lib.t_step(robot, t0 + age, team._arr(X[2 * me:]).ctypes.data,
                           team._arr(Xdot[2 * me:]).ctypes.data, theta[me], thetadot[me],
                           U.ctypes.data, flags.ctypes.data) == abi.OK
    assert flags[0] == 0
    ref = lib.control(t0 + age, _extrapolated(X, Xdot, age, me), Xdot, theta, thetadot)
    assert np.abs(U - ref[2 * me:2 * me + 2]).max() <= 1e-9 * np.abs(ref[2 * me:]).max()
    unextrapolated = lib.control(t0 + age, X, Xdot, theta, thetadot)[2 * me:2 * me + 2]
    assert np.abs(U - unextrapolated).max() > 1e-6 * np.abs(ref[2 * me:]).max()


def _brake_torque(robot, theta, thetadot, Xdot, rate):
    """B⁻¹(−λ_b Ẋ − A Ẋ − C) from eq. (1) in numpy (docs/concepts.md's B, A, C)."""
    s, c = np.sin(theta), np.cos(theta)
    m, r, d, R = robot.mass, robot.wheel_radius, robot.offset, robot.axle
    J = robot.inertia - m * d * d
    a, b = 1 / (m * r), d * R / (J * r)
    B = np.array([[a * c - b * s, a * c + b * s], [a * s + b * c, a * s - b * c]])
    A = thetadot * np.array([[-s * c, -s * s], [c * c, s * c]])
    C = -d * thetadot**2 * np.array([c, s])
    return np.linalg.solve(B, -rate * Xdot - A @ Xdot - C)


@pytest.mark.parametrize("lost", ["never heard", "older than max_age"])
def test_beyond_max_age_the_robot_brakes_and_says_so(paper_team, lost):
    """A teammate never heard from, or heard from longer ago than max_age: SAFE_POLICY, U the
    brake Ẍ = −λ_b Ẋ (checked against numpy's B⁻¹), and the message flags it. Within max_age
    the same inbox gives OK."""
    design, team, _ = paper_team
    rng = np.random.default_rng(4)
    X, Xdot, theta, thetadot = random_state(9, rng)
    me, t = 2, 5.0
    robot, _ = team.robot(me + 1)
    stamp = t - 1.01 * max_age(design) if lost == "older than max_age" else t
    for j in range(9):
        if lost == "never heard" and j == 7:
            continue
        team.lib.t_receive(robot, j + 1, stamp if j == 7 else t,
                           team._arr(X[2 * j:]).ctypes.data, team._arr(Xdot[2 * j:]).ctypes.data)
    U, flags = np.zeros(2), np.zeros(1, np.intc)
    rc = team.lib.t_step(robot, t, team._arr(X[2 * me:]).ctypes.data,
                         team._arr(Xdot[2 * me:]).ctypes.data, theta[me], thetadot[me],
                         U.ctypes.data, flags.ctypes.data)
    assert rc == SAFE_POLICY and flags[0] == 1
    brake = _brake_torque(design.robots[me], theta[me], thetadot[me], Xdot[2 * me:2 * me + 2],
                          brake_rate(design))
    assert np.allclose(U, brake, rtol=1e-12, atol=1e-12)
    team.lib.t_receive(robot, 8, t, team._arr(X[14:]).ctypes.data,
                       team._arr(Xdot[14:]).ctypes.data)
    assert team.lib.t_step(robot, t, team._arr(X[2 * me:]).ctypes.data,
                           team._arr(Xdot[2 * me:]).ctypes.data, theta[me], thetadot[me],
                           U.ctypes.data, flags.ctypes.data) == abi.OK


def test_guards_arguments_and_non_finite_values(paper_team):
    """ERR_ARGUMENT for robot numbers and senders outside 1..N; a non-finite message is refused
    and leaves the inbox; a non-finite input or output leaves U untouched."""
    _, team, _ = paper_team
    assert team.robot(0)[1] == abi.ERR_ARGUMENT and team.robot(10)[1] == abi.ERR_ARGUMENT
    robot, _ = team.robot(1)
    p, v = team._arr([1.0, 2.0]), team._arr([0.0, 0.0])
    assert team.lib.t_receive(robot, 0, 0.0, p.ctypes.data, v.ctypes.data) == abi.ERR_ARGUMENT
    assert team.lib.t_receive(robot, 10, 0.0, p.ctypes.data, v.ctypes.data) == abi.ERR_ARGUMENT
    nan = team._arr([np.nan, 0.0])
    for j in range(2, 10):
        assert team.lib.t_receive(robot, j, 1.0, nan.ctypes.data, v.ctypes.data) \
            == abi.ERR_NONFINITE
    U, flags = np.full(2, 7.0), np.zeros(1, np.intc)
    X, Xdot = team._arr([0.0, 0.0]), team._arr([0.1, 0.0])
    # the refused messages left the inbox empty: the robot brakes
    assert team.lib.t_step(robot, 1.0, X.ctypes.data, Xdot.ctypes.data, 0.0, 0.0,
                           U.ctypes.data, flags.ctypes.data) == SAFE_POLICY
    for j in range(2, 10):   # now every teammate: the law itself runs
        assert team.lib.t_receive(robot, j, 1.0, team._arr([j, 1.0]).ctypes.data,
                                  v.ctypes.data) == abi.OK
    U[:] = 7.0
    assert team.lib.t_step(robot, 1.0, nan.ctypes.data, Xdot.ctypes.data, 0.0, 0.0,
                           U.ctypes.data, flags.ctypes.data) == abi.ERR_NONFINITE
    assert team.lib.t_step(robot, 1.0, X.ctypes.data, Xdot.ctypes.data, 0.0, 1e200,
                           U.ctypes.data, flags.ctypes.data) == abi.ERR_NONFINITE_OUTPUT
    assert (U == 7.0).all()
    assert team.lib.t_step(robot, 1.0, X.ctypes.data, Xdot.ctypes.data, 0.0, 0.0,
                           U.ctypes.data, flags.ctypes.data) == abi.OK


def test_the_message_is_at_most_30_bytes_with_the_documented_layout(paper_team, tmp_path):
    """The float build's struct is ≤ 30 bytes; the packet is 23 bytes, little-endian: sender
    uint16, flags uint8, then t, p, v as binary32; through the packet the ideal network gives
    the central commands to float's rounding of the teammates' positions."""
    design, team, lib = paper_team
    float_team = OnboardTeam(design, tmp_path, "float")
    assert float_team.lib.t_msg_size() <= 30
    wire = np.zeros(WIRE_BYTES + 4, np.uint8)
    p, v = team._arr([1.5, -2.25]), team._arr([0.125, 3.0])
    team.lib.t_pack(12.5, 300, p.ctypes.data, v.ctypes.data, wire.ctypes.data)
    assert struct.unpack("<HBfffff", wire[:WIRE_BYTES].tobytes()) == (300, 1, 12.5, 1.5, -2.25,
                                                                       0.125, 3.0)
    assert (wire[WIRE_BYTES:] == 0).all()
    rng = np.random.default_rng(6)
    state = random_state(9, rng)
    fresh = OnboardTeam(design, tmp_path / "wire")
    U_wire, codes = fresh.period(3.0, *state, wire=True)
    assert (codes == abi.OK).all()
    X32 = [np.float32(v).astype(float) for v in state[:2]]
    ref = np.array([lib.control(3.0, np.where(np.arange(18) // 2 == i, state[0], X32[0]),
                                np.where(np.arange(18) // 2 == i, state[1], X32[1]),
                                *state[2:])[2 * i:2 * i + 2] for i in range(9)]).ravel()
    assert per_robot_error(U_wire, ref).max() <= 1e-9


SANITIZED = r"""
#include <stdio.h>
#include "PREFIX_robot.c"

int main(void) {
  PREFIX_robot team[PFX_N_ROBOTS];
  PREFIX_msg msgs[PFX_N_ROBOTS], got, out;
  unsigned char wire[PFX_MSG_WIRE_BYTES];
  PREFIX_real X[2], V[2], U[2];
  int i, j, k, rc, bad = 0;
  for (i = 0; i < PFX_N_ROBOTS; ++i) bad |= PREFIX_robot_init(&team[i], i + 1);
  for (k = 0; k < 50; ++k) {
    for (j = 0; j < PFX_N_ROBOTS; ++j) {
      X[0] = (PREFIX_real)(j % 3) + (PREFIX_real)0.01 * k; X[1] = (PREFIX_real)(j / 3);
      V[0] = (PREFIX_real)0.1; V[1] = (PREFIX_real)0.0;
      PREFIX_robot_message(&team[j], (PREFIX_real)0.01 * k, X, V, &msgs[j]);
    }
    for (i = 0; i < PFX_N_ROBOTS; ++i) {
      for (j = 0; j < PFX_N_ROBOTS; ++j) {
        if (k % 7 == 3 && j == 2) continue;   /* robot 3's message lost sometimes */
        PREFIX_msg_pack(&msgs[j], wire);
        PREFIX_msg_unpack(wire, &got);
        bad |= PREFIX_robot_receive(&team[i], &got);
      }
      rc = PREFIX_robot_step(&team[i], (PREFIX_real)0.01 * k, msgs[i].p, msgs[i].v,
                             (PREFIX_real)0.3, (PREFIX_real)0.1, U, &out);
      if (rc != PFX_OK && rc != PFX_SAFE_POLICY) bad = 1;
    }
  }
  printf("%s\n", bad ? "bad" : "ok");
  return bad;
}
"""


@pytest.mark.parametrize("preset", ["sarkar-kar-3x3", "crossing-groups",
                                    "crossing-groups --cutoff"])
def test_the_step_is_sanitizer_clean(preset, tmp_path):
    """A team of steps over a lossy packet network under ASan/UBSan, double and float (with a
    cut-off: the grid's pair loop)."""
    name, *cutoff = preset.split()
    design = petal.load(name)
    design = design.replace_source("potential", cutoff=3.0) if cutoff else design
    for precision in ("double", "float"):
        code = generate_onboard(design, CodegenOptions(precision=precision))
        done = run_sanitized_harness(tmp_path / precision, code, SANITIZED, precision)
        assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr[-2000:]


def _object(design, folder, precision="double"):
    code = generate_onboard(design, CodegenOptions(precision=precision))
    code.write(folder)
    obj = folder / f"{code.prefix}_robot.o"
    subprocess.run([CC, *WARNINGS, "-O2", "-c", str(folder / f"{code.prefix}_robot.c"), "-o",
                    str(obj)], check=True, capture_output=True)
    return code.prefix, obj


def _sections(obj) -> dict[str, int]:
    out = subprocess.run(["size", "-A", str(obj)], capture_output=True, text=True, check=True)
    return {p[0]: int(p[1]) for p in (ln.split() for ln in out.stdout.splitlines()[2:]) if
            len(p) >= 2 and p[1].isdigit()}


@pytest.mark.skipif(shutil.which("size") is None or shutil.which("nm") is None,
                    reason="binutils")
def test_code_size_is_independent_of_the_team_and_nothing_is_mutable(tmp_path):
    """Teams of 9, 50 and 200: the step's .text is the same size ±5 % (the team is .rodata);
    no .data, no .bss, no malloc; both precisions compile under the strict flags."""
    texts = {"double": [], "float": []}
    for groups in ([3, 3, 3], [5] * 10, [10] * 20):
        design = make_design(groups, gains={"lambda": 1.0, "delta": 1.0, "epsilon": [0.1, 0.1]})
        for precision in ("double", "float"):
            folder = tmp_path / f"{len(groups)}-{precision}"
            _, obj = _object(design, folder, precision)
            sections = _sections(obj)
            assert sections.get(".data", 0) == 0 and sections.get(".bss", 0) == 0
            symbols = subprocess.run(["nm", str(obj)], capture_output=True, text=True).stdout
            assert "malloc" not in symbols and "free" not in symbols
            texts[precision].append(sections[".text"])
    for sizes in texts.values():   # measured in float: 3612, 3628, 3676 bytes
        assert max(sizes) <= 1.05 * min(sizes), texts


@pytest.mark.parametrize("preset, key", [("robotarium-9", "safety.method"),
                                         ("circle-swap", "safety.method"),
                                         ("robotarium-9 --team", "limit_scaling"),
                                         ("sarkar-kar-3x3 --twisting", "gains.switching")])
def test_what_one_robot_cannot_evaluate_is_refused_in_one_line(preset, key, tmp_path):
    name, *variant = preset.split()
    variants = {"--team": ['safety.method="none"', 'robot.limit_scaling="team"'],
                "--twisting": ['gains.switching="implicit-super-twisting"',
                               "simulation.control_period=0.001"]}
    sets = variants[variant[0]] if variant else []
    design = load_with_overrides(name, sets)
    with pytest.raises(DesignError, match=key.replace(".", r"\.")):
        generate_onboard(design)
    if sets:
        design.save(tmp_path / "design.toml")
        name = str(tmp_path / "design.toml")
    done = subprocess.run([sys.executable, "-c", "import sys; from petal.apps.cli import main; "
                           "sys.exit(main(sys.argv[1:]))", "generate", name,
                           "--onboard", "-o", str(tmp_path / "out")],
                          capture_output=True, text=True)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1
    assert key in done.stderr and not (tmp_path / "out").exists()


def test_the_cli_writes_the_onboard_folder_and_cmake_builds_it(tmp_path):
    done = subprocess.run([sys.executable, "-c", "import sys; from petal.apps.cli import main; "
                           "sys.exit(main(sys.argv[1:]))", "generate", "sarkar-kar-3x3",
                           "--onboard", "--precision", "float", "-o", str(tmp_path / "o")],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    names = {p.name for p in (tmp_path / "o").iterdir()}
    assert {"sarkar_kar_3x3_robot.h", "sarkar_kar_3x3_robot.c", "sarkar_kar_3x3.h"} <= names
    assert "sarkar_kar_3x3_robot.c" in (tmp_path / "o" / "CMakeLists.txt").read_text()
    assert "| `sarkar_kar_3x3_robot.h`, `sarkar_kar_3x3_robot.c` |" in \
        (tmp_path / "o" / "README.md").read_text()          # the folder's table of files
    subprocess.run([CC, *WARNINGS, "-c", "sarkar_kar_3x3_robot.c"], cwd=tmp_path / "o",
                   check=True)


def test_the_header_states_the_abi_return_codes():
    """The onboard header's codes are petal.native.abi's (and the central header's)."""
    import re

    code = generate_onboard(petal.load("sarkar-kar-3x3"))
    header = code.files["sarkar_kar_3x3_robot.h"]
    macros = dict(re.findall(r"#define SARKAR_KAR_3X3_(\w+) (\d+)\b", header))
    assert int(macros["SAFE_POLICY"]) == abi.SAFE_POLICY == SAFE_POLICY
    assert int(macros["ERR_ARGUMENT"]) == abi.ERR_ARGUMENT
    assert int(macros["MSG_WIRE_BYTES"]) == WIRE_BYTES == struct.calcsize("<HBfffff")
    assert abi.SAFE_POLICY not in abi.RETURN_CODES.values()   # distinct from the runtime's


def test_the_tables_grow_linearly_where_phi_and_its_inverse_are_quadratic():
    """A flat group of k robots: Φ and Φ⁻¹ hold O(k²) non-zeros (20,299 and 39,291 at
    k = 200), the step's tree tables O(k) entries: per entry (n robots, M < n nodes) its
    parent, place, weight and place in a node's children, per node three, per robot its
    scale, so at most 10 per robot for flat groups and trees alike."""
    from petal.codegen.team_c import tree_tables

    flat = make_design([200], gains={"lambda": 1.0, "delta": 1.0, "epsilon": 0.1})
    phi, inverse = flat.cbt.coefficients(), flat.cbt.inverse_coefficients()
    assert (np.count_nonzero(phi), np.count_nonzero(inverse)) == (20299, 39291)
    for groups in ([9], [50], [200], [3, 3, 3], [5] * 10, [[5, 5]] * 20):
        design = make_design(groups, gains={"lambda": 1.0, "delta": 1.0, "epsilon": 0.1})
        entries = sum(v.size for v in tree_tables(design).values())
        assert entries <= 10 * design.n_robots, (groups, entries)


def _random_tree(rng, depth: int):
    """Groups of 2–5 robots, nested ``depth`` − 1 times under 2–4 children a node."""
    if depth == 1:
        return int(rng.integers(2, 6))
    return [_random_tree(rng, depth - 1) for _ in range(int(rng.integers(2, 5)))]


def test_one_message_is_at_most_30_bytes_for_every_design(tmp_path):
    """Every preset the step carries (a safety filter switched off where there is one) and
    eight random trees of two to four levels: the packet is WIRE_BYTES = 23 and the float
    build's message struct ≤ 30 bytes (checked by the compiler: a negative array size
    otherwise), whatever the team."""
    rng = np.random.default_rng(28)
    designs = []
    for name in preset_names():
        design = petal.load(name)
        if design.safety.active:
            design = design.replace_source("safety", method="none")
        if design.actuation.velocity and design.actuation.limit_scaling == "team":
            design = design.replace_source("robot", limit_scaling="robot")
        designs.append(design)
    for k in range(8):
        groups = _random_tree(rng, 2 + k % 3)
        groups = groups if isinstance(groups, list) else [groups, 2]
        designs.append(make_design(groups, seed=k,
                                   gains={"lambda": 1.0, "delta": 1.0, "epsilon": 0.2}))
    assert len(designs) >= 16
    for k, design in enumerate(designs):
        code = generate_onboard(design, CodegenOptions(precision="float"))
        folder = tmp_path / str(k)
        code.write(folder)
        P = code.prefix.upper()
        assert f"#define {P}_MSG_WIRE_BYTES {WIRE_BYTES} " in code.files[f"{code.prefix}_robot.h"]
        probe = folder / "probe.c"
        probe.write_text(f'#include "{code.prefix}_robot.h"\n'
                         f"typedef char fits[sizeof({code.prefix}_msg) <= 30 ? 1 : -1];\n"
                         f"typedef char wire[{P}_MSG_WIRE_BYTES <= 30 ? 1 : -1];\n")
        done = subprocess.run([CC, *WARNINGS, "-Wno-unused-local-typedefs", "-fsyntax-only",
                               str(probe)], capture_output=True, text=True)
        assert done.returncode == 0, (design.name, done.stderr)
    assert WIRE_BYTES == 23

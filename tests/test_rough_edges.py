"""What a new user hits first: each case is a correct run or one line on stderr with exit 2."""

import json

import pytest

from petal.apps.cli import main

ONE_GROUP = """name = "one-group"
[topology]
groups = [8]
[formation]
basis = [[0, 0], [2, 0], [4, 0], [6, 0], [0, 2], [2, 2], [4, 2], [6, 2]]
[trajectory]
centroid = ["t", "0"]
"""
ONE_ROBOT = """name = "one-robot"
[topology]
groups = [1]
[formation]
basis = [[0, 0]]
[trajectory]
centroid = ["t", "0"]
"""


def run(args, capsys):
    code = main(args)
    out = capsys.readouterr()
    return code, out.out, out.err


def one_line_error(code, err, fragment):
    assert code == 2 and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1 and fragment in err, err


@pytest.mark.parametrize("backend", ["casadi", "c"])
def test_single_group_design_simulates(tmp_path, capsys, backend):
    path = tmp_path / "one-group.toml"
    path.write_text(ONE_GROUP)
    code, out, err = run(["simulate", str(path), "--t-final", "0.05", "--quiet",
                          "--backend", backend, "--plot", str(tmp_path / "plots")], capsys)
    assert code == 0, err
    figures = json.loads(out)
    assert set(figures["final_error_inf"]) == {"intra", "centroid"}   # inter is empty
    assert len(list((tmp_path / "plots").glob("*.png"))) == 4


def test_one_robot_design_simulates_with_valid_json(tmp_path, capsys):
    path = tmp_path / "one-robot.toml"
    path.write_text(ONE_ROBOT)
    code, out, err = run(["simulate", str(path), "--t-final", "0.05", "--quiet",
                          "--json", str(tmp_path / "s.json")], capsys)
    assert code == 0, err
    figures = json.loads((tmp_path / "s.json").read_text(), parse_constant=pytest.fail)
    assert figures["min_distance"] is None and figures["min_distance_pair"] is None
    assert set(figures["final_error_inf"]) == {"centroid"}


def test_t_final_shorter_than_one_step(capsys):
    code, _, err = run(["simulate", "sarkar-kar-3x3", "--t-final", "1e-5", "--quiet"], capsys)
    one_line_error(code, err, "t_final: 1e-05 s is shorter than one step")


def test_typo_in_a_section_name_lists_the_sections(tmp_path, capsys):
    path = tmp_path / "typo.toml"
    path.write_text(ONE_GROUP + "[simulaton]\nt_final = 1.0\n")
    code, _, err = run(["check", str(path)], capsys)
    one_line_error(code, err, "simulaton: unknown section in the top level (did you mean "
                              "'simulation'? known sections: certificate, formation, gains, "
                              "network, potential, requirements, robot, safety, simulation, sweep, "
                              "target, topology, trajectory, verify")


def test_switching_off_a_potential_the_design_does_not_have(capsys):
    code, out, err = run(["simulate", "sarkar-kar-3x3", "--set", "potential.enabled=false",
                          "--t-final", "0.01", "--quiet"], capsys)
    assert code == 0, err
    assert json.loads(out)["design"] == "sarkar-kar-3x3"


def test_a_failed_build_leaves_no_files(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path / "no-tools"))   # no C compiler to be found
    out = tmp_path / "out"
    code, _, err = run(["build", "sarkar-kar-3x3", "-o", str(out)], capsys)
    one_line_error(code, err, "cc: C compiler not found")
    assert not out.exists()
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    code, _, err = run(["build", "sarkar-kar-3x3", "-o", str(mine)], capsys)
    assert code == 2 and [p.name for p in mine.iterdir()] == ["notes.txt"]


def test_one_numbering_of_robots_in_simulate_and_verify(tmp_path, capsys):
    """The closest pair reads the same (numbered from 1) in simulate.json and report.json."""
    args = ["sarkar-kar-3x3", "--t-final", "0.5", "--quiet", "--json"]
    assert run(["simulate", *args, str(tmp_path / "s.json")], capsys)[0] == 0
    assert run(["verify", *args, str(tmp_path / "r.json")], capsys)[0] in (0, 1)
    sim = json.loads((tmp_path / "s.json").read_text())
    report = json.loads((tmp_path / "r.json").read_text())
    pair = sim["min_distance_pair"]
    assert report["min_distance_pair"] == pair == report["closest_pairs"][0]["robots"]
    assert min(pair) >= 1 and max(pair) <= 9
    check = next(c for c in report["checks"] if c["name"] == "min-distance")
    assert check["detail"] == f"robots {pair[0]} and {pair[1]}, in m"


TWINS = ONE_GROUP.replace("[6, 2]]", "[2, 0]]")         # robot 8 on robot 2's slot
CROWDED = ONE_GROUP.replace("[6, 2]]", "[2.3, 0.1]]")   # 0.32 m from robot 2: less than 0.4 m


def test_two_robots_on_one_formation_slot_are_refused(tmp_path, capsys):
    """Issue 25 item 15: two robots on one slot can never pass verify (at their slots they
    would be at one point): every command refuses the design, naming both robots."""
    path = tmp_path / "twins.toml"
    path.write_text(TWINS)
    for command in (["check"], ["verify", "--quiet"]):
        code, out, err = run([*command, str(path)], capsys)
        one_line_error(code, err, "formation.basis: robot 2 (group 1, member 2) and robot 8 "
                                  "(group 1, member 8) share the slot [2, 0]")


def test_slots_closer_than_the_radii_are_warned_of(tmp_path, capsys):
    """Slots closer than r_i + r_j: the design may still pass with a potential holding the
    pair apart, so check warns on stderr (exit 0) and names the robots."""
    path = tmp_path / "crowded.toml"
    path.write_text(CROWDED)
    code, out, err = run(["check", str(path)], capsys)
    assert code == 0 and "robots      8" in out
    assert err.count("petal check: warning:") == 1
    assert "robot 2 (group 1, member 2) and robot 8 (group 1, member 8)" in err
    assert "0.3162 m apart, less than their radii r_i + r_j = 0.4 m" in err
    spaced = tmp_path / "spaced.toml"
    spaced.write_text(ONE_GROUP)
    assert run(["check", str(spaced)], capsys)[2] == ""

"""Findings 5-8: bad input of every kind found so far gets one line naming the key or value and
exit 2 (or a correct run), never a traceback, in bounded time."""

from __future__ import annotations

import json

import pytest

from .conftest import SMALL, one_error_line, small, work_budget

BAD_INPUT_CALLS = 3_000_000
"""Python calls a refusal may take (a warm ``check`` of a small design makes about 11,000; the
first, importing the libraries, about 250,000): a parser that loops, or grows with a value in
the file, runs past it and is aborted."""

# name -> (design text, fragment of the one-line error)
BAD = {
    # 5. a design cannot switch off its own verification
    "empty check list": (small(**{"verify.checks": "[]"}), "verify.checks: an empty list"),
    "huge reaching band": (small(**{"verify.reaching_band": "1e9"}), "verify.reaching_band"),
    "huge settle tol": (small(**{"verify.settle_tol": "1e9"}), "verify.settle_tol"),
    "huge slack": (small(**{"verify.reaching_slack": "1e12"}), "verify.reaching_slack"),
    "uncertainty >= 1": (small(**{"verify.uncertainty.mass": "1.5"}),
                         "verify.uncertainty.mass"),
    # 6. expressions and values that used to raise
    "1/t": (SMALL.replace('"0.5*t"', '"1/t"'), r"trajectory.centroid\[0\].*t = 0"),
    "0/0": (SMALL.replace('"0.5*t"', '"0/0"'), r"trajectory.centroid\[0\]"),
    "tower of powers": (SMALL.replace('"0.5*t"', '"9**9**9**9"'), r"trajectory.centroid\[0\]"),
    "complex power": (SMALL.replace('"0.5*t"', '"(t-1)**0.5"'), r"trajectory.centroid\[0\]"),
    "199 parentheses": (SMALL.replace('"0.5*t"', '"' + "(" * 199 + "t" + ")" * 199 + '"'),
                        r"trajectory.centroid\[0\]"),
    "log(0)": (SMALL.replace('"0.5*t"', '"log(t)"'), r"trajectory.centroid\[0\]"),
    "sqrt(t) derivative": (SMALL.replace('"0.5*t"', '"sqrt(t)"'), "derivative 1"),
    "epsilon 1e-30": (SMALL.replace("epsilon = [0.2, 0.2]", "epsilon = [1e-30, 0.2]"),
                      r"gains.epsilon\[0\]"),
    "20 single-child levels": (SMALL.replace("groups = [2, 2]", "groups = " + "[" * 20 + "4"
                                             + "]" * 20).replace(
        "epsilon = [0.2, 0.2]", "epsilon = 0.2"), "MAX_TREE_DEPTH"),
    "override not a table": (SMALL + '\n[robot.overrides]\n"1" = 5\n', "robot.overrides.1"),
    "override superscript key": (SMALL + '\n[robot.overrides."²"]\nmass = 3\n',
                                 "robot.overrides"),
    "text uncertainty seed": (small(**{"verify.uncertainty.seed": '"abc"'}),
                              "verify.uncertainty.seed"),
    "huge record_every": (small(**{"simulation.record_every": "10000000000000"}),
                          "simulation.record_every"),
    "t_final 1e308": (SMALL.replace("t_final = 0.05", "t_final = 1e308"), "MAX_STEPS"),
    "control character in name": (small(name='"a\\u0007b"'), "name: contains the control"),
    "huge integer": (small(**{"gains.delta": "1" + "0" * 400}), "gains.delta"),
    # 7. bounded cost
    "1 MB expression": (SMALL.replace('"0.5*t"', '"' + "t+" * 500_000 + 't"'), "MAX_LENGTH"),
    "a billion robots": (SMALL.replace("groups = [2, 2]", "groups = [1000000000]"),
                         "MAX_ROBOTS"),
    "dt 1e-300": (SMALL.replace("dt = 0.001", "dt = 1e-300"), "MAX_STEPS"),
    "deep TOML": ("x = " + "[" * 5000 + "]" * 5000 + "\n" + SMALL, "nested too deeply"),
    # 8. accepted nonsense
    "override key 01": (SMALL + '\n[robot.overrides."01"]\nmass = 3\n', "robot.overrides.01"),
    "override key arabic digit": (SMALL + '\n[robot.overrides."١"]\nmass = 3\n',
                                  "robot.overrides"),
    "description list": (small(description='["a"]'), "description: expected a string"),
    "custom rows as strings": (SMALL.replace("[topology]\n", '[topology]\ntransform = "custom"\n'
                                             'custom = {root = [["1", "-1"]]}\n'),
                               "topology.custom.root"),
    "custom rows as booleans": (SMALL.replace("[topology]\n", '[topology]\ntransform = '
                                              '"custom"\ncustom = {root = [[true, false]]}\n'),
                                "topology.custom.root"),
    "empty table name": (SMALL + '\n[""]\nx = 1\n', "'': unknown section in the top level"),
    "unicode digit in expression": (SMALL.replace('"0.5*t"', '"٣*t"'), "U\\+0663"),
    "infinite trajectory": (SMALL.replace('"0.5*t"', '"exp(100000*t)"'),
                            r"trajectory.centroid\[0\]"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_check_refuses_with_one_line(cli, tmp_path, case):
    text, fragment = BAD[case]
    path = tmp_path / "design.toml"
    path.write_text(text, encoding="utf-8")
    with work_budget(BAD_INPUT_CALLS):
        code, _, err = cli("check", str(path))
    assert code == 2, err
    import re

    assert re.search(fragment, one_error_line(err)), err


def test_t_final_shorter_than_dt(cli):
    code, _, err = cli("simulate", "sarkar-kar-3x3", "--t-final", "1e-5", "--quiet")
    assert code == 2 and "shorter than one step" in one_error_line(err)


def test_t_final_beyond_max_steps(cli):
    code, _, err = cli("verify", "sarkar-kar-3x3", "--t-final", "1e300", "--quiet")
    assert code == 2 and "MAX_STEPS" in one_error_line(err)


def test_full_disk_during_a_build(cli, tmp_path, monkeypatch):
    import errno
    import subprocess

    def no_space(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setenv("PETAL_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(subprocess, "run", no_space)
    code, _, err = cli("simulate", "sarkar-kar-3x3", "--backend", "c", "--t-final", "0.01",
                       "--quiet")
    assert code == 2 and "No space left" in one_error_line(err)


def test_ten_thousand_robots_check_is_cheap(cli, tmp_path):
    n = 10_000
    basis = [[float(i % 100), float(i // 100)] for i in range(n)]
    text = small().replace("groups = [2, 2]", "groups = " + json.dumps([100] * 100)).replace(
        "basis = [[0, 0], [1, 0], [5, 0], [6, 0]]", "basis = " + json.dumps(basis))
    path = tmp_path / "big.toml"
    path.write_text(text)
    import resource

    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with work_budget(200 * n):   # measured: about 59 calls a robot; one pass over pairs: 10⁸
        code, out, err = cli("check", str(path))
    assert code == 0, err
    assert "robots      10000" in out and "not computed above" in out
    grown_mb = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024
    assert grown_mb < 1000, grown_mb      # a dense Φ_M alone would be 3.2 GB


def test_hundred_thousand_robots_refused_at_once(cli, tmp_path):
    path = tmp_path / "huge.toml"
    path.write_text(SMALL.replace("groups = [2, 2]", "groups = [50000, 50000]"))
    cli("check", str(tmp_path / "missing.toml"))   # the imports a first command makes
    with work_budget(50_000):   # fewer calls than robots: refused before any per-robot work
        code, _, err = cli("check", str(path))
    assert code == 2 and "MAX_ROBOTS" in err


def test_a_file_named_like_a_preset_does_not_replace_it(cli, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sarkar-kar-3x3").write_text(SMALL)
    code, out, _ = cli("check", "sarkar-kar-3x3")
    assert code == 0 and "robots      9" in out          # the preset
    code, out, _ = cli("check", "./sarkar-kar-3x3")
    assert code == 0 and "robots      4" in out          # the file, written as a path


def test_simulate_json_is_strict(cli, tmp_path):
    """Figures are strict JSON: a non-finite value is written as null."""
    from petal._io import dumps_json

    assert json.loads(dumps_json({"a": float("nan"), "b": [float("inf"), 1.0]})) == {
        "a": None, "b": [None, 1.0]}
    out = tmp_path / "s.json"
    code, _, err = cli("simulate", "sarkar-kar-3x3", "--t-final", "0.01", "--quiet",
                       "--json", str(out))
    assert code == 0, err
    json.loads(out.read_text(),
               parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))


def test_the_work_budget_ends_a_runaway_check(cli, monkeypatch):
    """The seeded fault of the bound above: a loader that never returns is aborted, not waited
    for (and the command line's internal-error handler does not swallow the abort)."""
    import petal.design

    from .conftest import WorkBudgetExceeded

    def endless(*args, **kwargs):
        while True:
            petal.design.preset_names()

    monkeypatch.setattr(petal.design, "load", endless)
    with pytest.raises(WorkBudgetExceeded):
        with work_budget(BAD_INPUT_CALLS):
            cli("check", "sarkar-kar-3x3")

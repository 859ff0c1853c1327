"""CLI: `petal check`/`derive`, and bad input (exit 2, one line naming the problem)."""

import os
import subprocess
import sys
from importlib import resources

import pytest

from petal.apps.cli import main

PAPER = (resources.files("petal") / "presets" / "sarkar-kar-3x3.toml").read_text()


def run(args, capsys):
    code = main(args)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_check_prints_summary(capsys):
    code, out, _ = run(["check", "sarkar-kar-3x3"], capsys)
    assert code == 0
    for word in ("robots      9", "Z_s size 12", "Z_r size 4", "z_c size 2", "cond(Phi_M)",
                 "operations"):
        assert word in out


def test_derive_latex(capsys):
    code, out, _ = run(["derive", "sarkar-kar-3x3", "--latex"], capsys)
    assert code == 0 and "P_{intra}" in out and "R_{centroid}" in out and "\\sin" in out


BAD = {
    "missing key": (lambda s: s.replace('name = "sarkar-kar-3x3"\n', ""), "name: missing"),
    "unknown key": (lambda s: s.replace("delta = 1.0", "delta = 1.0\ndelat = 2.0"),
                    "gains.delat: unknown key"),
    "unknown section": (lambda s: s + "\n[gainz]\nx = 1\n",
                        "gainz: unknown section in the top level .did you mean .gains.. "
                        "known sections: certificate, formation, gains, network, potential"),
    "group of size 0": (lambda s: s.replace("groups = [3, 3, 3]", "groups = [3, 0, 3]"),
                        r"topology.groups\[1\]: a group must have at least one robot"),
    "basis count": (lambda s: s.replace("  [0, 15.588457268119896],\n", ""),
                    "formation.basis: expected 9 points"),
    "d = 0": (lambda s: s.replace("offset = 0.1", "offset = 0.0"), "offset d must be non-zero"),
    "J <= 0": (lambda s: s.replace("inertia = 0.5", "inertia = 0.04"), "J = I − m d²"),
    "lambda <= 0": (lambda s: s.replace("lambda = 1.0", "lambda = -1.0"),
                    "gains.lambda: must be > 0"),
    "delta = 0": (lambda s: s.replace("delta = 1.0", "delta = [1.0, 0.0, 1.0]"),
                  r"gains.delta\[1\]: must be > 0"),
    "epsilon <= 0": (lambda s: s.replace("epsilon = [0.1, 0.1]", "epsilon = [0.1, 0]"),
                     r"gains.epsilon\[1\]: must be ≥ 1e-6, got 0"),
    "epsilon >= 1": (lambda s: s.replace("epsilon = [0.1, 0.1]", "epsilon = [1.0, 0.1]"),
                     r"gains.epsilon\[0\]: must be < 1"),
    "custom row sum": (lambda s: s.replace('transform = "jacobi-paper"',
                                           'transform = "custom"\ncustom = {"2" = '
                                           '[[1, -1, 0], [1, 1, 1]]}'),
                       r"topology.custom.2: row 2 sums to 3"),
    "custom singular": (lambda s: s.replace('transform = "jacobi-paper"',
                                            'transform = "custom"\ncustom = {root = '
                                            '[[1, -1, 0], [-1, 1, 0]]}'),
                        "topology.custom.root: the rows are linearly dependent"),
    "whitelist": (lambda s: s.replace('"30*sin(0.1*t)"',
                                      "\"__import__('os').system('touch x')\""),
                  r"trajectory.centroid\[1\]: name '__import__' is not allowed"),
    "not toml": (lambda s: "this is [not toml", "not valid TOML"),
    # issue 25 (3): [""] read as the top level again, ["a.b"] as a section never read
    "empty section": (lambda s: s + '\n[""]\nname = "x"\n',
                      "'': unknown section in the top level"),
    "empty key": (lambda s: s.replace("delta = 1.0", 'delta = 1.0\n"" = 2.0'),
                  r"gains.'': unknown key in \[gains\]"),
    "empty subsection": (lambda s: s + '\n[gains.""]\n', r"gains.'': unknown section"),
    "quoted dotted section": (lambda s: s + '\n["simulation.initial"]\nseed = 5\n',
                              "'simulation.initial': unknown section in the top level"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_exit_2(case, tmp_path, capsys, monkeypatch):
    edit, fragment = BAD[case]
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "design.toml"
    path.write_text(edit(PAPER))
    code, out, err = run(["check", str(path)], capsys)
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    import re

    assert re.search(fragment, err), err
    assert not (tmp_path / "x").exists()


def test_missing_path_and_traceback_free_subprocess(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "petal.apps.cli", "check",
                           str(tmp_path / "nope.toml")],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "no such file" in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_whitelist_executes_nothing_subprocess(tmp_path):
    path = tmp_path / "evil.toml"
    path.write_text(BAD["whitelist"][0](PAPER))
    proc = subprocess.run([sys.executable, "-m", "petal.apps.cli", "check", str(path)],
                          capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 2 and not os.path.exists(tmp_path / "x")


def test_unwritable_output_is_one_line(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["generate", "sarkar-kar-3x3", "-o", str(blocker / "sub")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("petal: error:") and len(err.splitlines()) == 1


def test_version_presets_and_help(capsys):
    import petal

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.strip() == f"petal {petal.__version__}"
    code, out, _ = run(["presets"], capsys)
    lines = out.splitlines()
    assert code == 0 and len(lines) == len(petal.preset_names())
    for name, line in zip(petal.preset_names(), lines, strict=True):
        assert line.startswith(name + " ") and line.split(None, 1)[1] == \
            petal.load(name).description
    with pytest.raises(SystemExit):
        main(["--help"])
    text = capsys.readouterr().out
    assert "``" not in text and ":func:" not in text
    description = text.split("\n\n")[1]
    assert description.rstrip().endswith("verifies what the theory promises.")
    assert "presets" in text and "--version" in text


def test_an_internal_error_is_exit_3_with_one_line_and_debug_shows_the_traceback(
        capsys, monkeypatch):
    """Issue 25 (1): exit 1 is a failed verdict only; a bug is exit 3, one line naming the
    command, and `petal --debug` adds the traceback."""
    import petal.apps.cli as cli

    def broken(args):
        raise KeyError("a bug\nover two lines")

    monkeypatch.setattr(cli, "_cmd_check", broken)
    code, _, err = run(["check", "sarkar-kar-3x3"], capsys)
    assert code == 3 and "Traceback" not in err
    assert err.count("\n") == 1
    assert err.startswith("petal: internal error: petal check: KeyError: 'a bug\\nover two "
                          "lines' (petal --debug ... prints the traceback)")
    code, _, err = run(["--debug", "check", "sarkar-kar-3x3"], capsys)
    assert code == 3 and "Traceback (most recent call last)" in err and "in broken" in err
    assert err.strip().splitlines()[-1].startswith("petal: internal error: petal check: KeyError")
    code, _, err = run(["--debug", "derive", "no-such-design"], capsys)   # bad input stays 2
    assert code == 2 and err.strip().splitlines()[-1].startswith("petal: error: no-such-design")

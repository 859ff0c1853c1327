"""`petal sweep`: its options, its printout and its exit codes."""

import argparse
import json

import pytest

from petal.design.sweep import parse_sweep
from petal.errors import DesignError
from petal.sweeps import command

from .fakes import fake_run, is_design_key, make_design


def parser():
    p = argparse.ArgumentParser(prog="petal")
    command.add_parser(p.add_subparsers(dest="command", required=True))
    return p


def design_with(require):
    d = make_design()
    spec = parse_sweep({"runs": 40, "vary": {"plant.mass": {"uniform": [-0.1, 0.1]}},
                        "require": require}, d.source, is_design_key)
    return make_design(sweep=spec)


def test_options():
    args = parser().parse_args(["sweep", "team.toml", "--runs", "10", "--out", "d",
                                "--workers", "3", "--dask", "local", "--resume", "--quiet",
                                "--junit", "j.xml"])
    assert (args.design, args.runs, args.out, args.workers, args.dask, args.junit) == (
        "team.toml", 10, "d", 3, "local", "j.xml")
    assert args.resume and args.quiet and args.func is command.run_command
    defaults = parser().parse_args(["sweep", "team.toml", "--out", "d"])
    assert defaults.runs is None and defaults.workers is None and defaults.dask is None
    with pytest.raises(SystemExit):
        parser().parse_args(["sweep", "team.toml"])          # --out is required


@pytest.mark.parametrize("limit, code", [(1.0, 0), (0.0, 1)])
def test_exit_code_follows_require(tmp_path, monkeypatch, capsys, limit, code):
    monkeypatch.setattr(command, "load_design", lambda name, sets: design_with({"heading": limit}))
    args = parser().parse_args(["sweep", "x", "--out", str(tmp_path / "s"), "--workers", "1",
                                "--quiet", "--junit", str(tmp_path / "j.xml")])
    assert command.run_command(args, run_function=fake_run) == code
    out = capsys.readouterr().out
    assert "sweep fake-team:" in out and "heading" in out
    assert ("EXCEEDED" in out) == (code == 1)
    summary = json.loads((tmp_path / "s" / "summary.json").read_text())
    assert summary["runs"] == 40 and (tmp_path / "j.xml").exists()


def test_runs_option_overrides_the_section(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(command, "load_design", lambda name, sets: design_with({}))
    args = parser().parse_args(["sweep", "x", "--out", str(tmp_path), "--runs", "7",
                                "--workers", "1", "--quiet"])
    assert command.run_command(args, run_function=fake_run) == 0
    assert "of 7 runs passed" in capsys.readouterr().out
    args.runs = 1_000_001
    with pytest.raises(DesignError, match="--runs: expected an integer in 1..1_000_000"):
        command.run_command(args, run_function=fake_run)


def test_the_replay_hint_repeats_the_sweeps_overrides():
    """A sweep run with --set is another sweep without them: the hint to replay its first
    failure carries them, quoted for the shell."""
    from types import SimpleNamespace

    from petal.sweeps.command import summary_text

    summary = {"design": "d", "passed": 1, "runs": 2, "require": {}, "verdict": "no requirements",
               "checks": {"collision": {"failed": 1, "runs": 2, "rate": 0.5,
                                        "wilson95": [0.1, 0.9], "verdict": "falsified",
                                        "first_failed_run": 1}}}
    result = SimpleNamespace(summary=summary, computed=2, directory="out")
    text = summary_text(result, ["simulation.t_final=10", 'sweep.vary={"gains.lambda" = [1]}'])
    assert ("petal verify DESIGN --set simulation.t_final=10 --set "
            "'sweep.vary={\"gains.lambda\" = [1]}' --sweep-run out 1") in text
    assert "--set" not in summary_text(result)

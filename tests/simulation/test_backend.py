"""Issue 25 item 12: one default backend everywhere, the fast one: compiled C where a C
compiler is found, else CasADi with a one-line notice; the other named."""

from __future__ import annotations

import inspect
import json

import pytest

import petal
from petal.apps.cli import build_parser, main
from petal.simulation import backend as backend_module
from petal.simulation import simulate
from petal.simulation.backend import resolve_backend
from petal.verification.envelope import envelope

from ..conftest import make_design
from ..verification.test_verifier import FAST


@pytest.fixture
def no_compiler(monkeypatch):
    monkeypatch.setattr(backend_module.shutil, "which", lambda name: None)
    monkeypatch.setattr(backend_module, "_noticed", False)


def test_every_entry_point_defaults_to_auto():
    for function in (petal.simulate, petal.verify, envelope):
        assert inspect.signature(function).parameters["backend"].default == "auto", function
    sub = build_parser()._subparsers._group_actions[0].choices
    for command in ("simulate", "verify", "envelope"):
        args = sub[command].parse_args(["sarkar-kar-3x3"])
        assert args.backend == "auto", command


def test_auto_is_the_compiled_backend_where_there_is_a_compiler(tmp_path, capsys):
    design = make_design([2, 2], **FAST)
    assert resolve_backend("auto") == "c"
    assert simulate(design, t_final=0.05).backend == "c"
    assert petal.verify(design, t_final=0.05).simulation["backend"] == "c"
    path = design.save(tmp_path / "d.toml")
    assert main(["simulate", str(path), "--quiet", "--t-final", "0.05"]) == 0
    assert json.loads(capsys.readouterr().out)["backend"] == "c"


def test_without_a_compiler_auto_falls_back_to_casadi_with_one_notice(no_compiler, capsys):
    design = make_design([2, 2], **FAST)
    assert simulate(design, t_final=0.02).backend == "casadi"
    assert petal.verify(design, t_final=0.02).simulation["backend"] == "casadi"
    err = capsys.readouterr().err.splitlines()
    notices = [line for line in err if "no C compiler (cc) on PATH" in line]
    assert len(notices) == 1 and "CasADi backend runs instead" in notices[0]
    assert resolve_backend("c") == "c" and resolve_backend("casadi") == "casadi"


def test_a_named_backend_is_kept_and_a_bad_one_refused():
    design = make_design([2, 2], **FAST)
    assert simulate(design, t_final=0.02, backend="casadi").backend == "casadi"
    with pytest.raises(petal.DesignError, match="backend: 'fortran' is not one of auto, c"):
        simulate(design, t_final=0.02, backend="fortran")

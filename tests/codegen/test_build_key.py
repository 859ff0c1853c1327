"""The design key (petal.codegen.build_key): every input that changes a library changes its
key, a warm build derives and generates nothing, and the key's entry is checked as any
build-cache entry is."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import petal
from petal.cache import MANIFEST, cached_entry, library_sha256
from petal.codegen import build_key, host
from petal.codegen.build_key import Unkeyable, canonical, design_key, petal_sources
from petal.codegen.c_printer import CPrinter
from petal.design import replace

from ..conftest import make_design


def _design():
    return make_design([3], seed=2, simulation={"t_final": 0.2, "dt": 1e-3})


def _changed(design):
    """One design per input of the generated C that the key must see."""
    return {
        "a gain": design.with_gains(**{"lambda": 2.0}),
        "the law": design.with_gains(switching="sat", boundary_layer=0.1),
        "a robot parameter": design.replace_source("robot", mass=5.0),
        "the potential": design.replace_source("potential", b=10.0, c=2.0),
        "the integrated state": design.replace_source("simulation", state="six-state"),
        "the control period": design.replace_source("simulation", control_period=0.002),
        "a copy made by replace": replace(design, robots=tuple(
            dataclasses.replace(r, inertia=0.7) for r in design.robots)),
    }


def _key(design, **inputs):
    inputs = {"precision": "double", "robots": tuple(design.robots), "state":
              design.simulation.state, "lifted": False, **inputs}
    return design_key("host", design, **inputs)


def test_the_key_is_the_same_for_the_same_design_in_another_process():
    here = _key(petal.load("sarkar-kar-3x3"))
    assert here == _key(petal.load("sarkar-kar-3x3"))
    code = ("import petal; from petal.codegen.build_key import design_key; d = "
            "petal.load('sarkar-kar-3x3'); print(design_key('host', d, precision='double', "
            "robots=tuple(d.robots), state=d.simulation.state, lifted=False))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env=os.environ.copy())
    assert out.stdout.strip() == here


@pytest.mark.parametrize("preset", petal.preset_names())
def test_every_preset_has_a_design_key(preset):
    assert _key(petal.load(preset)) is not None


def test_every_input_of_the_generated_c_changes_the_key():
    design = _design()
    base = _key(design)
    keys = {name: _key(other) for name, other in _changed(design).items()}
    other_robots = tuple(dataclasses.replace(r, mass=4.5) for r in design.robots)
    keys |= {"the precision": _key(design, precision="float"),
             "the simulated robots": _key(design, robots=other_robots),
             "the lifted plant": _key(design, lifted=True),
             "the kind of library": design_key("measuring", design, robots=tuple(design.robots),
                                               state=design.simulation.state, lifted=False),
             "a build for this CPU": design_key("host", design, tuned=True,
                                                robots=tuple(design.robots),
                                                state=design.simulation.state, lifted=False,
                                                precision="double")}
    assert base not in keys.values()
    assert len(set(keys.values())) == len(keys), keys


def test_the_compiler_flags_and_petals_files_are_in_the_key(monkeypatch, tmp_path):
    design = _design()
    base = _key(design)
    monkeypatch.setattr(build_key.compiler, "HOST_FLAGS", [*build_key.compiler.HOST_FLAGS,
                                                           "-DPETAL_OTHER"])
    monkeypatch.setattr(build_key, "KEYED", True)
    assert _key(design) != base
    # an edited file of the package (a development checkout) changes the sources' hash
    (tmp_path / "module.py").write_text("x = 1\n")
    monkeypatch.setattr(build_key, "PACKAGE", tmp_path)
    before = petal_sources.__wrapped__()
    (tmp_path / "module.py").write_text("x = 2\n")
    assert petal_sources.__wrapped__() != before
    assert petal_sources() == petal_sources()   # once per process


def test_what_the_key_cannot_write_leaves_the_key_out():
    with pytest.raises(Unkeyable):
        canonical(object())
    assert design_key("host", _design(), extra=object()) is None
    assert canonical(np.float64(0.1)) == canonical(0.1)
    assert canonical(-0.0) != canonical(0.0)
    assert canonical(np.arange(3.0)) != canonical(np.arange(3.0) + 1e-16 * 4)


@pytest.fixture
def counted(tmp_path, monkeypatch):
    """A fresh build cache and the number of C functions printed (every generated C goes
    through CPrinter.body)."""
    monkeypatch.setenv("PETAL_CACHE", str(tmp_path / "cache"))
    printed = []
    body = CPrinter.body
    monkeypatch.setattr(CPrinter, "body", lambda self, *a, **k: printed.append(1)
                        or body(self, *a, **k))
    monkeypatch.setattr(build_key, "KEYED", True)   # counting changes nothing it keys
    return printed


def test_a_warm_build_generates_nothing_and_a_changed_input_rebuilds(counted):
    design = _design()
    first = host.build(design).path
    assert counted, "a cold build generates C"
    counted.clear()
    again = host.build(_design())            # a new design object: nothing cached in it
    assert counted == [] and again.path == first
    assert "symbolic" not in again.design.__dict__   # the law was not derived
    for name, other in [*_changed(design).items(), ("the precision", None)]:
        counted.clear()
        lib = (host.build(design, precision="float") if other is None else host.build(other))
        assert counted, f"{name}: not rebuilt"
        assert lib.path != first, name


def test_the_design_keys_entry_is_checked_like_any_entry(counted):
    design = _design()
    lib = host.build(design).path
    entry = Path(lib).parent
    manifest = json.loads((entry / MANIFEST).read_text())
    assert manifest == {"library": Path(lib).name, "sha256": library_sha256(lib)}
    assert cached_entry(entry.name) == lib
    with open(lib, "ab") as f:   # a library changed after its build
        f.write(b"poison")
    assert cached_entry(entry.name) is None          # detected, moved aside
    counted.clear()
    rebuilt = host.build(_design()).path
    assert counted, "rebuilt from the design"
    assert json.loads((Path(rebuilt).parent / MANIFEST).read_text())["sha256"] == (
        library_sha256(rebuilt))

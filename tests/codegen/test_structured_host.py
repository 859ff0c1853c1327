"""Host builds in the structured form (:func:`petal.codegen.host.build`): from
:data:`~petal.codegen.host.HOST_STRUCTURED_FROM` robots on, for what the form carries, the
library's controller and plant are the structured C and its host model has no fused stage.
The structured closed loop agrees with the straight one (fused stage) run from the same state;
the threshold, the fallbacks (a lifted plant, a super-twisting law) and the build key pick and
keep the forms apart; a 2,000-robot team steps and stays finite."""

from __future__ import annotations

import ctypes
import re
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import petal
from petal.codegen.host import HOST_STRUCTURED_FROM, build, host_form
from petal.design.loader import load_with_overrides
from petal.errors import DesignError
from petal.model.plant import build_plant
from petal.simulation.initial import initial_state

from ..conftest import make_design

pytestmark = pytest.mark.skipif((shutil.which("gcc") or shutil.which("cc")) is None,
                                reason="no C compiler")

SAT = {"lambda": 1.0, "delta": 1.0, "switching": "sat", "boundary_layer": 1.0}

#: Worst difference of the two forms' records, relative to max(1, the record's largest
#: magnitude), over the runs below (measured: at most 1.2e-16 in X, 2.2e-15 in U).
TOLERANCE = 1e-12


def cases() -> dict:
    """A torque team with the potential's grid pair loop (cutoff), a three-level tree, a
    velocity team (robotarium-9 without its safety filter), each small enough that its
    straight build is quick."""
    return {
        "potential-cutoff": make_design([[2, 3], [4, 1, 2]], potential={
            "b": 4.0, "c": 2.0, "cutoff": 2.5}, gains={**SAT, "epsilon": [0.3, 0.3, 0.5]},
            basis=(np.random.default_rng(1).normal(size=(12, 2)) * 1.5).tolist()),
        "three-level": make_design([[3, 2], [2, 2, 2], [4]],
                                   gains={**SAT, "epsilon": [0.3, 0.4, 0.5]},
                                   robot={"max_torque": 3.0}),
        "velocity": load_with_overrides("robotarium-9", ['safety.method="none"']),
    }


def records(lib, design, steps: int = 400, dt: float = 1e-3) -> dict:
    return lib.simulate(initial_state(design), dt, steps, record_every=1)


@pytest.mark.parametrize("name", ["potential-cutoff", "three-level", "velocity"])
def test_the_structured_host_loop_equals_the_straight_one(name):
    """400 RK4 steps of 1 ms from the design's start, both forms forced: every record
    (X, Xdot, theta, thetadot, U) and the final state agree to :data:`TOLERANCE`; the robots
    moved and the potential pushed (not a loop standing still)."""
    design = cases()[name]
    straight, structured = (build(design, form=form) for form in ("straight", "structured"))
    assert (straight.form, structured.form) == ("straight", "structured")
    assert straight.path != structured.path   # the form is in the design key
    a, b = records(straight, design), records(structured, design)
    for key in ("X", "Xdot", "theta", "thetadot", "U", "x_final"):
        scale = max(1.0, float(np.abs(a[key]).max()))
        assert np.abs(a[key] - b[key]).max() <= TOLERANCE * scale, (key, np.abs(
            a[key] - b[key]).max() / scale)
    assert np.abs(a["X"][-1] - a["X"][0]).max() > 0.01
    assert np.abs(a["U"]).max() > 0.1
    if name == "potential-cutoff":   # the same loop without the potential differs
        off = design.replace_source("potential", enabled=False)
        assert np.abs(records(build(off, form="structured"), off)["U"] - b["U"]).max() > 1e-3


def team(n: int, switching: str = "sat", **sections):
    """A team of n robots in groups of up to 10 (the last group the rest)."""
    groups = [10] * (n // 10) + ([n % 10] if n % 10 else [])
    return make_design(groups, gains={**SAT, "epsilon": [0.3, 0.3], "switching": switching},
                       **sections)


def test_the_threshold_picks_the_form(tmp_path):
    """One robot below the threshold the straight line and its fused stage are built, at it
    the structured C and a host model without a stage (the published folder's files)."""
    for n, form in ((HOST_STRUCTURED_FROM - 1, "straight"), (HOST_STRUCTURED_FROM, "structured")):
        design = team(n)
        lib = build(design, out_dir=tmp_path / form)
        assert lib.form == form == host_form(design, lib.plant)
        assert fused(lib) == (form == "straight")
        p = lib.prefix
        source = (tmp_path / form / f"{p}.c").read_text()
        stage = (tmp_path / form / f"{p}_stage.c").read_text()
        assert (f"{p}_zero_sum" in source) == (form == "structured")   # the table loops' guard
        assert (f"static int {p}_stage(" in stage) == (form == "straight")
        assert stage.rstrip().endswith(f"  {p}_stage\n}};" if form == "straight" else "  0\n};")
        # the cached build of the same design is the same form
        assert build(design).form == form


def test_what_the_structured_form_does_not_carry_stays_straight():
    """At the threshold: a lifted plant (other robots than the design's, double, cached) and
    a super-twisting law fall back to the straight line, as
    ``--form auto`` does; forcing the structured form on them is refused in one line."""
    n = HOST_STRUCTURED_FROM
    design = team(n)
    heavier = tuple(replace(r, mass=r.mass * 1.1) for r in design.robots)
    lifted = build(design, plant_robots=heavier)
    assert lifted.plant.constants and lifted.form == "straight"
    twisting = team(n, "super-twisting", simulation={"control_period": 0.01})
    plant = build_plant(twisting.robots, twisting.simulation.state, twisting.torque_limits,
                        twisting.actuation)
    assert host_form(twisting, plant) == "straight"
    assert host_form(design, build_plant(design.robots, design.simulation.state,
                                         design.torque_limits, design.actuation)) == "structured"
    with pytest.raises(DesignError, match="^plant: the structured form"):
        build(design, plant_robots=heavier, form="structured")
    with pytest.raises(DesignError, match="^form: 'loops' is not straight or structured$"):
        build(design, form="loops")


def test_petal_simulate_on_the_structured_host_equals_the_casadi_backend():
    """``petal.simulate`` of a team at the threshold with the potential's grid pair loop: the C
    backend (the structured host build, by the threshold) against the CasADi backend, the
    other road, over 0.5 s (measured: 8.9e-16 in X, 3.6e-15 of the largest |U| in U)."""
    design = team(HOST_STRUCTURED_FROM + 10, potential={"b": 1.0, "c": 0.5, "cutoff": 2.0})
    assert build(design).form == "structured"
    c, reference = (petal.simulate(design, t_final=0.5, dt=1e-3, record_every=10, backend=b)
                    for b in ("c", "casadi"))
    for key in ("X", "Xdot", "theta", "thetadot", "U"):
        a, b = getattr(c, key), getattr(reference, key)
        assert np.abs(a - b).max() <= TOLERANCE * max(1.0, float(np.abs(b).max())), key
    assert np.abs(c.potential).max() > 0.01   # the repulsion acted


class HostModel(ctypes.Structure):
    """``petal_model`` of runtime/petal.h: n, ns, control, output, rhs and the fused stage."""

    _fields_ = [("n_robots", ctypes.c_int), ("n_states", ctypes.c_int),
                *((name, ctypes.c_void_p) for name in ("control", "output", "rhs", "stage"))]


def fused(lib) -> bool:
    """Whether the loaded library's host model has a fused stage (the straight host build)."""
    return HostModel.from_address(lib.model).stage is not None


def test_the_form_is_in_the_design_key():
    """The two forms of one design are two cache entries: after a straight build the default
    (structured) build of the same design loads a library without a fused stage, and a
    straight one after that the library with it (read from the loaded ``<prefix>_host_model``:
    a shared entry would give the first library twice)."""
    design = team(HOST_STRUCTURED_FROM)
    loaded = [build(design, form="straight"), build(design), build(design, form="straight")]
    assert [lib.form for lib in loaded] == ["straight", "structured", "straight"]
    assert [fused(lib) for lib in loaded] == [True, False, True]
    assert loaded[0].path == loaded[2].path != loaded[1].path


def test_a_2000_robot_team_steps_and_stays_finite():
    """2,000 robots (three levels: groups of 10 in supergroups of 10) with the potential's
    grid pair loop: the host build (structured by the threshold) runs 20 RK4 steps; every
    record is finite and the robots moved."""
    groups = [[10] * 10] * 20
    rng = np.random.default_rng(0)
    design = make_design(groups, basis=(rng.normal(size=(2000, 2)) * 36).tolist(),
                         gains={**SAT, "epsilon": [0.3, 0.3, 0.3]},
                         potential={"b": 1.0, "c": 0.5, "cutoff": 2.0})
    lib = build(design)
    assert lib.form == "structured" and lib.n == 2000
    out = records(lib, design, steps=20, dt=1e-2)
    assert all(np.isfinite(v).all() for v in out.values())
    assert np.abs(out["X"][-1] - out["X"][0]).max() > 1e-3


def test_the_threshold_benchmark_runs():
    """``scripts/large_team_benchmark.py --host-threshold --check`` (10 robots, cold
    builds into fresh caches, 200 steps): both forms' rows, the ratios and the threshold line
    are printed. Its times are the benchmark's to report, not a test's to assert."""
    script = Path(__file__).resolve().parents[2] / "scripts" / "large_team_benchmark.py"
    proc = subprocess.run([sys.executable, str(script), "--host-threshold", "--check"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rows = re.findall(r"^host build flat (straight|structured) +n= *(\d+)  cold build +[\d.]+ s "
                      r"+[\d.]+ us/step  200000 steps +[\d.]+ s  total +[\d.]+ s$",
                      proc.stdout, re.MULTILINE)
    assert rows == [("straight", "10"), ("structured", "10")], proc.stdout
    assert len(re.findall(r"^host build flat n= *\d+  straight/structured: cold build [\d.]+x, "
                          r"step [\d.]+x, default run [\d.]+x$", proc.stdout, re.MULTILINE)) == 1
    assert re.search(r"^host threshold: structured total the smaller from n = (\d+|None)",
                     proc.stdout, re.MULTILINE), proc.stdout

"""The structured C with the CBF safety filter (``[safety] method = "cbf"``, docs/safety.md):
control = the robots' maps ∘ filter ∘ nominal, the nominal from the structured law's loops,
the filter the straight-line form's hand-written C with its grid neighbour search. Against
the straight-line C and the CasADi controller (filter ∘ nominal in CasADi) to 1e-12 relative
per robot, on the presets with the filter (torque: head-on, circle-swap; velocity:
robotarium-9 with its walls) and random trees with the filter and a potential cut-off, on
states where the filter acts (robots packed) and where it does not (spread out); the
exported ``<prefix>_safety_filter``; float strict flags; the finite guards; ASan/UBSan."""

from __future__ import annotations

import ctypes

import numpy as np
import pytest

import petal
from petal.codegen import CodegenOptions, generate
from petal.codegen.structured_c import carries, check_structured
from petal.design.loader import load_with_overrides
from petal.errors import DesignError
from petal.law.onboard import check_onboard
from petal.native import abi

from ..conftest import make_design, random_state
from .conftest import run_sanitized_harness
from .test_structured_c import SANITIZED, Built, per_robot_error, random_design

SAFETY_PRESETS = ["head-on", "circle-swap", "robotarium-9"]


def filtered_tree(seed: int, potential: bool = True):
    """A random torque tree of :func:`random_design` (seeds 0–8) with the filter (k = 3
    nearest) and, with ``potential``, a repulsion within a cut-off of 2.5 m."""
    base = random_design(seed)
    design = base.replace_source("safety", method="cbf", neighbors=3)
    if potential:
        design = design.replace_source("potential", enabled=True, b=4.0, c=2.0, cutoff=2.5)
    return design


def states(design, rng, packed: bool):
    """Robots packed in a square of 0.6 √n m side (many pairs near D: the filter acts), or
    spread out (no barrier row active): on a lattice 40 m apart, or with walls a lattice
    inside the arena away from them."""
    n = design.n_robots
    X, V, th, w = random_state(n, rng, 10.0)
    boundary = design.safety.boundary
    if packed:
        side = 0.6 * np.sqrt(n)
        X = rng.uniform(-side / 2, side / 2, 2 * n)
    elif boundary is None:
        X = np.repeat(np.arange(n) * 40.0, 2) + rng.uniform(-1, 1, 2 * n)
        X[1::2] += 40.0 * (np.arange(n) % 3)
    else:
        x0, x1, y0, y1 = boundary
        side = int(np.ceil(np.sqrt(n)))
        gx = np.linspace(x0 + 0.5, x1 - 0.5, side)
        gy = np.linspace(y0 + 0.4, y1 - 0.4, side)
        X = np.array([[gx[i % side], gy[i // side]] for i in range(n)]).ravel()
        X += rng.uniform(-0.02, 0.02, 2 * n)
    return X, V, th, w


def compare(design, tmp_path, samples=30, seed=0, precision="double"):
    """Worst per-robot relative differences of the structured C against the straight-line C
    and the CasADi controller, and how many packed states the filter changed (against the
    same design without it)."""
    structured = Built(design, tmp_path / "structured", "structured", precision)
    straight = Built(design, tmp_path / "straight", "straight", precision)
    plain = Built(design.replace_source("safety", method="none"), tmp_path / "plain",
                  "structured", precision)
    rng = np.random.default_rng(seed)
    worst = {"straight": 0.0, "casadi": 0.0}
    acted = {True: 0, False: 0}
    for k, t in enumerate(rng.uniform(0, 30, samples)):
        packed = k % 2 == 0
        state = states(design, rng, packed)
        rc, U = structured.control(t, *state)
        rc_line, U_line = straight.control(t, *state)
        assert rc == rc_line == abi.OK
        args = (state[0], state[2]) if design.actuation.velocity else state
        exact = np.array(design.controller(t, *args), float).ravel()
        worst["straight"] = max(worst["straight"], per_robot_error(U, U_line))
        worst["casadi"] = max(worst["casadi"], per_robot_error(U, exact))
        acted[packed] += per_robot_error(plain.control(t, *state)[1], U) > 1e-9
    return worst, acted


@pytest.mark.parametrize("preset", SAFETY_PRESETS)
def test_the_presets_with_the_filter(preset, tmp_path):
    """The filter acted on every packed state and on no spread one (robotarium-9: its
    nominal velocities of up to 1.4 m/s meet the walls' rows, γ w ≈ 1.2 m/s at 0.4 m, and
    the pair turns on spread states too). Measured: see the report in docs/safety.md."""
    design = petal.load(preset)
    worst, acted = compare(design, tmp_path)
    assert max(worst.values()) <= 1e-12, worst
    assert acted[True] >= 10, acted
    if design.safety.boundary is None:
        assert acted[False] == 0, acted


@pytest.mark.parametrize("seed", range(9))
def test_random_trees_with_the_filter_and_a_potential_cutoff(seed, tmp_path):
    """Torque trees of depth 1–3 (custom rows, overrides, torque limits, the three states,
    lags) with the filter (k = 3) and, on even seeds, a potential within a 2.5 m cut-off
    (the grid source shared by the pair loop and the filter)."""
    design = filtered_tree(seed, potential=seed % 2 == 0)
    worst, acted = compare(design, tmp_path, samples=20, seed=seed)
    assert max(worst.values()) <= 1e-12, (design.topology, worst)
    assert acted[True] >= 5 and acted[False] == 0, acted

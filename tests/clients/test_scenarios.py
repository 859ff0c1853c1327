"""petal.clients.scenarios and scripts/robotarium_scenarios.py --check: drawn scenarios are
deterministic and formable, and the script's small version passes on the simulator."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from petal.clients.scenarios import SLOT_SPACING, STILL, draw, formable

ROOT = Path(__file__).resolve().parents[2]


def test_draws_are_deterministic_and_formable():
    for seed in range(12):
        a, b = draw(seed), draw(seed)
        assert a.groups == b.groups and np.array_equal(a.basis, b.basis)
        assert formable(a) and 2 <= sum(a.groups) <= 20
        assert a.design().n_robots == len(a.basis) == sum(a.groups)


def test_formable_refuses_crowded_slots_and_slots_beyond_the_walls():
    scenario = replace(draw(0), centroid=STILL)
    basis = np.array(scenario.basis, float)
    crowded = basis.copy()
    crowded[1] = crowded[0] + [SLOT_SPACING * 0.9, 0.0]
    assert not formable(replace(scenario, basis=crowded))
    outside = basis.copy()
    outside[0] = [5.0, 0.0]
    assert not formable(replace(scenario, basis=outside))


def test_the_scripts_check_passes_on_the_simulator(simulator):
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "robotarium_scenarios.py"),
                           "--check"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "6 scenarios: 0 with a simulator error" in proc.stdout

"""petal.verification.reaching: the reaching closed form of each switching law, and verify using it.

The closed forms are checked against RK4 on the scalar law ṡ = −K sw(s) itself; then correct
`sat` and `tanh` designs pass their reaching checks (the sgn closed form would fail them), and a
seeded fault (the loop's boundary layer twice the designed one) fails them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import petal.law.derive
from petal.apps.cli import main
from petal.verification import verify
from petal.verification.reaching import LAWS, ReachingLaw

from .test_world import SECTIONS, two_and_five

EXPONENTS = (0.5, 1.5)   # the fixed-time law's (a, b)
SW = {"sign": np.sign, "sat": lambda s: np.clip(s, -1, 1), "tanh": np.tanh,
      "fixed-time": lambda s: np.sign(s) * (abs(s) ** EXPONENTS[0] + abs(s) ** EXPONENTS[1])}


def rk4_entry(kind: str, K: float, phi: float, band: float, x: float, dt: float) -> float:
    """First time RK4 on ṡ = −K sw(s/φ) brings |s| ≤ band (sgn, fixed-time: sw(s))."""
    def f(s):
        return -K * SW[kind](s if kind in ("sign", "fixed-time") else s / phi)

    s, t = x, 0.0
    while abs(s) > band:
        k1 = f(s)
        k2 = f(s + dt / 2 * k1)
        k3 = f(s + dt / 2 * k2)
        k4 = f(s + dt * k3)
        s, t = s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4), t + dt
    return t


@pytest.mark.parametrize("kind", LAWS)
@pytest.mark.parametrize("x", [0.02, 0.3, 4.0])
def test_entry_time_matches_rk4_of_the_law(kind, x):
    K, phi, dt = 5.0, 0.1, 1e-4
    law = ReachingLaw(kind, K, phi, 2 * K * dt, exponents=EXPONENTS)
    measured = rk4_entry(kind, K, phi, law.band, x, dt)
    assert measured == pytest.approx(law.entry_time(x), abs=1.5 * dt)
    assert law.entry_time(x) <= law.bound(x) + 1e-12           # T* bounds each component


def test_tanh_entry_time_does_not_overflow():
    law = ReachingLaw("tanh", 1.0, 1e-3, 1e-4)
    assert law.entry_time(50.0) == pytest.approx(50.0 - 1e-3 * math.log(2 * math.sinh(0.1)),
                                                 rel=1e-9)


@pytest.fixture(scope="module", params=["sat", "tanh"])
def boundary_layer_report(request):
    design = two_and_five(gains={**SECTIONS["gains"], "switching": request.param})
    return design, verify(design)


def test_boundary_layer_designs_pass_their_reaching_checks(boundary_layer_report):
    design, report = boundary_layer_report
    assert report.passed, str(report)
    law = design.gains.switching
    for lv in report.levels:
        assert lv.reaching_error_dt <= 3 and law in lv.reaching_law
    # the sgn closed form would be off by more than the slack (3 dt) at the slow level
    slow = report.levels[-1]
    sgn = ReachingLaw("sign", slow.reaching_rate, design.gains.boundary_layer,
                      slow.reaching_band)
    run = report.run
    x = float(np.abs(run.level(slow.name)["s"][0]).max())
    assert abs(slow.reaching_time - sgn.entry_time(x)) > 3 * run.dt


def test_wrong_boundary_layer_fails_the_closed_form(tmp_path, capsys, monkeypatch):
    """Seeded fault: the loop runs sat(s/2φ) while the design says φ."""
    design = two_and_five(gains={**SECTIONS["gains"], "switching": "sat"})
    path = design.save(tmp_path / "d.toml")
    original = petal.law.derive.derive
    phi = design.gains.boundary_layer
    monkeypatch.setattr(petal.law.derive, "derive",
                        lambda d: original(d.with_gains(boundary_layer=2 * phi)))
    assert main(["verify", str(path), "--quiet", "--t-final", "3"]) == 1
    assert "[FAIL] reaching-closed-form" in capsys.readouterr().out

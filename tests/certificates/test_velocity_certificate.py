"""The symbolic certificate of a robot that takes velocity commands: the law's command put into
the unicycle written on its own in SymPy moves the controlled point at the commanded velocity
(ṗ − u ≡ 0), and each level obeys ṡ = −(λs + K sw(s))/c (c = 1 + λT for the implicit law)."""

from __future__ import annotations

import dataclasses

import pytest

import petal
from petal.certificates import symbolic
from petal.certificates.symbolic import symbolic_certificates
from petal.certificates.velocity import velocity_robot_residual

VELOCITY = """
name = "velocity-certificate"
[topology]
groups = [2, 3]
[formation]
basis = [[0, 0], [1, 0], [3, 0], [4, 0], [3.5, 0.8]]
[trajectory]
centroid = ["0.1*t", "0.2*sin(0.1*t)"]
[gains]
lambda = 0.7
delta = 0.3
epsilon = [0.5, 0.5]
switching = "SWITCHING"
[robot]
interface = "INTERFACE"
offset = 0.05
[simulation]
t_final = 5.0
dt = 1e-3
control_period = 0.025
"""


def velocity_design(tmp_path, interface="twist", switching="implicit", extra=""):
    path = tmp_path / f"{interface}-{switching}.toml"
    path.write_text(VELOCITY.replace("INTERFACE", interface).replace("SWITCHING", switching)
                    .replace("offset = 0.05\n", "offset = 0.05\n" + extra))
    return petal.load(str(path))


@pytest.mark.parametrize("interface", ["twist", "wheel_speed"])
@pytest.mark.parametrize("switching", ["sign", "sat", "tanh", "implicit"])
def test_proved_for_every_law_and_interface(tmp_path, interface, switching):
    design = velocity_design(tmp_path, interface, switching)
    entries = symbolic_certificates(design)
    assert [e["verdict"] for e in entries] == ["proved"] * 3, entries
    claim = entries[0]["claim"]
    assert "λ s_intra + K sw(s_intra)" in claim and ("/c" in claim) == (switching == "implicit")
    assert any("unicycle" in a for a in entries[0]["assumptions"])


def test_the_nominal_robot_identity_is_exactly_zero():
    for interface in ("twist", "wheel_speed"):
        outcome = velocity_robot_residual(interface)
        assert outcome.zero and outcome.residual == (0, 0)


def test_a_seeded_offset_mismatch_falsifies_it_with_the_residual(tmp_path):
    design = velocity_design(tmp_path)
    plant = tuple(dataclasses.replace(r, offset=r.offset * 1.02) for r in design.robots)
    entries = symbolic_certificates(design, plant)
    assert all(e["verdict"] == "falsified" for e in entries)
    assert "ṗ_x − u_x" in entries[0]["residual"] and "/50" in entries[0]["residual"]
    assert float(entries[0]["witness"].split(" at ")[0]) != 0.0


def test_a_wheel_radius_mismatch_matters_to_wheel_speeds_only(tmp_path):
    for interface, verdict in (("wheel_speed", "falsified"), ("twist", "proved")):
        design = velocity_design(tmp_path, interface)
        plant = tuple(dataclasses.replace(r, wheel_radius=r.wheel_radius * 1.1)
                      for r in design.robots)
        assert {e["verdict"] for e in symbolic_certificates(design, plant)} == {verdict}


def test_a_seeded_fault_in_the_level_law_falsifies_it(tmp_path, monkeypatch):
    """The law's rate command 1 % too strong: the level identity fails with its residual."""
    design = velocity_design(tmp_path, switching="sat")
    real = symbolic.sliding_mode_level

    def too_strong(*args, **kwargs):
        surface, rate = real(*args, **kwargs)
        return surface, 1.01 * rate

    monkeypatch.setattr(symbolic, "sliding_mode_level", too_strong)
    symbolic._level_residual.cache_clear()
    try:
        entries = symbolic_certificates(design)
    finally:
        symbolic._level_residual.cache_clear()
    assert all(e["verdict"] == "falsified" for e in entries)
    assert "ṡ_0 + (λ s_0 + K σ_0)/c" in entries[0]["residual"]


def test_limits_and_the_wheel_loop_are_stated_as_assumptions(tmp_path):
    design = velocity_design(tmp_path, extra="max_speed = 0.2\n")
    assumptions = symbolic_certificates(design)[0]["assumptions"]
    assert any("no velocity limit active" in a for a in assumptions)
    from petal.certificates.interval import interval_certificates

    assert {e["verdict"] for e in interval_certificates(design)} == {"untested"}

"""Super-twisting, explicit and implicit (petal.law.sliding_mode): the CasADi law against an
independent numpy form (the closed-loop identity through the plain numpy plant of conftest), the
generated C against CasADi, the two simulation backends bit for bit, the design file's rules,
and the quasi-sliding band's O(T²) scaling on the paper's case."""

import json
import subprocess
import sys

import numpy as np
import pytest

import petal
from petal.codegen import CodegenOptions, generate
from petal.codegen.host import build
from petal.design import from_dict
from petal.design.twisting import meets_levant_condition, super_twisting_gains
from petal.errors import DesignError

from ..conftest import plant_acceleration, random_state

LAWS = ("super-twisting", "implicit-super-twisting")


def twisting(switching: str, period: float = 0.001, **gains) -> petal.Design:
    """The paper's case with a super-twisting law sampled at ``period``."""
    source = json.loads(json.dumps(petal.load("sarkar-kar-3x3").source))
    source["gains"].update(switching=switching, **gains)
    source.setdefault("simulation", {})["control_period"] = period
    return from_dict(source)


def _surface_rates(design, t, X, Xdot, theta, thetadot, U):
    """(s, ṡ) per Z component from plain numpy: Φ_M, the centroid's derivatives by finite
    differences of its own expressions (h = 1e-4, fourth order), the plant's Ẍ of eq. (1)."""
    phi = design.cbt.matrix()

    def centroid(tt):
        return np.array([e.evaluate(tt, "numpy") for e in design.trajectory], dtype=float)

    h = 1e-3
    zc = centroid(t)
    zc_dot = (-centroid(t + 2 * h) + 8 * centroid(t + h) - 8 * centroid(t - h)
              + centroid(t - 2 * h)) / (12 * h)
    zc_ddot = (-centroid(t + 2 * h) + 16 * centroid(t + h) - 30 * zc + 16 * centroid(t - h)
               - centroid(t - 2 * h)) / (12 * h * h)
    shape = design.desired_shape()
    e = phi @ X - np.concatenate([shape, zc])
    edot = phi @ Xdot - np.concatenate([0 * shape, zc_dot])
    eddot = phi @ plant_acceleration(design, X, Xdot, theta, thetadot, U) - np.concatenate(
        [0 * shape, zc_ddot])
    lam = np.concatenate([np.full(lv.size * 2, g.lam) for lv, g in
                          zip(design.topology.levels, design.level_gains(), strict=True)])
    return lam * e + edot, lam * edot + eddot


def _gains_per_component(design):
    k1, k2 = [], []
    for lv, g in zip(design.topology.levels, design.level_gains(), strict=True):
        k1 += [g.k1] * (2 * lv.size)
        k2 += [g.k2] * (2 * lv.size)
    return np.array(k1), np.array(k2)


def _states(design, count, seed, implicit):
    """Random team states with a random integral state; for the implicit law half of the
    components get v ≈ −s/T, so that w = s + T v falls inside the layer k2 T² as well."""
    rng = np.random.default_rng(seed)
    T = design.simulation.control_period
    surfaces = design.symbolic.surfaces
    k2 = _gains_per_component(design)[1]
    for _ in range(count):
        t = rng.uniform(0, 20)
        X, Xdot, theta, thetadot = random_state(design.n_robots, rng)
        v = rng.normal(size=2 * design.n_robots) * 50
        if implicit:
            s = np.array(surfaces(t, X, Xdot)[2]).ravel()
            inside = rng.uniform(size=s.size) < 0.5
            v[inside] = (-s[inside] + rng.uniform(-1, 1, inside.sum()) * k2[inside] * T * T) / T
        yield t, X, Xdot, theta, thetadot, v


@pytest.mark.parametrize("law", LAWS)
def test_law_against_an_independent_numpy_form(law):
    """ṡ and v_next of the CasADi controller, through the numpy plant, obey the law's own
    equations: explicit ṡ = −k1|s|^½ sgn s + v, v⁺ = v − T k2 sgn s; implicit, with
    s⁺ = s + T ṡ: v⁺ = v − T k2 σ, ṡ = −k1 |s⁺|^½ σ + v⁺ for a σ ∈ Sgn(s⁺) (|σ| ≤ 1, σ = sgn s⁺
    where s⁺ ≠ 0). Not a re-evaluation of the same formula: the implicit check is the
    inclusion the closed form claims to solve."""
    design = twisting(law)
    T = design.simulation.control_period
    k1, k2 = _gains_per_component(design)
    worst, inside = 0.0, 0
    for t, X, Xdot, theta, thetadot, v in _states(design, 200, 4, law.startswith("implicit")):
        U, v_next = (np.array(a).ravel() for a in design.controller(t, X, Xdot, theta,
                                                                    thetadot, v))
        s, sdot = _surface_rates(design, t, X, Xdot, theta, thetadot, U)
        scale = np.maximum(1.0, np.abs(sdot))
        if law == "super-twisting":
            residual = sdot - (-k1 * np.sqrt(np.abs(s)) * np.sign(s) + v)
            state = v_next - (v - T * k2 * np.sign(s))
        else:
            s_next = s + T * sdot
            sigma = (v - v_next) / (T * k2)
            away = np.abs(s_next) > 1e-9 * np.maximum(1.0, np.abs(s))
            inside += int((~away).sum())
            assert np.all(np.abs(sigma) <= 1 + 1e-9)
            state = np.where(away, sigma - np.sign(s_next), 0.0) * T * k2
            residual = sdot - (-k1 * np.sqrt(np.abs(s_next)) * sigma + v_next)
        worst = max(worst, np.abs(residual / scale).max(), np.abs(state / scale).max())
    assert worst < 1e-6   # the finite-difference centroid derivatives: ~1e-8 here
    if law.startswith("implicit"):
        assert inside > 100   # both branches of the closed form were exercised


@pytest.mark.parametrize("law", LAWS)
def test_generated_c_matches_casadi(law):
    design = twisting(law)
    lib = build(design)
    worst = 0.0
    for t, *state in _states(design, 300, 5, law.startswith("implicit")):
        U_ref, v_ref = (np.array(a).ravel() for a in design.controller(t, *state))
        U, v_next = lib.control(t, *state)
        worst = max(worst, np.abs(U - U_ref).max() / np.abs(U_ref).max(),
                    np.abs(v_next - v_ref).max() / max(1.0, np.abs(v_ref).max()))
    assert worst <= 1e-12
    X, Xdot, theta, thetadot = random_state(design.n_robots, np.random.default_rng(0))
    v = np.zeros(2 * design.n_robots)
    v[3] = np.nan   # a non-finite state is refused, nothing written
    rc, (U, v_out) = lib.control_raw(0.5, X, Xdot, theta, thetadot, v)
    assert rc == 1 and not U.any() and np.isnan(v_out[3])


@pytest.mark.parametrize("precision", ["double", "float"])
def test_generated_c_is_strict_c99_and_loop_control_refuses(tmp_path, precision):
    """The folder compiles under the strict flags; the model's stateless petal_control_fn
    returns ERR_STATEFUL so that the runtime's stepper never runs the law without its state."""
    design = twisting("implicit-super-twisting")
    code = generate(design, CodegenOptions(precision=precision))
    code.write(tmp_path)
    p = code.prefix
    readme = (tmp_path / "README.md").read_text()   # the folder's ABI says the same
    assert f"{p}_real v[], {p}_real U[]);" in readme and f"{p.upper()}_V_LEN" in readme
    (tmp_path / "main.c").write_text(f"""
#include <stdio.h>
#include "petal.h"
#include "{p}.h"
#include "{p}_model.h"
int main(void) {{
  {p}_real X[{p.upper()}_X_LEN] = {{0}}, Xd[{p.upper()}_X_LEN] = {{0}};
  {p}_real th[{p.upper()}_THETA_LEN] = {{0}}, thd[{p.upper()}_THETA_LEN] = {{0}};
  {p}_real v[{p.upper()}_V_LEN] = {{0}}, U[{p.upper()}_U_LEN] = {{0}};
  petal_real x[{p.upper()}_N_STATES] = {{0}}, work[1000];
  long done = 0;
  if ({p}_control(0, X, Xd, th, thd, v, U) != {p.upper()}_OK) return 1;
  if ({p}_loop_control(0, X, Xd, th, thd, U) != {p.upper()}_ERR_STATEFUL) return 2;
  if (petal_simulate(&{p}_model, (petal_real)1e-3, 0, 10, 1, 0, x, work, NULL, &done)
      != {p.upper()}_ERR_STATEFUL || done != 0) return 3;
  puts("ok");
  return 0;
}}
""")
    flags = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wdouble-promotion"]
    sources = [f"{p}.c", f"{p}_model.c", "petal_stepper.c", "main.c"]
    subprocess.run(["gcc", *flags, *sources, "-lm", "-o", "main"], cwd=tmp_path, check=True)
    run = subprocess.run(["./main"], cwd=tmp_path, capture_output=True, text=True)
    assert run.returncode == 0 and run.stdout.strip() == "ok", run


@pytest.mark.parametrize("law", LAWS)
def test_backends_agree_bit_for_bit(law):
    """The C loop (the library's P_control with the caller's v, petal_rk4_held) and the CasADi
    loop (v in the period map's state) give the same bits, with noise and a delay."""
    design = twisting(law).replace_source("simulation.sensing", position_noise=1e-3, delay=1,
                                          seed=3)
    runs = [petal.simulate(design, backend=b, t_final=0.3) for b in ("casadi", "c")]
    assert runs[0].diverged_at is None
    np.testing.assert_array_equal(runs[0].X, runs[1].X)
    np.testing.assert_array_equal(runs[0].U_samples, runs[1].U_samples)


def test_default_gains_meet_levants_condition():
    for L in (1e-3, 1.0, 250.0):
        k1, k2 = super_twisting_gains(L)
        assert meets_levant_condition(k1, k2, L)
        assert not meets_levant_condition(k1 * 0.99, k2, L)
        assert not meets_levant_condition(k1, L, L)
    design = twisting("super-twisting", k2=[5.0, 6.0, 7.0])
    gains = design.level_gains()
    assert [g.k2 for g in gains] == [5.0, 6.0, 7.0]
    # L_k = L/ε_k, k1 from it where not written
    assert gains[0].lipschitz == pytest.approx(1 / 0.01)
    assert gains[0].k1 == pytest.approx(super_twisting_gains(100.0)[0])


@pytest.mark.parametrize("change, message", [
    ({"simulation": {"control_period": 0.0}}, "needs simulation.control_period > 0"),
    ({"gains": {"switching": "sign", "k1": 3.0}}, "gains.k1: only read by"),
    ({"gains": {"k2": -1.0}}, "gains.k2"),
    ({"robot": {"interface": "twist"}}, "torque robots only"),
])
def test_design_rules(change, message):
    source = json.loads(json.dumps(twisting("super-twisting").source))
    for section, values in change.items():
        source.setdefault(section, {}).update(values)
    with pytest.raises(DesignError, match=message):
        from_dict(source)


def test_cli_refuses_in_one_line(tmp_path):
    design = twisting("super-twisting")
    path = tmp_path / "st.toml"
    source = json.loads(json.dumps(design.source))
    source["simulation"]["control_period"] = 0.0
    path.write_text(petal.design.toml_writer.to_toml(source))
    proc = subprocess.run([sys.executable, "-m", "petal.apps.cli", "check", str(path)],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert "gains.switching" in proc.stderr


def _intra_band(law: str, period: float) -> float:
    """The intra level's quasi-sliding band: max |s| over t ∈ [1, 1.5] s (reached by then)."""
    design = twisting(law, period)
    run = petal.simulate(design, backend="c", t_final=1.5)
    assert run.diverged_at is None
    window = run.t >= 1.0
    return float(np.abs(run.s[window][:, design.topology.levels[0].slice()]).max())


@pytest.mark.parametrize("law", LAWS)
def test_band_scales_as_period_squared(law):
    """The log-log slope of the band over T = 0.5, 1, 2 ms is 2 (O(T²)) to within ±0.5; a
    first-order law's would be 1 (the sign law's band is K T)."""
    periods = np.array([0.0005, 0.001, 0.002])
    bands = np.array([_intra_band(law, T) for T in periods])
    slope = np.polyfit(np.log(periods), np.log(bands), 1)[0]
    assert abs(slope - 2) <= 0.5, (slope, bands)


def _paper_short(law: str):
    """The paper's case at T = 1 ms over 6 s (reached by 2.2 s, settled by 5 s)."""
    return twisting(law).replace_source("simulation", t_final=6.0)


def _band_checks(report):
    return {c.name: c for c in report.checks if c.name.startswith("quasi-sliding-band-")}


@pytest.mark.parametrize("law", LAWS)
def test_verify_passes_with_its_own_band_and_says_what_does_not_apply(law):
    """Verify on a super-twisting design: the band check is required (the law's own map from
    the run's (s, v) at the entry, with the model's held drift) and passes; so does each
    component's reaching against the same map from the start (within 0.9 periods, measured);
    the first-order bound, envelope and drift are reported as informational, with the
    reason."""
    from petal.verification import verify

    report = verify(_paper_short(law), backend="c", certificates=False)
    assert report.passed, [c.name for c in report.failed()]
    bands = _band_checks(report)
    assert bands and all(c.required and c.passed for c in bands.values())
    closed = [c for c in report.checks if c.name.startswith("reaching-closed-form-")]
    assert len(closed) == 3 and all(c.required and c.passed and c.value <= 1.0
                                    and "sampled map" in c.detail for c in closed), closed
    first_order = [c for c in report.checks if c.name.startswith(("reaching-bound-",
                                                                  "lyapunov-envelope-"))]
    assert first_order and all(not c.required and "super-twisting" in c.detail
                               for c in first_order)
    replay = next(c for c in report.checks if c.name == "sensing-replay")
    assert replay.required and replay.passed and "from v = 0" in replay.detail


def forgetful_controller(design):
    """Seeded fault: a firmware that forgets the integral state (v = 0 at every call)."""
    import casadi as ca

    from petal.law.derive import loop_controller as real

    law = real(design)
    if law.n_in() < 6:
        return law
    args = [ca.MX.sym(law.name_in(i), law.sparsity_in(i)) for i in range(6)]
    U, v_next = law(*args[:5], ca.MX.zeros(law.sparsity_in(5)))
    return ca.Function("forgetful", args, [U, v_next])


@pytest.mark.parametrize("law", LAWS)
def test_replay_fails_when_the_state_is_forgotten(monkeypatch, law):
    """Seeded fault: the loop's controller forgets v (0 at every call); the band barely moves
    (the drift is small against the law's own chattering), the replay of the law with its own
    state from 0 does not match."""
    import petal.simulation.sampled as sampled
    from petal.verification import verify

    monkeypatch.setattr(sampled, "loop_controller", forgetful_controller)
    report = verify(_paper_short(law), backend="casadi", certificates=False)
    replay = next(c for c in report.checks if c.name == "sensing-replay")
    assert replay.required and not replay.passed and "from v = 0" in replay.detail, replay
    assert not report.passed


def test_band_check_fails_on_a_firmware_with_another_k2(monkeypatch):
    """Seeded fault: the loop runs a controller compiled with k2 four times the design's (the
    band the design's own map predicts is then not the one measured)."""
    import petal.simulation.sampled as sampled
    from petal.law.derive import loop_controller as real
    from petal.verification import verify

    def stronger(design):
        k2 = [4 * g.k2 for g in design.level_gains()]
        return real(design.with_gains(k2=k2))

    monkeypatch.setattr(sampled, "loop_controller", stronger)
    report = verify(_paper_short("super-twisting"), backend="casadi", certificates=False)
    failed = [c for c in _band_checks(report).values() if c.required and not c.passed]
    assert failed, [(c.name, c.value) for c in _band_checks(report).values()]
    assert not report.passed


def test_laws_table_check_mode():
    """scripts/laws_table.py --check: on the paper's case from near its slots, at T = 0.5, 2 and
    10 ms, the band slopes (both super-twisting forms 2, sign 1, each within a factor 1.5) and
    the implicit super-twisting torque variation 10× below the sign law's at no larger tracking
    RMS."""
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "scripts" / "laws_table.py"
    proc = subprocess.run([sys.executable, str(script), "--check"], capture_output=True,
                          text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "| implicit-super-twisting | T^2 |" in proc.stdout
    assert "| super-twisting | 10 ms |" in proc.stdout and "diverged" not in proc.stdout


def test_certificate_proves_the_identity_and_falsifies_a_wrong_law(monkeypatch):
    """The symbolic certificate's claim for super-twisting is ṡ_k = u_k (σ standing for the
    reaching term); a law that applies 0.9 u is falsified (seeded fault)."""
    from petal.certificates import symbolic

    design = twisting("super-twisting")
    symbolic._level_residual.cache_clear()
    assert all(r == 0 for r in symbolic.level_residual(design, 0).residual)
    real = symbolic.sliding_mode_level

    def weaker(*args, **kwargs):
        kwargs["switching_value"] = 0.9 * kwargs["switching_value"]
        return real(*args, **kwargs)

    monkeypatch.setattr(symbolic, "sliding_mode_level", weaker)
    symbolic._level_residual.cache_clear()
    try:
        assert any(r != 0 for r in symbolic.level_residual(design, 0).residual)
    finally:
        symbolic._level_residual.cache_clear()


def test_laws_table_check_fails_on_a_first_order_band():
    """The check of scripts/laws_table.py fails where super-twisting's band scaled as T (seeded
    fault on the rows), where its torque variation is not 10× below sign's, and where its
    tracking is worse."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "scripts" / "laws_table.py"
    spec = importlib.util.spec_from_file_location("laws_table", path)
    table = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(table)

    def rows(order: dict[str, int], tv_ratio: float, rms_ratio: float) -> list[dict]:
        out = []
        for law in table.CHECK_LAWS:
            for T in table.CHECK_PERIODS:
                twisting = law != "sign"
                out.append({"law": law, "period": T, "diverged_at": None,
                            "bands": {"intra": T ** order[law], "inter": 0.1 * T ** order[law]},
                            "torque_tv_per_s": 1e4 / (tv_ratio if twisting else 1.0),
                            "tracking_rms": 0.1 * (rms_ratio if twisting else 1.0)})
        return out

    good = {"sign": 1, "super-twisting": 2, "implicit-super-twisting": 2}
    sound = rows(good, 100.0, 0.5)
    assert table.check(sound, table.slopes(sound)) == []
    first_order = rows({**good, "implicit-super-twisting": 1}, 100.0, 0.5)
    assert any("band slope" in f for f in table.check(first_order, table.slopes(first_order)))
    chattering = rows(good, 5.0, 0.5)
    assert any("torque TV" in f for f in table.check(chattering, table.slopes(chattering)))
    worse = rows(good, 100.0, 2.0)
    assert any("tracking RMS" in f for f in table.check(worse, table.slopes(worse)))


def _slower(design):
    """Seeded fault: a controller compiled with half the design's k1 (it reaches later than
    the design's map says)."""
    from petal.law.derive import loop_controller as real

    return real(design.with_gains(k1=[0.5 * g.k1 for g in design.level_gains()]))


@pytest.mark.parametrize("law", LAWS)
def test_reaching_closed_form_fails_on_a_controller_with_half_the_k1(monkeypatch, law):
    import petal.simulation.sampled as sampled
    from petal.verification import verify

    monkeypatch.setattr(sampled, "loop_controller", _slower)
    report = verify(_paper_short(law), backend="casadi", certificates=False)
    closed = {c.name: c for c in report.checks if c.name.startswith("reaching-closed-form-")}
    assert any(c.required and not c.passed for c in closed.values()), closed
    assert not report.passed


def test_with_a_sensing_delay_the_map_is_not_claimed():
    """The reaching map has no delay line: with one period of sensing delay its
    ``reaching-closed-form-<level>`` is informational and says why, rather than a verdict on a
    loop the map does not model."""
    from petal.verification import verify

    design = (_paper_short("super-twisting").replace_source("simulation.sensing", delay=1)
              .replace_source("verify", reaching_band=50))   # the delay widens the band
    report = verify(design, backend="c", certificates=False)
    closed = [c for c in report.checks if c.name.startswith("reaching-closed-form-")]
    assert len(closed) >= 2 and all(not c.required and "no delay line" in c.detail
                                    for c in closed), closed

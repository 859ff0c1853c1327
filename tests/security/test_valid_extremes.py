"""Issue 25 F: tracebacks on valid input. A run that diverges at its very first step, a TOML date
or time anywhere, an integer of more than 4300 digits, a control period of 1e308, and the NumPy
warnings a run of extreme values printed before its result."""

from __future__ import annotations

import json
import warnings

import pytest

import petal
from petal.design import from_dict
from petal.verification import verify

from .conftest import one_error_line, small

FIRST_STEP = {"potential.b": "1e308", "potential.c": "1.0"}   # F_pot overflows at t = 0


def _no_noise(err: str) -> None:
    assert "Traceback" not in err and "Warning" not in err and "warn" not in err.lower(), err


@pytest.mark.parametrize("backend", ["c", "casadi"])
@pytest.mark.parametrize("period", ["0.0", "0.002"])
def test_a_run_diverging_at_its_first_step_is_a_result(cli, tmp_path, backend, period):
    path = tmp_path / "overflow.toml"
    path.write_text(small(**FIRST_STEP, **{"simulation.control_period": period}))
    code, out, err = cli("simulate", str(path), "--backend", backend, "--quiet",
                         "--plot", str(tmp_path / "plots"))
    assert code == 0, err
    assert json.loads(out)["diverged_at"] is not None
    assert len(list((tmp_path / "plots").glob("*.png"))) == 4
    assert all(line.startswith("wrote ") for line in err.splitlines()), err
    code, out, err = cli("verify", str(path), "--backend", backend, "--quiet")
    assert code == 1 and "DIVERGED at t =" in out
    assert err.strip().splitlines() == [err.strip()] and "diverged" in err
    _no_noise(err)


def test_the_preset_of_the_issue_diverging_at_its_first_step(cli):
    code, out, err = cli("verify", "sarkar-kar-3x3-avoid", "--set", "potential.b=1e308",
                         "--t-final", "0.05", "--quiet", "--backend", "c")
    assert code == 1 and "[FAIL] diverged" in out
    _no_noise(err)


def test_verify_of_extreme_values_warns_nothing():
    design = from_dict(__import__("tomllib").loads(small(**FIRST_STEP)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for backend in ("c", "casadi"):
            assert not verify(design, backend=backend).passed


DATES = ["1979-05-27", "07:32:00", "1979-05-27T07:32:00Z", "1979-05-27 07:32:00.5"]


@pytest.mark.parametrize("date", DATES)
@pytest.mark.parametrize("key, expected", [
    ("safety.gain", "safety.gain"), ("safety.neighbors", "safety.neighbors"),
    ("safety.method", "safety.method"), ("sweep.runs", "sweep.runs"),
    ("sweep.seed", "sweep.seed"), ("sweep.require", "sweep.require.collision"),
    ("sweep.vary", "sweep.vary.gains.delta.uniform[0]"), ("gains.delta", "gains.delta[1]"),
    ("robot.mass", "robot.mass"), ("description", "description"),
    ("verify.checks", "verify.checks[0]"), ("topology.custom", "topology.custom.root[0][0]")])
def test_a_toml_date_or_time_is_one_line_naming_the_key(cli, tmp_path, date, key, expected):
    value = {"sweep.require": f"{{ collision = {date} }}",
             "sweep.vary": f'{{ "gains.delta" = {{ uniform = [{date}, 1] }} }}',
             "gains.delta": f"[1.0, {date}, 1.0]", "verify.checks": f"[{date}]",
             "topology.custom": f"{{ root = [[{date}, 1]] }}"}.get(key, date)
    path = tmp_path / "dated.toml"
    path.write_text(small(**{key: value}))
    code, _, err = cli("check", str(path))
    assert code == 2
    assert one_error_line(err).startswith(f"petal: error: {expected}: a TOML date or time")


def test_an_integer_of_more_than_4300_digits(cli, tmp_path):
    path = tmp_path / "digits.toml"
    path.write_text(small(**{"gains.lambda": "1" * 5000}))
    code, _, err = cli("check", str(path))
    assert code == 2 and one_error_line(err).endswith(
        "not valid TOML: an integer of more than 4300 digits")
    path.write_text(small(**{"sweep.seed": "0x" + "f" * 2000}))     # TOML reads hex of any size
    code, _, err = cli("check", str(path))
    assert code == 2 and "sweep.seed: an integer beyond the 64-bit range of TOML" in (
        one_error_line(err))
    for value in ("1" * 5000, "[" + "2" * 4400 + "]", "0x" + "f" * 3000):
        code, _, err = cli("verify", "sarkar-kar-3x3", "--set", f"gains.delta={value}",
                           "--quiet", "--t-final", "0.01")
        assert code == 2 and "gains.delta" in one_error_line(err)


@pytest.mark.parametrize("period", ["1e308", "1e7", "1.7976931348623157e308"])
def test_a_control_period_beyond_its_bound(cli, tmp_path, period):
    path = tmp_path / "period.toml"
    path.write_text(small(**{"simulation.control_period": period}))
    code, _, err = cli("check", str(path))
    assert code == 2
    assert "simulation.control_period: must be ≤ 1e6" in one_error_line(err)
    code, _, err = cli("verify", "sarkar-kar-3x3", "--set",
                       f"simulation.control_period={period}", "--quiet")
    assert code == 2 and "simulation.control_period" in one_error_line(err)


@pytest.mark.parametrize("key, value", [("robot.offset", "5e-324"), ("robot.axle", "5e-324"),
                                        ("robot.axle", "1e-320"),
                                        ("robot.wheel_radius", "1e-320")])
def test_parameters_whose_products_leave_the_doubles(cli, tmp_path, key, value):
    path = tmp_path / "tiny.toml"
    path.write_text(small(**{key: value}))
    code, _, err = cli("check", str(path))
    assert code == 2 and "is not a usable double" in one_error_line(err)


def test_the_presets_still_load():
    for name in petal.design.preset_names():
        petal.load(name)

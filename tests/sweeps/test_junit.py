"""JUnit XML of a sweep: one case per required check, strings escaped."""

import xml.etree.ElementTree as ET

from petal.sweeps import run_sweep
from petal.sweeps.junit import junit_xml

from .fakes import fake_run, make_design
from .fakes import reference_spec as spec


def test_junit_escapes_strings(tmp_path):
    design = make_design(name='a<b & "c"\n]]>')
    r = run_sweep(design, out=tmp_path / "s", workers=1, quiet=True, run_function=fake_run,
                  spec=spec(runs=5, vary={}, require={"heading": 1.0}), junit=tmp_path / "j.xml")
    suite = ET.parse(tmp_path / "j.xml").getroot()
    assert suite.get("name") == 'petal sweep a<b & "c"\n]]>' and r.exit_code == 0
    case = suite.find("testcase")
    assert case.get("name") == "heading" and case.find("failure") is None
    assert "95 % Wilson interval" in case.find("system-out").text


def test_one_case_per_required_check():
    summary = {"design": "d", "runs": 10, "verdict": "failed",
               "checks": {"a": {"failed": 0, "runs": 10, "rate": 0.0, "wilson95": [0.0, 0.27]},
                          "b": {"failed": 5, "runs": 10, "rate": 0.5, "wilson95": [0.24, 0.76]},
                          "c": {"failed": 1, "runs": 10, "rate": 0.1, "wilson95": [0.02, 0.4]}},
               "require": {"a": {"limit": 0.3, "upper95": 0.27, "passed": True},
                           "b": {"limit": 0.1, "upper95": 0.76, "passed": False}}}
    suite = ET.fromstring(junit_xml(summary))
    assert (suite.get("tests"), suite.get("failures")) == ("2", "1")
    cases = {c.get("name"): c for c in suite.iter("testcase")}
    assert set(cases) == {"a", "b"}
    failure = cases["b"].find("failure")
    assert failure.get("message") == "upper 95 % bound 0.76 exceeds the limit 0.1"
    assert "failed in 5 of 10 runs, rate 0.5" in failure.text

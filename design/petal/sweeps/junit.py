"""JUnit XML of a sweep for CI systems: one test case per required check, with its failure
rate, 95 % Wilson interval and limit."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .._escape import xml_attr, xml_text
from .._io import atomic_write_text


def junit_xml(summary: dict[str, Any]) -> str:
    """The JUnit XML text of a sweep summary (every string escaped for XML)."""
    suite = f"petal sweep {summary.get('design', '')}".strip()
    cases = []
    failures = 0
    for name, verdict in summary["require"].items():
        check = summary["checks"][name]
        lo, hi = check["wilson95"]
        text = (f"{name}: failed in {check['failed']} of {check['runs']} runs, rate "
                f"{_rate(check['rate'])}, 95 % Wilson interval [{lo:.6g}, {hi:.6g}], "
                f"limit {verdict['limit']:.6g}")
        body = f"<system-out>{xml_text(text)}</system-out>"
        if not verdict["passed"]:
            failures += 1
            message = f"upper 95 % bound {hi:.6g} exceeds the limit {verdict['limit']:.6g}"
            body = (f'<failure message={xml_attr(message)} type="sweep-rate">'
                    f"{xml_text(text)}</failure>" + body)
        cases.append(f"  <testcase classname={xml_attr(suite)} name={xml_attr(name)} "
                     f'time="0">{body}</testcase>')
    return ('<?xml version="1.0" encoding="UTF-8"?>\n'
            f'<testsuite name={xml_attr(suite)} tests="{len(cases)}" failures="{failures}" '
            f'errors="0" skipped="0">\n'
            f'  <properties><property name="runs" value="{summary["runs"]}"/>'
            f'<property name="verdict" value={xml_attr(summary["verdict"])}/></properties>\n'
            + "".join(c + "\n" for c in cases) + "</testsuite>\n")


def write_junit(summary: dict[str, Any], path: str | Path) -> Path:
    """Write :func:`junit_xml` to ``path`` atomically."""
    return atomic_write_text(path, junit_xml(summary))


def _rate(rate: float | None) -> str:
    return "n/a" if rate is None else f"{rate:.6g}"

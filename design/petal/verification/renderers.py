"""The verification report rendered for people and tools: text (terminal), HTML (notebooks) and
JUnit XML (CI). JSON is :meth:`petal.verification.report.Report.to_dict`."""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._escape import html_text, one_line, xml_attr, xml_text

if TYPE_CHECKING:
    from .report import Check, Report


def fig(v) -> str:
    """A figure as the reports print it: 4 significant digits, '-' when absent."""
    if v is None:
        return "-"
    return f"{v:.4g}" if isinstance(v, float) else str(v)


# how each direction of a check (petal.verification.report.DIRECTIONS) compares, in print
SYMBOLS = {"at_most": "≤", "at_least": "≥", "above": ">"}


def comparison(check: Check) -> str:
    """What a check compared, as the reports print it: ``value 0.21, required ≥ 0.4``."""
    if check.direction == "none":
        return "nothing to compare"
    if check.direction == "never":
        return f"value {fig(check.value)}, required: never"
    return f"value {fig(check.value)}, required {SYMBOLS[check.direction]} {fig(check.limit)}"


def provenance(report: Report) -> str:
    """The line naming the Petal that verified and the design's sha256."""
    return f"petal {report.petal_version or '?'}, design sha256 {report.design_sha256 or '?'}"


def text_report(report: Report) -> str:
    """The terminal report: one row per level, then the summary and every check."""
    lines = [f"petal verify {one_line(report.design)}: "
             f"{'PASSED' if report.passed else 'FAILED'}", provenance(report)]
    lines.append(f"{'level':<10}{'eps':>8}{'reach[s]':>10}{'closed':>10}{'T*':>10}"
                 f"{'settle[s]':>11}{'decay[1/s]':>12}{'lyap viol':>11}")
    for lv in report.levels:
        lines.append(f"{lv.name:<10}{lv.epsilon:>8.3g}{fig(lv.reaching_time):>10}"
                     f"{lv.reaching_closed_form:>10.4g}{lv.reaching_bound:>10.4g}"
                     f"{fig(lv.settling_time):>11}{fig(lv.decay_rate):>12}"
                     f"{lv.lyapunov_slack_violation:>11.3g}")
    lines += report.summary
    for c in report.checks:
        mark = "ok  " if c.passed else ("FAIL" if c.required else "info")
        lines.append(f"  [{mark}] {c.name}: {comparison(c)}"
                     + (f"  ({c.detail})" if c.detail else ""))
    return "\n".join(lines + verdict_lines(report))


def verdict_lines(report: Report) -> list[str]:
    """The requirements and certificates with their verdicts, and the count of each class
    (docs/verdicts.md)."""
    from .verdicts import counts, describe

    lines = []
    for entry in report.requirements:
        rho = entry.get("robustness")
        lines.append(f"  requirement {entry['name']}: {describe(entry)}; robustness "
                     f"{fig(rho)} {entry['unit']}  ({one_line(entry['formula'])[:80]})")
    for entry in report.certificates:
        lines.append(f"  certificate {entry['name']}: {describe(entry)}"
                     + (f"; residual {entry['residual']}" if "residual" in entry else ""))
    if report.verdicts:
        # an informational check that failed is a finding, not a failed verdict: counted apart
        info_failed = [e for e in report.verdicts if e.get("kind") == "check"
                       and not e.get("required", True) and e["verdict"] == "falsified"]
        tally = counts([e for e in report.verdicts if e not in info_failed])
        lines.append("Verdicts: " + ", ".join(f"{v} {k}" for v, k in tally.items())
                     + (f"; {len(info_failed)} informational checks failed (they do not fail "
                        "the report)" if info_failed else ""))
    return lines


def html_report(report: Report) -> str:
    """The notebook view: levels and checks as tables, every string escaped."""
    rows = "".join(f"<tr><td>{lv.name}</td><td>{lv.epsilon:.3g}</td>"
                   f"<td>{fig(lv.reaching_time)}</td><td>{lv.reaching_bound:.4g}</td>"
                   f"<td>{fig(lv.settling_time)}</td><td>{fig(lv.decay_rate)}</td></tr>"
                   for lv in report.levels)
    checks = "".join(f"<tr><td>{c.name}</td><td>{'✔' if c.passed else '✘'}</td>"
                     f"<td>{fig(c.value)}</td><td>{fig(c.limit)}</td></tr>"
                     for c in report.checks)
    return (f"<b>petal verify {html_text(report.design)}: "
            f"{'passed' if report.passed else 'FAILED'}</b> ({html_text(provenance(report))})"
            "<table><tr><th>level</th><th>ε</th><th>reaching [s]</th><th>T* [s]</th>"
            f"<th>settling [s]</th><th>decay [1/s]</th></tr>{rows}</table>"
            "<table><tr><th>check</th><th></th><th>value</th><th>limit</th></tr>"
            f"{checks}</table><p>{'<br>'.join(map(html_text, report.summary))}</p>")


def junit_xml(report: Report) -> str:
    """JUnit XML: one test case per check, failures carry value, limit and detail."""
    cases = []
    narrowed = set((report.narrowed or {}).get("not_required", ()))
    for c in report.checks:
        body = ""
        if not c.passed and c.required:
            body = (f"<failure message={xml_attr(comparison(c))}>"
                    f"{xml_text(c.detail)}</failure>")
        elif not c.passed:
            why = ("not required (narrowed on the command line): " if c.name in narrowed
                   else "not required: ")
            body = f"<skipped message={xml_attr(why + comparison(c) + '; ' + c.detail)}/>"
        cases.append(f'  <testcase classname={xml_attr("petal.verify." + report.design)} '
                     f'name={xml_attr(c.name)} time="0">{body}{_verdict_out(report, c.name)}'
                     '</testcase>')
    n_fail = sum(1 for c in report.checks if c.required and not c.passed)
    n_skip = sum(1 for c in report.checks if not c.required and not c.passed)
    extra, more_fail, more_skip = _verdict_cases(report)
    properties = [("petal.version", report.petal_version),
                  ("petal.design_sha256", report.design_sha256)]
    if report.narrowed is not None:
        properties += [("petal.only_checks", ",".join(report.narrowed["only"] or ())),
                       ("petal.skip_checks", ",".join(report.narrowed["skip"])),
                       ("petal.not_required", ",".join(report.narrowed["not_required"]))]
    props = "".join(f"    <property name={xml_attr(k)} value={xml_attr(v)}/>\n"
                    for k, v in properties)
    xml = ('<?xml version="1.0" encoding="UTF-8"?>\n'
           f'<testsuite name={xml_attr("petal verify " + report.design)} '
           f'tests="{len(report.checks) + len(extra)}" failures="{n_fail + more_fail}" '
           f'errors="0" skipped="{n_skip + more_skip}">\n'
           f"  <properties>\n{props}  </properties>\n"
           + "\n".join(cases + extra) + "\n</testsuite>\n")
    return xml


def _verdict_out(report: Report, name: str) -> str:
    """A check's verdict class as the test case's system-out."""
    from .verdicts import describe

    for entry in report.verdicts:
        if entry.get("kind") == "check" and entry["name"] == name:
            return f"<system-out>{xml_text('verdict: ' + describe(entry))}</system-out>"
    return ""


def _verdict_cases(report: Report) -> tuple[list[str], int, int]:
    """One test case per requirement and certificate: falsified fails, untested is skipped,
    proved and tested pass; each says its verdict."""
    from .verdicts import describe

    cases, failed, skipped = [], 0, 0
    for kind, entries in (("requirement", report.requirements),
                          ("certificate", report.certificates)):
        for entry in entries:
            text = describe(entry)
            if entry["verdict"] == "falsified":
                failed += 1
                body = (f"<failure message={xml_attr(text)}>"
                        f"{xml_text(entry.get('residual', entry.get('formula', '')))}</failure>")
            elif entry["verdict"] == "untested":
                skipped += 1
                body = f"<skipped message={xml_attr(text)}/>"
            else:
                body = ""
            cases.append(f'  <testcase classname='
                         f'{xml_attr(f"petal.verify.{report.design}.{kind}")} '
                         f'name={xml_attr(entry["name"])} time="0">{body}'
                         f"<system-out>{xml_text('verdict: ' + text)}</system-out></testcase>")
    return cases, failed, skipped

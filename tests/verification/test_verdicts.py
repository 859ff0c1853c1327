"""petal.verification.renderers: how the text counts the verdicts (docs/verdicts.md)."""

from __future__ import annotations


def test_a_failed_informational_check_is_not_counted_as_a_falsified_verdict():
    """The text's count of verdicts: a required check that failed is falsified; an
    informational one that failed is named apart (it does not fail the report)."""
    from types import SimpleNamespace

    from petal.verification.renderers import verdict_lines

    entries = [{"name": "a", "kind": "check", "required": True, "verdict": "tested"},
               {"name": "b", "kind": "check", "required": False, "verdict": "falsified"},
               {"name": "c", "kind": "check", "required": True, "verdict": "falsified"}]
    report = SimpleNamespace(requirements=[], certificates=[], verdicts=entries)
    line = verdict_lines(report)[-1]
    assert "falsified 1" in line and "tested 1" in line
    assert "1 informational checks failed" in line
    entries[2]["verdict"] = "tested"
    assert "falsified 0" in verdict_lines(report)[-1]

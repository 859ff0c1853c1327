"""A warm `petal verify` re-derives nothing: with the build cache holding the design's
libraries, a second verify of the same design (a new process, as far as Petal's memory goes)
derives the law 0 times and prints no C; the first, on a cold cache, derives and prints."""

from __future__ import annotations

import pytest

import petal.law.derive
from petal.apps.cli import main
from petal.codegen import build_key, measuring
from petal.codegen.c_printer import CPrinter


@pytest.fixture
def counts(tmp_path, monkeypatch):
    """A fresh build cache; the law's derivations and the C functions printed, counted."""
    monkeypatch.setenv("PETAL_CACHE", str(tmp_path / "cache"))
    seen = {"derived": 0, "printed": 0}
    derive, body = petal.law.derive.derive, CPrinter.body

    def counted_derive(design):
        seen["derived"] += 1
        return derive(design)

    def counted_body(self, *args, **kwargs):
        seen["printed"] += 1
        return body(self, *args, **kwargs)

    monkeypatch.setattr(petal.law.derive, "derive", counted_derive)
    monkeypatch.setattr(CPrinter, "body", counted_body)
    monkeypatch.setattr(build_key, "KEYED", True)   # counting changes nothing it keys
    return seen, monkeypatch


def _verify(counts, capsys) -> dict:
    """`petal verify` in this process as a new process would run it: nothing remembered."""
    seen, monkeypatch = counts
    monkeypatch.setattr(measuring, "_BUILDS", {})
    monkeypatch.setattr(build_key, "KEYED", True)
    seen.update(derived=0, printed=0)
    code = main(["verify", "sarkar-kar-3x3", "--t-final", "0.3", "--quiet", "--backend", "c"])
    out = capsys.readouterr().out
    assert code in (0, 1) and "petal verify sarkar-kar-3x3" in out, out
    return dict(seen), out


def test_a_warm_verify_derives_nothing_and_generates_no_c(counts, capsys):
    cold, cold_report = _verify(counts, capsys)
    assert cold["derived"] >= 1 and cold["printed"] >= 1, cold
    warm, warm_report = _verify(counts, capsys)
    assert warm == {"derived": 0, "printed": 0}, warm
    assert warm_report == cold_report    # the same library, the same report


def test_a_changed_gain_derives_again(counts, capsys, tmp_path):
    _verify(counts, capsys)
    design = petal.load("sarkar-kar-3x3").with_gains(**{"lambda": 1.5})
    path = design.save(tmp_path / "changed.toml")
    seen, _ = counts
    seen.update(derived=0, printed=0)
    main(["verify", str(path), "--t-final", "0.3", "--quiet", "--backend", "c"])
    assert seen["derived"] >= 1 and seen["printed"] >= 1, seen

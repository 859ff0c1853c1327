"""petal.native.compiler.build_and_publish, the one helper every build publishes through: a
failed build leaves no folder (the host build, the Cortex-M4F library and its QEMU test image
alike), a foreign folder is refused before anything is built, a good build is published."""

from __future__ import annotations

import numpy as np
import pytest

import petal
from petal._io import MARKER
from petal.errors import DesignError, ToolchainError
from petal.native.compiler import build_and_publish
from petal.target.firmware import build_firmware
from petal.target.library import build_library
from petal.target.toolchain import Toolchain


def test_a_good_build_is_published(tmp_path):
    def build(folder):
        (folder / "a.txt").write_text("built")

    out = build_and_publish(tmp_path / "out", "test-kind", build)
    assert (out / "a.txt").read_text() == "built" and (out / MARKER).exists()


def test_a_failed_build_leaves_no_folder(tmp_path):
    def build(folder):
        (folder / "half.txt").write_text("half")
        raise RuntimeError("the compiler failed")

    with pytest.raises(RuntimeError):
        build_and_publish(tmp_path / "out" / "deeper", "test-kind", build)
    assert not (tmp_path / "out").exists()


def test_a_foreign_folder_is_refused_before_the_build(tmp_path):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("mine")
    built = []
    with pytest.raises(DesignError, match="--force"):
        build_and_publish(tmp_path / "mine", "test-kind", built.append)
    assert built == [] and [p.name for p in (tmp_path / "mine").iterdir()] == ["notes.txt"]


def test_only_the_files_the_build_returns_are_published(tmp_path):
    def build(folder):
        (folder / "keep.a").write_text("archive")
        (folder / "object.o").write_text("object")
        return {"keep.a": folder / "keep.a"}

    out = build_and_publish(tmp_path / "out", "test-kind", build)
    assert sorted(p.name for p in out.iterdir()) == sorted(["keep.a", MARKER])


BROKEN = Toolchain(gcc="false", nm="false", objdump="false", size="false", qemu="false",
                   ar="false")


def test_a_failed_cortex_m4_library_build_leaves_no_folder(paper, tmp_path):
    """Before the helper, the library and the firmware made their folder first: a failed
    cross build left an empty folder behind."""
    with pytest.raises(ToolchainError):
        build_library(paper, tmp_path / "fw", BROKEN)
    assert not (tmp_path / "fw").exists()


def test_a_failed_firmware_build_leaves_no_folder(paper, tmp_path):
    x0 = np.zeros(5 * paper.n_robots)
    with pytest.raises(ToolchainError):
        build_firmware(paper, tmp_path / "image", np.zeros((1, 1 + 6 * paper.n_robots)), x0,
                       1e-4, 10, BROKEN)
    assert not (tmp_path / "image").exists()


def test_a_failed_host_build_leaves_no_folder(tmp_path, monkeypatch):
    import petal.native.compiler as compiler

    monkeypatch.setattr(compiler, "HOST_FLAGS", [*compiler.HOST_FLAGS, "-fno-such-flag"])
    with pytest.raises(petal.BuildError):
        petal.build(petal.load("sarkar-kar-3x3"), out_dir=tmp_path / "b")
    assert not (tmp_path / "b").exists()

"""Every notebook runs top to bottom (nbclient) and shows its figures; committed without
outputs."""

from __future__ import annotations

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = Path(__file__).resolve().parents[2] / "notebooks"
ALL = sorted(p.name for p in NOTEBOOKS.glob("*.ipynb"))


def test_the_three_notebooks_exist():
    assert {"01_reproduce_the_paper.ipynb", "02_design_your_formation.ipynb",
            "03_from_design_to_firmware.ipynb"} <= set(ALL)


@pytest.mark.parametrize("name", ALL)
def test_committed_without_outputs(name):
    book = nbformat.read(NOTEBOOKS / name, as_version=4)
    for cell in book.cells:
        if cell.cell_type == "code":
            assert not cell.outputs and cell.execution_count is None, name


def _execute(name: str, tmp_path: Path):
    book = nbformat.read(NOTEBOOKS / name, as_version=4)
    client = NotebookClient(book, timeout=900, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    images = sum(1 for cell in book.cells if cell.cell_type == "code"
                 for out in cell.outputs if "image/png" in out.get("data", {}))
    errors = [out for cell in book.cells if cell.cell_type == "code" for out in cell.outputs
              if out.get("output_type") == "error"]
    return book, images, errors


@pytest.mark.slow
@pytest.mark.parametrize("name, min_images", [("01_reproduce_the_paper.ipynb", 5),
                                              ("02_design_your_formation.ipynb", 2),
                                              ("05_how_often_does_it_fail.ipynb", 2),
                                              ("06_the_deployed_loop.ipynb", 3),
                                              ("07_the_physics_engine.ipynb", 4)])
def test_notebook_runs(tmp_path, monkeypatch, name, min_images):
    monkeypatch.delenv("MPLBACKEND", raising=False)
    _, images, errors = _execute(name, tmp_path)
    assert not errors
    assert images >= min_images


@pytest.mark.slow
@pytest.mark.embedded
def test_firmware_notebook_runs(toolchain, tmp_path, monkeypatch):
    monkeypatch.delenv("MPLBACKEND", raising=False)
    _, images, errors = _execute("03_from_design_to_firmware.ipynb", tmp_path)
    assert not errors
    assert images >= 1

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


@pytest.mark.parametrize("name", ALL)
def test_each_notebook_asserts_what_it_shows(name):
    """A notebook that prints a wrong result would still run: each asserts its key results
    (issue 25 item 9: notebook 06 printed "baseline FAILED … no envelope" and passed), so an
    executed notebook fails its test when a result it shows is wrong."""
    book = nbformat.read(NOTEBOOKS / name, as_version=4)
    asserts = sum(line.lstrip().startswith("assert ") for cell in book.cells
                  if cell.cell_type == "code" for line in cell.source.splitlines())
    assert asserts >= 3, f"{name}: {asserts} assert statements"


def test_no_notebook_writes_into_the_checkout():
    """Outputs go to temporary folders: no relative output path in a notebook's code."""
    for name in ALL:
        book = nbformat.read(NOTEBOOKS / name, as_version=4)
        code = "\n".join(c.source for c in book.cells if c.cell_type == "code")
        assert "out=\"" not in code and "sweep-05\"" not in code, name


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
                                              ("07_the_physics_engine.ipynb", 4),
                                              ("08_the_robotarium.ipynb", 2),
                                              ("09_the_onboard_team.ipynb", 1)])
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

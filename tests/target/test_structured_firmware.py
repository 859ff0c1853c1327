"""The structured controller (``--form structured``) on the emulated Cortex-M4F: it gives the
host CasADi controller's torques within the float bound, and its flash splits into code that
does not grow with the team and tables that do (``petal resources --form``)."""

from __future__ import annotations

import functools
import importlib.util
import re
from pathlib import Path

import pytest

import petal
from petal.apps.cli import main
from petal.design.loader import load_with_overrides
from petal.design.toml_writer import to_toml
from petal.target import build_firmware, compare, firmware_inputs, resources, run_firmware
from petal.target.elf import flash_input_sections
from petal.target.onboard_resources import scaled_team
from petal.target.report import flash_table
from petal.target.resource_use import FLASH_PARTS
from petal.target.toolchain import run_tool

pytestmark = pytest.mark.embedded
ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "large_team_benchmark.py"

CODE_MARGIN = 64
"""Bytes the controller's code may differ by between two team sizes: the loops' bounds and
the arrays' offsets are immediates, and a larger one can take a longer Thumb-2 encoding
(measured: 2,256 B at 20 robots, 2,288 at 30, 2,320 at 200)."""


@functools.cache
def team(n: int) -> petal.Design:
    """sarkar-kar-3x3's law on a team of ``n`` in groups of 3 under the root (one Design per
    size: its law is derived once)."""
    return scaled_team(petal.load("sarkar-kar-3x3"), n)


@pytest.fixture(scope="module")
def structured(toolchain, tmp_path_factory):
    """resources() of the structured firmware at 30 and 60 robots, their builds kept."""
    root = tmp_path_factory.mktemp("structured")
    return {n: {**resources(team(n), root / str(n), n_states=3, form="structured"),
                "folder": root / str(n)} for n in (30, 60)}


def test_structured_firmware_matches_the_host(toolchain, tmp_path):
    """30 robots, 200 random states: the float structured call on QEMU against the host's
    double CasADi law, within target-check's float bound; a controller of another λ fails."""
    design = team(30)
    vectors, x0, steps = firmware_inputs(design, 0, 200, loop_time=0.01)
    fw = build_firmware(design, tmp_path / "fw", vectors, x0, design.simulation.dt, steps,
                        form="structured")
    assert fw.form == "structured"
    assert "_node_child" in (tmp_path / "fw" / f"{fw.prefix}.c").read_text()   # the tables
    out = run_firmware(fw)
    report = compare(design, vectors, out, x0, steps, 200)
    assert report.passed, str(report)
    assert 0 < report.max_error and report.worst_bound_ratio <= 1.0
    other = compare(design.with_gains(**{"lambda": 1.001}), vectors, out, x0, steps, 200)
    assert not other.passed and other.worst_bound_ratio > 10


@pytest.mark.parametrize("n", [30, 60])
def test_the_flash_split_sums_to_the_elf(structured, n):
    """The link map's flash sections sum to the ELF's text + data (arm-none-eabi-size), the
    five parts to flash_bytes, and the tables are the controller object's ``<prefix>_*``
    read-only symbols (arm-none-eabi-nm -S: another road to the same bytes)."""
    r = structured[n]
    folder, split = r["folder"], r["flash_split"]
    size = run_tool(["arm-none-eabi-size", str(folder / "firmware.elf")]).splitlines()[1]
    text, data = map(int, size.split()[:2])
    assert sum(s.size for s in flash_input_sections(folder / "firmware.map")) == text + data
    assert sum(split[p] for p in FLASH_PARTS) == r["flash_bytes"] == text + data - \
        split["test_vectors"]
    assert split["test_vectors"] == r["test_vector_bytes"] > 0
    prefix = next(folder.glob("*_model.h")).name[:-len("_model.h")]
    nm = 0
    for line in run_tool(["arm-none-eabi-nm", "-S", str(folder / f"{prefix}.o")]).splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[2] in "rR" and parts[3].startswith(f"{prefix}_"):
            nm += int(parts[1], 16)
    assert split["tables"] == nm > 0
    assert split["code"] > 1000 and split["library"] > 0   # sinf/cosf of the torque kernel
    assert r["form"] == "structured" and r["board"]["fits"]


def test_code_is_flat_while_tables_grow(structured):
    small, large = structured[30]["flash_split"], structured[60]["flash_split"]
    assert abs(large["code"] - small["code"]) <= CODE_MARGIN, (small, large)
    assert abs(large["plant_and_constants"] - small["plant_and_constants"]) <= CODE_MARGIN
    assert large["tables"] > 1.8 * small["tables"]
    per_robot = [structured[n]["instructions_per_call"] / n for n in (30, 60)]
    assert per_robot[1] == pytest.approx(per_robot[0], rel=0.1)   # O(n) per call
    assert structured[60]["stack_bytes_measured"] > structured[30]["stack_bytes_measured"]


def test_auto_below_the_crossover_is_the_straight_line(toolchain):
    r = resources(team(9), n_states=3, form="auto")
    assert r["form"] == "straight" and r["flash_split"]["tables"] == 0
    assert r["flash_split"]["code"] > 0


def test_cli_form(toolchain, tmp_path, capsys):
    path = tmp_path / "team.toml"
    path.write_text(to_toml(team(30).source))
    assert main(["resources", str(path), "--form", "structured", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "| structured | 30 |" in out and "| tables |" in out
    # super-twisting's state is what the structured form does not carry (one line, exit 2)
    twisting = tmp_path / "twisting.toml"
    twisting.write_text(to_toml(load_with_overrides("sarkar-kar-3x3", [
        'gains.switching="super-twisting"', "simulation.control_period=0.01"]).source))
    for argv in (["resources", str(twisting), "--form", "structured", "--quiet"],
                 ["target-check", str(twisting), "--form", "structured", "--quiet"],
                 ["resources", "head-on", "--form", "auto", "--onboard", "--quiet"]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "--form" in err, err


def test_the_firmware_library_in_the_structured_form(toolchain, tmp_path, capsys):
    """``petal build --target cortex-m4 --form structured``: the archive holds the structured
    form's tables (its ``<prefix>_robot_kind``), the default build does not; a design the form
    does not carry is refused in one line before anything is written."""
    path = tmp_path / "team.toml"
    path.write_text(to_toml(team(30).source))
    symbols = {}
    for form in ("structured", "straight"):
        out = tmp_path / form
        argv = ["build", str(path), "--target", "cortex-m4", "-o", str(out)]
        assert main(argv + (["--form", form] if form == "structured" else [])) == 0
        archive = Path(capsys.readouterr().out.strip())
        assert archive.parent == out.resolve() and archive.exists()
        symbols[form] = run_tool([toolchain.nm, str(archive)])
    prefix = team(30).name.replace("-", "_")
    assert re.search(rf"\b{prefix}_robot_kind\b", symbols["structured"])
    assert not re.search(rf"\b{prefix}_robot_kind\b", symbols["straight"])
    twisting = tmp_path / "twisting.toml"
    twisting.write_text(to_toml(load_with_overrides("sarkar-kar-3x3", [
        'gains.switching="super-twisting"', "simulation.control_period=0.01"]).source))
    refused = tmp_path / "refused"
    assert main(["build", str(twisting), "--target", "cortex-m4", "--form", "structured",
                 "-o", str(refused)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--form" in err and not refused.exists()


QUOTED_TEAMS = {20: [10, 10], 100: [[10] * 5] * 2, 200: [[10] * 10] * 2}
"""docs/verification.md's structured-firmware table: a flat team of 20, and three-level trees
of 100 and 200 (2 supergroups of 5 and of 10 groups of 10)."""


def quoted_team(n: int) -> petal.Design:
    """scripts/large_team_benchmark.py's design of QUOTED_TEAMS[n], named for its size."""
    spec = importlib.util.spec_from_file_location("large_team_benchmark", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    design = module.design_of(QUOTED_TEAMS[n])
    return design.rebuild({**design.source, "name": f"large-team-{n}"})


def quoted_rows() -> dict[str, str]:
    """The rows of docs/verification.md's structured-firmware table, by their first cells."""
    text = (ROOT / "docs" / "verification.md").read_text()
    return {line.split(" | ")[0] + " | " + line.split(" | ")[1]: line
            for line in text.splitlines() if line.startswith("| `large-team-")}


@pytest.mark.parametrize("n, form", [(20, "structured"), (200, "structured")])
def test_quoted_structured_figures(toolchain, n, form):
    """docs/verification.md's rows are what resources(..., form) measures now (the 20- and
    200-robot structured rows; ELF sizes and QEMU -icount counts are deterministic for one
    toolchain). Re-measure: python tests/target/test_structured_firmware.py."""
    row = flash_table([resources(quoted_team(n), form=form)]).splitlines()[-1]
    key = " | ".join(row.split(" | ")[:2])
    assert quoted_rows().get(key) == row, (row, "re-measure: python "
                                           "tests/target/test_structured_firmware.py")


QUOTED_ROWS = ("20:straight", "100:straight", "20:structured", "100:structured",
               "200:structured")
"""The table's rows (robots:form), in its order."""


if __name__ == "__main__":   # the table docs/verification.md quotes (or the rows given)
    import sys

    print(flash_table([resources(quoted_team(int(n)), form=form)
                       for n, form in (a.split(":") for a in sys.argv[1:] or QUOTED_ROWS)]))

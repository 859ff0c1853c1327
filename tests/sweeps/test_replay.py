"""Replaying run i of a sweep alone gives the figures the sweep recorded."""

import pytest

from petal.errors import DesignError
from petal.sweeps import replay_design, run_inputs

from .fakes import apply_overrides, fake_run, make_design


def test_replay_gives_the_recorded_figures(reference):
    design, robots, initial = replay_design(reference.directory, 61, make_design(),
                                            override_function=apply_overrides)
    outcome = fake_run(design, robots, initial)
    row = {k: v[61] for k, v in reference.table.to_pydict().items()}
    assert outcome.figures == {k: row[k] if row[k] == row[k] else None
                               for k in outcome.figures}
    assert outcome.checks == {k: row[f"check:{k}"] for k in outcome.checks}
    assert design.values["gains.switching"] == row["gains.switching"] == "sat"
    assert [r.mass for r in robots] == pytest.approx(
        [4.0 * (1 + row[f"plant.mass[{j}]"]) for j in range(4)])


def test_run_inputs_from_the_folder_match_the_table(reference):
    inputs = run_inputs(make_design(), reference.directory, 17)
    row = {k: v[17] for k, v in reference.table.to_pydict().items()}
    assert {k: row[k] for k in inputs.columns()} == inputs.columns()


def test_replay_refuses_other_runs_and_designs(reference):
    with pytest.raises(DesignError, match=r"sweep run 100: .* has runs 0..99"):
        replay_design(reference.directory, 100, make_design())
    with pytest.raises(DesignError, match=r"sweep run True"):
        run_inputs(make_design(), reference.directory, True)
    other = make_design(source_extra={"gains": {"delta": 3.0}})
    with pytest.raises(DesignError, match=r"holds a different sweep \(design.gains.delta"):
        replay_design(reference.directory, 3, other)
    with pytest.raises(DesignError, match="not a sweep folder"):
        replay_design(reference.directory / "plots", 3, make_design())

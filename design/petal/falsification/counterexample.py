"""A counterexample as a design file: the design with the run's keys set, its exact initial
state in ``[simulation.initial]`` and its plant errors in ``[simulation.plant]``, so that
``petal verify FILE`` replays the run bit for bit (docs/verdicts.md)."""

from __future__ import annotations

import json
from pathlib import Path

from .._io import prepare_output_folder, publish_files
from .._version import __version__
from ..design import from_dict, section_table
from ..sweeps.sampling import RunInputs

KIND = "counterexample"
FILE = "counterexample.toml"


def counterexample_source(design, inputs: RunInputs) -> dict:
    """The design data of ``inputs``' run of ``design``: its overrides set, ``[sweep]`` left
    out (a replay is one run), one start, explicit p(0), θ(0), v(0) = θ̇(0) = 0, and the plant
    errors per robot."""
    source = json.loads(json.dumps(design.source))
    source.pop("sweep", None)
    for key, value in inputs.overrides(design).items():
        section, _, last = key.rpartition(".")
        section_table(source, section, key)[last] = value
    n = design.n_robots
    simulation = section_table(source, "simulation", "simulation")
    simulation["initial"] = {"positions": [[float(x), float(y)] for x, y in inputs.positions],
                             "headings": [float(h) for h in inputs.headings],
                             "speeds": [0.0] * n, "turn_rates": [0.0] * n}
    if inputs.plant_errors:
        simulation["plant"] = {key.removeprefix("plant."): [float(e) for e in per_robot]
                               for key, per_robot in inputs.plant_errors}
    section_table(source, "verify", "verify")["initial_states"] = 1
    return source


def write_counterexample(design, inputs: RunInputs, folder: str | Path, report: dict,
                         force: bool = False) -> Path:
    """Write ``counterexample.toml`` (checked by loading it back) and ``falsify.json`` into
    ``folder`` (a new or empty folder, or a previous counterexample output: Petal writes
    over nothing it did not write)."""
    from .._io import dumps_json

    source = counterexample_source(design, inputs)
    text = from_dict(source).to_toml()
    out = prepare_output_folder(folder, KIND, force=force, label=f"--out {folder}")
    publish_files(out, KIND, {FILE: text, "falsify.json": dumps_json(report)}, __version__)
    return out / FILE

"""Designs: what a control engineer writes down (team, formation, trajectory, gains, robots).

- :mod:`.spec` — :class:`Design` and the frozen specs of its sections
- :mod:`.loader` — :func:`load` (a TOML file or a preset), :func:`from_dict`, :func:`new_design`
- :mod:`.values` — scalar values checked against the schema (:mod:`petal.schema`)
- :mod:`.sections` — each section's spec built from checked values
- :mod:`.presets` — the built-in presets
- :mod:`.toml_writer`, :mod:`.html` — a design written back as TOML, shown as HTML
"""

from .loader import from_dict, load, new_design
from .presets import is_preset_argument, preset_names
from .spec import (
    Design,
    Gains,
    InitialState,
    LevelGains,
    SensingSpec,
    SimulationSpec,
    TargetSpec,
    VerifySpec,
    period_steps,
    random_initial,
    replace,
    section_table,
    start_centroid,
)
from .summary import check_warnings
from .toml_writer import to_toml

__all__ = ["Design", "Gains", "InitialState", "LevelGains", "SensingSpec", "SimulationSpec",
           "TargetSpec", "VerifySpec", "check_warnings", "from_dict", "is_preset_argument", "load",
           "new_design",
           "period_steps", "preset_names", "random_initial", "replace", "section_table",
           "start_centroid", "to_toml"]

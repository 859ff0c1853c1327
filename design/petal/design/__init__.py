"""Designs: what a control engineer writes down (team, formation, trajectory, gains, robots),
read from a design file and checked key by key.

- :mod:`.schema` — every key of a design file: type, range, default, unit (it drives the
  loader and docs/design-file.md)
- :mod:`.spec` — :class:`Design` and the frozen specs of its sections
- :mod:`.loader` — :func:`load` (a TOML file or a preset), :func:`from_dict`, :func:`new_design`
- :mod:`.values` — scalar values checked against the schema
- :mod:`.sections` — each section's spec built from checked values; the sections of the
  features: :mod:`.safety` (``[safety]``), :mod:`.sweep` (``[sweep]``), :mod:`.certificate`
  (``[certificate]``), :mod:`.sensing` (``[simulation.sensing]``), :mod:`.network`
  (``[network]``), :mod:`.fixed_time` (the fixed-time law's keys); ``[requirements]`` is
  :mod:`petal.requirements`
- :mod:`.presets` — the built-in presets
- :mod:`.toml_writer`, :mod:`.html`, :mod:`.summary` — a design written back as TOML, shown as
  HTML and as text
"""

from .loader import from_dict, load, new_design
from .presets import is_preset_argument, preset_names
from .sensing import SensingSpec
from .spec import (
    Design,
    Gains,
    InitialState,
    LevelGains,
    SimulationSpec,
    TargetSpec,
    VerifySpec,
    period_steps,
    random_initial,
    replace,
    section_table,
)
from .summary import check_warnings
from .toml_writer import to_toml

__all__ = ["Design", "Gains", "InitialState", "LevelGains", "SensingSpec", "SimulationSpec",
           "TargetSpec", "VerifySpec", "check_warnings", "from_dict", "is_preset_argument", "load",
           "new_design",
           "period_steps", "preset_names", "random_initial", "replace", "section_table", "to_toml"]

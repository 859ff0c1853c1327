"""User requirements in signal temporal logic (``[requirements]`` of a design file;
docs/verdicts.md): the formula language (:mod:`.formula`), the signals a formula may name
(:mod:`.signals`), and the quantitative monitor (:mod:`.monitor`) that gives each
requirement's robustness on a run, recorded or measured while it integrates."""

from .formula import Formula, parse
from .monitor import robustness

__all__ = ["Formula", "parse", "robustness"]

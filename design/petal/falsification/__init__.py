"""Falsification (docs/verdicts.md): search a design's declared uncertainty — the initial
state box, the ``[sweep]`` ranges, the sensing noise — for a run that violates a requirement,
on the compiled measuring loop the sweeps use (:mod:`.space`, :mod:`.evaluate`,
:mod:`.search`), and save a counterexample that ``petal verify FILE`` replays bit for bit
(:mod:`.counterexample`)."""

from .search import FalsifyResult, falsify

__all__ = ["FalsifyResult", "falsify"]

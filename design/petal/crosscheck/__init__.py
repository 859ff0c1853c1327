"""``petal crosscheck``: the design's loop on the physics engine (:mod:`petal.engine`) beside
the same loop on Petal's plant, and how far they agree (docs/crosscheck.md).

- :mod:`.agreement` — both runs, both reports, the figures compared
- :mod:`.figures` — the comparison as plots
- :mod:`.command` — the sub-command and ``petal envelope --friction``'s options
"""

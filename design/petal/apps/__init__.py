"""What a user runs: the command line and the plots.

- :mod:`.cli` — ``petal`` (argparse and the handlers; each feature's sub-command lives with
  the feature: :mod:`petal.target.command`, :mod:`petal.sweeps.command`,
  :mod:`petal.falsification.command`, :mod:`petal.crosscheck.command`)
- :mod:`.plots` — matplotlib figures of a recorded run
"""

"""Small real designs for the sweep tests (4 robots, 3 s), verified on the compiled backend."""

from __future__ import annotations

import dataclasses

import numpy as np

from petal.design import InitialState

from ..conftest import make_design

FAST = {"gains": {"epsilon": [0.3, 0.3], "lambda": 2.0, "delta": [2.0, 1.0, 1.0]},
        "simulation": {"t_final": 3.0, "dt": 2e-3, "initial": {"seed": 1, "box": [12.0, 12.0]}}}


def small_design(simulation=None, **sections):
    """A 2 × 2 team that reaches every level within 3 s; ``simulation`` keys are merged."""
    data = {**FAST, **sections}
    data["simulation"] = {**FAST["simulation"], **(simulation or {})}
    return make_design([2, 2], seed=2, **data)


def perturbed(design, mass=0.13, inertia=-0.07, offset=0.05):
    """The design's robots with relative errors (alternating in sign from robot to robot)."""
    return tuple(dataclasses.replace(r, mass=r.mass * (1 + (-1) ** i * mass),
                                     inertia=r.inertia * (1 + inertia),
                                     offset=r.offset * (1 + (-1) ** i * offset))
                 for i, r in enumerate(design.robots))


def random_start(design, seed=5) -> InitialState:
    rng = np.random.default_rng(seed)
    n = design.n_robots
    return InitialState(rng.uniform(-8, 8, (n, 2)), rng.uniform(-3, 3, n), np.zeros(n),
                        np.zeros(n))


def rows_equal(row: dict, outcome, rtol=1e-9, atol=1e-12) -> list[str]:
    """What differs between a table row and a run's outcome (figures to rounding, checks and
    verdict exactly); checks a run did not report are null in its row."""
    bad = []
    for name, value in outcome.figures.items():
        got = row[name]
        null = got is None or got != got      # None, or NaN in the table
        if value is None or null:
            if not (value is None and null):
                bad.append(f"{name}: {got} for {value}")
        elif not np.isclose(got, value, rtol=rtol, atol=atol):
            bad.append(f"{name}: {got} != {value}")
    checks = {k.removeprefix("check:"): v for k, v in row.items()
              if k.startswith("check:") and v is not None}
    if checks != outcome.checks:
        bad.append(f"checks {checks} != {outcome.checks}")
    if row["passed"] != outcome.passed:
        bad.append("passed")
    return bad

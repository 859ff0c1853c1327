"""A stand-in design, override function and run function for the sweep tests: deterministic in
their inputs, no simulator. Module-level so that worker processes can unpickle them."""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from petal.design.safety import NO_SAFETY, SafetySettings
from petal.errors import DesignError
from petal.model.robot import RobotParams


@dataclass(frozen=True)
class Expr:
    value: float

    def evaluate(self, t: float, backend: str) -> float:
        assert backend == "numpy"
        return self.value + 0.0 * t


@dataclass(frozen=True)
class Box:
    box: tuple


@dataclass(frozen=True)
class Simulation:
    initial: Any = None


@dataclass(frozen=True, eq=False)
class FakeDesign:
    name: str
    robots: tuple
    trajectory: tuple
    simulation: Simulation
    source: dict
    sweep: Any = None
    values: dict = field(default_factory=dict)
    safety: SafetySettings = NO_SAFETY       # no [safety]: starts drawn in the box alone

    @property
    def n_robots(self) -> int:
        return len(self.robots)


def make_design(n: int = 4, *, centre=(5.0, -3.0), box=None, sweep=None, source_extra=None,
                name: str = "fake-team") -> FakeDesign:
    source = {"name": name, "gains": {"delta": 1.0, "switching": "sign"},
              "simulation": {"control_period": 0.001}}
    if box is not None:
        source["simulation"]["initial"] = {"box": list(box)}
    for section, table in (source_extra or {}).items():
        source.setdefault(section, {}).update(table)
    return FakeDesign(name, tuple(RobotParams() for _ in range(n)),
                      (Expr(centre[0]), Expr(centre[1])), Simulation(), source, sweep)


DESIGN_KEYS = {"gains.delta", "gains.lambda", "gains.switching", "simulation.control_period",
               "simulation.dt", "simulation.sensing.position_noise", "simulation.sensing.seed",
               "simulation.initial.box", "simulation.initial.seed", "name"}


def is_design_key(key: str) -> bool:
    return key in DESIGN_KEYS


def apply_overrides(design: FakeDesign, overrides: dict) -> FakeDesign:
    source = json.loads(json.dumps(design.source))
    for key, value in overrides.items():
        if key not in DESIGN_KEYS:
            raise DesignError(f"{key}: unknown design key")
        if key == "gains.delta" and not value > 0:
            raise DesignError(f"gains.delta: must be > 0, got {value!r}")
        section, _, last = key.rpartition(".")
        table = source
        for part in section.split("."):
            table = table.setdefault(part, {})
        table[last] = value
    return dataclasses.replace(design, source=source, values={**design.values, **overrides})


@dataclass(frozen=True)
class Outcome:
    passed: bool
    figures: dict
    checks: dict


HEADING_LIMIT = -0.8 * math.pi     # check "heading" fails with probability exactly 0.1


def fake_run(design: FakeDesign, plant_robots: tuple, initial) -> Outcome:
    p = np.asarray(initial.positions)
    d = np.linalg.norm(p[:, None] - p[None, :], axis=-1)[np.triu_indices(len(p), 1)]
    min_distance = float(d.min())
    delta = float(getattr(design, "values", {}).get("gains.delta", 1.0))
    peak_torque = 10.0 * max(r.mass for r in plant_robots) * delta
    heading = float(initial.headings[0])
    checks = {"heading": heading > HEADING_LIMIT, "torque": peak_torque < 1e6,
              "min_distance": min_distance > 0.5}
    figures = {"min_distance": min_distance, "peak_torque": peak_torque,
               "settling_time": None if heading > 0 else abs(heading),
               "levels.intra.reaching_time": float(p[0, 0])}
    return Outcome(all(checks.values()), figures, checks)


def trivial_run(design, plant_robots, initial) -> Outcome:
    return Outcome(True, {"min_distance": 1.0, "peak_torque": 2.0}, {"ok": True})


class InterruptAt:
    """A run function that raises KeyboardInterrupt on its (stop + 1)-th call (run ``stop``
    when runs go in order in this process)."""

    def __init__(self, stop: int):
        self.stop, self.calls = stop, 0

    def __call__(self, design, plant_robots, initial) -> Outcome:
        if self.calls == self.stop:
            raise KeyboardInterrupt
        self.calls += 1
        return fake_run(design, plant_robots, initial)


REFERENCE_VARY = {"gains.delta": {"uniform": [0.5, 1.5]}, "plant.mass": {"normal": [0.0, 0.05]},
                  "gains.switching": ["sign", "sat", "tanh"]}


def reference_spec(runs=100, require=None, vary=None, batch=25):
    """The sweep most tests run: 100 runs, seed 9, a uniform, a normal plant error, a grid."""
    from petal.design.sweep import parse_sweep

    return parse_sweep({"runs": runs, "seed": 9, "batch": batch,
                        "vary": REFERENCE_VARY if vary is None else vary,
                        "require": require or {}}, make_design().source, is_design_key)


def sweep_with_fakes(out, *, workers=1, run_function=fake_run, **kw):
    """run_sweep of the fake design with the fake run and override functions, quiet."""
    from petal.sweeps import run_sweep

    kw.setdefault("spec", reference_spec())
    return run_sweep(make_design(), out=out, workers=workers, quiet=True,
                     run_function=run_function, override_function=apply_overrides, **kw)


def tables_equal(a, b) -> bool:
    """Row-for-row equality of two pyarrow tables (NaN equal to NaN)."""
    if a.schema != b.schema or a.num_rows != b.num_rows:
        return False
    for name in a.column_names:
        x, y = a[name], b[name]
        if x.type.equals(b[name].type) and str(x.type) == "double":
            if not np.array_equal(x.to_numpy(), y.to_numpy(), equal_nan=True):
                return False
        elif x.to_pylist() != y.to_pylist():
            return False
    return True


def slow_run(design, plant_robots, initial) -> Outcome:
    """fake_run, 20 ms a run (for killing a sweep part-way)."""
    import time

    time.sleep(0.02)
    return fake_run(design, plant_robots, initial)


KILL_FLAG = "PETAL_TEST_KILL"


def killing_run(design, plant_robots, initial) -> Outcome:
    """fake_run, except that the worker process is killed (SIGKILL, as the out-of-memory killer
    does) while the file named by $PETAL_TEST_KILL exists: once if it holds "once" (the
    first worker to get there removes it), every time if it holds "always"."""
    import os
    import signal

    flag = os.environ.get(KILL_FLAG)
    if flag:
        try:
            with open(flag) as f:
                how = f.read()
            if how == "once":
                os.unlink(flag)
            os.kill(os.getpid(), signal.SIGKILL)
        except FileNotFoundError:
            pass
    return fake_run(design, plant_robots, initial)

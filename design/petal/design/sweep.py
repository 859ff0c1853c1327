"""The ``[sweep]`` section of a design file: what varies from run to run, and how often a check
may fail.

.. code-block:: toml

    [sweep]
    runs = 1000
    seed = 7
    vary."gains.delta" = { uniform = [0.8, 1.2] }
    vary."simulation.control_period" = [0.001, 0.002, 0.005]     # a grid: run i takes i mod 3
    vary."plant.mass" = { normal = [0.0, 0.05] }                  # relative error, per robot
    require.min_distance = 0.01                                  # largest allowed failure rate

A key of ``vary`` is a scalar design key (dotted, as in ``--set``) or ``plant.<parameter>``: a
relative error of the simulated plant's robot parameter, drawn independently per robot while the
controller keeps the nominal value (model mismatch). The initial state is always drawn per run,
uniform in ``simulation.initial.box`` (see :mod:`petal.sweeps.sampling`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from .._escape import one_line
from ..errors import DesignError
from .schema import FREE_TABLES, SCHEMA

MAX_RUNS = 1_000_000
MAX_BATCH = 10_000
DEFAULT_RUNS = SCHEMA["sweep"]["runs"].default
DEFAULT_BATCH = SCHEMA["sweep"]["batch"].default
PLANT_PARAMETERS = ("mass", "inertia", "offset", "axle", "wheel_radius")
DISTRIBUTIONS = ("uniform", "normal", "choice")
_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*(\.[A-Za-z0-9_\-]+)*$")
_CHECK = re.compile(r"^[A-Za-z_][A-Za-z0-9_.:\-]*$")

#: The keys of the ``[sweep]`` section: key -> (type, default, unit, doc), from
#: :data:`petal.design.schema.SCHEMA` (``vary`` and ``require`` are its free tables).
SWEEP_SCHEMA: dict[str, tuple[str, Any, str, str]] = {
    **{k: (key.kind, key.default, key.unit, key.doc) for k, key in SCHEMA["sweep"].items()},
    "vary": ("table: dotted design key -> distribution", None, "", FREE_TABLES["sweep.vary"]),
    "require": ("table: check name -> number in [0, 1]", None, "",
                FREE_TABLES["sweep.require"]),
}


@dataclass(frozen=True)
class Uniform:
    """Uniform on [lo, hi]."""

    lo: float
    hi: float

    def draw(self, rng, size=None):
        return rng.uniform(self.lo, self.hi, size)

    def to_source(self) -> dict:
        return {"uniform": [self.lo, self.hi]}


@dataclass(frozen=True)
class Normal:
    """Normal with the given mean and standard deviation."""

    mean: float
    std: float

    def draw(self, rng, size=None):
        return rng.normal(self.mean, self.std, size)

    def to_source(self) -> dict:
        return {"normal": [self.mean, self.std]}


@dataclass(frozen=True)
class Choice:
    """One of ``values``, each equally likely."""

    values: tuple

    def draw(self, rng, size=None):
        picks = rng.integers(0, len(self.values), size)
        if size is None:
            return self.values[int(picks)]
        return [self.values[int(k)] for k in picks]

    def to_source(self) -> dict:
        return {"choice": list(self.values)}


@dataclass(frozen=True)
class Grid:
    """A fixed list: run i takes ``values[i mod len(values)]`` (no random draw)."""

    values: tuple

    def at(self, run: int):
        return self.values[run % len(self.values)]

    def to_source(self) -> list:
        return list(self.values)


Distribution = Uniform | Normal | Choice | Grid


@dataclass(frozen=True)
class SweepSpec:
    """A parsed ``[sweep]`` section (or the defaults when a design has none).

    ``vary`` is sorted by key: the order keys are written in does not change the draws.
    ``require`` maps a check name to the largest allowed failure rate.
    """

    runs: int = DEFAULT_RUNS
    seed: int = 0
    batch: int = DEFAULT_BATCH
    vary: tuple[tuple[str, Distribution], ...] = ()
    require: tuple[tuple[str, float], ...] = ()
    start: str = "random"   # "design": every run from the design's own initial state

    @property
    def design_keys(self) -> tuple[str, ...]:
        """Varied design keys (everything but ``plant.*``), in draw order."""
        return tuple(k for k, _ in self.vary if not is_plant_key(k))

    @property
    def plant_keys(self) -> tuple[str, ...]:
        """Varied plant parameters (``plant.mass``, …), in draw order."""
        return tuple(k for k, _ in self.vary if is_plant_key(k))

    def distribution(self, key: str) -> Distribution:
        return dict(self.vary)[key]

    def to_source(self) -> dict:
        """The section as design-file data (what :func:`parse_sweep` reads back)."""
        return {"runs": self.runs, "seed": self.seed, "batch": self.batch,
                "vary": {k: d.to_source() for k, d in self.vary},
                "require": dict(self.require), "start": self.start}


def is_plant_key(key: str) -> bool:
    return key.startswith("plant.")


def parse_sweep(table: dict, design_source: dict,
                is_design_key: Callable[[str], bool]) -> SweepSpec:
    """Validate a design file's ``[sweep]`` table into a :class:`SweepSpec`.

    Parameters
    ----------
    table : dict
        The ``[sweep]`` section as read from TOML.
    design_source : dict
        The whole design file's data (to tell scalar keys from lists and sections).
    is_design_key : callable
        ``is_design_key("gains.delta") -> bool``: whether the design schema knows the key.

    Raises
    ------
    DesignError
        One line naming the key, e.g. ``sweep.vary.gains.delat: unknown design key``.
    """
    if not isinstance(table, dict):
        raise DesignError(f"sweep: expected a table, got {table!r}")
    unknown = sorted(set(table) - set(SWEEP_SCHEMA))
    if unknown:
        raise DesignError(f"sweep.{unknown[0]}: unknown key (known: {', '.join(SWEEP_SCHEMA)})")
    runs = check_count(table.get("runs", DEFAULT_RUNS), "sweep.runs", MAX_RUNS)
    batch = check_count(table.get("batch", DEFAULT_BATCH), "sweep.batch", MAX_BATCH)
    seed = table.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise DesignError(f"sweep.seed: expected a non-negative integer, got {seed!r}")
    start = table.get("start", "random")
    if start not in SCHEMA["sweep"]["start"].choices:
        raise DesignError(f"sweep.start: expected \"random\" or \"design\", got {start!r}")
    vary = _flatten(table.get("vary", {}), "sweep.vary", _is_distribution)
    require = _flatten(table.get("require", {}), "sweep.require",
                       lambda v: not isinstance(v, dict))
    return SweepSpec(
        runs=runs, seed=seed, batch=batch,
        vary=tuple(sorted((k, _distribution(k, v, design_source, is_design_key))
                          for k, v in vary.items())),
        require=tuple(sorted((k, _limit(k, v)) for k, v in require.items())), start=start)


def check_count(value: Any, where: str, largest: int) -> int:
    """``value`` as an integer in 1..largest, else a DesignError naming ``where``."""
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= largest:
        raise DesignError(f"{where}: expected an integer in 1..{largest:_}, got {value!r}")
    return value


def _is_distribution(value: Any) -> bool:
    return not isinstance(value, dict) or any(name in value for name in DISTRIBUTIONS)


def _flatten(table: Any, where: str, is_leaf: Callable[[Any], bool]) -> dict:
    """Dotted keys written bare (``vary.gains.delta = …``) and quoted (``"gains.delta" = …``)
    alike, as one flat ``{dotted key: value}``."""
    if not isinstance(table, dict):
        raise DesignError(f"{where}: expected a table, got {table!r}")
    out: dict = {}

    def walk(t: dict, prefix: str) -> None:
        for key, value in t.items():
            dotted = f"{prefix}.{key}" if prefix else str(key)
            if isinstance(value, dict) and not is_leaf(value):
                if not value:
                    raise DesignError(f"{where}.{one_line(dotted)[:100]}: empty table")
                walk(value, dotted)
            elif dotted in out:
                raise DesignError(f"{where}.{one_line(dotted)[:100]}: given twice")
            else:
                out[dotted] = value

    walk(table, "")
    return out


def _number(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise DesignError(f"{where}: expected a finite number, got {v!r}")
    return float(v)


def _scalars(values: Any, where: str, plant: bool) -> tuple:
    """A non-empty list of numbers (ints stay ints unless mixed with floats), strings or
    booleans, all of one kind."""
    what = "numbers" if plant else "numbers, strings or booleans of one kind"
    if not isinstance(values, list) or not values:
        raise DesignError(f"{where}: expected a non-empty list of {what}, got {values!r}")
    kinds = {"bool" if isinstance(v, bool) else "number" if isinstance(v, int | float)
             else "string" if isinstance(v, str) else "other" for v in values}
    if len(kinds) != 1 or "other" in kinds or (plant and kinds != {"number"}):
        raise DesignError(f"{where}: expected a non-empty list of {what}, got {values!r}")
    if kinds == {"number"}:
        for j, v in enumerate(values):
            _number(v, f"{where}[{j}]")
        if any(isinstance(v, float) for v in values):
            return tuple(float(v) for v in values)
    return tuple(values)


def _distribution(key: str, value: Any, source: dict,
                  is_design_key: Callable[[str], bool]) -> Distribution:
    where = f"sweep.vary.{one_line(key)[:100]}"
    plant = _check_key(key, where, source, is_design_key)
    if isinstance(value, list):
        dist: Distribution = Grid(_scalars(value, where, plant))
    elif isinstance(value, dict):
        names = [n for n in value if n in DISTRIBUTIONS]
        extra = sorted(set(value) - set(DISTRIBUTIONS))
        if extra:
            raise DesignError(f"{where}.{one_line(str(extra[0]))[:40]}: unknown distribution "
                              f"(known: {', '.join(DISTRIBUTIONS)})")
        if len(names) != 1:
            raise DesignError(f"{where}: give one of {', '.join(DISTRIBUTIONS)}, not "
                              f"{' and '.join(names)}")
        name = names[0]
        args, w = value[name], f"{where}.{name}"
        if name == "choice":
            dist = Choice(_scalars(args, w, plant))
        else:
            shape = "[lo, hi] with lo ≤ hi" if name == "uniform" else "[mean, std] with std ≥ 0"
            if not isinstance(args, list) or len(args) != 2:
                raise DesignError(f"{w}: expected {shape}, got {args!r}")
            a, b = (_number(x, w) for x in args)
            if (name == "uniform" and a > b) or (name == "normal" and b < 0):
                raise DesignError(f"{w}: expected {shape}, got {args!r}")
            dist = Uniform(a, b) if name == "uniform" else Normal(a, b)
    else:
        raise DesignError(f"{where}: expected {{uniform = [lo, hi]}}, {{normal = [mean, std]}}, "
                          f"{{choice = [a, b, …]}} or a list [a, b, …], got {value!r}")
    if plant:
        _check_relative(dist, where)
    return dist


def _check_key(key: str, where: str, source: dict,
               is_design_key: Callable[[str], bool]) -> bool:
    """Refuse keys that are not scalar design keys or plant parameters; True for plant keys."""
    if not _KEY.fullmatch(key):
        raise DesignError(f"{where}: not a dotted design key")
    if is_plant_key(key):
        parameter, _, rest = key.removeprefix("plant.").partition(".")
        if parameter in PLANT_PARAMETERS and rest:
            raise DesignError(f"{where}: unknown distribution "
                              f"(known: {', '.join(DISTRIBUTIONS)})")
        if parameter not in PLANT_PARAMETERS:
            raise DesignError(f"{where}: unknown plant parameter "
                              f"(known: {', '.join('plant.' + p for p in PLANT_PARAMETERS)})")
        return True
    if key == "sweep" or key.startswith("sweep."):
        raise DesignError(f"{where}: the sweep's own keys cannot be varied")
    if key.startswith("robot."):
        raise DesignError(f"{where}: the controller keeps its robot model; vary the simulated "
                          f"robot with plant.<parameter> (a relative error, e.g. plant.mass)")
    if key.startswith("simulation.initial."):
        raise DesignError(f"{where}: the initial state is drawn per run (uniform in "
                          "simulation.initial.box); it cannot be varied")
    if not is_design_key(key):
        parent = key.rpartition(".")[0]
        if parent and (is_design_key(parent) or is_plant_key(parent)):
            raise DesignError(f"{where}: unknown distribution "
                              f"(known: {', '.join(DISTRIBUTIONS)})")
        raise DesignError(f"{where}: unknown design key")
    current: Any = source
    for part in key.split("."):
        current = current.get(part) if isinstance(current, dict) else None
    if isinstance(current, dict | list):
        kind = "a table" if isinstance(current, dict) else "a list"
        raise DesignError(f"{where}: not a scalar key (its value in the design is {kind})")
    return False


def _check_relative(dist: Distribution, where: str) -> None:
    """A relative error e scales a parameter by 1 + e: refuse e ≤ −1 where it is certain."""
    if isinstance(dist, Uniform):
        values, w = (dist.lo, dist.hi), f"{where}.uniform"
    elif isinstance(dist, Normal):
        values, w = (dist.mean,), f"{where}.normal"
    else:
        values, w = dist.values, where + (".choice" if isinstance(dist, Choice) else "")
    if min(values) <= -1:
        raise DesignError(f"{w}: a relative error must be > -1 (the parameter is scaled by "
                          f"1 + error), got {min(values)!r}")


def _limit(name: str, value: Any) -> float:
    where = f"sweep.require.{one_line(name)[:100]}"
    if not _CHECK.fullmatch(name):
        raise DesignError(f"{where}: not a check name")
    rate = _number(value, where)
    if not 0 <= rate <= 1:
        raise DesignError(f"{where}: expected a failure rate in [0, 1], got {value!r}")
    return rate

"""Designs: what a control engineer writes down (team, formation, trajectory, gains, robots).

:func:`load` reads a TOML design file or a built-in preset into a frozen :class:`Design`. All
validation happens here, so every later stage can trust its input; errors are one-line
:class:`~petal.errors.DesignError` messages naming the key, the robot or the value.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from . import expr
from ._io import atomic_write_text, html_text, one_line, short_repr
from .cbt import CBT, build_cbt
from .errors import DesignError
from .limits import (
    MAX_DESCRIPTION_LENGTH,
    MAX_DESIGN_BYTES,
    MAX_NAME_LENGTH,
    MAX_STEPS,
)
from .potential import MODES, PotentialSpec
from .robot import RobotParams
from .safety.spec import NO_SAFETY, SafetySettings, parse_safety
from .schema import FREE_TABLES, OPTIONAL_SECTIONS, REQUIRED, SCHEMA
from .topology import Topology, build_topology

SWITCHING = ("sign", "sat", "tanh", "implicit")
ACTUATOR_KEYS = ("max_torque",)   # [robot] keys that are not RobotParams (the plant's motors)
STATES = ("constraint-exact", "wheel-axis", "six-state")

# Ranges outside which a value is not a design but a mistake (or an attempt to make the
# verification vacuous); each is stated in the schema's reference.
MAX_GAIN = 1e6
MIN_EPSILON = 1e-6
MAX_ROBOT_PARAMETER = 1e6
MAX_SETTLE_TOL = 0.2
MAX_REACHING_BAND = 100.0
MAX_REACHING_SLACK = 1000.0
MAX_REACHING_DRIFT = 1.0
MAX_DELAY_PERIODS = 10_000
MAX_UNCERTAINTY = 0.9
MAX_COORDINATE = 1e6   # m: positions and formation points


@dataclass(frozen=True)
class LevelGains:
    """Resolved gains of one level k: λ_k, δ_k and its time-scale factor ε_k (ε_c = 1)."""

    name: str
    lam: float
    delta: float
    epsilon: float

    @property
    def reaching_rate(self) -> float:
        """K_k = δ_k / ε_k, the |ṡ| of the reaching phase."""
        return self.delta / self.epsilon


@dataclass(frozen=True)
class Gains:
    """Gains as written: λ and δ per level (leaves up, centroid last), ε from the root down."""

    lam: tuple[float, ...]
    delta: tuple[float, ...]
    epsilon: tuple[float, ...]
    switching: str = "sign"
    boundary_layer: float = 0.05
    time_scaled: bool = False


@dataclass(frozen=True)
class InitialState:
    """p(0), θ(0), v(0), θ̇(0) per robot (arrays of shape (n, 2), (n,), (n,), (n,))."""

    positions: np.ndarray
    headings: np.ndarray
    speeds: np.ndarray
    turn_rates: np.ndarray


@dataclass(frozen=True)
class SensingSpec:
    """What the sampled controller sees (``[simulation.sensing]``): Gaussian errors (std) on
    positions [m], headings [rad], velocities and turn rates [m/s, rad/s], a delay in whole
    control periods, an optional position quantum [m] and the noise seed."""

    position_noise: float = 0.0
    heading_noise: float = 0.0
    rate_noise: float = 0.0
    delay: int = 0
    position_quantum: float | None = None
    seed: int = 0

    @property
    def active(self) -> bool:
        """True when the measurement differs from the true state in any way."""
        return bool(self.position_noise or self.heading_noise or self.rate_noise or self.delay
                    or self.position_quantum)


@dataclass(frozen=True)
class SimulationSpec:
    t_final: float = 20.0
    dt: float = 1e-4
    record_every: int = 1
    state: str = "constraint-exact"
    initial: InitialState | None = None
    control_period: float = 0.0
    sensing: SensingSpec = SensingSpec()

    @property
    def steps_per_period(self) -> int:
        """m = T/dt, RK4 steps per control period (0 when continuous)."""
        return period_steps(self.control_period, self.dt) if self.control_period > 0 else 0


@dataclass(frozen=True)
class VerifySpec:
    settle_tol: float = 0.01
    reaching_band: float = 2.0
    reaching_slack: float = 3.0
    reaching_drift: float = 0.05
    min_distance: float = 0.0
    max_torque: float | None = None
    checks: tuple[str, ...] | None = None
    uncertainty: dict = field(default_factory=dict)
    uncertainty_seed: int = 0


@dataclass(frozen=True, eq=False)
class Design:
    """A complete formation-control design (frozen).

    ``basis`` is the paper's ξ, shape (n, 2); ``trajectory`` the two expressions of z_cd(t);
    ``robots`` one :class:`RobotParams` per robot, in robot order; ``potential`` the
    collision-avoidance term (:mod:`petal.potential`), None when off.
    """

    name: str
    topology: Topology
    cbt: CBT
    basis: np.ndarray
    trajectory: tuple[expr.Expression, expr.Expression]
    gains: Gains
    robots: tuple[RobotParams, ...]
    simulation: SimulationSpec
    verify: VerifySpec
    description: str = ""
    source: dict = field(default_factory=dict, repr=False)
    potential: PotentialSpec | None = None
    torque_limits: tuple[float | None, ...] = ()
    sweep: Any = None   # petal.sweeps.SweepSpec of the [sweep] section, None without one
    safety: SafetySettings = NO_SAFETY   # [safety] (petal.safety.spec); method "none" without

    @property
    def n_robots(self) -> int:
        return self.topology.n_robots

    def level_gains(self) -> tuple[LevelGains, ...]:
        """λ_k, δ_k, ε_k per level, deepest first, centroid last (docs/concepts.md)."""
        out = []
        for i, level in enumerate(self.topology.levels):
            eps = 1.0 if level.depth is None else math.prod(self.gains.epsilon[:level.depth + 1])
            lam, delta = self.gains.lam[i], self.gains.delta[i]
            if self.gains.time_scaled:
                lam, delta = lam / eps, delta / eps
            out.append(LevelGains(level.name, lam, delta, eps))
        return tuple(out)

    @cached_property
    def symbolic(self):
        """The CasADi derivation (:class:`petal.derive.Derivation`), built on first use."""
        from .derive import derive

        return derive(self)

    @property
    def controller(self):
        """``casadi.Function`` controller(t, X, Xdot, theta, thetadot) -> U (docs/concepts.md)."""
        return self.symbolic.controller

    def desired_shape(self) -> np.ndarray:
        """Z_d's shape part Φ_M ξ (all levels but the centroid), as a 2(n−1) vector."""
        return self.cbt.apply(self.basis.reshape(-1))[:-2]

    def fingerprint(self) -> str:
        """sha256 of the design's canonical content (not of the file's bytes)."""
        blob = json.dumps(self.source, sort_keys=True, separators=(",", ":"), default=str)
        return hashlib.sha256(blob.encode()).hexdigest()

    def with_gains(self, **changes: Any) -> Design:
        """A copy with gains changed, e.g. ``design.with_gains(epsilon=[0.05, 0.1])``."""
        source = json.loads(json.dumps(self.source))
        source.setdefault("gains", {}).update(changes)
        return from_dict(source)

    def replace_source(self, section: str, **changes: Any) -> Design:
        """A copy with keys of one design-file section changed (dotted section names)."""
        source = json.loads(json.dumps(self.source))
        section_table(source, section, section).update(changes)
        return from_dict(source)

    def to_toml(self) -> str:
        """The design as a TOML design file (what :func:`load` reads back)."""
        return to_toml(self.source)

    def save(self, path: str | Path) -> Path:
        """Write :meth:`to_toml` to ``path`` (whole, then renamed)."""
        return atomic_write_text(path, self.to_toml())

    def _repr_html_(self) -> str:
        topo = self.topology
        rows = "".join(
            f"<tr><td>{lv.name}</td><td>{2 * lv.size}</td><td>{g.lam:.4g}</td>"
            f"<td>{g.delta:.4g}</td><td>{g.epsilon:.4g}</td><td>{g.reaching_rate:.4g}</td>"
            f"<td>{'yes' if self.potential and lv.name in self.potential.levels else ''}</td>"
            "</tr>" for lv, g in zip(topo.levels, self.level_gains(), strict=True))
        pot = ("off" if self.potential is None else
               f"b = {self.potential.b:g}, c = {self.potential.c:g}, {self.potential.mode}"
               + (f", cut-off {self.potential.cutoff:g} m" if self.potential.cutoff else ""))
        traj = ", ".join(e.text for e in self.trajectory)
        return (f"<b>Design {html_text(self.name)}</b>: {self.n_robots} robots in "
                f"{len(topo.groups)} groups (sizes {[g.n_robots for g in topo.groups]}), "
                f"{len(topo.levels)} levels; switching {self.gains.switching}; "
                f"z<sub>cd</sub>(t) = ({html_text(traj)}); potential {pot}"
                + (f"<br><i>{html_text(self.description)}</i>" if self.description else "")
                + "<table><tr><th>level</th><th>size of Z<sub>k</sub></th><th>λ</th>"
                "<th>δ</th><th>ε</th><th>K = δ/ε</th><th>potential</th></tr>"
                f"{rows}</table>")

    def __repr__(self) -> str:
        sizes = "/".join(str(2 * lv.size) for lv in self.topology.levels)
        return (f"<Design {self.name!r}: {self.n_robots} robots, "
                f"{len(self.topology.groups)} groups, {len(self.topology.levels)} levels "
                f"(Z sizes {sizes})>")


# ---------------------------------------------------------------------------------------------
# Loading


def section_table(source: dict, section: str, where: str) -> dict:
    """The table of dotted ``section`` inside design data ``source`` ("" is the top level),
    created where missing; ``where`` names the caller's key in the error."""
    table = source
    for part in section.split(".") if section else []:
        table = table.setdefault(part, {})
        if not isinstance(table, dict):
            raise DesignError(f"{where}: {part!r} is not a section")
    return table


_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def _toml_key(key: str) -> str:
    return key if _BARE_KEY.fullmatch(key) else json.dumps(key)


def new_design(name: str, groups: list, basis, centroid=("0", "0"), *,
               description: str = "", transform: str = "jacobi", **sections: Any) -> Design:
    """Build a design in code, validated exactly as a design file.

    ``groups`` as ``topology.groups`` (e.g. ``[[3, 3], [4, 4]]`` for a three-level tree),
    ``basis`` the desired positions ξ (n × 2, any array-like), ``centroid`` the two trajectory
    expressions (strings or numbers); further sections by name, e.g.
    ``gains={"lambda": 1.0, "epsilon": [0.2, 0.2]}``, ``robot={"mass": 3.0}``,
    ``simulation={"t_final": 10.0, "initial": {"seed": 1, "box": [30, 30]}}``,
    ``potential={"b": 5.0, "c": 2.0}``.
    """
    data: dict[str, Any] = {"name": name, "description": description,
                            "topology": {"groups": groups, "transform": transform},
                            "formation": {"basis": np.asarray(basis, float).tolist()},
                            "trajectory": {"centroid": [str(c) if not isinstance(c, str) else c
                                                        for c in centroid]}}
    for section, table in sections.items():
        data[section] = table
    return from_dict(json.loads(json.dumps(data)))


def to_toml(data: dict) -> str:
    """A small TOML writer for design data (strings, numbers, booleans, lists, tables)."""
    def value(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, int | float):
            return repr(v) if isinstance(v, int) or math.isfinite(v) else "nan"
        if isinstance(v, str):
            return json.dumps(v, ensure_ascii=False)
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        raise DesignError(f"to_toml: cannot write {v!r}")

    lines: list[str] = []

    def table(t: dict, prefix: str) -> None:
        scalars = {k: v for k, v in t.items() if not isinstance(v, dict)}
        tables = {k: v for k, v in t.items() if isinstance(v, dict)}
        if prefix and (scalars or not tables):
            lines.append(f"\n[{prefix}]")
        for k, v in scalars.items():
            lines.append(f"{_toml_key(k)} = {value(v)}")
        for k, v in tables.items():
            table(v, f"{prefix}.{_toml_key(k)}" if prefix else _toml_key(k))

    table(data, "")
    return "\n".join(lines).lstrip("\n") + "\n"


def preset_names() -> list[str]:
    """Names of the built-in presets."""
    folder = resources.files("petal") / "presets"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def load(name_or_path: str | Path) -> Design:
    """Load a design: a built-in preset name (see :func:`preset_names`) or a TOML file path."""
    text, origin = _read(name_or_path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DesignError(f"{origin}: not valid TOML: {one_line(str(exc))}") from None
    except RecursionError:   # tomllib recurses on nested arrays and inline tables
        raise DesignError(f"{origin}: not valid TOML: nested too deeply") from None
    return from_dict(data)


def is_preset_argument(name: str) -> bool:
    """Whether a command-line argument names a preset: a preset's name, written without a
    folder or a ``.toml`` suffix. A file of that name is loaded only when written as a path
    (``./sarkar-kar-3x3``), so a file in the current folder never silently replaces a preset."""
    return name in preset_names()


def _read(name_or_path: str | Path) -> tuple[str, str]:
    name = str(name_or_path)
    if isinstance(name_or_path, str) and is_preset_argument(name):
        return (resources.files("petal") / "presets" / f"{name}.toml").read_text(), name
    shown = one_line(name)
    path = Path(name)
    try:
        if not path.exists():
            raise DesignError(f"{shown}: no such file, and not a preset "
                              f"(presets: {', '.join(preset_names())})")
        if path.is_dir():
            raise DesignError(f"{shown}: is a directory, expected a TOML design file")
        with open(path, "rb") as f:
            data = f.read(MAX_DESIGN_BYTES + 1)
    except (OSError, ValueError) as exc:
        raise DesignError(f"{shown}: cannot read: {one_line(str(exc))}") from None
    if len(data) > MAX_DESIGN_BYTES:
        raise DesignError(f"{shown}: larger than MAX_DESIGN_BYTES = {MAX_DESIGN_BYTES} bytes")
    try:
        return data.decode("utf-8"), shown
    except UnicodeDecodeError as exc:
        raise DesignError(f"{shown}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None


def from_dict(data: dict) -> Design:
    """Build a :class:`Design` from the parsed content of a design file."""
    if not isinstance(data, dict):
        raise DesignError("design: expected a table of sections")
    _check_keys(data)
    top = _section(data, "")
    name = _text(top["name"], "name", MAX_NAME_LENGTH, allow_newlines=False)
    if not name.strip():
        raise DesignError(f"name: expected a non-empty string, got {name!r}")
    description = _text(top["description"], "description", MAX_DESCRIPTION_LENGTH,
                        allow_newlines=True)
    topo = build_topology(_section(data, "topology")["groups"])
    n = topo.n_robots
    t = _section(data, "topology")
    cbt = build_cbt(topo, t["transform"], data.get("topology", {}).get("custom"))

    basis = _points(_section(data, "formation")["basis"], n, "formation.basis")
    traj_spec = _section(data, "trajectory")["centroid"]
    if not isinstance(traj_spec, list) or len(traj_spec) != 2:
        raise DesignError(f"trajectory.centroid: expected [x(t), y(t)], got {traj_spec!r}")
    trajectory = tuple(expr.parse(str(v) if isinstance(v, int | float) and not isinstance(
        v, bool) else v, f"trajectory.centroid[{i}]") for i, v in enumerate(traj_spec))

    gains = _gains(_section(data, "gains"), len(topo.levels))
    robots = _robots(data.get("robot", {}), topo)
    torque_limits = _torque_limits(data.get("robot", {}), topo)
    simulation = _simulation(data, n, trajectory)
    _check_trajectory(trajectory, simulation.t_final)
    if gains.switching == "implicit" and simulation.control_period <= 0:
        raise DesignError("gains.switching: \"implicit\" needs simulation.control_period > 0 "
                          "(its layer is K_k·T, one period's reach)")
    verify = _verify(data)
    potential = _potential(data, topo)
    return Design(name=name, topology=topo, cbt=cbt, basis=basis, trajectory=trajectory,
                  gains=gains, robots=robots, simulation=simulation, verify=verify,
                  description=description, source=json.loads(json.dumps(data)),
                  potential=potential, torque_limits=torque_limits, sweep=_sweep(data),
                  safety=parse_safety(data.get("safety"), robots, torque_limits))


def _text(value: Any, where: str, limit: int, *, allow_newlines: bool) -> str:
    """A design text field: a string of at most ``limit`` printable characters (tab and
    newline allowed where ``allow_newlines``), so that no sink ever meets a control character."""
    if not isinstance(value, str):
        raise DesignError(f"{where}: expected a string, got {type(value).__name__}")
    if len(value) > limit:
        raise DesignError(f"{where}: {len(value)} characters, more than {limit}")
    allowed = "\t\n" if allow_newlines else ""
    bad = next((c for c in value if not c.isprintable() and c not in allowed), None)
    if bad is not None:
        raise DesignError(f"{where}: contains the control character U+{ord(bad):04X}")
    return value


_TRAJECTORY_SAMPLES = 2001


def _check_trajectory(trajectory, t_final: float) -> None:
    """Refuse a centroid trajectory that is not finite, or whose first two derivatives (which
    the law uses, ż_cd and z̈_cd) are not, at any of 2001 times spanning [0, t_final]."""
    import casadi as ca

    times = np.linspace(0.0, t_final, _TRAJECTORY_SAMPLES)
    t = ca.SX.sym("t")
    for i, e in enumerate(trajectory):
        where = f"trajectory.centroid[{i}]"
        expr.check_finite(e, times, where)
        z = e.evaluate(t, "casadi")
        dz = ca.jacobian(z, t)
        f = ca.Function("z", [t], [dz, ca.jacobian(dz, t)])
        with np.errstate(all="ignore"):
            d1, d2 = (np.asarray(v).ravel() for v in f.map(len(times))(times[None, :]))
        for order, values in ((1, d1), (2, d2)):
            bad = ~np.isfinite(values)
            if bad.any():
                raise DesignError(f"{where}: derivative {order} of {e.text[:60]!r} is not "
                                  f"finite at t = {times[np.argmax(bad)]:.6g}")


def _check_keys(data: dict) -> None:
    def walk(table: dict, prefix: str) -> None:
        for key, value in table.items():
            dotted = f"{prefix}.{key}" if prefix else key
            if dotted in FREE_TABLES:
                if not isinstance(value, dict):
                    raise DesignError(f"{dotted}: expected a table")
                continue
            if dotted in SCHEMA:
                if not isinstance(value, dict):
                    raise DesignError(f"{dotted}: expected a table [{dotted}], got {value!r}")
                walk(value, dotted)
                continue
            if key not in SCHEMA.get(prefix, {}):
                raise DesignError(_unknown_key(dotted, prefix, isinstance(value, dict)))
        switched_off = table.get("enabled") is False   # e.g. --set potential.enabled=false
        for key, spec in SCHEMA.get(prefix, {}).items():
            if spec.default is REQUIRED and key not in table and not switched_off:
                raise DesignError(f"{prefix + '.' if prefix else ''}{key}: missing required key")

    walk(data, "")
    for section, keys in SCHEMA.items():
        if section and section not in data and "." not in section and (
                section not in OPTIONAL_SECTIONS) and any(
                k.default is REQUIRED for k in keys.values()):
            raise DesignError(f"[{section}]: missing required section")


def _unknown_key(dotted: str, prefix: str, is_table: bool) -> str:
    """The one-line error for an unknown key or section: the known keys and sections of
    ``prefix``, and the closest known name when there is one."""
    where = f"[{prefix}]" if prefix else "the top level"
    keys = sorted(SCHEMA.get(prefix, {}))
    sections = sorted(name.rpartition(".")[2] for name in [*SCHEMA, *FREE_TABLES]
                      if name and name.rpartition(".")[0] == prefix)
    last = dotted.rpartition(".")[2][:100]   # a hostile key may be megabytes long
    close = difflib.get_close_matches(last, sections if is_table else keys + sections, n=1)
    hint = f"did you mean {close[0]!r}? " if close else ""
    what = "section" if is_table else "key"
    return (f"{one_line(dotted)[:80]}: unknown {what} in {where} ({hint}known sections: "
            f"{', '.join(sections) or 'none'}; known keys: {', '.join(keys) or 'none'})")


def _section(data: dict, name: str) -> dict:
    table = data
    for part in name.split(".") if name else []:
        table = table.get(part, {})
    return {k: table.get(k, spec.default) for k, spec in SCHEMA[name].items()}


def _number(v: Any, where: str, *, positive: bool = False, nonneg: bool = False,
            below_one: bool = False, maximum: float | None = None,
            minimum: float | None = None) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not _finite(v):
        raise DesignError(f"{where}: expected a finite number, got {short_repr(v)}")
    if positive and v <= 0:
        raise DesignError(f"{where}: must be > 0, got {v}")
    if nonneg and v < 0:
        raise DesignError(f"{where}: must be ≥ 0, got {v}")
    if below_one and v >= 1:
        raise DesignError(f"{where}: must be < 1 (ε < 1 makes the level faster), got {v}")
    if maximum is not None and v > maximum:
        raise DesignError(f"{where}: must be ≤ {maximum:g}, got {v:g}")
    if minimum is not None and v < minimum:
        raise DesignError(f"{where}: must be ≥ {minimum:g}, got {v:g}")
    return float(v)


def _finite(v: int | float) -> bool:
    try:
        return math.isfinite(v)
    except OverflowError:   # an integer beyond the double range
        return False


def _points(v: Any, n: int, where: str) -> np.ndarray:
    if not isinstance(v, list) or len(v) != n:
        got = len(v) if isinstance(v, list) else repr(v)
        raise DesignError(f"{where}: expected {n} points [x, y] (one per robot), got {got}")
    out = np.zeros((n, 2))
    for i, p in enumerate(v):
        if not isinstance(p, list) or len(p) != 2:
            raise DesignError(f"{where}[{i}]: expected a point [x, y], got {p!r}")
        out[i] = [_number(x, f"{where}[{i}]", maximum=MAX_COORDINATE, minimum=-MAX_COORDINATE)
                  for x in p]
    return out


def _per_level(v: Any, count: int, where: str, **checks: bool) -> tuple[float, ...]:
    if isinstance(v, list):
        if len(v) != count:
            raise DesignError(f"{where}: expected {count} values, got {len(v)}")
        return tuple(_number(x, f"{where}[{i}]", **checks) for i, x in enumerate(v))
    return (_number(v, where, **checks),) * count


def _gains(g: dict, n_levels: int) -> Gains:
    switching = g["switching"]
    if switching not in SWITCHING:
        raise DesignError(f"gains.switching: {switching!r} is not one of {', '.join(SWITCHING)}")
    if not isinstance(g["time_scaled"], bool):
        raise DesignError(f"gains.time_scaled: expected true or false, got {g['time_scaled']!r}")
    return Gains(
        lam=_per_level(g["lambda"], n_levels, "gains.lambda", positive=True,
                       maximum=MAX_GAIN),
        delta=_per_level(g["delta"], n_levels, "gains.delta", positive=True,
                         maximum=MAX_GAIN),
        epsilon=_per_level(g["epsilon"], n_levels - 1, "gains.epsilon", positive=True,
                           below_one=True, minimum=MIN_EPSILON),
        switching=switching,
        boundary_layer=_number(g["boundary_layer"], "gains.boundary_layer", positive=True,
                               maximum=MAX_GAIN),
        time_scaled=g["time_scaled"])


def _robots(table: dict, topo: Topology) -> tuple[RobotParams, ...]:
    bounds = {"maximum": MAX_ROBOT_PARAMETER, "minimum": -MAX_ROBOT_PARAMETER}
    defaults = {k: _number(v, f"robot.{k}", **bounds)
                for k, v in _section({"robot": table}, "robot").items()
                if k not in ACTUATOR_KEYS}
    overrides = table.get("overrides", {})
    out = []
    for key, value in overrides.items():
        # robot numbers as written in the file: ASCII digits, no leading zero ("01", "١" are
        # refused rather than silently never applied)
        if not (re.fullmatch(r"[1-9][0-9]{0,5}", key) and int(key) <= topo.n_robots):
            raise DesignError(f"robot.overrides.{one_line(key)[:40]!s}: no such robot "
                              f"(1..{topo.n_robots}, written without leading zeros)")
        if not isinstance(value, dict):
            raise DesignError(f"robot.overrides.{key}: expected a table of [robot] keys")
    for i in range(topo.n_robots):
        params = dict(defaults)
        for k, v in overrides.get(str(i + 1), {}).items():
            if k not in SCHEMA["robot"]:
                raise DesignError(f"robot.overrides.{i + 1}.{k}: unknown key "
                                  f"(known: {', '.join(SCHEMA['robot'])})")
            if k not in ACTUATOR_KEYS:
                params[k] = _number(v, f"robot.overrides.{i + 1}.{k}", **bounds)
        who = topo.robot_name(i) if str(i + 1) in overrides else "robot"
        out.append(RobotParams(**params).validate(who))
    return tuple(out)


def _torque_limits(table: dict, topo: Topology) -> tuple[float | None, ...]:
    """``robot.max_torque`` per robot (the overrides win), None where unlimited; () when no
    robot has a limit (the plant is then exactly eq. (1))."""
    def limit(v: Any, where: str) -> float | None:
        return None if v is None else _number(v, where, positive=True)

    default = limit(table.get("max_torque"), "robot.max_torque")
    overrides = table.get("overrides", {})
    out = tuple(limit(overrides[str(i + 1)]["max_torque"],
                      f"robot.overrides.{i + 1}.max_torque")
                if "max_torque" in overrides.get(str(i + 1), {}) else default
                for i in range(topo.n_robots))
    return out if any(v is not None for v in out) else ()


def period_steps(period: float, dt: float) -> int:
    """m = T/dt, RK4 steps per control period; refused unless dt divides T to rounding,
    |T/dt − round(T/dt)| ≤ 1e-9·T/dt."""
    ratio = period / dt
    m = int(round(ratio))
    if m < 1 or abs(ratio - m) > 1e-9 * ratio:
        raise DesignError(f"simulation.control_period: {period:g} s is not a whole multiple of "
                          f"simulation.dt = {dt:g} s (T/dt = {ratio:.12g}); the torque is held "
                          "over whole RK4 steps")
    return m


def _sampling(s: dict, sensing: dict, dt: float, t_final: float) -> tuple[float, SensingSpec]:
    """``simulation.control_period`` (dt must divide it) and ``[simulation.sensing]``."""
    period = _number(s["control_period"], "simulation.control_period", nonneg=True)
    if period > 0:
        period_steps(period, dt)
        if period > t_final:
            raise DesignError(f"simulation.control_period: {period:g} s is longer than "
                              f"t_final {t_final:g} s")
    w = "simulation.sensing"
    for key in ("delay", "seed"):
        v = sensing[key]
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < 2**63:
            raise DesignError(f"{w}.{key}: expected an integer ≥ 0, got {short_repr(v)}")
    if sensing["delay"] > MAX_DELAY_PERIODS:
        raise DesignError(f"{w}.delay: {sensing['delay']} periods, more than "
                          f"{MAX_DELAY_PERIODS}")
    quantum = sensing["position_quantum"]
    spec = SensingSpec(
        position_noise=_number(sensing["position_noise"], f"{w}.position_noise", nonneg=True,
                               maximum=MAX_COORDINATE),
        heading_noise=_number(sensing["heading_noise"], f"{w}.heading_noise", nonneg=True,
                               maximum=MAX_COORDINATE),
        rate_noise=_number(sensing["rate_noise"], f"{w}.rate_noise", nonneg=True,
                               maximum=MAX_COORDINATE),
        delay=sensing["delay"],
        position_quantum=None if quantum is None else _number(
            quantum, f"{w}.position_quantum", positive=True, maximum=MAX_COORDINATE),
        seed=sensing["seed"])
    if spec.active and period == 0:
        raise DesignError(f"[{w}]: sensing errors need simulation.control_period > 0 (the "
                          "controller samples its measurements once per period)")
    return period, spec


def _simulation(data: dict, n: int, trajectory) -> SimulationSpec:
    s = _section(data, "simulation")
    if s["state"] not in STATES:
        raise DesignError(f"simulation.state: {s['state']!r} is not one of {', '.join(STATES)}")
    rec = s["record_every"]
    if isinstance(rec, bool) or not isinstance(rec, int) or rec < 1:
        raise DesignError(f"simulation.record_every: expected an integer ≥ 1, got {rec!r}")
    t_final = _number(s["t_final"], "simulation.t_final", positive=True)
    dt = _number(s["dt"], "simulation.dt", positive=True)
    if dt > t_final:
        raise DesignError(f"simulation.dt: {dt} is larger than t_final {t_final}")
    steps = t_final / dt
    if steps > MAX_STEPS:
        raise DesignError(f"simulation.dt: t_final / dt = {steps:.3g} steps, more than "
                          f"MAX_STEPS = {MAX_STEPS:.3g}")
    if rec > steps:
        raise DesignError(f"simulation.record_every: {rec} is more than the {steps:.0f} steps "
                          "of the run")
    period, sensing = _sampling(s, _section(data, "simulation.sensing"), dt, t_final)
    return SimulationSpec(t_final, dt, rec, s["state"],
                          _initial(data.get("simulation", {}).get("initial"), n, trajectory),
                          period, sensing)


def _initial(table: dict | None, n: int, trajectory) -> InitialState | None:
    if table is None:
        return None
    w = "simulation.initial"
    explicit = any(k in table for k in ("positions", "headings", "speeds", "turn_rates"))
    random = any(k in table for k in ("seed", "box"))
    if explicit and random:
        raise DesignError(f"{w}: give either positions/headings/… or seed/box, not both")
    if random:
        seed = table.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise DesignError(f"{w}.seed: expected a non-negative integer, got {seed!r}")
        box = table.get("box", [40.0, 40.0])
        if not isinstance(box, list) or len(box) != 2:
            raise DesignError(f"{w}.box: expected [width, height], got {box!r}")
        width, height = (_number(b, f"{w}.box", positive=True, maximum=MAX_COORDINATE)
                         for b in box)
        rng = np.random.default_rng(seed)
        centre = np.array([float(e.evaluate(0.0, "numpy")) for e in trajectory])
        pos = centre + (rng.random((n, 2)) - 0.5) * [width, height]
        return InitialState(pos, rng.uniform(-math.pi, math.pi, n), np.zeros(n), np.zeros(n))
    if "positions" not in table or "headings" not in table:
        raise DesignError(f"{w}: explicit initial state needs positions and headings "
                          "(or give seed and box)")
    pos = _points(table["positions"], n, f"{w}.positions")

    def vector(key: str) -> np.ndarray:
        v = table.get(key, [0.0] * n)
        if not isinstance(v, list) or len(v) != n:
            raise DesignError(f"{w}.{key}: expected {n} numbers (one per robot)")
        return np.array([_number(x, f"{w}.{key}[{i}]", maximum=MAX_COORDINATE,
                                 minimum=-MAX_COORDINATE) for i, x in enumerate(v)])

    return InitialState(pos, vector("headings"), vector("speeds"), vector("turn_rates"))


def _verify(data: dict) -> VerifySpec:
    v = _section(data, "verify")
    u = _section(data, "verify.uncertainty")
    checks = v["checks"]
    if checks is not None and (not isinstance(checks, list) or not all(
            isinstance(c, str) for c in checks)):
        raise DesignError(f"verify.checks: expected a list of check names, "
                          f"got {short_repr(checks)}")
    if checks is not None and not checks:
        raise DesignError("verify.checks: an empty list would switch every check off; leave "
                          "the key out to require every check that applies")
    seed = u.pop("seed")
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
        raise DesignError(f"verify.uncertainty.seed: expected a non-negative integer, "
                          f"got {short_repr(seed)}")
    # Tolerances are bounded so that a design cannot make its own verification vacuous.
    return VerifySpec(
        settle_tol=_number(v["settle_tol"], "verify.settle_tol", positive=True,
                           maximum=MAX_SETTLE_TOL),
        reaching_band=_number(v["reaching_band"], "verify.reaching_band", positive=True,
                              maximum=MAX_REACHING_BAND),
        reaching_slack=_number(v["reaching_slack"], "verify.reaching_slack", nonneg=True,
                               maximum=MAX_REACHING_SLACK),
        reaching_drift=_number(v["reaching_drift"], "verify.reaching_drift", positive=True,
                               maximum=MAX_REACHING_DRIFT),
        min_distance=_number(v["min_distance"], "verify.min_distance", nonneg=True,
                             maximum=1e6),
        max_torque=None if v["max_torque"] is None else _number(
            v["max_torque"], "verify.max_torque", positive=True),
        checks=None if checks is None else tuple(checks),
        uncertainty={k: _number(e, f"verify.uncertainty.{k}", nonneg=True,
                                maximum=MAX_UNCERTAINTY)
                     for k, e in u.items() if e},
        uncertainty_seed=seed)


def _potential(data: dict, topo: Topology) -> PotentialSpec | None:
    if "potential" not in data:
        return None
    p = _section(data, "potential")
    if not isinstance(p["enabled"], bool):
        raise DesignError(f"potential.enabled: expected true or false, got {p['enabled']!r}")
    if not p["enabled"]:   # switched off: nothing of it is used (b, c not required)
        return None
    if p["mode"] not in MODES:
        raise DesignError(f"potential.mode: {p['mode']!r} is not one of {', '.join(MODES)}")
    names = [lv.name for lv in topo.levels]
    levels = p["levels"]
    if levels is None:
        levels = names
    if not isinstance(levels, list) or not levels:
        raise DesignError(f"potential.levels: expected a non-empty list of level names "
                          f"({', '.join(names)}), got {levels!r}")
    for name in levels:
        if name not in names:
            raise DesignError(f"potential.levels: {name!r} is not a level of this design "
                              f"(levels: {', '.join(names)})")
    spec = PotentialSpec(
        b=_number(p["b"], "potential.b", positive=True),
        c=_number(p["c"], "potential.c", positive=True),
        cutoff=None if p["cutoff"] is None else _number(p["cutoff"], "potential.cutoff",
                                                        positive=True),
        levels=tuple(n for n in names if n in levels), mode=p["mode"],
        margin=_number(p["margin"], "potential.margin", nonneg=True))
    return spec


def _sweep(data: dict):
    """The ``[sweep]`` section as a :class:`petal.sweeps.SweepSpec` (None without one)."""
    if "sweep" not in data:
        return None
    from .schema import is_scalar_key
    from .sweeps.config import parse_sweep

    return parse_sweep(data["sweep"], data, is_scalar_key)


def replace(design: Design, **changes: Any) -> Design:
    """``dataclasses.replace`` for designs (drops cached derivations)."""
    return dataclasses.replace(design, **changes)

"""Loading a design: a TOML file or a preset, checked key by key against the schema
(:mod:`petal.design.schema`), into a frozen :class:`~petal.design.spec.Design`.

All validation happens here, so every later stage can trust its input; errors are one-line
:class:`~petal.errors.DesignError` messages naming the key, the robot or the value.
"""

from __future__ import annotations

import dataclasses
import datetime
import difflib
import json
import sys
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import expr
from .._escape import check_design_name, one_line, short_repr
from ..errors import DesignError
from ..limits import MAX_DESIGN_BYTES
from ..model.cbt import build_cbt
from ..model.topology import build_topology
from . import sections, values
from .actuation import parse_actuation, velocity_potential, velocity_verify_keys
from .network import parse_network
from .presets import is_preset_argument, preset_names, preset_text
from .safety import parse_safety, start_walls
from .schema import FREE_TABLES, OPTIONAL_SECTIONS, REQUIRED, SCHEMA
from .spec import Design, random_initial, replace, section_table


def load(name_or_path: str | Path) -> Design:
    """Load a design: a built-in preset name (see :func:`preset_names`) or a TOML file path."""
    text, origin = _read(name_or_path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DesignError(f"{origin}: not valid TOML: {one_line(str(exc))}") from None
    except RecursionError:   # tomllib recurses on nested arrays and inline tables
        raise DesignError(f"{origin}: not valid TOML: nested too deeply") from None
    except ValueError as exc:   # an integer of more than sys.get_int_max_str_digits() digits
        raise DesignError(f"{origin}: not valid TOML: {toml_value_error(exc)}") from None
    return from_dict(data)


def toml_value_error(exc: ValueError) -> str:
    """The reason of a ValueError that ``tomllib`` lets through, for a one-line message."""
    text = str(exc)
    if "integer string conversion" in text:
        return f"an integer of more than {sys.get_int_max_str_digits()} digits"
    return one_line(text)[:160]


def _read(name_or_path: str | Path) -> tuple[str, str]:
    name = str(name_or_path)
    if isinstance(name_or_path, str) and is_preset_argument(name):
        return preset_text(name), name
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
    except DesignError:
        raise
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
    _check_plain_values(data)
    _check_keys(data)
    top = values.section_values(data, "")
    name = values.text(top["name"], "name", values.entry("name"), allow_newlines=False)
    if not name.strip():
        raise DesignError(f"name: expected a non-empty string, got {name!r}")
    check_design_name(name)   # it is the default C prefix: file and CMake target names
    description = values.text(top["description"], "description", values.entry("description"),
                              allow_newlines=True)
    t = values.section_values(data, "topology")
    topo = build_topology(t["groups"])
    n = topo.n_robots
    cbt = build_cbt(topo, t["transform"], data.get("topology", {}).get("custom"))

    basis = values.points(data["formation"]["basis"], n, "formation.basis",
                          values.entry("formation.basis"))
    _distinct_slots(basis, topo)
    traj_spec = data["trajectory"]["centroid"]
    if not isinstance(traj_spec, list) or len(traj_spec) != 2:
        raise DesignError(f"trajectory.centroid: expected [x(t), y(t)], got {traj_spec!r}")
    trajectory = tuple(expr.parse(str(v) if isinstance(v, int | float) and not isinstance(
        v, bool) else v, f"trajectory.centroid[{i}]") for i, v in enumerate(traj_spec))

    gains = sections.gains(data, len(topo.levels))
    robots, torque_limits, velocity_limits, team_keys = sections.robots(data, topo)
    simulation = sections.simulation(data, n, trajectory)
    actuation = parse_actuation(velocity_limits, team_keys, robots, torque_limits,
                                simulation.control_period, simulation.dt)
    _check_trajectory(trajectory, simulation.t_final)
    if gains.switching == "implicit" and simulation.control_period <= 0:
        raise DesignError("gains.switching: \"implicit\" needs simulation.control_period > 0 "
                          "(its layer is K_k·T, one period's reach)")
    if gains.super_twisting:
        _super_twisting_scope(gains.switching, simulation.control_period, actuation)
    if robots[0].actuator_lag is not None and (actuation.velocity
                                               or actuation.wheel_loop is not None):
        raise DesignError("robot.actuator_lag: the plant's torque lag is built for torque "
                          "robots without robot.wheel_loop")
    verify = sections.verify(data)
    if simulation.sensing.estimated:
        _estimated_scope(simulation.sensing.velocities, actuation, verify, data)
    if actuation.velocity:
        velocity_verify_keys(verify)
    potential = sections.potential(data, topo)
    if actuation.velocity and potential is not None:
        potential = velocity_potential(potential, data)
    safety = parse_safety(data.get("safety"), robots, torque_limits, velocity=actuation.velocity)
    walls = start_walls(safety, [p.radius for p in robots])
    init = simulation.initial
    if walls is not None and init is not None and init.seed is not None:
        # a seeded start of a design with walls is drawn inside them (InitialState.random)
        simulation = dataclasses.replace(simulation, initial=random_initial(
            n, expr.start_centroid(trajectory), init.seed, init.box, walls))
    design = Design(name=name, topology=topo, cbt=cbt, basis=basis, trajectory=trajectory,
                    gains=gains, robots=robots, simulation=simulation, verify=verify,
                    description=description, source=json.loads(json.dumps(data)),
                    potential=potential, torque_limits=torque_limits, sweep=sections.sweep(data),
                    safety=safety, target=sections.target(data), rebuild=from_dict,
                    actuation=actuation,
                    network=parse_network(data.get("network"), _section(data, "network"), n,
                                          simulation.control_period))
    if gains.super_twisting and (design.safety.active or (
            potential is not None and potential.cutoff is not None)
            or verify.plant != "lagrangian"):
        raise DesignError(f"gains.switching: \"{gains.switching}\" is not built with "
                          "[safety], potential.cutoff or verify.plant = \"mujoco\"")
    if robots[0].actuator_lag is not None and verify.plant != "lagrangian":
        raise DesignError("robot.actuator_lag: not modelled on verify.plant = \"mujoco\"")
    return _with_verdict_sections(design, data)


def _super_twisting_scope(switching: str, period: float, actuation) -> None:
    """Where the super-twisting laws are built: a sampled torque design (their integral state is
    updated once per period by the controller, docs/concepts.md, "Super-twisting")."""
    where = f"gains.switching: \"{switching}\" "
    if period <= 0:
        raise DesignError(where + "needs simulation.control_period > 0 (its integral state is "
                          "updated once per period)")
    if actuation.velocity:
        raise DesignError(where + "is built for torque robots only (robot.interface "
                          "\"torque\")")
    if actuation.wheel_loop is not None:
        raise DesignError(where + "is not built with robot.wheel_loop")


def _section(data: dict, name: str) -> dict | None:
    """The checked values of the table ``name`` (None when it is absent or not a table)."""
    return values.section_values(data, name) if isinstance(data.get(name), dict) else None


def _with_verdict_sections(design: Design, data: dict) -> Design:
    """``[requirements]`` and ``[certificate]``, which are checked against the design."""
    from ..requirements.spec import parse_requirements
    from .certificate import parse_certificate

    requirements = parse_requirements(data.get("requirements"), design)
    certificate = parse_certificate(data.get("certificate"))
    plant = _plant_errors(data.get("simulation", {}).get("plant"), design.n_robots)
    if not requirements and certificate is None and not plant:
        return design
    design = replace(design, requirements=requirements, certificate=certificate,
                     plant_errors=plant)
    design.simulated_robots()   # a parameter made ≤ 0 or a J ≤ 0 is refused now
    return design


def _plant_errors(table, n: int) -> tuple:
    """``[simulation.plant]`` as (parameter, per-robot errors) pairs."""
    if not table:
        return ()
    out = []
    for name in table:
        where = f"simulation.plant.{name}"
        errors = values.numbers(table[name], n, where, values.entry(where),
                                scalar_repeats=False)
        out.append((name, tuple(float(e) for e in errors)))
    return tuple(out)



def load_with_overrides(name: str | Path, overrides: Sequence[str]) -> Design:
    """Load a design and apply ``section.key=value`` overrides (values parsed as TOML data,
    never evaluated); the result is validated like a design file."""
    design = load(name)
    if not overrides:
        return design
    source = json.loads(json.dumps(design.source))
    for item in overrides:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise DesignError(f"--set {short_repr(item)}: expected KEY=VALUE, e.g. "
                              "potential.b=5")
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text
        except RecursionError:
            raise DesignError(f"--set {one_line(key)}: nested too deeply") from None
        except ValueError as exc:   # an integer of more than 4300 digits
            raise DesignError(f"--set {one_line(key)}: {toml_value_error(exc)}") from None
        section, _, last = key.rpartition(".")
        section_table(source, section, f"--set {key}")[last] = value
    return from_dict(source)


def _distinct_slots(basis: np.ndarray, topo) -> None:
    """Refuse a formation that puts two robots on one slot: at their slots they would be at
    one point, which no radius allows (`collision` fails, and with a potential holding them
    apart `potential-shape` does), so such a design can never pass `petal verify`."""
    _, first, inverse, counts = np.unique(basis, axis=0, return_index=True,
                                          return_inverse=True, return_counts=True)
    if counts.max(initial=1) < 2:
        return
    slot = int(np.argmax(counts > 1))
    twins = np.nonzero(inverse.ravel() == slot)[0]
    x, y = basis[first[slot]]
    raise DesignError(f"formation.basis: {topo.robot_name(int(twins[0]))} and "
                      f"{topo.robot_name(int(twins[1]))} share the slot [{x:g}, {y:g}]; two "
                      "robots cannot be at one point (each is a disc of robot.radius)")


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
        for order, derivative in ((1, d1), (2, d2)):
            bad = ~np.isfinite(derivative)
            if bad.any():
                raise DesignError(f"{where}: derivative {order} of {e.text[:60]!r} is not "
                                  f"finite at t = {times[np.argmax(bad)]:.6g}")


def _check_plain_values(data: dict) -> None:
    """Refuse, anywhere in the data, a value no design key takes: a TOML date or time, or an
    integer outside the 64-bit range the TOML standard sets (Python reads any size, and one of
    over 4300 digits cannot even be printed)."""
    stack: list[tuple[str, Any]] = [("", data)]
    while stack:
        where, value = stack.pop()
        if isinstance(value, dict):
            stack.extend((f"{where}.{k}" if where else str(k), v) for k, v in value.items())
        elif isinstance(value, list):
            stack.extend((f"{where}[{i}]", v) for i, v in enumerate(value))
        elif isinstance(value, datetime.date | datetime.time):
            raise DesignError(f"{one_line(where)[:100]}: a TOML date or time "
                              f"({value.isoformat()[:40]}) is not a value of any design key; "
                              "write a number or a string")
        elif isinstance(value, int) and not isinstance(value, bool) and not (
                -2**63 <= value < 2**63):
            raise DesignError(f"{one_line(where)[:100]}: an integer beyond the 64-bit range of "
                              f"TOML (±2⁶³, {value.bit_length()} bits)")


def _check_keys(data: dict) -> None:
    def walk(table: dict, prefix: str) -> None:
        for key, value in table.items():
            if not key or "." in key:   # [""] would read as the top level, ["a.b"] as [a.b]
                where = f"[{prefix}]" if prefix else "the top level"
                raise DesignError(f"{prefix + '.' if prefix else ''}{one_line(repr(key))[:80]}: "
                                  f"unknown {'section' if isinstance(value, dict) else 'key'} "
                                  f"in {where} (a name must be non-empty and without a dot; "
                                  "write dotted sections as [a.b])")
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


def _estimated_scope(velocities: str, actuation, verify, data: dict) -> None:
    """Refuse estimated velocities where no loop estimates them: a robot commanded in velocity
    reads none, and the wheel-loop, physics-engine and onboard loops measure their own."""
    w = "simulation.sensing.velocities"
    if actuation.velocity:
        raise DesignError(f"{w}: {velocities!r} needs a torque robot (robot.interface = "
                          f"{actuation.interface} reads no velocities)")
    if actuation.wheel_loop is not None:
        raise DesignError(f"{w}: {velocities!r} is not built with robot.wheel_loop")
    if verify.plant != "lagrangian":
        raise DesignError(f"{w}: {velocities!r} is not built with verify.plant = "
                          f"{verify.plant!r}")
    if data.get("network") is not None:
        raise DesignError(f"{w}: {velocities!r} is not built with [network]")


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

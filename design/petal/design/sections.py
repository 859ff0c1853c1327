"""Each design-file section turned into its frozen spec (:mod:`petal.design.spec`).

Scalars arrive checked against the schema (:func:`petal.design.values.section_values`); what
is left here are the rules that span keys (dt divides T, J = I − m d² > 0, an initial state is
either explicit or random) and the composite values (lists per level, points, overrides).
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np

from .._escape import one_line, short_repr
from ..errors import DesignError
from ..expr import start_centroid
from ..limits import MAX_STEPS
from ..model.potential import PotentialSpec
from ..model.robot import RobotParams
from ..model.topology import Topology
from . import values
from .actuation import LIMIT_KEYS, TEAM_KEYS
from .fixed_time import FIXED_TIME, FIXED_TIME_KEYS
from .schema import SCHEMA
from .sensing import DifferentiatorSpec, SensingSpec
from .spec import (
    Gains,
    InitialState,
    SimulationSpec,
    TargetSpec,
    VerifySpec,
    period_steps,
    random_initial,
)
from .twisting import SUPER_TWISTING

ACTUATOR_KEYS = ("max_torque",)   # [robot] keys that are not RobotParams (the plant's motors)


def gains(data: dict, n_levels: int) -> Gains:
    g = values.section_values(data, "gains")
    per_level = {key: values.numbers(g[key], n_levels, f"gains.{key}",
                                     values.entry(f"gains.{key}"), scalar_repeats=True)
                 for key in ("lambda", "delta")}
    epsilon = values.numbers(g["epsilon"], n_levels - 1, "gains.epsilon",
                             values.entry("gains.epsilon"), scalar_repeats=True)
    twisting = {key: None if g[key] is None else values.numbers(
        g[key], n_levels, f"gains.{key}", values.entry(f"gains.{key}"), scalar_repeats=True)
        for key in ("k1", "k2", "lipschitz")}
    if g["switching"] not in SUPER_TWISTING:
        for key in ("k1", "k2"):
            if twisting[key] is not None:
                raise DesignError(f"gains.{key}: only read by gains.switching "
                                  "\"super-twisting\" or \"implicit-super-twisting\"")
    if g["switching"] != FIXED_TIME:
        for key, *_ in FIXED_TIME_KEYS:
            if key in data.get("gains", {}):
                raise DesignError(f"gains.{key}: only read by gains.switching \"{FIXED_TIME}\"")
    return Gains(lam=per_level["lambda"], delta=per_level["delta"], epsilon=epsilon,
                 switching=g["switching"], boundary_layer=g["boundary_layer"],
                 time_scaled=g["time_scaled"], k1=twisting["k1"], k2=twisting["k2"],
                 lipschitz=twisting["lipschitz"],
                 exponents=(g["fixed_time_a"], g["fixed_time_b"]))


def _robot_overrides(table: dict, topo: Topology) -> dict[str, dict]:
    overrides = table.get("overrides", {})
    for key, value in overrides.items():
        # robot numbers as written in the file: ASCII digits, no leading zero ("01", "١" are
        # refused rather than silently never applied)
        if not (re.fullmatch(r"[1-9][0-9]{0,5}", key) and int(key) <= topo.n_robots):
            raise DesignError(f"robot.overrides.{one_line(key)[:40]!s}: no such robot "
                              f"(1..{topo.n_robots}, written without leading zeros)")
        if not isinstance(value, dict):
            raise DesignError(f"robot.overrides.{key}: expected a table of [robot] keys")
        for k in value:
            if k not in SCHEMA["robot"]:
                raise DesignError(f"robot.overrides.{key}.{one_line(k)[:40]}: unknown key "
                                  f"(known: {', '.join(SCHEMA['robot'])})")
            if k in (*TEAM_KEYS, "actuator_lag"):
                raise DesignError(f"robot.overrides.{key}.{k}: holds for the whole team; set "
                                  f"robot.{k} instead")
    return overrides


def robots(data: dict, topo: Topology) -> tuple[tuple[RobotParams, ...], tuple, list, dict]:
    """One :class:`RobotParams` per robot (``[robot]`` with its overrides), the torque
    limits: ``robot.max_torque`` per robot, None where unlimited, () when no robot has one
    (the plant is then exactly eq. (1)), and the actuation keys (:mod:`.actuation`): per robot
    the velocity limits, and the team's."""
    table = data.get("robot", {})
    defaults = values.section_values(data, "robot")
    overrides = _robot_overrides(table, topo)
    out, limits, velocity_limits = [], [], []
    for i in range(topo.n_robots):
        own = overrides.get(str(i + 1), {})
        params = dict(defaults)
        for k, v in own.items():
            params[k] = values.checked(v, f"robot.overrides.{i + 1}.{k}",
                                       SCHEMA["robot"][k])
        limits.append(params.pop("max_torque"))
        velocity_limits.append({k: params.pop(k) for k in LIMIT_KEYS})
        for k in TEAM_KEYS:
            params.pop(k)
        who = topo.robot_name(i) if own else "robot"
        out.append(RobotParams(**params).validate(who))
    return (tuple(out), (tuple(limits) if any(v is not None for v in limits) else ()),
            velocity_limits, {k: defaults[k] for k in TEAM_KEYS})


def _sensing(data: dict, period: float) -> SensingSpec:
    keys = values.section_values(data, "simulation.sensing")
    keys["differentiator"] = _differentiator(data, keys)
    spec = SensingSpec(**keys)
    if spec.active and period == 0:
        raise DesignError("[simulation.sensing]: sensing errors need simulation.control_period "
                          "> 0 (the controller samples its measurements once per period)")
    return spec


def _differentiator(data: dict, sensing: dict) -> DifferentiatorSpec | None:
    """``[simulation.sensing.differentiator]`` of a design whose velocities it estimates
    (L and L_θ required there; the table refused elsewhere, where nothing would read it)."""
    w = "simulation.sensing.differentiator"
    given = "differentiator" in data.get("simulation", {}).get("sensing", {})
    if sensing["velocities"] != "differentiator":
        if given:
            raise DesignError(f"[{w}]: only read with simulation.sensing.velocities = "
                              f"\"differentiator\" (it is {sensing['velocities']!r})")
        return None
    if sensing["rate_noise"]:
        raise DesignError("simulation.sensing.rate_noise: the velocities are estimated "
                          "(velocities = \"differentiator\"), none is measured")
    keys = values.section_values(data, w)
    for key in ("lipschitz", "heading_lipschitz"):
        if keys[key] is None:
            raise DesignError(f"{w}.{key}: required with simulation.sensing.velocities = "
                              "\"differentiator\"")
    if keys["lambda0"] <= 1:
        raise DesignError(f"{w}.lambda0: {keys['lambda0']:g} must exceed 1 (the integral gain "
                          "k2 = λ0 L must dominate |f̈| ≤ L)")
    return DifferentiatorSpec(**keys)


def simulation(data: dict, n: int, trajectory) -> SimulationSpec:
    s = values.section_values(data, "simulation")
    t_final, dt, rec, period = s["t_final"], s["dt"], s["record_every"], s["control_period"]
    if dt > t_final:
        raise DesignError(f"simulation.dt: {dt} is larger than t_final {t_final}")
    steps = t_final / dt
    if steps > MAX_STEPS:
        raise DesignError(f"simulation.dt: t_final / dt = {steps:.3g} steps, more than "
                          f"MAX_STEPS = {MAX_STEPS:.3g}")
    if rec > steps:
        raise DesignError(f"simulation.record_every: {rec} is more than the {steps:.0f} steps "
                          "of the run")
    if period > 0:
        if period > t_final:
            raise DesignError(f"simulation.control_period: {period:g} s is longer than "
                              f"t_final {t_final:g} s")
        period_steps(period, dt)
    return SimulationSpec(t_final, dt, rec, s["state"],
                          initial(data.get("simulation", {}).get("initial"), n, trajectory),
                          period, _sensing(data, period))


def initial(table: dict | None, n: int, trajectory) -> InitialState | None:
    """``[simulation.initial]``: explicit positions and headings, or a seeded random box."""
    if table is None:
        return None
    w = "simulation.initial"
    explicit = any(k in table for k in ("positions", "headings", "speeds", "turn_rates"))
    random = any(k in table for k in ("seed", "box"))
    if explicit and random:
        raise DesignError(f"{w}: give either positions/headings/… or seed/box, not both")
    spec = SCHEMA[w]
    if random:
        seed = values.checked(table.get("seed", 0), f"{w}.seed", spec["seed"])
        box = table.get("box", [40.0, 40.0])
        width, height = values.numbers(box, 2, f"{w}.box", spec["box"], scalar_repeats=False)
        return random_initial(n, start_centroid(trajectory), seed, (width, height))
    if "positions" not in table or "headings" not in table:
        raise DesignError(f"{w}: explicit initial state needs positions and headings "
                          "(or give seed and box)")
    pos = values.points(table["positions"], n, f"{w}.positions", spec["positions"])
    vectors = {key: np.array(values.numbers(table.get(key, [0.0] * n), n, f"{w}.{key}",
                                            spec[key], scalar_repeats=False))
               for key in ("headings", "speeds", "turn_rates")}
    return InitialState(pos, vectors["headings"], vectors["speeds"], vectors["turn_rates"])


def verify(data: dict) -> VerifySpec:
    v = values.section_values(data, "verify")
    u = values.section_values(data, "verify.uncertainty")
    checks = v.pop("checks")
    if checks is not None and (not isinstance(checks, list) or not all(
            isinstance(c, str) for c in checks)):
        raise DesignError(f"verify.checks: expected a list of check names, "
                          f"got {short_repr(checks)}")
    if checks is not None and not checks:
        raise DesignError("verify.checks: an empty list adds no requirement; leave the key "
                          "out (every check that applies is required anyway)")
    # The schema bounds every tolerance, so that a design cannot make its own verification
    # vacuous.
    seed = u.pop("seed")
    return VerifySpec(**v, checks=None if checks is None else tuple(checks),
                      uncertainty={k: e for k, e in u.items() if e}, uncertainty_seed=seed)


def potential(data: dict, topo: Topology) -> PotentialSpec | None:
    if "potential" not in data:
        return None
    enabled = values.checked(data["potential"].get("enabled", True), "potential.enabled",
                             SCHEMA["potential"]["enabled"])
    if not enabled:   # switched off: nothing of it is used (b, c not required)
        return None
    p = values.section_values(data, "potential")
    names = [lv.name for lv in topo.levels]
    levels = names if p["levels"] is None else p["levels"]
    if not isinstance(levels, list) or not levels:
        raise DesignError(f"potential.levels: expected a non-empty list of level names "
                          f"({', '.join(names)}), got {short_repr(levels)}")
    for name in levels:
        if name not in names:
            raise DesignError(f"potential.levels: {short_repr(name)} is not a level of this "
                              f"design (levels: {', '.join(names)})")
    return PotentialSpec(b=p["b"], c=p["c"], cutoff=p["cutoff"],
                         levels=tuple(n for n in names if n in levels), mode=p["mode"],
                         margin=p["margin"])


def target(data: dict) -> TargetSpec:
    """``[target]``: the clock and the load limit of the control-period budget."""
    return TargetSpec(**values.section_values(data, "target"))


def sweep(data: dict) -> Any:
    """The ``[sweep]`` section as a :class:`petal.design.sweep.SweepSpec` (None without one)."""
    if "sweep" not in data:
        return None
    from .schema import is_scalar_key
    from .sweep import parse_sweep

    return parse_sweep(data["sweep"], data, is_scalar_key)

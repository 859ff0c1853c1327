"""A design described in text, as ``petal check`` prints it."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .._escape import one_line
from ..limits import (
    DENSE_SUMMARY_MAX_ROBOTS,
    PAIRS_BUILD_WARN_ROBOTS,
    POTENTIAL_SUMMARY_MAX_ROBOTS,
    SAFETY_SUMMARY_MAX_ROBOTS,
)

if TYPE_CHECKING:
    from .spec import Design


def text_summary(design: Design) -> str:
    """The text ``petal check`` prints: team, levels and gains, switching, sampling and the
    controller's size (the costly figures are skipped above DENSE_SUMMARY_MAX_ROBOTS)."""
    topo = design.topology
    large = design.n_robots > DENSE_SUMMARY_MAX_ROBOTS
    skipped = f"not computed above {DENSE_SUMMARY_MAX_ROBOTS} robots"
    sizes = [g.n_robots for g in topo.groups]
    shown_sizes = str(sizes) if len(sizes) <= 20 else f"{sizes[:20]}... ".replace("]...", ", ...]")
    lines = [f"design      {one_line(design.name)}" + (f"  ({one_line(design.description)})"
                                                       if design.description else ""),
             f"robots      {design.n_robots}",
             f"groups      {len(topo.groups)} (sizes {shown_sizes.strip()})",
             f"levels      {len(topo.levels)} (tree depth {topo.depth})",
             f"transform   {design.source.get('topology', {}).get('transform', 'jacobi')}, "
             + (f"cond(Phi_M) {skipped}" if large
                else f"cond(Phi_M) = {design.cbt.condition_number():.6g}")]
    for level, g in zip(topo.levels, design.level_gains(), strict=True):
        label = {"intra": "Z_s", "inter": "Z_r", "centroid": "z_c"}.get(level.name, "Z")
        lines.append(f"  {level.name:<10} {label} size {2 * level.size:<5} "
                     f"lambda {g.lam:<8.4g} delta {g.delta:<8.4g} eps {g.epsilon:<8.4g} "
                     f"K=delta/eps {g.reaching_rate:.4g}")
        if design.gains.super_twisting:
            lines[-1] += f"  k1 {g.k1:.4g} k2 {g.k2:.4g} (L {g.lipschitz:.4g})"
        if design.gains.fixed_time:
            lines[-1] += f"  T_max {g.fixed_time_bound:.4g} s"
    law, period = design.gains.switching, design.simulation.control_period
    layer = (f" (layer K_k·T, T = {period:g} s)" if law == "implicit" else
             f" (integral state v, {2 * design.n_robots} reals, T = {period:g} s)"
             if design.gains.super_twisting else
             " (K_k(sig(s)^{:g} + sig(s)^{:g}), T_max = (1/(1 − a) + 1/(b − 1))/K_k)".format(
                 *design.gains.exponents) if design.gains.fixed_time else
             f" (boundary layer {design.gains.boundary_layer})" if law != "sign" else "")
    lines.append(f"switching   {law}{layer}")
    act = design.actuation
    if act.velocity:   # the relative-degree-one law, its limits and the robots' own loop
        limits = ", ".join(_limit_text(key, values)
                           for key, values in (("max_speed", act.max_speed),
                                               ("max_turn_rate", act.max_turn_rate),
                                               ("max_wheel_speed", act.max_wheel_speed))
                           if values) or "no limits"
        loop = ("ideal wheel loop" if act.wheel_loop is None else
                f"PI wheel loop at {act.wheel_loop.rate:g} Hz (kp {act.wheel_loop.kp:.4g}, "
                f"ki {act.wheel_loop.ki:.4g})")
        lines.append(f"interface   {act.interface}: controller (t, X, theta), {limits} "
                     f"(scaling per {act.limit_scaling}), {loop}")
    if period > 0:
        lines.append(f"sampling    controller every {period:g} s (zero-order hold, "
                     f"{design.simulation.steps_per_period} RK4 steps)")
    why = skipped if large else count_skipped(design)
    if why:
        lines.append(f"controller  operation count {why} (petal derive counts them)")
    else:
        lines.append(f"controller  {design.symbolic.n_operations} operations (CasADi SX "
                     "instructions)")
    return "\n".join(lines)


def count_skipped(design: Design) -> str | None:
    """Why ``petal check`` does not count the controller's operations of a design whose
    CasADi controller is costly to build (None: it counts them)."""
    n = design.n_robots
    if design.safety.active and n > SAFETY_SUMMARY_MAX_ROBOTS:
        return (f"not computed for a [safety] design above {SAFETY_SUMMARY_MAX_ROBOTS} robots "
                "(its CasADi reference filter grows as n³; the compiled one is O(n·k))")
    if design.potential is not None and n > POTENTIAL_SUMMARY_MAX_ROBOTS:
        return (f"not computed for a [potential] design above {POTENTIAL_SUMMARY_MAX_ROBOTS} "
                "robots (its CasADi expression carries all n(n−1)/2 pairs)")
    return None


def check_warnings(design: Design, structured: bool = False) -> list[str]:
    """What ``petal check`` warns of: :func:`crowded_slots`, :func:`barrier_slots` and
    :func:`cost_warnings` (``structured``: its host build and probe are the structured
    form's, which the codegen layer decides)."""
    return crowded_slots(design) + barrier_slots(design) + cost_warnings(design, structured)


SLOT_CLEARANCE = 0.06
"""m: with the safety filter, formation slots closer than D_ij + this are warned of. Measured
on the Robotarium (docs/robotarium.md): 20 robots with slots D + 0.06 m apart converged from
8 of 8 seeded starts; slots D + 0.04 to 0.05 m apart jam or livelock in some starts."""


def barrier_slots(design: Design, shown: int = 5) -> list[str]:
    """With ``[safety] method = "cbf"``: pairs of formation slots closer than the filter's
    D_ij + :data:`SLOT_CLEARANCE`. Closer than D_ij the filter never lets both robots reach
    their slots; within the clearance pairs crowd and the deadlock rules can jam."""
    if not design.safety.active or design.n_robots < 2:
        return []
    from ..law.filtered_law import barrier_spec_of

    spec = barrier_spec_of(design)
    i, j = np.triu_indices(design.n_robots, 1)
    gap = np.linalg.norm(design.basis[i] - design.basis[j], axis=1)
    D = np.array([spec.pair_distance(int(a), int(b)) for a, b in zip(i, j, strict=True)])
    close = np.flatnonzero(gap < D + SLOT_CLEARANCE)
    names = design.topology.robot_name
    lines = [f"formation slots of {names(int(i[k]))} and {names(int(j[k]))} are {gap[k]:.4g} m "
             f"apart, less than the safety distance D = {D[k]:.4g} m + {SLOT_CLEARANCE:g} m: "
             + ("the filter keeps the robots D apart, so they cannot both reach their slots"
                if gap[k] < D[k] else "crowded slots can jam the filter (docs/safety.md)")
             for k in close[:shown]]
    if len(close) > shown:
        lines.append(f"{len(close) - shown} more pairs of slots closer than D + "
                     f"{SLOT_CLEARANCE:g} m")
    return lines


def cost_warnings(design: Design, structured: bool = False) -> list[str]:
    """What will take long in a host build or verify of ``design`` (``petal check`` prints it
    as warnings, ``petal verify`` before it starts); nothing when its host build and probe are
    ``structured`` (loops over the grid's neighbours, :mod:`petal.codegen.structured_c`)."""
    n = design.n_robots
    if design.potential is None or n < PAIRS_BUILD_WARN_ROBOTS or structured:
        return []
    return [f"the potential's {n * (n - 1) // 2} pairs are all in the CasADi expressions a host "
            "build compiles (the fused RK4 stage and verify's probe, O(n²) straight-line C): "
            "gcc takes minutes from about 50 robots on and grows faster than n²; the folder "
            "`petal generate` writes with potential.cutoff loops over the neighbours instead"]


def crowded_slots(design: Design, shown: int = 5) -> list[str]:
    """``petal check``'s warnings: pairs of formation slots closer than the two robots' radii
    r_i + r_j (identical slots are refused when loading). At their slots those robots overlap,
    so `collision` fails once the team settles, unless a potential holds them apart within
    `verify.shape_tolerance`: a design that can still pass is warned of, not refused."""
    n = design.n_robots
    if n < 2:
        return []
    from scipy.spatial import cKDTree

    radii = np.array([p.radius for p in design.robots])
    pairs = cKDTree(design.basis).query_pairs(2 * float(radii.max()), output_type="ndarray")
    gap = np.linalg.norm(design.basis[pairs[:, 0]] - design.basis[pairs[:, 1]], axis=1)
    close = pairs[gap < radii[pairs[:, 0]] + radii[pairs[:, 1]]]
    names = design.topology.robot_name
    lines = [f"formation slots of {names(int(i))} and {names(int(j))} are "
             f"{np.linalg.norm(design.basis[i] - design.basis[j]):.4g} m apart, less than "
             f"their radii r_i + r_j = {radii[i] + radii[j]:.4g} m: at their slots they "
             "collide (`petal verify` fails `collision` unless a potential holds them apart)"
             for i, j in sorted(map(tuple, close))[:shown]]
    if len(close) > shown:
        lines.append(f"{len(close) - shown} more pairs of formation slots closer than their "
                     "radii")
    return lines


def _limit_text(key: str, values: tuple) -> str:
    """``max_speed 0.2`` (every robot), or ``max_speed 0.2 (robots 2, 7)`` where only some
    robots have the limit (through the overrides)."""
    given = sorted({v for v in values if v is not None})
    text = f"{key} {'/'.join(f'{v:g}' for v in given)}"
    if None in values:
        robots = [str(i + 1) for i, v in enumerate(values) if v is not None]
        shown = ", ".join(robots[:8]) + (", …" if len(robots) > 8 else "")
        text += f" (robot{'s' if len(robots) > 1 else ''} {shown})"
    return text


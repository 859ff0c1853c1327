"""The design-file schema: every key Petal reads, its type, default and unit.

This table is the single source for the loader's checks (unknown keys are errors naming the key)
and for the reference in ``docs/design-file.md`` (a test checks the two list the same keys).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

REQUIRED = object()


@dataclass(frozen=True)
class Key:
    kind: str          # human-readable type, as in the reference
    default: Any       # REQUIRED, None (optional, no default) or the default value
    unit: str
    doc: str


# Section name -> {key -> Key}. "" is the top level. Sections whose keys are free (node names,
# robot numbers) are listed in FREE_TABLES instead.
SCHEMA: dict[str, dict[str, Key]] = {
    "": {
        "name": Key("string, ≤ 200 printable characters", REQUIRED, "",
                    "design name; also the default C prefix (see docs/c-abi.md)"),
        "description": Key("string, ≤ 4000 printable characters (newlines allowed)", "", "",
                           "free text shown by `petal check`"),
    },
    "topology": {
        "groups": Key("list of int / nested lists", REQUIRED, "",
                      "group sizes; nest lists for deeper trees"),
        "transform": Key("\"jacobi\" | \"jacobi-paper\" | \"custom\"", "jacobi", "",
                         "CBT at every node"),
    },
    "formation": {
        "basis": Key("list of [x, y], one per robot", REQUIRED, "m",
                     "desired positions ξ in robot order (their shape is the target)"),
    },
    "trajectory": {
        "centroid": Key("[expr, expr]", REQUIRED, "m",
                        "x(t), y(t) of the desired team centroid (whitelisted expressions)"),
    },
    "gains": {
        "lambda": Key("number in (0, 1e6] or list per level", 1.0, "1/s",
                      "sliding-surface slope λ_k; list from the leaves up, centroid last"),
        "delta": Key("number in (0, 1e6] or list per level", 1.0, "m/s²",
                     "reaching gain δ_k; same form as lambda"),
        "epsilon": Key("number or list of L numbers in [1e-6, 1)", 0.1, "",
                       "time-scale factors [ε1, ε2, …] from the root down"),
        "switching": Key("\"sign\" | \"sat\" | \"tanh\" | \"implicit\"", "sign", "",
                         "switching function in the reaching term; \"implicit\" is the "
                         "backward-Euler law proj_[−1,1](s/(K_k T)), needs "
                         "simulation.control_period > 0"),
        "boundary_layer": Key("number in (0, 1e6]", 0.05, "m/s",
                              "φ of sat(s/φ) and tanh(s/φ), and of the linearized view"),
        "time_scaled": Key("bool", False, "",
                           "λ_k = λ/ε_k and δ_k = δ/ε_k: every level a time-scaled copy"),
    },
    "robot": {
        "mass": Key("number > 0", 4.0, "kg", "m"),
        "inertia": Key("number > 0", 0.5, "kg m²", "I (J = I − m d² must be > 0)"),
        "offset": Key("number ≠ 0", 0.1, "m", "d, wheel axis to the controlled point"),
        "axle": Key("number > 0", 0.3, "m", "R, distance between the wheels"),
        "wheel_radius": Key("number > 0", 0.05, "m", "r"),
        "radius": Key("number > 0", 0.2, "m",
                      "disc centred on the controlled point p: the `collision` check requires "
                      "‖p_i − p_j‖ ≥ r_i + r_j"),
        "max_torque": Key("number > 0", None, "N m",
                          "actuator limit: the plant saturates each wheel torque at ±max_torque "
                          "(the controller does not know); optional"),
    },
    "simulation": {
        "t_final": Key("number > 0", 20.0, "s", "simulated time (t_final/dt ≤ 10⁸ steps)"),
        "dt": Key("number in (0, t_final]", 1e-4, "s", "fixed RK4 step"),
        "record_every": Key("int in [1, steps]", 1, "steps",
                            "keep every k-th step in the result"),
        "state": Key("\"constraint-exact\" | \"wheel-axis\" | \"six-state\"",
                     "constraint-exact", "", "integrated state (see petal.plant)"),
        "control_period": Key("number ≥ 0", 0.0, "s",
                              "T: 0 evaluates the controller at every RK4 stage (continuous); "
                              "T > 0 samples it every T and holds its torque (ZOH) while RK4 "
                              "integrates at dt; dt must divide T"),
    },
    "simulation.sensing": {
        "position_noise": Key("number ≥ 0", 0.0, "m",
                              "std of the Gaussian error on each measured position coordinate"),
        "heading_noise": Key("number ≥ 0", 0.0, "rad", "std of the error on each heading"),
        "rate_noise": Key("number ≥ 0", 0.0, "m/s, rad/s",
                          "std of the error on measured velocities and turn rates"),
        "delay": Key("int ≥ 0", 0, "periods",
                     "the controller sees the measurement taken this many periods earlier"),
        "position_quantum": Key("number > 0", None, "m",
                                "measured positions rounded to multiples of it (optional)"),
        "seed": Key("int ≥ 0", 0, "", "seed of the measurement noise"),
    },
    "simulation.initial": {
        "positions": Key("list of [x, y]", None, "m", "p(0) of every robot"),
        "headings": Key("list of numbers", None, "rad", "θ(0) of every robot"),
        "speeds": Key("list of numbers", None, "m/s", "forward speed v(0) (default 0)"),
        "turn_rates": Key("list of numbers", None, "rad/s", "θ̇(0) (default 0)"),
        "seed": Key("int", None, "", "random initial state: seed"),
        "box": Key("[width, height]", None, "m",
                   "random initial state: box centred on the desired centroid at t = 0"),
    },
    "verify": {
        "settle_tol": Key("number in (0, 0.2]", 0.01, "",
                          "settling when ‖e_k‖∞ ≤ tol·max(1, ‖e_k(0)‖∞) from then on"),
        "reaching_band": Key("number in (0, 100]", 2.0, "K·dt",
                             "reaching when max|s_k,i| ≤ band·K_k·dt from then on, K = δ/ε"),
        "reaching_slack": Key("number in [0, 1000]", 3.0, "dt",
                              "allowed excess of measured reaching over the closed form"),
        "reaching_drift": Key("number in (0, 1]", 0.05, "",
                              "sampled loop: allowed shift of the measured reaching time from "
                              "the closed form, relative to it"),
        "min_distance": Key("number in [0, 1e6]", 0.0, "m",
                            "required minimum inter-robot distance"),
        "max_torque": Key("number > 0", None, "N m", "required peak |τ| bound (optional)"),
        "checks": Key("non-empty list of check names", None, "",
                      "checks that must pass (default: every check that applies); the others "
                      "are reported as informational (JUnit `skipped`)"),
    },
    "potential": {
        "enabled": Key("bool", True, "", "false keeps the section but switches the term off "
                       "(`--set potential.enabled=false`)"),
        "b": Key("number > 0", REQUIRED, "1/s",
                 "repulsion gain: f_i = Σ_j b (p_i − p_j) exp(−‖p_i − p_j‖²/c)"),
        "c": Key("number > 0", REQUIRED, "m²",
                 "repulsion range: largest push b√(c/2)e^(−1/2) at distance √(c/2)"),
        "cutoff": Key("number > 0", None, "m",
                      "smooth cut-off radius r_c: f × (1 − r²/r_c²)³ inside r_c, 0 outside"),
        "levels": Key("list of level names", None, "",
                      "levels whose surfaces carry F_pot,k (default: all, as the paper)"),
        "mode": Key("\"exact\" | \"robust\"", "exact", "",
                    "exact: u_eq carries dF_pot/dt (AD); robust: it does not, and verify checks "
                    "δ_k/ε_k > max‖dF_pot,k/dt‖∞ + γ"),
        "margin": Key("number ≥ 0", 0.0, "m/s²", "γ of the robust mode's reaching condition"),
    },
    "safety": {
        "method": Key("\"none\" | \"cbf\"", "none", "",
                      "cbf: the barrier-function safety filter between the law and the torques "
                      "(docs/safety.md)"),
        "distance": Key("number in (0, 1e6]", None, "m",
                        "D_s kept between controlled points (default r_i + r_j + 0.02)"),
        "max_acceleration": Key("number in (0, 1e6]", None, "m/s²",
                                "a_max of the braking barrier (default half the acceleration "
                                "robot.max_torque reaches in every direction, at most 1)"),
        "gain": Key("number in (0, 1e6]", 1000.0, "s/m²",
                    "γ of ḣ ≥ −γ h³ (large: the filter acts only near a pair's braking bound)"),
        "neighbors": Key("int k or float radius", None, "robots or m",
                         "the k nearest robots, or every robot within the radius (default "
                         "k = min(n − 1, 32))"),
        "deadlock_resolution": Key("bool", True, "",
                                   "right-hand-rule turn of a robot the filter blocks head-on"),
        "iterations": Key("int in 1..1000", 16, "sweeps",
                          "Hildreth sweeps of a robot with several active pairs"),
    },
    "verify.uncertainty": {
        "mass": Key("number in [0, 0.9]", 0.0, "relative", "plant mass off by this fraction"),
        "inertia": Key("number in [0, 0.9]", 0.0, "relative", "plant I off by this fraction"),
        "offset": Key("number in [0, 0.9]", 0.0, "relative", "plant d off by this fraction"),
        "axle": Key("number in [0, 0.9]", 0.0, "relative", "plant R off by this fraction"),
        "wheel_radius": Key("number in [0, 0.9]", 0.0, "relative",
                            "plant r off by this fraction"),
        "seed": Key("int ≥ 0", 0, "", "signs of the perturbation per robot (random ±)"),
    },
    "sweep": {
        "runs": Key("int in 1..1_000_000", 100, "runs",
                    "number of runs N of `petal sweep` (`--runs` overrides it)"),
        "seed": Key("int ≥ 0", 0, "",
                    "seed of the sweep's numpy SeedSequence; run i draws from its child i"),
        "batch": Key("int in 1..10_000", 25, "runs",
                     "runs per task and per file written; a killed sweep loses at most the "
                     "batches in flight"),
    },
}

# Tables whose keys are names chosen by the user, each mapping to a value of the given form.
# Sections that may be left out even though some of their keys are required when present.
OPTIONAL_SECTIONS = {"potential"}

FREE_TABLES = {
    "topology.custom": "node name (\"root\", \"1\", \"1.2\", …) -> list of coefficient rows",
    "robot.overrides": "robot number (1-based, as a string key) -> table of [robot] keys",
    "sweep.vary": "dotted design key -> `{uniform = [lo, hi]}`, `{normal = [mean, std]}`, "
                  "`{choice = [a, b, …]}` or a list `[a, b, …]` (run i takes element i mod "
                  "length): scalar keys such as `gains.delta`, `simulation.dt`, or "
                  "`plant.mass`, `plant.inertia`, `plant.offset`, `plant.axle`, "
                  "`plant.wheel_radius` (relative error of the simulated robot, drawn per "
                  "robot; the controller keeps its model)",
    "sweep.require": "check name -> largest allowed failure rate in [0, 1]: `petal sweep` exits "
                     "1 when the upper end of the check's 95 % Wilson interval exceeds it",
}


def all_keys() -> set[str]:
    """Every dotted key of the schema, e.g. ``gains.lambda``, plus the free tables."""
    keys = {f"{sec}.{k}" if sec else k for sec, table in SCHEMA.items() for k in table}
    return keys | set(FREE_TABLES)


def is_scalar_key(dotted: str) -> bool:
    """Whether ``dotted`` names one value of a design file (``gains.delta``,
    ``robot.overrides.3.mass``), not a section or a free table."""
    if dotted in FREE_TABLES:
        return False
    if dotted in all_keys():
        return True
    head, _, rest = dotted.partition(".overrides.")
    number, _, key = rest.partition(".")
    return head == "robot" and number.isdigit() and key in SCHEMA["robot"]

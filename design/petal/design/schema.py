"""The design-file schema: every key Petal reads, its type, range, default and unit.

This table drives the loader (:mod:`petal.design.values` checks every scalar against its
entry's type, range and choices; unknown keys are errors naming the key) and the reference in
``docs/design-file.md`` (generated from it; a test checks the two list the same keys).
"""

from __future__ import annotations

from ..limits import MAX_DESCRIPTION_LENGTH, MAX_NAME_LENGTH
from .fixed_time import FIXED_TIME_KEYS
from .network import NETWORK_KEYS
from .schema_keys import REQUIRED, Key, choice, composite, flag, integer, number, positive
from .twisting import PER_LEVEL, SWITCHING_DOC, SWITCHING_LAWS, TWISTING_KEYS

MAX_GAIN = 1e6
MAX_COORDINATE = 1e6          # m: positions, formation points, noise and quanta
MAX_ROBOT_PARAMETER = 1e6
MAX_DELAY_PERIODS = 10_000
MAX_UNCERTAINTY = 0.9
MAX_FRICTION = 100.0          # μ: far above rubber on anything (≈ 1), for envelopes
MAX_CONTROL_PERIOD = 1e6      # s (about 12 days): a period is at most t_final anyway


def _relative(name: str) -> Key:
    return number(0.0, "relative", f"plant {name} off by this fraction", low=0.0,
                  high=MAX_UNCERTAINTY)


# Section name -> {key -> Key}. "" is the top level. Sections whose keys are free (node names,
# robot numbers) are listed in FREE_TABLES instead.
SCHEMA: dict[str, dict[str, Key]] = {
    "": {
        "name": Key("text", REQUIRED, "", "design name; also the default C prefix (see "
                    "docs/c-abi.md)", high=MAX_NAME_LENGTH,
                    form=f"string, ≤ {MAX_NAME_LENGTH} printable characters"),
        "description": Key("text", "", "", "free text shown by `petal check`",
                           high=MAX_DESCRIPTION_LENGTH,
                           form=f"string, ≤ {MAX_DESCRIPTION_LENGTH} printable characters "
                                "(newlines allowed)"),
    },
    "topology": {
        "groups": composite("list of int / nested lists", REQUIRED, "",
                            "group sizes; nest lists for deeper trees"),
        "transform": choice("jacobi", "CBT at every node", "jacobi", "jacobi-paper", "custom"),
    },
    "formation": {
        "basis": composite("list of [x, y], one per robot", REQUIRED, "m",
                           "desired positions ξ in robot order (their shape is the target)",
                           low=-MAX_COORDINATE, high=MAX_COORDINATE),
    },
    "trajectory": {
        "centroid": composite("[expr, expr]", REQUIRED, "m", "x(t), y(t) of the desired team "
                              "centroid (whitelisted expressions)"),
    },
    "gains": {
        "lambda": positive(1.0, "1/s", "sliding-surface slope λ_k; list from the leaves up, "
                           "centroid last", MAX_GAIN, form="{} or list per level"),
        "delta": positive(1.0, "m/s²", "reaching gain δ_k; same form as lambda", MAX_GAIN,
                          form="{} or list per level"),
        "epsilon": number(0.1, "", "time-scale factors [ε1, ε2, …] from the root down "
                          "(ε < 1 makes the level faster)", low=1e-6, high=1.0,
                          open_high=True, form="{} or list of L numbers"),
        "switching": choice("sign", SWITCHING_DOC, *SWITCHING_LAWS),
        "boundary_layer": positive(0.05, "m/s", "φ of sat(s/φ) and tanh(s/φ), and of the "
                                   "linearized view", MAX_GAIN),
        **{key: positive(*spec, MAX_GAIN, PER_LEVEL) for key, *spec in TWISTING_KEYS},
        **{key: number(default, "", doc, low=low, high=high, open_low=True,
                       open_high=high == 1.0)
           for key, default, doc, low, high in FIXED_TIME_KEYS},
        "time_scaled": flag(False, "λ_k = λ/ε_k and δ_k = δ/ε_k: every level a time-scaled copy"),
    },
    "robot": {
        "mass": positive(4.0, "kg", "m", MAX_ROBOT_PARAMETER),
        "inertia": positive(0.5, "kg m²", "I (J = I − m d² must be > 0)", MAX_ROBOT_PARAMETER),
        "offset": number(0.1, "m", "d, wheel axis to the controlled point (≠ 0)",
                         low=-MAX_ROBOT_PARAMETER, high=MAX_ROBOT_PARAMETER),
        "axle": positive(0.3, "m", "R, distance between the wheels", MAX_ROBOT_PARAMETER),
        "wheel_radius": positive(0.05, "m", "r", MAX_ROBOT_PARAMETER),
        "radius": positive(0.2, "m", "disc centred on the controlled point p: the `collision` "
                           "check requires ‖p_i − p_j‖ ≥ r_i + r_j", MAX_ROBOT_PARAMETER),
        "max_torque": positive(None, "N m", "actuator limit: the plant saturates each wheel torque "
                               "at ±max_torque (the controller does not know); optional"),
        "actuator_lag": positive(None, "s", "first-order lag τ_a of each wheel torque in the "
                                 "plant, τ̇ = (sat(U) − τ)/τ_a (the controller does not know); "
                                 "optional, one for the team", MAX_ROBOT_PARAMETER),
        "friction": positive(0.8, "", "μ, wheel on floor: a wheel takes at most μ times its "
                             "load m g/2 from the ground (check `traction`), and the MuJoCo "
                             "plant's wheels grip with it (docs/crosscheck.md)", MAX_FRICTION),
        "interface": choice("torque", "what the robots take: wheel torques, a twist (v, ω) or "
                            "wheel speeds (ω_r, ω_l), the last two by the relative-degree-one "
                            "law (t, X, θ) -> U (docs/concepts.md); one for the team", "torque",
                            "twist", "wheel_speed"),
        **{key: positive(None, unit, f"velocity interfaces: {what} limit; the controller "
                         "scales a command onto it, the plant clips at it; optional",
                         MAX_ROBOT_PARAMETER)
           for key, unit, what in (("max_speed", "m/s", "|v|"),
                                   ("max_turn_rate", "rad/s", "|ω|"),
                                   ("max_wheel_speed", "rad/s", "|ω_r|, |ω_l|"))},
        "limit_scaling": choice("robot", "a command over a limit shrinks along its own direction "
                                "(\"robot\") or all by the team's smallest factor, keeping the "
                                "formation's geometry (\"team\"); one for the team", "robot",
                                "team"),
        "wheel_loop": composite("\"ideal\" or {{rate, kp, ki, max_torque}}", "ideal",
                                "Hz, N m s, N m, N m", "the robots' own loop in the verified "
                                "plant: \"ideal\" (unicycle kinematics) or a wheel-speed PI at "
                                "rate (≥ the control rate) on the torque plant, saturated at "
                                "max_torque (default robot.max_torque); kp, ki default to the "
                                "rule of docs/concepts.md; one for the team"),
    },
    "simulation": {
        "t_final": positive(20.0, "s", "simulated time (t_final/dt ≤ 10⁸ steps)"),
        "dt": positive(1e-4, "s", "fixed RK4 step (at most t_final)"),
        "record_every": integer(1, "steps", "keep every k-th step in the result (at most the "
                                "run's steps)", low=1),
        "state": choice("constraint-exact", "integrated state (see petal.model.plant)",
                        "constraint-exact", "wheel-axis", "six-state"),
        "control_period": number(0.0, "s", "T: 0 evaluates the controller at every RK4 stage "
                                 "(continuous); T > 0 samples it every T and holds its torque "
                                 "(ZOH) while RK4 integrates at dt; dt must divide T, T at most "
                                 "t_final", low=0.0, high=MAX_CONTROL_PERIOD),
    },
    "simulation.sensing": {
        "position_noise": number(0.0, "m", "std of the Gaussian error on each measured "
                                 "position coordinate", low=0.0, high=MAX_COORDINATE),
        "heading_noise": number(0.0, "rad", "std of the error on each heading", low=0.0,
                                high=MAX_COORDINATE),
        "rate_noise": number(0.0, "m/s, rad/s", "std of the error on measured velocities and "
                             "turn rates", low=0.0, high=MAX_COORDINATE),
        "delay": integer(0, "periods", "the controller sees the measurement taken this many "
                         "periods earlier", high=MAX_DELAY_PERIODS),
        "position_quantum": positive(None, "m", "measured positions rounded to multiples of it "
                                     "(optional)", MAX_COORDINATE),
        "seed": integer(0, "", "seed of the measurement noise"),
        "velocities": choice("measured", "the Ẋ, θ̇ the torque law receives: \"measured\" "
                             "(with rate_noise), \"differentiator\" (Levant's robust exact "
                             "differentiator on the measured positions and headings, implicit "
                             "Euler at T; [simulation.sensing.differentiator]) or "
                             "\"difference\" (the quotient (p_j − p_{j−1})/T)",
                             "measured", "differentiator", "difference"),
    },
    "simulation.sensing.differentiator": {
        "lipschitz": positive(None, "m/s²", "L: the bound on |ẍ|, |ÿ| of every controlled "
                              "point the differentiator assumes (required with velocities = "
                              "\"differentiator\")", MAX_GAIN),
        "heading_lipschitz": positive(None, "rad/s²", "L_θ: the bound on |θ̈| (required with "
                                      "velocities = \"differentiator\")", MAX_GAIN),
        "lambda0": positive(1.1, "", "λ0 of the integral gain k2 = λ0 L (Levant's 1.1; "
                            "above 1)", MAX_GAIN),
        "lambda1": positive(1.5, "", "λ1 of the root gain k1 = λ1 √L (Levant's 1.5)",
                            MAX_GAIN),
        "settle": number(0.5, "s", "the stated convergence time: differentiator-error judges "
                         "the estimate from then on", low=0.0, high=MAX_CONTROL_PERIOD),
    },
    "simulation.initial": {
        "positions": composite("list of [x, y]", None, "m", "p(0) of every robot",
                               low=-MAX_COORDINATE, high=MAX_COORDINATE),
        "headings": composite("list of numbers", None, "rad", "θ(0) of every robot",
                              low=-MAX_COORDINATE, high=MAX_COORDINATE),
        "speeds": composite("list of numbers", None, "m/s", "forward speed v(0) (default 0)",
                            low=-MAX_COORDINATE, high=MAX_COORDINATE),
        "turn_rates": composite("list of numbers", None, "rad/s", "θ̇(0) (default 0)",
                                low=-MAX_COORDINATE, high=MAX_COORDINATE),
        "seed": integer(None, "", "random initial state: seed"),
        "box": composite("[width, height]", None, "m", "random initial state: box centred on "
                         "the desired centroid at t = 0 (default [40, 40] with a seed)",
                         low=0.0, high=MAX_COORDINATE, open_low=True),
    },
    "simulation.plant": {
        **{name: composite("list of numbers, one per robot", None, "relative",
                           f"the simulated robot's {name} is the model's × (1 + error) (the "
                           "controller keeps its model; a counterexample of `petal falsify` "
                           "carries its plant errors here)", low=-0.9, high=0.9)
           for name in ("mass", "inertia", "offset", "axle", "wheel_radius")},
    },
    "verify": {
        "settle_tol": positive(0.01, "", "settling when ‖e_k‖∞ ≤ tol·max(1, ‖e_k(0)‖∞) from "
                               "then on", 0.2),
        "reaching_band": positive(2.0, "K·dt", "reaching when max|s_k,i| ≤ band·K_k·dt from "
                                  "then on, K = δ/ε", 100.0),
        "reaching_slack": number(3.0, "dt", "allowed excess of measured reaching over the "
                                 "closed form (plus record_every − 1: reaching is seen at the "
                                 "recorded samples)", low=0.0, high=1000.0),
        "reaching_drift": positive(0.05, "", "sampled loop: allowed shift of the measured "
                                   "reaching time from the closed form, relative to it", 1.0),
        "min_distance": number(0.0, "m", "required minimum inter-robot distance", low=0.0,
                               high=MAX_COORDINATE),
        "max_torque": positive(None, "N m", "required peak |τ| bound (optional)"),
        "separation": number(None, "", "required ratio of consecutive levels' sliding-phase "
                             "decay rates (check `separation`; optional, absent = no check)",
                             low=1.0, high=1e6),
        "initial_states": integer(1, "starts", "verify from this many seeded starts (seeds "
                                  "seed, seed+1, … of [simulation.initial]) and report the worst "
                                  "case of each figure", low=1, high=64),
        "shape_tolerance": positive(None, "m", "with a potential: how far the potential may "
                                    "hold a robot from its slot (relative to the team centroid) "
                                    "at t_final, check `potential-shape` (default 5 % of the "
                                    "smallest distance between two formation slots)",
                                    MAX_COORDINATE),
        "plant": choice("lagrangian", "the plant verify integrates: Petal's rigid-body "
                        "Lagrangian (rolling without slip), or the MuJoCo physics engine with "
                        "wheel contact and friction (`pip install 'petal[mujoco]'`, "
                        "docs/crosscheck.md)", "lagrangian", "mujoco"),
        "require_traction": flag(False, "make `traction` a required check (by default it is "
                                 "reported, informational: docs/crosscheck.md says why)"),
        "checks": composite("non-empty list of check names", None, "",
                            "checks required on top of every check that applies (an "
                            "informational one such as `potential-push-margin` becomes "
                            "required); a design cannot make a check informational: only "
                            "`petal verify --only-checks/--skip-check` narrows, never below the "
                            "safety checks"),
    },
    "potential": {
        "enabled": flag(True, "false keeps the section but switches the term off "
                        "(`--set potential.enabled=false`)"),
        "b": positive(REQUIRED, "1/s", "repulsion gain: f_i = Σ_j b (p_i − p_j) "
                      "exp(−‖p_i − p_j‖²/c)"),
        "c": positive(REQUIRED, "m²", "repulsion range: largest push b√(c/2)e^(−1/2) at "
                      "distance √(c/2)"),
        "cutoff": positive(None, "m", "smooth cut-off radius r_c: f × (1 − r²/r_c²)³ inside "
                           "r_c, 0 outside; the generated C then visits only the pairs within "
                           "r_c (grid neighbour search, O(n·k) per step)"),
        "levels": composite("list of level names", None, "", "levels whose surfaces carry "
                            "F_pot,k (default: all, as the paper)"),
        "mode": choice("exact", "exact: u_eq carries dF_pot/dt (AD); robust: it does not, and "
                       "verify checks δ_k/ε_k > max‖dF_pot,k/dt‖∞ + γ", "exact", "robust"),
        "margin": number(0.0, "m/s²", "γ of the robust mode's reaching condition", low=0.0),
    },
    "safety": {
        "method": choice("none", "cbf: the barrier filter on the law's output (docs/safety.md)",
                         "none", "cbf"),
        "distance": positive(None, "m", "D_s between controlled points (r_i + r_j + 0.02)", 1e6),
        "max_acceleration": positive(None, "m/s²", "a_max of the braking barrier (default half "
                                     "robot.max_torque's reach in every direction, ≤ 1)", 1e6),
        "gain": positive(None, "s/m², 1/s", "γ of ḣ ≥ −γ h³ (torque, default 1000: acts near the "
                         "braking bound) or of ḣ ≥ −γ h (velocity interfaces, default 3)", 1e6),
        "neighbors": composite("int k or float radius", None, "robots or m", "k nearest, or all "
                               "within it (default min(n − 1, 32))", low=0.0, open_low=True,
                               high=1e6),
        "deadlock_resolution": flag(True, "turn a pair the filter blocks head-on (docs/safety.md)"),
        "deadlock_angle": positive(1.2, "rad", "φ of that turn, ½ sin φ ‖Δ‖", 3.14159),
        "iterations": integer(16, "sweeps", "the velocity filter's Hildreth sweeps (the "
                              "acceleration filter solves exactly)", low=1, high=1000),
        "boundary": composite("[x_min, x_max, y_min, y_max]", None, "m", "arena the robots' discs "
                              "stay in (check `boundary`)", low=-MAX_COORDINATE, high=1e6),
    },
    "verify.uncertainty": {
        "mass": _relative("mass"),
        "inertia": _relative("I"),
        "offset": _relative("d"),
        "axle": _relative("R"),
        "wheel_radius": _relative("r"),
        "seed": integer(0, "", "signs of the perturbation per robot (random ±)"),
    },
    "network": NETWORK_KEYS,
    "target": {
        "clock_hz": positive(168e6, "Hz", "clock of the microcontroller the control call is "
                             "budgeted on (default: an STM32F4-class Cortex-M4F)", 1e10),
        "max_load": positive(0.5, "", "largest share of one control period a control call may "
                             "take (`petal target-check` fails `control-period-budget` above "
                             "it): QEMU counts instructions, a lower bound of cycles (flash "
                             "wait states, divides, libm cost more), and the core also senses, "
                             "estimates and communicates", 1.0),
    },
    "certificate": {
        **{name: number(0.0, "relative", f"the interval certificate covers a plant {name} "
                        "within ± this fraction of the model's (docs/verdicts.md)", low=0.0,
                        high=MAX_UNCERTAINTY)
           for name in ("mass", "inertia", "offset", "axle", "wheel_radius")},
        "turn_rate": composite("[lo, hi]", REQUIRED, "rad/s", "turn rates θ̇ the interval "
                               "certificate covers (every heading is covered: the mismatch is "
                               "rotation-equivariant, proved)",
                               low=-MAX_COORDINATE, high=MAX_COORDINATE),
        "speed": composite("[lo, hi]", REQUIRED, "m/s", "forward speeds v it covers",
                           low=-MAX_COORDINATE, high=MAX_COORDINATE),
        "acceleration": positive(REQUIRED, "m/s²", "bound on each component of every robot's "
                                 "commanded acceleration Φ_M⁻¹ G (an assumption the "
                                 "certificate states)", MAX_GAIN),
        "margin": positive(0.05, "m/s²", "η: the certificate proves K_k − sup|Δ_k| ≥ η on "
                           "every level (a zero margin does not close)", MAX_GAIN),
        "boxes": integer(20_000, "boxes", "branch-and-bound budget: most boxes evaluated",
                         low=1, high=10_000_000),
    },
    "sweep": {
        "runs": integer(100, "runs", "number of runs N of `petal sweep` (`--runs` overrides "
                        "it)", low=1, high=1_000_000),
        "seed": integer(0, "", "seed of the sweep's numpy SeedSequence; run i draws from its "
                        "child i"),
        "batch": integer(25, "runs", "runs per task and per file written; a killed sweep "
                         "loses at most the batches in flight", low=1, high=10_000),
        "start": choice("random", "each run's initial state: drawn per run (\"random\") or "
                        "the design's own [simulation.initial] (\"design\": only the varied "
                        "keys differ, e.g. network.seed)", "random", "design"),
    },
}

# Sections that may be left out even though some of their keys are required when present.
OPTIONAL_SECTIONS = {"potential", "certificate"}

# Tables whose keys are names chosen by the user, each mapping to a value of the given form.
FREE_TABLES = {
    "topology.custom": "node name (\"root\", \"1\", \"1.2\", …) -> list of coefficient rows",
    "robot.overrides": "robot number (1-based, as a string key) -> table of [robot] keys",
    "sweep.vary": "dotted design key -> `{uniform = [lo, hi]}`, `{normal = [mean, std]}`, "
                  "`{choice = [a, b, …]}` or a list `[a, b, …]` (run i takes element i mod "
                  "length): scalar keys such as `gains.delta`, `simulation.dt`, or "
                  "`plant.mass`, `plant.inertia`, `plant.offset`, `plant.axle`, "
                  "`plant.wheel_radius` (relative error of the simulated robot, drawn per "
                  "robot; the controller keeps its model)",
    "requirements": "requirement name -> formula in the temporal logic of docs/verdicts.md, "
                    "e.g. `separation = \"always[0, 20](min_pair_distance >= 0.45)\"`; "
                    "robustness in the signal's unit",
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
    robot_number, _, key = rest.partition(".")
    return head == "robot" and robot_number.isdigit() and key in SCHEMA["robot"]

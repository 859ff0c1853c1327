"""Embedded target: the float controller on an emulated Cortex-M4F, checked against the host.

:func:`build_firmware` compiles the float build of a design (controller, plant model, the
surface s for the check), ``runtime/`` (stepper) and ``runtime/cortex-m4/`` (start-up, linker
script, semihosting, harness) into a firmware ELF for QEMU's ``mps2-an386`` board.
:func:`target_check` runs it under ``qemu-system-arm`` and compares, on states from a simulated
trajectory and random states,

* the target's torques with the double reference evaluated *with the target's own switching
  pattern* σ = sw(s_target) (``Derivation.controller_given_switching``): near the sliding
  surface float may see sgn(s) flip, a jump of 2δ/ε by design, not a rounding error. Both
  sides get the same float-rounded inputs. Bound, per state::

      ‖U_target − U_ref‖∞ ≤ ρ (‖U_eq‖∞ + ‖U_ref − U_eq‖∞) + ‖∂U/∂σ‖∞ Δσ + a

  with ρ = 64 u (u = 2⁻²⁴, float's unit roundoff) and a = 1e-6 N m. U_eq (σ = 0, the
  equivalent control) and the switching part U_ref − U_eq are the pieces that cancel on the
  surface, so rounding scales with their size, not with U's; every torque is a sum of products
  along a chain of at most a few dozen float operations (Φ_M and Φ_M⁻¹ rows, B⁻¹, the gains,
  the potential's pair sums), whose forward error is ≤ γ_m = m u/(1 − m u) of the magnitudes
  summed (Higham, ch. 3): m = 64 covers the chain with room. Δσ is 0 for sgn; for sat/tanh the
  controller's own float s may differ from the reported one by ≲ 64 u (λ‖Z‖∞ + ‖Ż‖∞), so
  Δσ = that / φ. The floor a is the float resolution of a torque near zero;
* a short closed-loop run of the target's stepper (float RK4) with the host's double run from
  the same state: ‖x_target − x_host‖∞ ≤ 4 K u max‖x‖∞ for K steps (worst-case linear growth
  of one rounding per step and state). With ``simulation.control_period`` > 0 both run the
  sampled loop (``petal_simulate_sampled``: one control call per period, torque held; the
  design's delay and position quantum, no noise) over whole periods. The run is short
  (0.05 s): in the reaching phase sgn is
  constant and both runs switch alike; a level that already slides chatters within K_k·dt of
  its surface in both runs, a difference of O(K_k dt²) per step, far below the tolerance.

A super-twisting design (``gains.switching`` "super-twisting" or "implicit-super-twisting")
has an integral state v (2n, docs/c-abi.md) that is an input and an output of every call: each
test vector carries a v (:func:`sample_states`) and the target reports v_{j+1}. The reference is
then the double law with the target's own reaching term u = u(s_target, v)
(:func:`petal.verification.twisting.reaching_terms`; ``controller_given_switching`` takes u in
place of σ, U affine in it) and the σ-sensitivity term becomes Σ_k |∂U/∂u_k| Δu_k
(:func:`twisting_sensitivity`): Δu_k covers the controller's float s against the reported one
(Δs above) and the roundings of u itself. The explicit u_k = −k1 |s_k|^½ sgn(s_k) + v_k is
continuous but not Lipschitz at s = 0: |Δ(|s|^½ sgn s)| ≤ √(2Δs), and ≤ Δs/(2√(|s| − Δs))
away from 0; the implicit u depends on w = s + T v with slope at most 1/T (σ = w/(k2 T²) and
u = −s/T inside |w| ≤ k2 T², r' = 1/(2r + k1 T) outside). v_{j+1} is compared the same way
(:func:`integral_bound`): the explicit v − T k2 sgn(s) may jump by 2 T k2 on a component whose
|s_k| ≤ Δs, the implicit one moves by at most Δw/T. The closed loop carries v from call to call
on both sides (the harness holds the caller's v around the runtime's sampled loop; the host
runs the library's ``StatefulSampledRun``).

It also measures resources: flash (text + rodata + data image), RAM (data + bss), the stack
high-water mark of a control call (stack painting on the target) and the static frame from
``-fstack-usage``, instructions per control call (QEMU ``-icount shift=0``: virtual time counts
instructions; SysTick ticks are calibrated against a loop of known length), and it checks that
the link map has no ``malloc`` and that no software double routine is reachable from the
control call (call graph from ``objdump``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from ..design import Design
from ..expr import start_centroid
from ..verification.bands import switching_values

if TYPE_CHECKING:
    from ..simulation.result import SimulationResult

U_FLOAT = 2.0**-24


RHO = 64 * U_FLOAT      # relative bound, see the module docstring


FLOOR = 1e-6            # N m, absolute floor


RANGE_PERIODS = 100
"""Without a simulated run, random integral states are drawn within ±k2_k T per period over
this many periods of one sign (v moves by at most k2_k T a period)."""


def trajectory_run(design: Design) -> SimulationResult:
    """The host C backend's run of the design over t_final that :func:`sample_states` samples:
    about 1000 records, or every period's start for a design that estimates its velocities
    (the estimator's test rows replay every measurement: :mod:`.differentiator`)."""
    from ..simulation import simulate

    spec = design.simulation
    every = (spec.steps_per_period if spec.sensing.estimated and spec.control_period > 0
             else max(1, int(round(spec.t_final / spec.dt / 1000))))
    return simulate(design, backend="c", record_every=every)


def sample_states(design: Design, n_trajectory: int, n_random: int, seed: int = 0,
                  run: SimulationResult | None = None) -> np.ndarray:
    """Rows [t, X, Xdot, theta, thetadot], rounded to float: ``n_trajectory`` samples of the
    design's simulated run (host C backend, over t_final: reaching and sliding phases) and
    ``n_random`` random states around the formation. A super-twisting design's rows end with
    an integral state v (2n, :func:`integrals_of`): the v the run's controller read in the
    period of the sample, and for the random rows v_k uniform in ±R_k per level,
    R_k = 2 max |v| of the level over the run (at least k2_k T), or k2_k T ·
    :data:`RANGE_PERIODS` without a run. ``run``: the :func:`trajectory_run` to sample (run
    here when None and ``n_trajectory`` > 0)."""
    n = design.n_robots
    rows, integrals = [], []
    if not n_trajectory:
        run = None
    elif run is None:
        run = trajectory_run(design)
    if run is not None:
        idx = np.unique(np.linspace(0, len(run.t) - 1, n_trajectory).astype(int))
        rows += [np.concatenate([[run.t[k]], run.X[k], run.Xdot[k], run.theta[k],
                                 run.thetadot[k]]) for k in idx]
        if design.gains.super_twisting:
            integrals.append(run.integral_at(run.t[idx]))
    rng = np.random.default_rng(seed)
    centre = start_centroid(design.trajectory)
    extent = max(float(np.ptp(design.basis, axis=0).max()), 1.0)
    for _ in range(n_random):
        X = (design.basis + centre + rng.normal(size=(n, 2)) * extent / 4).ravel()
        rows.append(np.concatenate([[rng.uniform(0, design.simulation.t_final)], X,
                                    rng.normal(size=2 * n) * 2, rng.uniform(-np.pi, np.pi, n),
                                    rng.normal(size=n)]))
    if design.gains.super_twisting:   # drawn after the states: the states' draws unchanged
        reach = integral_range(design, None if run is None else run.integral_samples)
        integrals.append(rng.uniform(-1, 1, (n_random, 2 * n)) * reach)
        rows = np.hstack([np.array(rows), np.concatenate(integrals)])
    return np.asarray(np.array(rows, np.float32), np.float64)


def integral_range(design: Design, seen: np.ndarray | None) -> np.ndarray:
    """R_k per component (Z order) of :func:`sample_states`' random integral states."""
    T = design.simulation.control_period
    reach = np.zeros(2 * design.n_robots)
    for level, g in zip(design.topology.levels, design.level_gains(), strict=True):
        sl = level.slice()
        reach[sl] = (g.k2 * T * RANGE_PERIODS if seen is None or not len(seen)
                     else max(2 * float(np.abs(seen[:, sl]).max()), g.k2 * T))
    return reach


def integrals_of(vectors: np.ndarray, n: int) -> np.ndarray:
    """The integral states v (K × 2n) of a super-twisting design's state rows."""
    return vectors[:, 1 + 6 * n:1 + 8 * n]


def switching_of(design: Design, s: np.ndarray) -> np.ndarray:
    """sw(s) of the design's switching function, elementwise (numpy; s in Z order)."""
    implicit = design.gains.switching == "implicit"
    return switching_values(design, s, implicit_layers(design) if implicit else None)


def implicit_layers(design: Design) -> np.ndarray:
    """K_k T per component of s (Z order), the implicit law's layers."""
    return _per_component(design, "reaching_rate") * design.simulation.control_period


def split_vectors(vectors: np.ndarray, n: int) -> tuple[np.ndarray, ...]:
    """(t, X, Xdot, theta, thetadot) of the state rows [t, X, Xdot, theta, thetadot]."""
    return (vectors[:, 0], vectors[:, 1:1 + 2 * n], vectors[:, 1 + 2 * n:1 + 4 * n],
            vectors[:, 1 + 4 * n:1 + 5 * n], vectors[:, 1 + 5 * n:1 + 6 * n])


def reference_commands(design: Design, vectors: np.ndarray,
                       sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(U_ref, scale) per state row: the double law with the switching pattern ``sigma``
    (K × 2n) and the bound's scale ‖U_eq‖∞ + ‖U_ref − U_eq‖∞ (module doc)."""
    n, K = design.n_robots, len(vectors)
    t, X, Xd, th, thd = split_vectors(vectors, n)
    given = design.symbolic.controller_given_switching.map(K)
    args = (t[None, :], X.T, Xd.T, th.T, thd.T)
    U_ref = np.array(given(*args, sigma.T)).T
    U_eq = np.array(given(*args, np.zeros((2 * n, K)))).T
    return U_ref, np.abs(U_eq).max(axis=1) + np.abs(U_ref - U_eq).max(axis=1)


def double_surfaces(design: Design, vectors: np.ndarray) -> np.ndarray:
    """s (K × 2n) of the double law at every state row."""
    t, X, Xd, _, _ = split_vectors(vectors, design.n_robots)
    return np.array(design.symbolic.surfaces.map(len(vectors))(t[None, :], X.T, Xd.T)[2]).T


def switching_jacobians(design: Design, vectors: np.ndarray) -> list[np.ndarray]:
    """∂U/∂σ (2n × 2n) at every state row (at σ = 0: U is affine in σ)."""
    n = design.n_robots
    d = design.symbolic
    args = [ca.SX.sym(nm, sz) for nm, sz in (("t", 1), ("X", 2 * n), ("Xdot", 2 * n),
                                             ("theta", n), ("thetadot", n), ("sigma", 2 * n))]
    jac = ca.Function("dU_dsigma", args, [ca.jacobian(d.controller_given_switching(*args),
                                                      args[-1])])
    return [np.array(jac(v[0], v[1:1 + 2 * n], v[1 + 2 * n:1 + 4 * n], v[1 + 4 * n:1 + 5 * n],
                         v[1 + 5 * n:1 + 6 * n], np.zeros(2 * n))) for v in vectors]


def surface_error(design: Design, vectors: np.ndarray, rho: float = RHO) -> np.ndarray:
    """Δs per state: ρ (λ_max‖Z‖∞ + ‖Ż‖∞), how far a float s may be from the double one."""
    n = design.n_robots
    lam = max(g.lam for g in design.level_gains())
    return np.array([rho * (lam * np.abs(design.cbt.apply(v[1:1 + 2 * n])).max()
                            + np.abs(design.cbt.apply(v[1 + 2 * n:1 + 4 * n])).max())
                     for v in vectors])


def switching_sensitivity(design: Design, vectors: np.ndarray, rho: float = RHO) -> np.ndarray:
    """‖∂U/∂σ‖∞ Δσ per state for sat/tanh, Δσ = ρ (λ_max‖Z‖∞ + ‖Ż‖∞)/φ (module doc)."""
    phi = (float(implicit_layers(design).min()) if design.gains.switching == "implicit"
           else design.gains.boundary_layer)
    ds = surface_error(design, vectors, rho)
    return np.array([np.abs(J).sum(axis=1).max() * d / phi
                     for J, d in zip(switching_jacobians(design, vectors), ds, strict=True)])


def onboard_rho(design: Design) -> float:
    """ρ of the per-robot step (docs/verification.md, "The onboard step on the target"): the
    central chain's 64 roundings plus those the step adds on its way up the tree, at each of
    the D node levels at most 9 per child of the widest node (k_max): 2 for the centroid's
    weighted sum, 3 for the running mean of the shape vectors, 4 for the running means
    backwards (d_l, their mean, the weighted sum). The forward error of a chain of m roundings
    is ≤ γ_m ≈ m u (Higham, ch. 3)."""
    nodes = design.topology.internal_nodes()
    depth = max(len(node.path) for node in nodes) + 1
    widest = max(len(node.children) for node in nodes)
    return (64 + 9 * depth * widest) * U_FLOAT


def flip_allowance(design: Design, vectors: np.ndarray, s_double: np.ndarray,
                   rho: float) -> np.ndarray:
    """Per state and U component, what sgn flips may add for the sign law: a component whose
    |s_k| (double) is within the float error Δs of the surface may have the other sign on the
    target, a jump of 2 in σ_k, so 2 Σ_k |∂U/∂σ_k| over those components (0 elsewhere)."""
    ds = surface_error(design, vectors, rho)
    out = []
    for J, s, d in zip(switching_jacobians(design, vectors), s_double, ds, strict=True):
        near = np.abs(s) <= d
        out.append(2 * np.abs(J[:, near]).sum(axis=1))
    return np.array(out)


def _per_component(design: Design, gain: str) -> np.ndarray:
    """A level gain (``"k1"``, ``"k2"``, ``"reaching_rate"``) per component of Z."""
    out = np.zeros(2 * design.n_robots)
    for level, g in zip(design.topology.levels, design.level_gains(), strict=True):
        out[level.slice()] = getattr(g, gain)
    return out


def reaching_error(design: Design, vectors: np.ndarray, s: np.ndarray,
                   rho: float = RHO) -> np.ndarray:
    """Δu (K × 2n): how far a super-twisting controller's float reaching term may be from
    u(s, v) in double at the reported float s (module doc), per state and component."""
    n, T = design.n_robots, design.simulation.control_period
    v = integrals_of(vectors, n)
    k1, k2 = _per_component(design, "k1"), _per_component(design, "k2")
    ds = surface_error(design, vectors, rho)[:, None]
    a = np.abs(s)
    if design.gains.switching == "implicit-super-twisting":
        w = np.abs(s + T * v)
        return ((ds + rho * (a + T * np.abs(v))) / T
                + rho * (np.abs(v) + T * k2 + k1 * np.sqrt(w)))
    away = a > ds   # the interval |s| ± Δs does not reach 0: the slope of √ there
    slope = np.where(away, ds / (2 * np.sqrt(np.where(away, a - ds, 1.0))), np.inf)
    return k1 * np.minimum(np.sqrt(2 * ds), slope) + rho * (k1 * np.sqrt(a) + np.abs(v))


def twisting_sensitivity(design: Design, vectors: np.ndarray, s: np.ndarray,
                         rho: float = RHO) -> np.ndarray:
    """max_i Σ_k |∂U_i/∂u_k| Δu_k per state (:func:`reaching_error`; U is affine in u)."""
    du = reaching_error(design, vectors, s, rho)
    return np.array([(np.abs(J) @ d).max()
                     for J, d in zip(switching_jacobians(design, vectors), du, strict=True)])


def integral_bound(design: Design, vectors: np.ndarray, s: np.ndarray,
                   rho: float = RHO) -> np.ndarray:
    """The bound (K × 2n) of |v_{j+1,target} − v_{j+1,ref}|, v_{j+1,ref} the double law's at the
    reported float s (module doc): ρ(|v| + T k2) + a, plus 2 T k2 on an explicit component
    with |s_k| ≤ Δs (its sgn may differ inside the controller), or min(2 T k2, Δw/T) for the
    implicit law."""
    n, T = design.n_robots, design.simulation.control_period
    v = integrals_of(vectors, n)
    k2 = _per_component(design, "k2")
    ds = surface_error(design, vectors, rho)[:, None]
    rounding = rho * (np.abs(v) + T * k2) + FLOOR
    if design.gains.switching == "implicit-super-twisting":
        dw = ds + rho * (np.abs(s) + T * np.abs(v))
        return rounding + np.minimum(2 * T * k2, dw / T)
    return rounding + np.where(np.abs(s) <= ds, 2 * T * k2, 0.0)

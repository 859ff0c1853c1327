"""The laws' comparison of issue 33 on the paper's case (``sarkar-kar-3x3``, dt = 1e-4, C
backend): per switching law and control period T, the quasi-sliding band per level, torque
total variation per second, peak torque and tracking error RMS, with the band's log-log slope
in T per law against its predicted order (O(T) for the explicit first-order laws, O(T²) for
the implicit sign law's drift band and for both super-twisting forms; for the fixed-time law
O(T^(1/(1 − a))), T² at the default a = ½: its period-2 orbit 2s = K T (s^a + s^b)).

Two starts. ``--start paper`` (the default) is the design's own: the seeded random 40 m box,
headings random, at rest. At T = 10 ms every law diverges from it during reaching: the
offset point moves sideways only by turning (ω = v⊥/d, d = 0.1 m), the robots turn at
30–100 rad/s, and a torque held for 10 ms no longer matches the heading it was computed for.
``--start near`` puts every robot within reach of its slot, so that the band can be measured
up to 10 ms: slot ξ_i − ξ̄ + z_cd(0) plus a seeded N(0, (0.5 m)²) offset per coordinate,
headings uniform in [−π, π), at rest (seed 0). ``--mismatch F`` gives the plant F more mass
and inertia than the controller's model (an unknown matched perturbation).

    python scripts/laws_table.py              # the Markdown table (t_final 20 s)
    python scripts/laws_table.py --start near # the same from near the slots, to T = 10 ms
    python scripts/laws_table.py --json F     # and the figures as JSON
    python scripts/laws_table.py --lag 0.005  # the plant with a 5 ms torque lag (actuator_lag)
    python scripts/laws_table.py --mismatch 0.2 --start near   # 20 % more mass and inertia
    python scripts/laws_table.py --check      # a cheap subset whose claims it checks (exit 1)
    python scripts/laws_table.py --law fixed-time   # only these laws' rows (repeatable)

Figures, over the window t ∈ [t_final/2, t_final] (every level has reached by then on this
case): band_k = max_i |s_k,i|; torque TV/s = Σ_j Σ_w |U_w,j+1 − U_w,j| / (2n · window), the
mean per wheel; peak = max |U| over the whole run; tracking RMS = the RMS over the window and
the robots of ‖p_i − p_i,d(t)‖, p_d = Φ_M⁻¹ Z_d. ``--check`` runs from the near start,
t_final = 3 s (window [1.5, 3] s, the intra and inter levels) at T = 0.5, 2 and 10 ms for
sign, super-twisting and implicit-super-twisting and requires: both super-twisting slopes
within a factor 1.5 of 2, the sign law's within a factor 1.5 of 1, and the implicit
super-twisting torque TV/s at least 10× below the sign law's at every T with a tracking RMS
no larger than the sign law's.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys

import numpy as np

import petal
from petal.apps.cli import load_with_overrides
from petal.design.spec import InitialState
from petal.verification.world import slots

LAWS = ("sign", "sat", "implicit", "super-twisting", "implicit-super-twisting", "fixed-time")
PERIODS = (5e-4, 1e-3, 2e-3, 5e-3, 1e-2)
ORDER = {"sign": 1, "sat": 1, "tanh": 1, "implicit": 2, "super-twisting": 2,
         "implicit-super-twisting": 2, "fixed-time": 2}
CHECK_LAWS = ("sign", "super-twisting", "implicit-super-twisting")
CHECK_PERIODS = (5e-4, 2e-3, 1e-2)
SLOPE_FACTOR = 1.5
TV_RATIO = 10.0
NEAR_SPREAD = 0.5   # m: the near start's offset from the slots (standard deviation)


def near_start(design, seed: int = 0, spread: float = NEAR_SPREAD) -> InitialState:
    """The ``--start near`` state (module doc): slots plus N(0, spread²), random headings, at
    rest."""
    rng = np.random.default_rng(seed)
    n = design.n_robots
    return InitialState(slots(design, np.zeros(1))[0] + spread * rng.standard_normal((n, 2)),
                        rng.uniform(-math.pi, math.pi, n), np.zeros(n), np.zeros(n))


def figures(law: str, period: float, t_final: float, levels: int | None = None,
            lag: float | None = None, start: str = "paper", mismatch: float = 0.0) -> dict:
    """One run's figures (module doc); ``levels`` keeps the first that many levels' bands;
    ``lag`` the plant's ``robot.actuator_lag`` [s] (None: none); ``start`` "paper" or
    "near"; ``mismatch`` the plant's relative excess of mass and inertia."""
    sets = [f"simulation.control_period={period}", f'gains.switching="{law}"',
            f"simulation.t_final={t_final}"] + ([] if lag is None else
                                                [f"robot.actuator_lag={lag}"])
    design = load_with_overrides("sarkar-kar-3x3", sets)
    plant = [dataclasses.replace(r, mass=r.mass * (1 + mismatch),
                                 inertia=r.inertia * (1 + mismatch)) for r in design.robots]
    run = petal.simulate(design, backend="c", plant_robots=plant if mismatch else None,
                         initial=near_start(design) if start == "near" else None)
    row = {"law": law, "period": period, "diverged_at": run.diverged_at}
    if run.diverged_at is not None:
        return row
    start = t_final / 2
    window = run.t >= start
    chosen = design.topology.levels[:levels]
    row["bands"] = {lv.name: float(np.abs(run.s[window][:, lv.slice()]).max()) for lv in chosen}
    t_j, U = run.t_samples, run.applied_samples()
    after = t_j >= start
    steps = np.abs(np.diff(U[after], axis=0))
    row["torque_tv_per_s"] = float(steps.sum() / (U.shape[1] * (t_j[after][-1] - start)))
    row["peak_torque"] = float(np.abs(U).max())
    n = design.n_robots
    error = np.array([np.concatenate(design.cbt.inverse([e[2 * i:2 * i + 2] for i in range(n)]))
                      for e in run.e[window]])
    row["tracking_rms"] = float(np.sqrt(np.mean(
        np.sum(error.reshape(len(error), n, 2) ** 2, axis=2))))
    return row


def slopes(rows: list[dict]) -> dict[str, dict[str, float]]:
    """Per law and level, the least-squares slope of log band against log T over the periods
    that did not diverge (None with fewer than two)."""
    out: dict[str, dict[str, float]] = {}
    for law in dict.fromkeys(r["law"] for r in rows):
        good = [r for r in rows if r["law"] == law and r["diverged_at"] is None]
        if len(good) < 2:
            continue
        out[law] = {name: float(np.polyfit(np.log([r["period"] for r in good]),
                                           np.log([r["bands"][name] for r in good]), 1)[0])
                    for name in good[0]["bands"]}
    return out


def markdown(rows: list[dict], fitted: dict) -> str:
    names = next(list(r["bands"]) for r in rows if "bands" in r)
    head = ("| law | T | " + " | ".join(f"{n} band [m/s]" for n in names)
            + " | torque TV [N m/s per wheel] | peak torque [N m] | tracking RMS [m] |\n|"
            + "---|" * (len(names) + 5))
    lines = [head]
    for r in rows:
        if r["diverged_at"] is not None:
            lines.append(f"| {r['law']} | {1e3 * r['period']:g} ms | "
                         + " | ".join("—" for _ in names)
                         + f" | diverged at {r['diverged_at']:.3g} s | | |")
            continue
        bands = " | ".join(f"{r['bands'][n]:.3g}" for n in names)
        lines.append(f"| {r['law']} | {1e3 * r['period']:g} ms | {bands} | "
                     f"{r['torque_tv_per_s']:.4g} | {r['peak_torque']:.4g} | "
                     f"{r['tracking_rms']:.3g} |")
    lines += ["", "| law | predicted order | " + " | ".join(f"{n} slope" for n in names)
              + " |", "|---|---|" + "---|" * len(names)]
    for law, per in fitted.items():
        lines.append(f"| {law} | T^{ORDER[law]} | "
                     + " | ".join(f"{per[n]:.2f}" for n in names) + " |")
    return "\n".join(lines)


def check(rows: list[dict], fitted: dict) -> list[str]:
    """The claims ``--check`` requires (module doc): the failures, one line each."""
    failures = []
    for law, per in fitted.items():
        want = ORDER[law]
        for name, slope in per.items():
            if not want / SLOPE_FACTOR <= slope <= want * SLOPE_FACTOR:
                failures.append(f"{law} {name}: band slope {slope:.2f}, predicted {want} "
                                f"(within a factor {SLOPE_FACTOR:g})")
    for law in CHECK_LAWS:
        if law not in fitted:
            failures.append(f"{law}: fewer than two periods without divergence")
    by = {(r["law"], r["period"]): r for r in rows if r["diverged_at"] is None}
    for period in CHECK_PERIODS:
        sign, implicit = by.get(("sign", period)), by.get(("implicit-super-twisting", period))
        if not (sign and implicit):
            failures.append(f"T = {period:g} s: sign or implicit super-twisting diverged")
            continue
        if not implicit["torque_tv_per_s"] * TV_RATIO <= sign["torque_tv_per_s"]:
            failures.append(f"T = {period:g} s: implicit super-twisting torque TV/s "
                            f"{implicit['torque_tv_per_s']:.3g} not {TV_RATIO:g}x below the "
                            f"sign law's {sign['torque_tv_per_s']:.3g}")
        if not implicit["tracking_rms"] <= sign["tracking_rms"]:
            failures.append(f"T = {period:g} s: implicit super-twisting tracking RMS "
                            f"{implicit['tracking_rms']:.3g} m above the sign law's "
                            f"{sign['tracking_rms']:.3g} m")
    return failures


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", metavar="FILE")
    p.add_argument("--check", action="store_true", help="the cheap subset, checked")
    p.add_argument("--lag", type=float, default=None, metavar="S",
                   help="robot.actuator_lag of the plant [s] (not with --check)")
    p.add_argument("--law", action="append", choices=LAWS, help="only this law (repeatable)")
    p.add_argument("--start", choices=("paper", "near"), default="paper",
                   help="the design's random start, or near the slots (module doc)")
    p.add_argument("--mismatch", type=float, default=0.0, metavar="F",
                   help="the plant's relative excess of mass and inertia (not with --check)")
    args = p.parse_args(argv)
    if not (math.isfinite(args.mismatch) and -0.5 < args.mismatch < 10):
        p.error(f"--mismatch: expected a fraction in (-0.5, 10), got {args.mismatch}")
    laws, periods = (CHECK_LAWS, CHECK_PERIODS) if args.check else (LAWS, PERIODS)
    if args.law and not args.check:
        laws = tuple(args.law)
    t_final, levels = (3.0, 2) if args.check else (20.0, None)
    start = "near" if args.check else args.start
    rows = []
    for law in laws:
        for period in periods:
            print(f"laws_table: {law} at T = {period:g} s", file=sys.stderr, flush=True)
            rows.append(figures(law, period, t_final, levels, None if args.check
                                else args.lag, start, 0.0 if args.check else args.mismatch))
    fitted = slopes(rows)
    print(markdown(rows, fitted))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"rows": rows, "slopes": fitted}, fh, indent=2)
    if args.check:
        failures = check(rows, fitted)
        for line in failures:
            print(f"laws_table: FAILED: {line}", file=sys.stderr)
        return 1 if failures else 0
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

"""What the onboard team's network adds (docs/c-abi.md, "The onboard team in closed loop"):
the ``network`` object of ``petal verify``'s report (:func:`network_report`) and what
``petal simulate`` prints for a design with ``[network]`` (:func:`network_figures`), from the
runs of :mod:`.onboard` against the ideal network from the same start."""

from __future__ import annotations

import json
from collections import OrderedDict
from dataclasses import asdict

import numpy as np

from ..design import Design
from .onboard import run_team, shape_error, simulate_onboard
from .result import SimulationResult
from .wheel_loop import verified_plant


def network_report(design: Design, run: SimulationResult) -> dict:
    """The report's ``network`` object (docs/c-abi.md): the network's settings, per robot
    (1-based) ``age_mean``, ``age_max`` (s) and ``safe_policy_periods``, and the formation
    error (:func:`shape_error`) the network adds against the ideal network (its
    :meth:`~petal.design.network.NetworkSettings.ideal_counterpart`, the same start and plant):
    the largest excess over the run and the excess at its end."""
    meta, net = run.meta["network"], design.network
    ideal = _ideal_run(design, run)
    k = len(ideal.record_times)
    figures = added_formation_error(design, run.t[:-1] if len(run.t) > k else run.t,
                                    run.X[:-1] if len(run.t) > k else run.X,
                                    ideal.record_times, ideal.records["X"])
    robots = robot_figures(meta["age_mean"], meta["age_max"], meta["safe_policy_periods"])
    summary = (f"Network ({'ideal' if net.ideal else 'not ideal'}): "
               f"information up to {_worst(meta['age_max']):.3g} s old, "
               f"{int(np.sum(meta['safe_policy_periods']))} safe-policy steps over the team; "
               f"the network adds {_text(figures['added_formation_error_max'])} m of "
               f"formation error at most ({_text(figures['added_formation_error_final'])} m at "
               "the end) against the ideal network")
    return {"settings": {k: (list(v) if isinstance(v, tuple) else v)
                         for k, v in asdict(net).items()},
            "ideal": net.ideal, "synchronous": net.synchronous, "events": meta["events"],
            "robots": robots, **figures, "summary": summary}


_IDEAL_RUNS: OrderedDict = OrderedDict()
IDEAL_RUNS_KEPT = 4
"""Ideal-network runs remembered (an envelope's trials differ in the network only: each
trial's report measures against the same ideal run, which costs more than the trial's own,
every robot hearing every teammate every period)."""


def _ideal_run(design: Design, run: SimulationResult):
    """The onboard team over ``design``'s ideal counterpart network from ``run``'s start, plant
    and recording, computed once per distinct design (without its network), network, plant,
    start, t_final, record_every and dt (:data:`IDEAL_RUNS_KEPT` of them kept)."""
    meta, net = run.meta["network"], design.network
    ideal_net, robots = net.ideal_counterpart(), tuple(run.plant_robots)
    rest = {k: v for k, v in design.source.items() if k != "network"}
    key = (json.dumps(rest, sort_keys=True, default=str), repr(ideal_net), repr(robots),
           np.asarray(meta["x0"], float).tobytes(), meta["t_final"], meta["record_every"],
           run.dt)
    if key in _IDEAL_RUNS:
        _IDEAL_RUNS.move_to_end(key)
        return _IDEAL_RUNS[key]
    ideal = run_team(design, verified_plant(design, robots), meta["x0"], ideal_net,
                     t_final=meta["t_final"], record_every=meta["record_every"], dt=run.dt)
    _IDEAL_RUNS[key] = ideal
    while len(_IDEAL_RUNS) > IDEAL_RUNS_KEPT:
        _IDEAL_RUNS.popitem(last=False)
    return ideal


def _worst(values) -> float:
    finite = np.asarray(values, float)[np.isfinite(values)]
    return float(finite.max()) if finite.size else float("nan")


def _text(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.3g}"


def network_figures(design: Design, t_final: float | None = None) -> dict:
    """What ``petal simulate`` prints for a design with ``[network]``: the onboard run over
    it, per robot (1-based) the ages of the information it acted on and its safe-policy
    periods, and the formation error the network adds against the ideal network (the largest
    excess over the run, and at the end)."""
    run = simulate_onboard(design, design.network, t_final)
    ideal = simulate_onboard(design, design.network.ideal_counterpart(), t_final)
    figures = added_formation_error(design, run.t, run.X, ideal.t, ideal.X)
    end = design.simulation.t_final if t_final is None else t_final   # the run's end
    return {"design": design.name, "t_final": float(end if run.diverged_at is None else
                                                    run.diverged_at),
            "control_period": design.simulation.control_period, "diverged_at": run.diverged_at,
            "formation_error_final": figures["formation_error_final"],
            "ideal_formation_error_final": figures["ideal_formation_error_final"],
            "network": {"robots": robot_figures(run.age_mean, run.age_max,
                                                run.safe_policy_periods),
                        "added_formation_error_max": figures["added_formation_error_max"],
                        "added_formation_error_final": figures["added_formation_error_final"]}}


def robot_figures(age_mean, age_max, safe) -> list[dict]:
    """Per robot (1-based ``robot``) its ages (s; None: it never heard every teammate) and
    safe-policy periods."""
    return [{"robot": i + 1, "age_mean": _finite(age_mean[i]), "age_max": _finite(age_max[i]),
             "safe_policy_periods": int(safe[i])} for i in range(len(safe))]


def _finite(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


def added_formation_error(design: Design, t: np.ndarray, X: np.ndarray, t_ideal: np.ndarray,
                          X_ideal: np.ndarray) -> dict:
    """The formation error (:func:`shape_error`) a run at ``t`` adds against the ideal
    network's at ``t_ideal``, compared at their common times: the largest excess over the run
    and the excess at its end."""
    k = min(len(t), len(t_ideal))
    if k == 0:
        return dict.fromkeys(("formation_error_final", "ideal_formation_error_final",
                              "added_formation_error_max", "added_formation_error_final"))
    if not np.allclose(t[:k], t_ideal[:k], rtol=0, atol=1e-9 * max(1.0, float(t[k - 1]))):
        # asynchronous clocks: the ideal run's error at the run's times (held between samples)
        idx = np.clip(np.searchsorted(t_ideal, t + 1e-12, side="right") - 1, 0,
                      len(t_ideal) - 1)
        X_ideal, k = X_ideal[idx], len(t)
    err, ideal = shape_error(design, X[:k]), shape_error(design, X_ideal[:k])
    added = err - ideal
    return {"formation_error_final": float(err[-1]),
            "ideal_formation_error_final": float(ideal[-1]),
            "added_formation_error_max": float(added.max()),
            "added_formation_error_final": float(added[-1])}

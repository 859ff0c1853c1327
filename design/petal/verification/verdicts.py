"""Verdict classes (docs/verdicts.md): what a CI log may conclude from a check, a requirement
or a certificate, kept apart.

* ``proved``: holds for every state of a stated set, under stated assumptions (a certificate);
* ``falsified``: a counterexample was found, and the entry says how to replay it;
* ``tested``: held on n runs with no failure; the entry gives n and the 95 % Wilson upper
  bound on the failure rate (what n clean runs can show: about 3.84/n);
* ``untested``: neither (not evaluated, e.g. a horizon longer than the run, or a proof that
  did not close and found no counterexample).

A verdict is a plain dict (it goes to JSON as is): ``verdict`` plus the fields of its class.
"""

from __future__ import annotations

import math
import shlex
from collections.abc import Sequence

VERDICTS = ("proved", "falsified", "tested", "untested")
Z95 = 1.96
"""The normal quantile of a two-sided 95 % interval."""


def wilson_interval(failed: int, runs: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a proportion ``failed / runs`` (clipped to [0, 1])."""
    if runs <= 0:
        return 0.0, 1.0
    p = failed / runs
    z2 = z * z
    centre = p + z2 / (2 * runs)
    half = z * math.sqrt(p * (1 - p) / runs + z2 / (4 * runs * runs))
    scale = 1 + z2 / runs
    lo = 0.0 if failed == 0 else max(0.0, (centre - half) / scale)
    hi = 1.0 if failed == runs else min(1.0, (centre + half) / scale)
    return lo, hi


def wilson_upper(failures: int, runs: int) -> float:
    """The upper end of the 95 % Wilson interval of ``failures / runs``."""
    return wilson_interval(failures, runs)[1]


def from_runs(runs: int, failures: int, replay: str | None = None,
              seed: int | None = None) -> dict:
    """``tested`` (no failure in ``runs``) or ``falsified`` (with the replay command and the
    seed of the first failing run); ``untested`` when no run was evaluated."""
    if runs <= 0:
        return {"verdict": "untested", "runs": 0}
    out = {"verdict": "falsified" if failures else "tested", "runs": runs,
           "failures": failures, "failure_rate_upper95": wilson_upper(failures, runs)}
    if failures:
        out["replay"] = replay
        out["seed"] = seed
    return out


def replay_commands(prefix: str, seeds: Sequence[int], box: tuple[float, float] | None
                    ) -> list[str]:
    """The command replaying each start of a verify run: ``prefix`` (``petal verify DESIGN
    [--set …]``) alone for one start; for several, start k's seed and box set and one start
    verified (``box`` None: the design's own box)."""
    if len(seeds) <= 1:
        return [prefix] * len(seeds)
    out = []
    for seed in seeds:
        extra = [f"simulation.initial.seed={seed}", "verify.initial_states=1"]
        if box is not None:
            extra.append(f"simulation.initial.box=[{box[0]!r}, {box[1]!r}]")
        out.append(prefix + "".join(f" --set {shlex.quote(e)}" for e in extra))
    return out


def verify_command(args) -> str:
    """The ``petal verify`` command as typed (design, --set, --t-final, --sweep-run of the
    parsed ``args``), to which a falsified verdict adds its start."""
    words = ["petal", "verify", args.design]
    for item in args.set:
        words += ["--set", item]
    if args.t_final is not None:
        words += ["--t-final", repr(args.t_final)]
    if args.sweep_run:
        words += ["--sweep-run", *args.sweep_run]
    return shlex.join(words)


def describe(entry: dict) -> str:
    """One line for a report: ``tested (9 runs, 0 failures, rate ≤ 0.30 at 95 %)``, …"""
    verdict = entry["verdict"]
    if verdict == "tested":
        return (f"tested ({entry['runs']} run{'s' if entry['runs'] != 1 else ''}, 0 failures, "
                f"failure rate ≤ {entry['failure_rate_upper95']:.3g} at 95 %)")
    if verdict == "falsified":
        how = f"; replay: {entry['replay']}" if entry.get("replay") else ""
        runs = (f" ({entry['failures']} of {entry['runs']} runs)" if "runs" in entry else "")
        return f"falsified{runs}{how}"
    if verdict == "proved":
        return "proved, assuming: " + "; ".join(entry.get("assumptions", []))
    return "untested" + (f" ({entry['note']})" if entry.get("note") else "")


def counts(entries: Sequence[dict]) -> dict[str, int]:
    """How many entries of each verdict class."""
    return {v: sum(1 for e in entries if e["verdict"] == v) for v in VERDICTS}

"""What one robot's controller costs on the Cortex-M4F (``petal resources --onboard``): the
per-robot step's flash (code and the team's tables apart), RAM (its state: inbox and the team
it acts on), stack and instructions per step, for the design and for teams of the same shape
at 9, 50 and 200 robots (:func:`scaled_team`), and how the instructions grow with the
teammates a robot hears (:func:`growth`)."""

from __future__ import annotations

import json
import re
import sys
import tempfile
from pathlib import Path

import numpy as np

from .._escape import one_line
from ..design import Design
from .elf import FORBIDDEN, heap_symbols, reachable_functions
from .float_bound import sample_states
from .onboard import WIRE, RobotFirmware, build_robot_firmware, run_robot_firmware
from .toolchain import find_toolchain, run_tool

TEAM_SIZES = (9, 50, 200)
SCALED_SPACING = 4.0
"""m between neighbouring slots of a scaled team's formation grid."""


def group_size(design: Design) -> int:
    """The robots of the design's widest lowest group (a node whose children are robots)."""
    return max(len(node.children) for node in design.topology.internal_nodes()
               if all(ch.is_robot for ch in node.children))


def scaled_team(design: Design, n: int) -> Design:
    """The design with ``n`` robots in groups of :func:`group_size` under the root (the
    remainder a smaller group, a single robot joining the last group), the formation a grid
    :data:`SCALED_SPACING` apart, every other section as the design's but for its values given
    robot by robot (:func:`_drop_per_robot_values`); a custom transform becomes Jacobi (its rows
    are the design's tree's)."""
    g = group_size(design)
    groups = [g] * (n // g) + ([n % g] if n % g else [])
    if len(groups) > 1 and groups[-1] == 1:
        groups = groups[:-2] + [groups[-2] + 1]
    source = json.loads(json.dumps(design.source))
    topology = source.setdefault("topology", {})
    topology["groups"] = groups
    if topology.get("transform") == "custom":
        topology["transform"] = "jacobi"
        topology.pop("custom", None)
    cols = int(np.ceil(np.sqrt(n)))
    source.setdefault("formation", {})["basis"] = [
        [SCALED_SPACING * (j % cols), SCALED_SPACING * (j // cols)] for j in range(n)]
    _drop_per_robot_values(source)
    source["name"] = f"{design.name}-team-{n}"
    return design.rebuild(source)


def _drop_per_robot_values(source: dict) -> None:
    """Remove from ``source`` the values given robot by robot, which a team of another size
    cannot keep: the listed start (a seeded one is kept), the simulated plant's per-robot
    errors, and the network's per-robot lists (loss, clock offsets and drifts)."""
    simulation = source.get("simulation", {})
    if "seed" not in simulation.get("initial", {}):
        simulation.pop("initial", None)   # the default start, drawn for the team's size
    else:
        for key in ("positions", "headings", "speeds", "turn_rates"):
            simulation["initial"].pop(key, None)
    simulation.pop("plant", None)
    for key, value in list(source.get("network", {}).items()):
        if isinstance(value, list):
            del source["network"][key]


def _object_sizes(fw: RobotFirmware) -> dict[str, int]:
    """The step's object file: its code (.text*), constant data (.rodata*) and the team's
    tables among it (the ``static const`` arrays ``<prefix>_<table>``)."""
    obj = fw.folder / f"{fw.prefix}_robot.o"
    text = run_tool([fw.toolchain.size, "-A", str(obj)])
    code = rodata = 0
    for line in text.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[1].isdigit():
            code += int(parts[1]) if parts[0].startswith(".text") else 0
            rodata += int(parts[1]) if parts[0].startswith(".rodata") else 0
    tables = 0
    pattern = re.compile(rf"^{re.escape(fw.prefix)}_[a-z_]+$")
    for line in run_tool([fw.toolchain.nm, "-S", str(obj)]).splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[2] in "rR" and pattern.match(parts[3]):
            tables += int(parts[1], 16)
    return {"code_bytes": code, "rodata_bytes": rodata, "table_bytes": tables}


def robot_resources(design: Design, n_states: int = 3, folder: str | Path | None = None
                    ) -> dict:
    """One team's figures: the first, a middle and the last robot stepped on ``n_states``
    random states with a full inbox."""
    tc = find_toolchain()
    vectors = sample_states(design, 0, n_states)
    n = design.n_robots
    numbers = tuple(sorted({1, n // 2 + 1, n}))
    spec = design.potential
    pair_loop = ("none" if spec is None else "all pairs" if spec.cutoff is None
                 else "grid")   # the step's repulsion sum (codegen.onboard_c.pair_loop)
    with tempfile.TemporaryDirectory(prefix="petal-robot-resources-") as scratch:
        fw = build_robot_firmware(design, Path(folder) if folder else Path(scratch) / "fw",
                                  vectors, numbers, tc)
        out = run_robot_firmware(fw)
        sizes = _object_sizes(fw)
        heap = heap_symbols(fw)
        reach = reachable_functions(fw, f"{fw.prefix}_robot_step")
    return {"design": design.name, "robots": n, "teammates_heard": n - 1,
            **sizes, "flash_bytes": sizes["code_bytes"] + sizes["rodata_bytes"],
            "ram_bytes": out.robot_bytes, "inbox_bytes": out.inbox_bytes,
            "stack_bytes_measured": out.stack_bytes,
            "instructions_per_step": float(out.step_instructions.mean()),
            "instructions_max": float(out.step_instructions.max()),
            "inbox_instructions": float(out.inbox_instructions.mean()),
            "message_bytes": WIRE.size, "pair_loop": pair_loop,
            "pairs_per_step": n * (n - 1) // 2 if pair_loop == "all pairs" else 0,
            "return_codes": sorted({int(c) for c in out.rc.ravel()}), "heap_symbols": heap,
            "reachable_from_step": sorted(reach),
            "double_routines_reachable": sorted(f for f in reach if f in FORBIDDEN)}


def growth(rows: list[dict]) -> dict:
    """Instructions per step against teammates heard: the least-squares line a + b (n − 1)
    over the teams, its largest relative residual, and the slopes between consecutive teams
    (linear growth: equal slopes; quadratic: the slope grows with the team)."""
    heard = np.array([r["teammates_heard"] for r in rows], float)
    cost = np.array([r["instructions_max"] for r in rows], float)
    b, a = np.polyfit(heard, cost, 1)
    slopes = np.diff(cost) / np.diff(heard)
    return {"per_teammate": float(b), "fixed": float(a),
            "max_relative_residual": float(np.abs(a + b * heard - cost).max() / cost.max()),
            "slopes": slopes.tolist(),
            "slope_ratio": float(slopes[-1] / slopes[0]) if len(slopes) > 1 else 1.0}


def onboard_resources(design: Design, sizes: tuple[int, ...] | None = None,
                      progress: bool = False) -> dict:
    """``petal resources --onboard``'s figures: the design's team and the scaled teams
    (default :data:`TEAM_SIZES`), the code's spread over the scaled teams and the instructions'
    growth."""
    from ..law.onboard import check_onboard

    check_onboard(design)

    def say(what: str) -> None:
        if progress:
            print(f"resources --onboard {one_line(design.name)}: {what}", file=sys.stderr,
                  flush=True)

    say(f"the design's team ({design.n_robots} robots) on qemu-system-arm")
    own = robot_resources(design)
    teams = []
    for n in TEAM_SIZES if sizes is None else sizes:
        say(f"a team of {n} in groups of {group_size(design)}")
        teams.append(robot_resources(scaled_team(design, n)))
    code = [r["code_bytes"] for r in teams]
    return {"design": design.name, "robots": design.n_robots, "robot": own,
            "group_size": group_size(design), "teams": teams,
            "code_spread": max(code) / min(code) - 1, "growth": growth(teams)}


def onboard_table(results: list[dict]) -> str:
    """The Markdown table of :func:`onboard_resources` results (a ``label`` key names the row
    when present), a line per team: the design's own, then the scaled ones."""
    head = ("| design | team | robots | code (.text) | team tables | flash | RAM: state (its "
            "inbox) | stack per step | instructions per step (mean / max) | inbox receives |\n"
            "|---|---|---|---|---|---|---|---|---|---|")
    body = []
    for res in results:
        name = one_line(res.get("label", res["design"]))
        for team, r in [("the design's", res["robot"]),
                        *((f"groups of {res['group_size']}", t) for t in res["teams"])]:
            body.append(f"| `{name}` | {team} | {r['robots']} | {r['code_bytes']:,} B | "
                        f"{r['table_bytes']:,} B | {r['flash_bytes']:,} B | "
                        f"{r['ram_bytes']:,} B ({r['inbox_bytes']:,} B) | "
                        f"{r['stack_bytes_measured']:,} B | "
                        f"{r['instructions_per_step']:,.0f} / {r['instructions_max']:,.0f} | "
                        f"{r['inbox_instructions']:,.0f} |")
    return "\n".join([head, *body])

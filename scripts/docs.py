"""Write the generated parts of the user guide: the design-file reference (from
petal.design.schema), the CLI reference (from petal.apps.cli's parser) and README's measured M4F
figures (from docs/resources.json, docs/target-check.json and docs/onboard-resources.json,
which `python scripts/figures.py --resources`, `--target-check` and `--onboard-resources`
measure).

    python scripts/docs.py          # rewrite docs/design-file.md, docs/cli.md, README's blocks
    python scripts/docs.py --check  # exit 1 if they are stale (what the test does)

README's generated text sits between ``<!-- generated: NAME -->`` and ``<!-- /generated -->``.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

from petal.apps.cli import build_parser
from petal.design.schema import FREE_TABLES, OPTIONAL_SECTIONS, REQUIRED, SCHEMA

DOCS = Path(__file__).resolve().parents[1] / "docs"
README = DOCS.parent / "README.md"
RESOURCES = DOCS / "resources.json"
TARGET_CHECK = DOCS / "target-check.json"
ONBOARD_RESOURCES = DOCS / "onboard-resources.json"
BLOCK = re.compile(r"<!-- generated: (?P<name>[a-z0-9-]+) -->(?P<body>.*?)<!-- /generated -->",
                   re.S)
#: The designs of README's resource table, in its order (labels of docs/resources.json).
RESOURCE_TABLE = ("sarkar-kar-3x3", "petal-flower", "sarkar-kar-3x3-avoid", "crossing-groups")

DESIGN_INTRO = """# Design-file reference

A design is a TOML file (or a built-in preset, `petal.preset_names()`). Every key Petal reads
is listed here with its type, default and unit. An unknown key is an error that names the key,
and so is a missing required one: `petal` exits with code 2 and one line on stderr.
Trajectory expressions are parsed with a whitelist (numbers, `t`, `pi`, `+ - * / ^ **`,
`sin cos tan exp log sqrt abs tanh`). They are never evaluated as Python.
The same structure can be built in code with `petal.new_design(name, groups, basis,
centroid, gains={...}, ...)` and written back with `design.save(path)`.

*Generated from `petal/design/schema.py` by `python scripts/docs.py`; a test checks it is fresh and
lists exactly the loader's keys.*
"""

CLI_INTRO = """# Command-line reference

`petal <command> …`. Exit codes, for every command: **0** success (for `verify` and
`target-check`: every required check holds), **1** a check failed, **2** bad input or a
missing tool (one line on stderr naming the key, robot, value or tool, never a traceback;
nothing half-written on disk), **3** an internal error (one line naming the command;
`petal --debug <command> …` prints the traceback as well). Long runs report progress on stderr
(`--quiet` silences it).

*Generated from `petal/apps/cli.py` by `python scripts/docs.py`; a test checks it is fresh.*
"""


def _default(key) -> str:
    if key.default is REQUIRED:
        return "**required**"
    if key.default is None:
        return "—"
    if isinstance(key.default, bool):
        return "`true`" if key.default else "`false`"
    if isinstance(key.default, str):
        return f'`"{key.default}"`'
    return f"`{key.default!r}`"


def design_file() -> str:
    out = [DESIGN_INTRO]
    for section, table in SCHEMA.items():
        title = "top level" if not section else f"[{section}]"
        note = " (optional section)" if section in OPTIONAL_SECTIONS else ""
        out += [f"## {title}{note}", "", "| key | type | default | unit | meaning |",
                "|---|---|---|---|---|"]
        for name, key in table.items():
            dotted = f"{section}.{name}" if section else name
            cells = [f"`{dotted}`", key.kind, _default(key), key.unit or "—", key.doc]
            out.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
        out.append("")
    out += ["## Free tables", "", "| table | form |", "|---|---|"]
    out += [f"| `{name}` | {form} |" for name, form in FREE_TABLES.items()]
    return "\n".join(out) + "\n"


def cli() -> str:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    helps = {c.dest: c.help for c in sub._choices_actions}
    out = [CLI_INTRO]
    for name, p in sub.choices.items():
        out += [f"## `petal {name}`", "", helps.get(name, "") + ".", "",
                "```", p.format_usage().replace("usage: ", "").strip(), "```", "",
                "| argument | meaning | default |", "|---|---|---|"]
        for action in p._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            flag = ", ".join(action.option_strings) or action.dest
            default = "" if action.default in (None, False, [], argparse.SUPPRESS) else \
                f"`{action.default}`"
            choices = f" (one of {', '.join(map(str, action.choices))})" if action.choices \
                else ""
            out.append(f"| `{flag}` | {(action.help or '').replace('|', '/')}{choices} | "
                       f"{default} |")
        out.append("")
    return "\n".join(out)


def resource_blocks(figures: dict) -> dict[str, str]:
    """README's generated resource text, by block name, from docs/resources.json."""
    from petal.target import markdown_table

    rows = {entry["label"]: entry["resources"] for entry in figures["designs"]}
    head_on, implicit = rows["head-on"], rows["sarkar-kar-3x3-implicit-1ms"]
    load = implicit["cpu_load"]
    return {
        "resources-table": "\n" + markdown_table([rows[k] for k in RESOURCE_TABLE]) + "\n",
        "resources-head-on": (
            f"{head_on['flash_bytes']:,} B of flash, {head_on['ram_bytes']:,} B of RAM, "
            f"{head_on['stack_bytes_measured']:,} B of stack per control call, "
            f"{head_on['instructions_per_call']:,.0f} instructions per call, "
            f"{'no heap' if not head_on['heap_symbols'] else 'heap'}."),
        "resources-implicit": (
            f"{implicit['instructions_per_call']:,.0f} instructions per call, "
            f"{100 * load['load']:.2g} % of a {load['clock_hz'] / 1e6:g} MHz STM32F4-class "
            "core."),
        "resources-toolchain": (f"with {figures['toolchain']['gcc']} and "
                                f"{figures['toolchain']['qemu']} (`{figures['command']}`)."),
    }


def _short(value: float, digits: int = 2) -> str:
    """A figure as README writes it: 8.2e-6, 0.051."""
    return f"{value:.{digits}g}".replace("e-0", "e-").replace("e+0", "e")


def target_check_blocks(figures: dict) -> dict[str, str]:
    """README's generated target-check text, by block name, from docs/target-check.json."""
    rows = {entry["design"]: entry for entry in figures["designs"]}
    table = ["| preset | states | max ‖ΔU‖∞ | worst error / bound | sgn flips (states) | "
             "closed loop ‖Δx‖∞ (tolerance) |", "|---|---|---|---|---|---|"]
    for name, r in rows.items():
        if name == "head-on":
            continue
        table.append(f"| `{name}` | {r['n_vectors']} | {_short(r['max_error'], 3)} N m | "
                     f"{_short(r['worst_bound_ratio'])} | {r['switching_flips']} "
                     f"({r['states_with_flips']}) | {_short(r['loop_error'])} "
                     f"({_short(r['loop_tolerance'])}) |")
    head_on = rows["head-on"]
    return {"target-check-table": "\n" + "\n".join(table) + "\n",
            "target-check-head-on": (
                f"{'passes' if head_on['passed'] else 'FAILS'}: {head_on['n_vectors']} "
                f"states, worst torque error {_short(head_on['worst_bound_ratio'])} of the "
                f"float bound, and a {head_on['loop_steps']}-step closed loop within "
                f"{_short(head_on['loop_error'])} of the host.")}


def onboard_blocks(figures: dict) -> dict[str, str]:
    """README's generated onboard text, by block name, from docs/onboard-resources.json."""
    from petal.target.onboard_resources import onboard_table

    fits = []
    for entry in figures["designs"]:
        g, teams = entry["growth"], entry["teams"]
        fits.append(f"`{entry['label']}`: the code is the same size within "
                    f"{100 * entry['code_spread']:.2g} %, the instructions per step (max) fit "
                    f"{g['fixed']:,.0f} + {g['per_teammate']:,.0f} (n − 1) with a residual of "
                    f"{100 * g['max_relative_residual']:.2g} %, and the slope from "
                    f"{teams[1]['robots']} to {teams[2]['robots']} robots is "
                    f"{g['slope_ratio']:.3g} times the slope from {teams[0]['robots']} to "
                    f"{teams[1]['robots']}")
    return {"onboard-resources-table": "\n" + onboard_table(figures["designs"]) + "\n",
            "onboard-resources-fit": "; ".join(fits) + "."}


def readme() -> str:
    """README.md with every generated block rewritten from its source (an unknown block name
    or a block missing from README is an error: the figures must land somewhere)."""
    blocks = {**resource_blocks(json.loads(RESOURCES.read_text())),
              **target_check_blocks(json.loads(TARGET_CHECK.read_text())),
              **onboard_blocks(json.loads(ONBOARD_RESOURCES.read_text()))}
    text = README.read_text()
    found = {m.group("name") for m in BLOCK.finditer(text)}
    if found != set(blocks):
        raise SystemExit(f"README.md: generated blocks {sorted(found)} are not "
                         f"{sorted(blocks)}")
    return BLOCK.sub(lambda m: f"<!-- generated: {m.group('name')} -->"
                     f"{blocks[m.group('name')]}<!-- /generated -->", text)


def expected() -> dict[Path, str]:
    return {DOCS / "design-file.md": design_file(), DOCS / "cli.md": cli(), README: readme()}


def main(argv: list[str]) -> int:
    files = expected()
    if "--check" in argv:
        stale = [p for p, text in files.items() if not p.exists() or p.read_text() != text]
        for p in stale:
            print(f"stale: {p.relative_to(DOCS.parent)}")
        return 1 if stale else 0
    for path, text in files.items():
        path.write_text(text)
        print(path.relative_to(DOCS.parent))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

"""Write the generated parts of the user guide: the design-file reference (from petal.schema)
and the CLI reference (from petal.cli's parser).

    python scripts/docs.py          # rewrite docs/design-file.md and docs/cli.md
    python scripts/docs.py --check  # exit 1 if they are stale (what the test does)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from petal.cli import build_parser
from petal.schema import FREE_TABLES, OPTIONAL_SECTIONS, REQUIRED, SCHEMA

DOCS = Path(__file__).resolve().parents[1] / "docs"

DESIGN_INTRO = """# Design-file reference

A design is a TOML file (or a built-in preset, `petal.preset_names()`). Every key Petal reads
is listed here with its type, default and unit. An unknown key is an error that names the key,
and so is a missing required one: `petal` exits with code 2 and one line on stderr.
Trajectory expressions are parsed with a whitelist (numbers, `t`, `pi`, `+ - * / ^ **`,
`sin cos tan exp log sqrt abs tanh`). They are never evaluated as Python.
The same structure can be built in code with `petal.new_design(name, groups, basis,
centroid, gains={...}, ...)` and written back with `design.save(path)`.

*Generated from `petal/schema.py` by `python scripts/docs.py`; a test checks it is fresh and
lists exactly the loader's keys.*
"""

CLI_INTRO = """# Command-line reference

`petal <command> …`. Exit codes, for every command: **0** success (for `verify` and
`target-check`: every required check holds), **1** a check failed, **2** bad input or a
missing tool (one line on stderr naming the key, robot, value or tool, never a traceback;
nothing half-written on disk), **3** an internal error (one line naming the command;
`petal --debug <command> …` prints the traceback as well). Long runs report progress on stderr
(`--quiet` silences it).

*Generated from `petal/cli.py` by `python scripts/docs.py`; a test checks it is fresh.*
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


def expected() -> dict[Path, str]:
    return {DOCS / "design-file.md": design_file(), DOCS / "cli.md": cli()}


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

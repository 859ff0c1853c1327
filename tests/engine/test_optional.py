"""MuJoCo is an optional extra: Petal imports and verifies on its own plant without it, and the
commands that need it say in one line how to install it (exit 2)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
# a Python in which `import mujoco` fails as it does where the extra is not installed
BLOCKED = "import sys; sys.modules['mujoco'] = None; "


def python(code: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT / "design")}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=env, timeout=600)


def test_petal_and_a_verify_on_its_own_plant_do_not_import_mujoco():
    proc = python("import sys, petal\n"
                  "from petal.verification import verify\n"
                  "from petal.apps.cli import build_parser\n"
                  "build_parser()\n"
                  "r = verify(petal.load('sarkar-kar-3x3'), backend='c', t_final=0.5, "
                  "record=False)\n"
                  "assert any(c.name == 'traction' for c in r.checks)\n"
                  "print('mujoco' in sys.modules)")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "False"


def test_without_the_extra_the_engine_commands_say_how_to_install_it():
    for argv in (["crosscheck", "sarkar-kar-3x3-traction"],
                 ["verify", "sarkar-kar-3x3-traction", "--set", 'verify.plant="mujoco"'],
                 ["envelope", "sarkar-kar-3x3-traction", "--friction"]):
        proc = python(BLOCKED + f"from petal.apps.cli import main; sys.exit(main({argv!r}))")
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2, (argv, proc.stderr)
        assert lines[-1] == ("petal: error: the MuJoCo plant needs MuJoCo, which is not "
                             "installed: pip install 'petal[mujoco]'"), argv
        assert "Traceback" not in proc.stderr
        if argv[0] == "crosscheck":   # before any work: that line alone
            assert len(lines) == 1 and not proc.stdout

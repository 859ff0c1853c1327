"""Helpers for the security tests: a small design as text, and the CLI run in-process."""

from __future__ import annotations

import contextlib
import re
import sys

import pytest

from petal.apps.cli import main

SMALL = '''name = "small"
description = "two groups of two"

[topology]
groups = [2, 2]

[formation]
basis = [[0, 0], [1, 0], [5, 0], [6, 0]]

[trajectory]
centroid = ["0.5*t", "0"]

[gains]
epsilon = [0.2, 0.2]

[simulation]
t_final = 0.05
dt = 0.001
'''


def small(**replace: str) -> str:
    """The small design with ``key = value`` lines replaced or appended (``section.key``)."""
    text = SMALL
    for key, value in replace.items():
        section, _, name = key.rpartition(".")
        line = f"{name} = {value}\n"
        if section:
            head = f"[{section}]\n"
            text = (text.replace(head, head + line) if head in text
                    else text + f"\n{head}{line}")
        elif re.search(rf"^{name} = .*$", text, re.M):   # a top-level key: replace its line
            start = re.search(rf"^{name} = .*$", text, re.M)
            text = text[:start.start()] + line.rstrip("\n") + text[start.end():]
        else:
            text = line + text
    return text


@pytest.fixture
def cli(capsys):
    """Run ``petal ARGS`` in-process: (exit code, stdout, stderr); no exception may escape."""
    def run(*args: str) -> tuple[int, str, str]:
        code = main(list(args))
        out = capsys.readouterr()
        return code, out.out, out.err
    return run


def one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("petal: error: "), err
    assert "Traceback" not in err
    return lines[0]


class WorkBudgetExceeded(BaseException):
    """Raised inside the code under test when it made more Python calls than its budget: a
    BaseException, so that the command line's internal-error handler does not turn it into
    exit 3 and the test sees the overrun (and a runaway loop ends instead of hanging)."""


@contextlib.contextmanager
def work_budget(calls: int):
    """Count the Python function calls made inside the block; past ``calls``, abort it.

    Bounded work is asserted in calls, not seconds (a count does not depend on how loaded the
    machine is): ``with work_budget(10**5) as used: ...`` then ``used[0]`` is the count."""
    used = [0]

    def count(frame, event, arg):
        if event == "call":
            used[0] += 1
            if used[0] > calls:
                sys.setprofile(None)
                raise WorkBudgetExceeded(f"more than {calls} Python calls")

    sys.setprofile(count)
    try:
        yield used
    finally:
        sys.setprofile(None)

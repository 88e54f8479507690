"""Helpers every test directory shares (tests/conftest.py puts this folder on ``sys.path``).

One copy of: where the repository is, "skip without an installed tool, but fail under CI", and
running the command line in-process with its exit status, stdout and stderr.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import NoReturn

import pytest

ROOT = Path(__file__).resolve().parent.parent
#: A short carry with a small turn (a plan of about 3.5 s) of the console, run-closed and
#: fault-soak runs.
SHORT_CARRY = ROOT / "tests" / "data" / "short-carry.toml"


def skip_or_fail(message: str) -> NoReturn:
    """Skip the test for a missing tool or package; fail instead when CI is set, because the
    project's set-up (`make system-deps`, the test extra) installs everything the tests use."""
    if os.environ.get("CI"):
        pytest.fail(message)
    pytest.skip(message)


def require_module(name: str) -> None:
    """Skip the test when the Python module NAME cannot be imported; fail instead when CI is set
    (the test extra installs it)."""
    import importlib.util

    if importlib.util.find_spec(name) is None:
        skip_or_fail(f"missing {name} (pip install -e '.[test]')")


def run_cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    """``mobipulator ARGV`` in this process: (exit status, stdout, stderr)."""
    from mobipulator.cli import main

    try:
        code = main(list(argv))
    except SystemExit as exc:  # argparse errors
        code = int(exc.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def one_error_line(err: str, command: str) -> str:
    """The single ``mobipulator COMMAND: error: ...`` line of ``err`` (asserted to be one)."""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"mobipulator {command}: error: "), err
    assert "Traceback" not in err
    return lines[0]


#: The Debian package's browser (``make system-deps``) and the flags every browser test uses.
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def chromium_path() -> str | None:
    if Path(CHROMIUM).exists():
        return CHROMIUM
    return shutil.which("chromium")


#: The wall-clock cap of :func:`work`: only a safety net (a plan bounded by work ends far sooner).
WORK_WALL_CAP_S = 600.0


def work(seconds: float) -> dict[str, float | int]:
    """A planner budget of the work an idle core does in ``seconds`` (``plan(sc, **work(5))``).

    Bounded by work, a plan is the same on any machine and at any load, so a test's answer does
    not depend on how busy CI is; the wall clock stays only as a generous cap.
    """
    from mobipulator.planning.budget import SECONDS_PER_UNIT

    return {"time_budget": WORK_WALL_CAP_S, "work_budget": round(seconds / SECONDS_PER_UNIT)}

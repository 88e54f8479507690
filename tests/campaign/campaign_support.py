"""Helpers of the campaign tests: a small spec, the dependency rule, table comparison."""

from __future__ import annotations

import importlib
import os
import time
from pathlib import Path
from types import ModuleType
from typing import Any

from mobipulator.campaign import WALL_TIME_COLUMNS
from mobipulator.campaign.run import RunTask, run_task
from support import ROOT, skip_or_fail

#: Two scenarios x 4 runs x 2 modes; the start jitter makes every run plan anew.
SMALL_SPEC = """
name = "small"
scenarios = ["{root}/scenarios/a4-carry.toml", "{root}/scenarios/a5-open.toml"]
runs = {runs}
seed = 11
planner = "search"
mode = ["ideal", "open-loop"]

[vary]
"robot.start" = {{ jitter = [0.002, 0.002, 0.01] }}
"margins.desk" = {{ uniform = [0.005, 0.015] }}
"""


def write_spec(folder: Path, runs: int = 4, name: str = "spec.toml", extra: str = "") -> Path:
    p = folder / name
    p.write_text(SMALL_SPEC.format(root=ROOT, runs=runs) + extra)
    return p


def require_module(name: str) -> ModuleType:
    """Import a module the test extra installs; fail under CI, skip elsewhere."""
    try:
        return importlib.import_module(name)
    except ImportError as exc:
        skip_or_fail(f"{name} is not importable ({exc}); pip install -e '.[test]'")


def comparable(table: Any) -> Any:
    """A results table without its wall-clock columns (the only ones that may differ)."""
    return table.drop_columns(list(WALL_TIME_COLUMNS))


def poison_run(task: RunTask) -> list[dict[str, Any]]:
    """The run function, except that run 1 of every scenario kills its worker process."""
    if task.run_index == 1:
        os._exit(17)
    return run_task(task)


def raising_run(task: RunTask) -> list[dict[str, Any]]:
    """The run function, except that run 1 of every scenario raises (outside run_task's own
    handling, as a broken run function or an unpicklable result would)."""
    if task.run_index == 1:
        raise RuntimeError(f"run {task.key} broke")
    return run_task(task)


#: [s] how long ``sleeping_run``'s run 1 sleeps: far past the time limit of the tests.
SLEEP_S = 60.0


def sleeping_run(task: RunTask) -> list[dict[str, Any]]:
    """The run function, except that run 1 of every scenario sleeps ``SLEEP_S`` (a stuck run)."""
    if task.run_index == 1:
        time.sleep(SLEEP_S)
    return run_task(task)


def check_timeout_rows(
    rows: list[dict[str, Any]], ref: list[dict[str, Any]], limit_s: float
) -> None:
    """Run 1 of every scenario is a ``timeout`` row naming the limit; every other row is the
    serial table's (``rows`` and ``ref`` without their wall-clock columns)."""
    ref_rows = {(r["scenario_index"], r["run"], r["mode"]): r for r in ref}
    assert {r["run"] for r in rows} == {0, 1}
    for r in rows:
        if r["run"] == 1:
            assert r["status"] == "timeout"
            assert r["error"] == f"time limit: the run did not finish within {limit_s:g} s"
        else:
            assert r == ref_rows[(r["scenario_index"], 0, r["mode"])]

"""A campaign plans with work budgets: the same rows on a machine eight times slower."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from mobipulator.campaign import WALL_TIME_COLUMNS
from mobipulator.campaign.run import clear_plan_cache, make_task, run_task
from mobipulator.campaign.spec import load_spec
from support import ROOT

SPEC = f"""
name = "cut"
scenarios = ["{ROOT}/scenarios/a5-open.toml"]
runs = 1
seed = 3
planner = "search"
mode = ["ideal"]
time_budget = 0.03
"""


def test_rows_do_not_depend_on_the_machine_speed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # A budget so short the plan is cut by it (60 work units): with a wall-clock budget the
    # slower machine would expand fewer nodes and report another plan.
    (tmp_path / "spec.toml").write_text(SPEC)
    task = make_task(load_spec(tmp_path / "spec.toml"), 0, 0)
    clear_plan_cache()
    idle = run_task(task)
    clear_plan_cache()
    real = time.perf_counter
    base = real()
    monkeypatch.setattr(time, "perf_counter", lambda: base + (real() - base) * 8.0)
    loaded = run_task(task)
    monkeypatch.undo()
    clear_plan_cache()

    def strip(rows: list[dict[str, object]]) -> list[dict[str, object]]:
        return [{k: v for k, v in r.items() if k not in WALL_TIME_COLUMNS} for r in rows]

    assert strip(loaded) == strip(idle)
    assert {r["planning_status"] for r in idle} == {"timeout"}

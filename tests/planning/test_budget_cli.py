"""``mobipulator plan --work-budget``: the plan, its budget report, bad values."""

from __future__ import annotations

import json

import pytest

from support import run_cli


def test_plan_with_a_work_budget_reports_it(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run_cli(capsys, "plan", "default", "--work-budget", "2000", "--json")
    assert code == 0
    budget = json.loads(out)["budget"]
    assert budget["kind"] == "work" and budget["limit"] == 2000.0
    assert budget["wall_cap_s"] == 600.0 and budget["ended_by"] == "finished"
    assert 0 < budget["work_used"] <= 2000
    code, out, _ = run_cli(capsys, "plan", "default", "--work-budget", "2000", "--time-budget", "9")
    assert code == 0
    assert f"work               {budget['work_used']} units, ended by: finished" in out


@pytest.mark.parametrize("bad", ["0", "1.5", "abc", "100000001"])
def test_bad_work_budget_is_one_line_and_status_2(
    capsys: pytest.CaptureFixture[str], bad: str
) -> None:
    code, _, err = run_cli(capsys, "plan", "default", "--work-budget", bad)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert lines[0].startswith("mobipulator plan") and "--work-budget" in lines[0]
    assert repr(bad) in lines[0]

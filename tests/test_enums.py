"""Event kinds and campaign row statuses are enums (strings still compare equal)."""

from __future__ import annotations

import json

import pytest

from mobipulator.campaign import STATUSES, RowStatus
from mobipulator.control.result import EventKind, RunEvent


def test_event_kinds() -> None:
    e = RunEvent(1.0, "replan", "left the tube", {"warm_start": "cold"})  # type: ignore[arg-type]
    assert e.kind is EventKind.REPLAN and e.kind == "replan"
    assert json.loads(json.dumps(e.to_dict()))["kind"] == "replan"
    with pytest.raises(ValueError, match="'replanned'"):
        RunEvent(1.0, "replanned", "a kind nobody declared")  # type: ignore[arg-type]


def test_row_statuses() -> None:
    assert STATUSES == (
        "reached",
        "missed",
        "violated",
        "plan-failed",
        "invalid",
        "error",
        "timeout",
    )
    assert tuple(RowStatus) == STATUSES and RowStatus("plan-failed") is RowStatus.PLAN_FAILED

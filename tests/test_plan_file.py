"""The plan file (docs/plan-format.md): the issue's exact shape, round trips, every malformation."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mobipulator.errors import PlanFormatError
from mobipulator.robot import Robot
from mobipulator.schedule import PLAN_FORMAT, PLAN_VERSION, Plan, Segment, load_plan, save_plan

ISSUE_EXAMPLE = """
{"format": "mobipulator-plan", "version": 1,
 "robot": {"half_length": 0.06, "half_width": 0.045, "wheel_radius": 0.0127},
 "segments": [{"wheel_speeds": [0.0, 0.0, 2.0, 2.0], "duration": 0.5, "label": "carry"}]}
"""


def good() -> dict[str, Any]:
    return json.loads(ISSUE_EXAMPLE)


def test_issue_example_parses(tmp_path: Path) -> None:
    p = tmp_path / "plan.json"
    p.write_text(ISSUE_EXAMPLE)
    plan = load_plan(p)
    assert plan.robot.half_length == 0.06 and plan.robot.half_width == 0.045
    assert plan.robot.wheel_radius == 0.0127
    assert plan.robot.wheel_width == Robot().wheel_width  # defaults for keys not given
    assert len(plan.segments) == 1
    s = plan.segments[0]
    np.testing.assert_array_equal(s.wheel_speeds, [0.0, 0.0, 2.0, 2.0])
    assert s.duration == 0.5 and s.label == "carry"
    assert plan.duration == 0.5


def test_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    robot = Robot(0.07, 0.05, 0.015, 0.01, 5.5)
    segs = tuple(
        Segment(rng.uniform(-5, 5, 4), float(d), f"seg {i}")
        for i, d in enumerate(rng.uniform(0, 2, 20))
    )
    plan = Plan(robot, segs, {"planner": "test", "cost": 1.5})
    path = save_plan(plan, tmp_path / "sub" / "plan.json")
    back = load_plan(path)
    assert back.robot == robot
    assert back.metadata == {"planner": "test", "cost": 1.5}
    for a, b in zip(plan.segments, back.segments, strict=True):
        assert np.array_equal(a.wheel_speeds, b.wheel_speeds)  # bit for bit through JSON
        assert a.duration == b.duration and a.label == b.label
    d = json.loads(path.read_text())
    assert d["format"] == PLAN_FORMAT and d["version"] == PLAN_VERSION
    assert set(d) == {"format", "version", "robot", "segments", "metadata"}
    assert set(d["segments"][0]) == {"wheel_speeds", "duration", "label"}
    # The issue's example survives from_dict -> to_dict with the keys it had.
    out = Plan.from_dict(good()).to_dict()
    for key in ("format", "version"):
        assert out[key] == good()[key]
    assert out["segments"] == good()["segments"]
    for k, v in good()["robot"].items():
        assert out["robot"][k] == v


def test_more_keys_are_allowed() -> None:
    d = good()
    d["planner"] = {"name": "hybrid-astar"}
    d["segments"][0]["comment"] = "anything"
    plan = Plan.from_dict(d)
    assert len(plan.segments) == 1


def test_label_optional_and_empty_segments() -> None:
    d = good()
    del d["segments"][0]["label"]
    assert Plan.from_dict(d).segments[0].label == ""
    d["segments"] = []
    assert Plan.from_dict(d).segments == ()


def mutate(path: str, value: Any) -> dict[str, Any]:
    """A copy of the good plan with the value at ``path`` replaced (``DELETE`` removes it)."""
    d = copy.deepcopy(good())
    keys: list[Any] = [int(k) if k.isdigit() else k for k in path.split("/")]
    node: Any = d
    for k in keys[:-1]:
        node = node[k]
    if value is DELETE:
        del node[keys[-1]]
    else:
        node[keys[-1]] = value
    return d


class _Delete:
    """Marks a key to delete; its repr is stable so test ids agree between pytest-xdist workers."""

    def __repr__(self) -> str:
        return "DELETE"


DELETE = _Delete()

MALFORMED = [
    # (path, value, key named in the error)
    ("format", DELETE, "format"),
    ("format", "mobipulator-plan-2", "format"),
    ("format", 1, "format"),
    ("version", DELETE, "version"),
    ("version", 2, "version"),
    ("version", "1", "version"),
    ("version", True, "version"),
    ("version", 1.0, "version"),
    ("robot", DELETE, "robot"),
    ("robot", [0.06, 0.045, 0.0127], "robot"),
    ("robot/half_length", DELETE, "robot.half_length"),
    ("robot/half_width", DELETE, "robot.half_width"),
    ("robot/wheel_radius", DELETE, "robot.wheel_radius"),
    ("robot/half_length", -0.06, "robot.half_length"),
    ("robot/half_width", 0, "robot.half_width"),
    ("robot/wheel_radius", "0.0127", "robot.wheel_radius"),
    ("robot/wheel_radius", math.nan, "robot.wheel_radius"),
    ("robot/half_length", math.inf, "robot.half_length"),
    ("robot/half_length", True, "robot.half_length"),
    ("robot/wheelbase", 0.12, "robot.wheelbase"),
    ("segments", DELETE, "segments"),
    ("segments", {"wheel_speeds": [0, 0, 0, 0]}, "segments"),
    ("segments/0", [0.0, 0.0, 2.0, 2.0, 0.5], "segments[0]"),
    ("segments/0/wheel_speeds", DELETE, "segments[0].wheel_speeds"),
    ("segments/0/wheel_speeds", [0.0, 2.0, 2.0], "segments[0].wheel_speeds"),
    ("segments/0/wheel_speeds", [0.0, 0.0, 2.0, 2.0, 1.0], "segments[0].wheel_speeds"),
    ("segments/0/wheel_speeds", [0.0, 0.0, "2", 2.0], "segments[0].wheel_speeds"),
    ("segments/0/wheel_speeds", [0.0, 0.0, math.nan, 2.0], "segments[0].wheel_speeds"),
    ("segments/0/wheel_speeds", [0.0, 0.0, math.inf, 2.0], "segments[0].wheel_speeds"),
    ("segments/0/wheel_speeds", [0.0, 0.0, True, 2.0], "segments[0].wheel_speeds"),
    ("segments/0/wheel_speeds", 2.0, "segments[0].wheel_speeds"),
    ("segments/0/duration", DELETE, "segments[0].duration"),
    ("segments/0/duration", -0.5, "segments[0].duration"),
    ("segments/0/duration", math.nan, "segments[0].duration"),
    ("segments/0/duration", math.inf, "segments[0].duration"),
    ("segments/0/duration", "0.5", "segments[0].duration"),
    ("segments/0/duration", False, "segments[0].duration"),
    ("segments/0/label", 3, "segments[0].label"),
    ("metadata", [1, 2], "metadata"),
]


@pytest.mark.parametrize(
    ("path", "value", "key"), MALFORMED, ids=[f"{p}={v!r}" for p, v, _ in MALFORMED]
)
def test_malformed_plan_files_are_refused_naming_the_key(
    tmp_path: Path, path: str, value: Any, key: str
) -> None:
    f = tmp_path / "bad.json"
    # Python's json writes NaN and Infinity, and reads them back: they must still be refused.
    f.write_text(json.dumps(mutate(path, value)))
    with pytest.raises(PlanFormatError) as info:
        load_plan(f)
    err = info.value
    assert err.field == key
    msg = str(err)
    assert msg.startswith(f"{f}: {key} = ")
    assert "expected" in msg and "\n" not in msg


def test_nan_literal_in_json_text(tmp_path: Path) -> None:
    f = tmp_path / "nan.json"
    f.write_text(ISSUE_EXAMPLE.replace('"duration": 0.5', '"duration": NaN'))
    with pytest.raises(PlanFormatError, match=r"segments\[0\]\.duration = nan"):
        load_plan(f)
    f.write_text(ISSUE_EXAMPLE.replace("2.0, 2.0]", "2.0, -Infinity]"))
    with pytest.raises(PlanFormatError, match=r"segments\[0\]\.wheel_speeds"):
        load_plan(f)


def test_not_json_and_not_an_object(tmp_path: Path) -> None:
    f = tmp_path / "p.json"
    f.write_text('{"format": "mobipulator-plan",')
    with pytest.raises(PlanFormatError, match=r"p\.json: \(line 1, column \d+\)"):
        load_plan(f)
    f.write_text("[1, 2, 3]")
    with pytest.raises(PlanFormatError, match=r"\(top level\) = 'list'"):
        load_plan(f)
    with pytest.raises(PlanFormatError, match="readable plan file"):
        load_plan(tmp_path / "missing.json")
    with pytest.raises(PlanFormatError, match="readable plan file"):
        load_plan(tmp_path)


def test_speed_limit() -> None:
    d = good()
    d["robot"]["max_wheel_speed"] = 1.5
    plan = Plan.from_dict(d, source="p.json")
    with pytest.raises(PlanFormatError, match=r"segments\[0\]\.wheel_speeds.*1\.5 rad/s"):
        plan.check_speed_limit()
    d["robot"]["max_wheel_speed"] = 2.0
    Plan.from_dict(d).check_speed_limit()  # exactly at the limit is allowed


def test_segment_validation() -> None:
    with pytest.raises(PlanFormatError, match="wheel_speeds"):
        Segment(np.zeros(3), 1.0)
    with pytest.raises(PlanFormatError, match="duration"):
        Segment(np.zeros(4), -1.0)
    s = Segment([1, 2, 3, 4], 1)  # type: ignore[arg-type]
    assert s.wheel_speeds.dtype == float and not s.wheel_speeds.flags.writeable

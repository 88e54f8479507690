"""Today's JSON-lines run logs (``robot run-closed --log FILE.jsonl``) as MCAP.

Each line of a :class:`~mobipulator.hardware.robot_link.RunLog` becomes the message of
:mod:`mobipulator.logs.recorder` that carries the same fact, stamped with the line's world time
``t``: ``command`` -> ``/wheels/commanded`` (and the speeds the pulses give on
``/wheels/sent``); ``measurement`` -> ``/camera/measurement`` and, when both poses were seen,
``/tf/true`` (on the robot the truth is the camera's last view); ``estimate`` -> ``/tf/estimate``
and ``/estimate/*`` (the line's ``std_m`` as the sheet's position covariance; the robot's is not in
the JSON lines); ``event``, ``plan``, ``note`` -> ``/events``; ``result`` -> ``/outcome``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from mobipulator.atomic import atomic_path
from mobipulator.errors import InvalidValueError, is_finite_number
from mobipulator.inputs import read_text
from mobipulator.logs import messages as msg
from mobipulator.logs.recorder import McapSink, run_metadata
from mobipulator.scenario import Scenario

EXPECTED = "a JSON-lines run log (`mobipulator robot run-closed --log FILE.jsonl`)"
KINDS = ("command", "measurement", "estimate", "event", "plan", "result", "note")


def _pose(line: dict[str, Any], key: str, where: str) -> np.ndarray | None:
    v = line.get(key)
    if v is None:
        return None
    if not (isinstance(v, list) and len(v) == 3 and all(is_finite_number(x) for x in v)):
        raise InvalidValueError(f"{where}: {key}", v, "null or [x, y, theta] of finite numbers")
    return np.asarray(v, dtype=float)


def _speeds(line: dict[str, Any], key: str, where: str) -> np.ndarray | None:
    v = line.get(key)
    if v is None:
        return None
    if not (isinstance(v, list) and len(v) == 4 and all(is_finite_number(x) for x in v)):
        raise InvalidValueError(f"{where}: {key}", v, "four finite wheel speeds [rad/s]")
    return np.asarray(v, dtype=float)


def read_run_lines(path: str | Path) -> list[dict[str, Any]]:
    """The lines of a JSON-lines run log, each checked for ``kind`` and a finite ``t``.

    Raises:
        InvalidValueError: naming the line and key of the first malformed line.
    """
    text = read_text(path, EXPECTED, kind="run log")
    lines: list[dict[str, Any]] = []
    for n, raw in enumerate(text.splitlines(), start=1):
        if not raw.strip():
            continue
        where = f"{path}: line {n}"
        try:
            line = json.loads(raw)
        except (json.JSONDecodeError, RecursionError, ValueError):
            raise InvalidValueError(
                where, raw[:60], f"one JSON object per line: {EXPECTED}"
            ) from None
        if not isinstance(line, dict):
            raise InvalidValueError(where, raw[:60], "a JSON object")
        if line.get("kind") not in KINDS:
            raise InvalidValueError(
                f"{where}: kind", line.get("kind"), f"one of {', '.join(KINDS)}"
            )
        if not is_finite_number(line.get("t")) or isinstance(line.get("t"), bool):
            raise InvalidValueError(f"{where}: t", line.get("t"), "a finite world time [s]")
        line["_where"] = where
        lines.append(line)
    if not lines:
        raise InvalidValueError("(file)", str(path), f"{EXPECTED} with at least one line")
    return lines


def convert_run_log(src: str | Path, dst: str | Path, scenario: Scenario) -> dict[str, int]:
    """Write the MCAP ``dst`` of the JSON-lines run log ``src``; ``scenario`` (its desk, goal)
    goes into the metadata and the scene. Returns the message count of each topic."""
    lines = read_run_lines(src)
    with atomic_path(dst) as tmp:
        return _write(lines, tmp, scenario)


def _write(lines: list[dict[str, Any]], dst: Path, scenario: Scenario) -> dict[str, int]:
    sink = McapSink(dst, run_metadata(scenario, "closed", "robot", "world"))
    counts: dict[str, int] = {}

    def put(topic: str, message: Any, k: int) -> None:
        counts[topic] = counts.get(topic, 0) + 1
        sink.write(topic, message, k)

    from mobipulator.logs.recorder import static_scene

    first = msg.ns(float(lines[0]["t"]))
    put("/scene", msg.scene_update(first, static_scene(scenario)), first)
    result: dict[str, Any] | None = None
    try:
        for line in lines:
            kind, where = line["kind"], line["_where"]
            t = float(line["t"])
            k = msg.ns(t)
            if kind == "command":
                w = _speeds(line, "wheel_speeds", where)
                if w is not None:
                    put("/wheels/commanded", msg.joint_states(k, w), k)
                sent = _speeds(line, "sent", where)
                if sent is not None:
                    put("/wheels/sent", msg.joint_states(k, sent), k)
            elif kind == "measurement":
                r, s = _pose(line, "robot", where), _pose(line, "sheet", where)
                put("/camera/measurement", msg.measurement(k, r, s, ("", "")), k)
                if r is not None and s is not None:
                    put("/tf/true", msg.frame_transform(k, "desk", "robot", r), k)
                    put("/tf/true", msg.frame_transform(k, "desk", "sheet", s), k)
            elif kind == "estimate":
                r, s = _pose(line, "robot", where), _pose(line, "sheet", where)
                if r is None or s is None:
                    raise InvalidValueError(f"{where}: robot, sheet", None, "both estimated poses")
                std = line.get("std_m", 0.0)
                if not is_finite_number(std) or std < 0:
                    raise InvalidValueError(f"{where}: std_m", std, "a finite number >= 0 [m]")
                cov = np.diag([std**2, std**2, 0.0])
                put("/tf/estimate", msg.frame_transform(k, "desk", "robot_estimated", r), k)
                put("/tf/estimate", msg.frame_transform(k, "desk", "sheet_estimated", s), k)
                put("/estimate/robot", msg.odometry(k, "robot_estimated", r, np.zeros((3, 3))), k)
                put("/estimate/sheet", msg.odometry(k, "sheet_estimated", s, cov), k)
            elif kind == "event":
                name = str(line.get("event", "event"))
                level = msg.LOG_LEVELS.get(name, "INFO")
                put("/events", msg.log_message(k, name, str(line.get("detail", "")), level), k)
            elif kind == "plan":
                text = f"{line.get('segments', '?')} segments, {line.get('duration_s', 0):.2f} s"
                put("/events", msg.log_message(k, "plan-sent", text), k)
            elif kind == "note":
                put("/events", msg.log_message(k, "note", str(line.get("text", ""))), k)
            elif kind == "result":
                result = {
                    key: v for key, v in line.items() if key not in ("kind", "t", "wall", "_where")
                }
                put("/outcome", msg.outcome(k, json.dumps(result)), k)
        meta = None
        if result is not None:
            meta = {"status": str(result.get("status")), "reason": str(result.get("reason", ""))}
    except BaseException:
        sink.close()
        raise
    sink.close(meta)
    return counts

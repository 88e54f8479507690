"""The scenario the console edits: a TOML-shaped table, its edits, its validity, its TOML text.

The console keeps the scenario as the parsed TOML of its file (``data``), so that whatever the
page changes (the goal, the robot's start, desk and sheet sizes, obstacles) is read back by the
one scenario reader, :func:`mobipulator.scenario.scenario_from_dict`, with the checks of
``mobipulator validate``, and then by the planners' certain infeasibility checks
(:func:`mobipulator.planning.feasibility.check_task`: no standing for the robot at the goal,
obstacles that cut the goal off). An edit that makes the task invalid is kept (the page shows
the goal where the user put it, red, with the reason) but nothing can be planned or run from it.

Edits arrive as JSON from the page or a script. :func:`parse_edit` refuses, naming the field,
anything but the documented fields with finite numbers of the documented shape: the value the
reader then sees is always a well-formed table.
"""

from __future__ import annotations

import copy
import json
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from mobipulator import se2
from mobipulator.console.status import ConsoleConflict
from mobipulator.errors import (
    InvalidValueError,
    MobipulatorError,
    ScenarioError,
    is_finite_number,
)
from mobipulator.geometry import SHEET_PRESETS
from mobipulator.inputs import parse_toml
from mobipulator.robot import Robot
from mobipulator.scenario import (
    COORDINATE_LIMIT,
    MAX_POLYGON_VERTICES,
    SCENARIO_FILE,
    Scenario,
    is_polygon_points,
    scenario_from_dict,
)
from mobipulator.state import State

#: Largest request body or uploaded scenario [bytes].
MAX_BODY_BYTES = 1_000_000
#: Most obstacles an edit may give.
MAX_OBSTACLES = 64
#: [s] wall-clock cap of the planners' infeasibility proofs per check (the page checks while a
#: goal is dragged; a proof not finished in time claims nothing, as in a planner).
CHECK_DEADLINE_S = 0.15

#: Pose fields of an edit: the key in the edit, the TOML table and key, what it means.
POSE_FIELDS = {
    "goal": ("sheet", "goal", "the sheet's goal"),
    "sheet_start": ("sheet", "start", "the sheet's start"),
    "robot_start": ("robot", "start", "the robot's start"),
}
#: Size fields: edit key -> (table, key, lowest, highest) [m].
SIZE_FIELDS = {
    "desk_size": ("desk", "size", 0.05, 100.0),
    "sheet_size": ("sheet", "size", 0.01, 10.0),
}
EDIT_FIELDS = (*POSE_FIELDS, *SIZE_FIELDS, "obstacles", "name")


class BadRequest(InvalidValueError):
    """A request of the console's API that is malformed (HTTP 400)."""


def parse_json_body(body: bytes, what: str = "the request body") -> Any:
    """JSON of a request: UTF-8, at most :data:`MAX_BODY_BYTES`, no NaN or Infinity."""
    if len(body) > MAX_BODY_BYTES:
        raise BadRequest(what, f"{len(body)} bytes", f"at most {MAX_BODY_BYTES} bytes")

    def refuse(name: str) -> Any:
        raise BadRequest(what, name, "JSON with finite numbers (no NaN or Infinity)")

    try:
        return json.loads(body.decode("utf-8"), parse_constant=refuse)
    except BadRequest:
        raise
    except UnicodeDecodeError:
        raise BadRequest(what, "bytes that are not UTF-8", "UTF-8 JSON") from None
    except json.JSONDecodeError as exc:
        raise BadRequest(
            what, exc.msg, f"valid JSON (line {exc.lineno}, column {exc.colno})"
        ) from None
    except (ValueError, RecursionError):
        raise BadRequest(what, "a number or nesting too large", "plain JSON") from None


def _numbers(key: str, value: Any, n: int, accepted: str, low: float, high: float) -> list[float]:
    ok = (
        isinstance(value, list)
        and len(value) == n
        and all(is_finite_number(v) and low <= v <= high for v in value)
    )
    if not ok:
        raise BadRequest(key, value, accepted)
    return [float(v) for v in value]


def parse_edit(edit: Any) -> dict[str, Any]:
    """The edit a request asks for, checked field by field (SI units: m, rad).

    Fields (all optional): ``goal``, ``sheet_start``, ``robot_start`` [x, y, theta];
    ``desk_size`` [width, depth]; ``sheet_size`` [length_x, length_y]; ``obstacles`` a list of
    polygons, each a list of [x, y] points (or ``{"polygon": [...], "name": str}``); ``name``.

    Raises:
        BadRequest: an unknown field, a value of the wrong shape, NaN, a number out of range.
    """
    if not isinstance(edit, Mapping):
        raise BadRequest("(body)", type(edit).__name__, f"a JSON object with {list(EDIT_FIELDS)}")
    unknown = sorted(set(edit) - set(EDIT_FIELDS))
    if unknown:
        raise BadRequest(unknown[0], edit[unknown[0]], f"one of the fields {list(EDIT_FIELDS)}")
    lim = COORDINATE_LIMIT
    out: dict[str, Any] = {}
    for key in POSE_FIELDS:
        if key in edit:
            out[key] = _numbers(
                key,
                edit[key],
                3,
                f"[x, y, theta] (m, m, rad), finite, within +/-{lim:g}",
                -lim,
                lim,
            )
    for key, (_, _, lo, hi) in SIZE_FIELDS.items():
        if key in edit:
            out[key] = _numbers(key, edit[key], 2, f"two sizes in [{lo:g}, {hi:g}] m", lo, hi)
    if "obstacles" in edit:
        obs = edit["obstacles"]
        if not isinstance(obs, list) or len(obs) > MAX_OBSTACLES:
            raise BadRequest("obstacles", obs, f"a list of at most {MAX_OBSTACLES} polygons")
        polys = []
        for i, ob in enumerate(obs):
            name = None
            if isinstance(ob, Mapping):
                if set(ob) - {"polygon", "name"} or not isinstance(ob.get("name", ""), str):
                    raise BadRequest(f"obstacles[{i}]", ob, "{polygon: [[x, y], ...], name: str}")
                name, ob = ob.get("name"), ob.get("polygon")
            if not is_polygon_points(ob):
                raise BadRequest(
                    f"obstacles[{i}]",
                    ob,
                    f"3 to {MAX_POLYGON_VERTICES} [x, y] points (m, finite, within +/-{lim:g})",
                )
            entry: dict[str, Any] = {"polygon": [[float(x), float(y)] for x, y in ob]}
            if name:
                entry["name"] = name
            polys.append(entry)
        out["obstacles"] = polys
    if "name" in edit:
        name = edit["name"]
        if not isinstance(name, str) or not 0 < len(name) <= 80:
            raise BadRequest("name", name, "a non-empty string of at most 80 characters")
        out["name"] = name
    return out


def apply_edit(data: Mapping[str, Any], edit: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of the scenario table ``data`` with a checked edit (:func:`parse_edit`)."""
    new = copy.deepcopy(dict(data))
    for key, (table, field, _) in POSE_FIELDS.items():
        if key in edit:
            new.setdefault(table, {})[field] = list(edit[key])
    for key, (table, field, _, _) in SIZE_FIELDS.items():
        if key in edit:
            t = new.setdefault(table, {})
            t[field] = list(edit[key])
            if table == "sheet":
                t.pop("preset", None)  # a size given replaces the preset
    if "obstacles" in edit:
        if edit["obstacles"]:
            new["obstacles"] = copy.deepcopy(edit["obstacles"])
        else:
            new.pop("obstacles", None)
    if "name" in edit:
        new["name"] = edit["name"]
    return new


@dataclass(frozen=True)
class Validity:
    """Whether the edited scenario can be planned and run.

    Attributes:
        ok: True when the scenario reader accepts it and no planner check proves it infeasible.
        reason: why not (one sentence naming the key, the value and what is accepted).
        key: the scenario key the reason is about (``sheet.goal``, ``robot.start``, ...).
        scenario: the scenario read (None when the reader refused it).
    """

    ok: bool
    reason: str
    key: str | None
    scenario: Scenario | None

    def to_dict(self) -> dict[str, Any]:
        return {"valid": self.ok, "reason": self.reason, "key": self.key}


def check(data: Mapping[str, Any], source: str = "<console>") -> Validity:
    """The validity of a scenario table: the checks of ``mobipulator validate`` (the scenario
    reader), then the planners' certain infeasibility checks, capped at
    :data:`CHECK_DEADLINE_S`."""
    from mobipulator.planning.feasibility import check_task

    try:
        sc = scenario_from_dict(data, source)
    except ScenarioError as exc:
        # The message of `mobipulator validate` without the file name: the page shows the key.
        text = str(InvalidValueError(exc.field, exc.value, exc.accepted))
        return Validity(False, text, exc.field, None)
    why = check_task(sc, deadline=time.perf_counter() + CHECK_DEADLINE_S)
    if why is not None:
        return Validity(False, f"infeasible: {why}", "sheet.goal", sc)
    return Validity(True, "", None, sc)


def parse_scenario_text(text: str, source: str) -> dict[str, Any]:
    """The table of an uploaded scenario file, if the scenario reader accepts it as
    ``mobipulator validate`` does (else its error, naming the key)."""
    if len(text.encode("utf-8")) > MAX_BODY_BYTES:
        raise BadRequest("(file)", source, f"a scenario of at most {MAX_BODY_BYTES} bytes")
    data = parse_toml(text, source, SCENARIO_FILE, ScenarioError)
    scenario_from_dict(data, source)
    return data


# -- TOML out ---------------------------------------------------------------------------------


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):  # never in a scenario the reader accepted
            raise InvalidValueError("value", v, "a finite number")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a TOML basic string (\uXXXX escapes included)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise InvalidValueError("value", v, "a TOML value")


def _toml_key(k: str) -> str:
    bare = k and all(c.isalnum() or c in "-_" for c in k) and k.isascii()
    return k if bare else json.dumps(k)


def scenario_toml(data: Mapping[str, Any], comment: str = "") -> str:
    """TOML text of a scenario table: scalars, then one ``[table]`` per table, then the
    ``[[obstacles]]``. ``tomllib.loads`` of it gives ``data`` back."""
    lines = [f"# {line}" for line in comment.splitlines()]
    tables = []
    for k, v in data.items():
        if isinstance(v, Mapping):
            tables.append((k, v))
        elif k != "obstacles":
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
    for name, table in tables:
        lines += ["", f"[{_toml_key(name)}]"]
        lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in table.items()]
    for ob in data.get("obstacles", []):
        lines += ["", "[[obstacles]]"]
        lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in ob.items()]
    return "\n".join(lines) + "\n"


def robot_doc(r: Robot) -> dict[str, Any]:
    """The robot's geometry as the page draws it: half length and width, wheel radius and
    width [m], the footprint's corners and the wheels' centres [m] (robot frame)."""
    return {
        "half_length": r.a,
        "half_width": r.b,
        "wheel_radius": r.c,
        "wheel_width": r.wheel_width,
        "footprint": [[float(x), float(y)] for x, y in r.footprint()],
        "wheels": [[float(x), float(y)] for x, y in r.wheel_positions()],
    }


def scene_of(sc: Scenario) -> dict[str, Any]:
    """The still scene a page draws: desk, sheet size, obstacles, the robot's geometry."""
    r = sc.robot
    return {
        "desk": [float(v) for v in sc.world.desk_size],
        "sheet_size": [float(v) for v in sc.world.sheet_size],
        "obstacles": [[[float(x), float(y)] for x, y in ob] for ob in sc.world.obstacles],
        "robot": robot_doc(r),
        "tolerance": [float(v) for v in sc.tolerance],
    }


def scene_from_data(data: Mapping[str, Any]) -> dict[str, Any] | None:
    """What can be drawn of a scenario table the reader refused (desk, sheet size, obstacles)."""
    try:
        desk = [float(v) for v in data["desk"]["size"]]
        sheet = data.get("sheet", {})
        size = SHEET_PRESETS[sheet["preset"]] if "preset" in sheet else sheet["size"]
        obstacles = [ob["polygon"] for ob in data.get("obstacles", [])]
        r = Robot(**{k: v for k, v in data.get("robot", {}).items() if k != "start"})
    except (KeyError, TypeError, ValueError, MobipulatorError):
        return None
    return {
        "desk": desk,
        "sheet_size": [float(v) for v in size],
        "obstacles": obstacles,
        "robot": robot_doc(r),
        "tolerance": [0.005, math.radians(2.0)],
    }


class Document:
    """The scenario the console edits: its table, where it came from and its validity.

    It holds no lock: the console reads and replaces it under its own.

    Args:
        data: the scenario table (parsed TOML).
        source: where it came from (shown, and in error messages).
    """

    def __init__(self, data: Mapping[str, Any], source: str) -> None:
        self.data: dict[str, Any] = dict(data)
        self.source = source
        self.validity: Validity = check(self.data, source)

    def with_edit(self, changes: Mapping[str, Any]) -> dict[str, Any]:
        """The table with ``changes`` (of :func:`parse_edit`) applied (this one unchanged)."""
        return apply_edit(self.data, changes)

    def check(self, data: Mapping[str, Any]) -> Validity:
        """The validity of ``data`` read as from this document's source."""
        return check(data, self.source)

    def replace(self, data: dict[str, Any], validity: Validity, source: str | None = None) -> None:
        """The table becomes ``data`` (checked: ``validity``), from ``source`` if given."""
        self.data, self.validity = data, validity
        if source is not None:
            self.source = source

    def require_valid(self, what: str) -> Scenario:
        """The scenario, or :class:`~mobipulator.console.status.ConsoleConflict` naming why
        one cannot ``what`` from it."""
        sc = self.validity.scenario
        if not self.validity.ok or sc is None:
            raise ConsoleConflict(f"cannot {what}: {self.validity.reason}")
        return sc

    def start_state(self) -> State | None:
        """The state at the start: the scenario's, or the table's when the reader refused it
        (None when even the table has no robot and sheet start)."""
        sc = self.validity.scenario
        if sc is not None:
            return State(np.asarray(sc.robot_start, dtype=float), sc.shape_start)
        try:
            robot = np.array(self.data["robot"]["start"], dtype=float).reshape(3)
            sheet = np.array(self.data["sheet"]["start"], dtype=float).reshape(3)
        except (KeyError, TypeError, ValueError):
            return None
        return State(robot, se2.relative(sheet, robot))

    def scene(self) -> dict[str, Any] | None:
        """The still scene a page draws (:func:`scene_of`; what can be drawn of a table the
        reader refused: :func:`scene_from_data`)."""
        sc = self.validity.scenario
        return scene_of(sc) if sc is not None else scene_from_data(self.data)

    def desk_size(self) -> tuple[float, float] | None:
        """[m] the desk of the scenario (or of the table the reader refused), or None."""
        sc = self.validity.scenario
        if sc is not None:
            return (float(sc.world.desk_size[0]), float(sc.world.desk_size[1]))
        scene = scene_from_data(self.data)
        return None if scene is None else (float(scene["desk"][0]), float(scene["desk"][1]))

    def text(self) -> str:
        """The scenario as a TOML file, saying where it came from."""
        return scenario_toml(self.data, f"saved by mobipulator console from {self.source}")

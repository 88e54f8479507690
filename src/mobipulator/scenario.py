"""Scenario files (TOML, docs/scenario-format.md): robot, desk, sheet start and goal, obstacles.

Bad input is rejected here, where it enters, with an error naming the file, the key, the value and
what is accepted. Nothing below this layer re-validates.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from mobipulator import geometry, se2
from mobipulator.constraints import CONSTRAINTS, clearance_matrix
from mobipulator.errors import InvalidValueError, ScenarioError, is_finite_number
from mobipulator.physics import PHYSICS_KEYS, PhysicsParams
from mobipulator.robot import Robot
from mobipulator.se2 import FloatArray
from mobipulator.sensing import SensingConfig, sensing_from_table
from mobipulator.world import Margins, World

DEFAULT_SCENARIO_NAME = "a4-carry"

_ROBOT_KEYS = {
    "half_length",
    "half_width",
    "wheel_radius",
    "wheel_width",
    "max_wheel_speed",
    "start",
    "goal",
}
_DESK_KEYS = {"size"}
_SHEET_KEYS = {"size", "preset", "start", "goal", "tolerance"}
_TOP_KEYS = {
    "name",
    "description",
    "robot",
    "desk",
    "sheet",
    "margins",
    "obstacles",
    "planner",
    "physics",
    "sensing",
}


@dataclass(frozen=True)
class Scenario:
    """A task: move the sheet from ``sheet_start`` to ``sheet_goal`` on the desk.

    Attributes:
        name: short identifier.
        robot: dimensions.
        world: desk, sheet size, obstacles, margins.
        robot_start: pose of the robot centre on the desk (x [m], y [m], theta [rad]).
        sheet_start, sheet_goal: poses of the sheet centre on the desk.
        tolerance: (position [m], angle [rad]) for reaching the goal.
        robot_goal: optional final pose of the robot on the desk.
        planner: free-form planner options from the file's [planner] table.
        physics: the [physics] table: which model simulates a plan, friction parameters.
        sensing: the simulated camera of the closed loop (the file's [sensing] table).
        description: free text.
        source: the file it came from, if any.
    """

    name: str
    robot: Robot
    world: World
    robot_start: FloatArray
    sheet_start: FloatArray
    sheet_goal: FloatArray
    tolerance: tuple[float, float] = (0.005, math.radians(2.0))
    robot_goal: FloatArray | None = None
    planner: Mapping[str, Any] = field(default_factory=dict)
    physics: PhysicsParams = field(default_factory=PhysicsParams)
    sensing: SensingConfig = field(default_factory=SensingConfig)
    description: str = ""
    source: str | None = None

    @property
    def shape_start(self) -> FloatArray:
        """``T_sheet_robot`` at the start: where on the sheet the robot stands."""
        return se2.relative(self.sheet_start, self.robot_start)

    def with_goal(self, sheet_goal: Any) -> Scenario:
        return replace(self, sheet_goal=np.asarray(sheet_goal, dtype=float))


class _Reader:
    """Typed access to a TOML table with errors that name the file and the dotted key."""

    def __init__(self, source: str) -> None:
        self.source = source

    def error(self, key: str, value: Any, accepted: str) -> ScenarioError:
        return ScenarioError(key, value, accepted, self.source)

    def table(
        self, data: Mapping[str, Any], key: str, allowed: set[str], required: bool = True
    ) -> Mapping[str, Any]:
        value = data.get(key.split(".")[-1])
        if value is None:
            if required:
                raise self.error(key, None, f"a [{key}] table (missing)")
            return {}
        if not isinstance(value, Mapping):
            raise self.error(key, value, f"a [{key}] table")
        unknown = sorted(set(value) - allowed)
        if unknown:
            raise self.error(
                f"{key}.{unknown[0]}", value[unknown[0]], f"one of the keys {sorted(allowed)}"
            )
        return value

    def number(
        self,
        data: Mapping[str, Any],
        key: str,
        *,
        positive: bool = False,
        nonneg: bool = False,
        default: float | None = None,
    ) -> float:
        name = key.split(".")[-1]
        if name not in data:
            if default is not None:
                return default
            raise self.error(key, None, "a number (missing)")
        v = data[name]
        rule = "a finite number" + (" > 0" if positive else " >= 0" if nonneg else "")
        if not is_finite_number(v):
            raise self.error(key, v, rule)
        if (positive and v <= 0) or (nonneg and v < 0):
            raise self.error(key, v, rule)
        return float(v)

    def maybe_vector(
        self,
        data: Mapping[str, Any],
        key: str,
        n: int,
        what: str,
        *,
        positive: bool = False,
    ) -> FloatArray | None:
        """The list of ``n`` finite numbers at ``key``, or None when the key is absent."""
        name = key.split(".")[-1]
        if name not in data:
            return None
        v = data[name]
        ok = (
            isinstance(v, list)
            and len(v) == n
            and all(is_finite_number(x) for x in v)
            and (not positive or all(x > 0 for x in v))
        )
        if not ok:
            raise self.error(key, v, what)
        return np.array(v, dtype=float)

    def vector(
        self, data: Mapping[str, Any], key: str, n: int, what: str, *, positive: bool = False
    ) -> FloatArray:
        """Like :meth:`maybe_vector` for a required key."""
        v = self.maybe_vector(data, key, n, what, positive=positive)
        if v is None:
            raise self.error(key, None, f"{what} (missing)")
        return v


def scenario_from_dict(data: Mapping[str, Any], source: str = "<scenario>") -> Scenario:
    """Build and validate a scenario from parsed TOML."""
    r = _Reader(source)
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise r.error(
            unknown[0], data[unknown[0]], f"one of the top-level keys {sorted(_TOP_KEYS)}"
        )
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        raise r.error("name", name, "a non-empty string")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise r.error("description", description, "a string")

    rt = r.table(data, "robot", _ROBOT_KEYS)
    defaults = Robot()
    robot_args = {
        f.name: r.number(rt, f"robot.{f.name}", positive=True, default=getattr(defaults, f.name))
        for f in fields(Robot)
    }
    robot = Robot(**robot_args)
    pose = "[x, y, theta] with finite numbers (m, m, rad)"
    robot_start = r.vector(rt, "robot.start", 3, pose)
    robot_goal = r.maybe_vector(rt, "robot.goal", 3, pose)

    dt = r.table(data, "desk", _DESK_KEYS)
    desk_size = r.vector(
        dt, "desk.size", 2, "[width, depth] with finite numbers > 0 (m)", positive=True
    )

    st = r.table(data, "sheet", _SHEET_KEYS)
    if "preset" in st:
        preset = st["preset"]
        if preset not in geometry.SHEET_PRESETS:
            raise r.error("sheet.preset", preset, f"one of {sorted(geometry.SHEET_PRESETS)}")
        if "size" in st:
            raise r.error("sheet.size", st["size"], "either sheet.size or sheet.preset, not both")
        sheet_size = np.array(geometry.SHEET_PRESETS[preset], dtype=float)
    else:
        sheet_size = r.vector(
            st,
            "sheet.size",
            2,
            "[length_x, length_y] with finite numbers > 0 (m), or sheet.preset",
            positive=True,
        )
    sheet_start = r.vector(st, "sheet.start", 3, pose)
    sheet_goal = r.vector(st, "sheet.goal", 3, pose)
    tol = r.maybe_vector(
        st, "sheet.tolerance", 2, "[position_m, angle_rad] with finite numbers > 0", positive=True
    )
    tolerance = (0.005, math.radians(2.0)) if tol is None else (float(tol[0]), float(tol[1]))

    mt = r.table(data, "margins", {f.name for f in fields(Margins)}, required=False)
    md = Margins()
    margins = Margins(
        **{
            f.name: r.number(mt, f"margins.{f.name}", nonneg=True, default=getattr(md, f.name))
            for f in fields(Margins)
        }
    )

    obstacles: list[FloatArray] = []
    raw_obs = data.get("obstacles", [])
    if not isinstance(raw_obs, list):
        raise r.error("obstacles", raw_obs, "an array of [[obstacles]] tables")
    for i, ob in enumerate(raw_obs):
        key = f"obstacles[{i}]"
        if not isinstance(ob, Mapping) or set(ob) - {"polygon", "name"}:
            raise r.error(key, ob, "a table with polygon = [[x, y], ...] (and an optional name)")
        poly = ob.get("polygon")
        ok = (
            isinstance(poly, list)
            and len(poly) >= 3
            and all(isinstance(p, list) and len(p) == 2 for p in poly)
            and all(is_finite_number(x) for p in poly for x in p)
        )
        if not ok:
            raise r.error(f"{key}.polygon", poly, "a list of at least 3 [x, y] points (m)")
        arr = np.array(poly, dtype=float)
        if not geometry.is_simple_polygon(arr):
            raise r.error(f"{key}.polygon", poly, "a simple polygon (no crossing edges, area > 0)")
        obstacles.append(arr)

    planner = data.get("planner", {})
    if not isinstance(planner, Mapping):
        raise r.error("planner", planner, "a [planner] table")

    physics = _physics(r, data, robot)
    sensing_table = data.get("sensing", {})
    if not isinstance(sensing_table, Mapping):
        raise r.error("sensing", sensing_table, "a [sensing] table")
    try:
        sensing = sensing_from_table(sensing_table)
    except InvalidValueError as exc:
        raise r.error(exc.field, exc.value, exc.accepted) from None

    world = World(
        desk_size=desk_size, sheet_size=sheet_size, obstacles=tuple(obstacles), margins=margins
    )
    scenario = Scenario(
        name=name,
        robot=robot,
        world=world,
        robot_start=robot_start,
        sheet_start=sheet_start,
        sheet_goal=sheet_goal,
        tolerance=tolerance,
        robot_goal=robot_goal,
        planner=dict(planner),
        physics=physics,
        sensing=sensing,
        description=description,
        source=source,
    )
    check_scenario(scenario)
    return scenario


def _physics(r: _Reader, data: Mapping[str, Any], robot: Robot) -> PhysicsParams:
    """The [physics] table (docs/physics.md); every key optional."""
    table = r.table(data, "physics", set(PHYSICS_KEYS), required=False)
    try:
        params = PhysicsParams(**dict(table))
        params.check_robot(robot.half_length, robot.half_width)
    except InvalidValueError as exc:
        raise r.error(exc.field, exc.value, exc.accepted) from None
    except TypeError as exc:  # pragma: no cover - unknown keys are refused above
        raise r.error("physics", dict(table), str(exc)) from None
    return params


def check_scenario(s: Scenario) -> None:
    """Refuse a start that breaks a constraint and a goal the sheet cannot occupy."""
    src = s.source
    M = clearance_matrix(s.world, s.robot, s.robot_start, s.shape_start)
    worst = int(np.argmin(M))
    if M[worst] < 0:
        c = CONSTRAINTS[worst]
        # Name the key the constraint depends on: the sheet's own constraints are fixed by moving
        # the sheet, the robot's by moving the robot (hands/feet depend on both: name the robot).
        on_sheet = c.name in ("sheet_on_desk", "sheet_clear_of_obstacles")
        key, value = ("sheet.start", s.sheet_start) if on_sheet else ("robot.start", s.robot_start)
        raise ScenarioError(
            key,
            value.tolist(),
            f"a start that satisfies {c.name} ({c.description}); its clearance is "
            f"{M[worst]:+.4f} m",
            src,
        )
    corners = geometry.rectangle_corners(s.sheet_goal, s.world.sheet_size)
    on_desk = geometry.inside_desk(corners, s.world.desk_size).min() - s.world.margins.sheet
    if on_desk < 0:
        raise ScenarioError(
            "sheet.goal",
            s.sheet_goal.tolist(),
            f"a goal with the whole sheet on the {s.world.desk_size.tolist()} m desk "
            f"(a corner is {-on_desk:.4f} m off it)",
            src,
        )
    for i, ob in enumerate(s.world.obstacles):
        gap = float(geometry.polygon_clearance(corners, ob))
        if gap < s.world.margins.obstacles:
            raise ScenarioError(
                "sheet.goal",
                s.sheet_goal.tolist(),
                f"a goal with the sheet clear of obstacles[{i}] (clearance {gap:+.4f} m, "
                f"margin {s.world.margins.obstacles} m)",
                src,
            )
    if s.robot_goal is not None:
        S_goal = se2.relative(s.sheet_goal, s.robot_goal)
        M = clearance_matrix(s.world, s.robot, s.robot_goal, S_goal)
        worst = int(np.argmin(M))
        if M[worst] < 0:
            c = CONSTRAINTS[worst]
            raise ScenarioError(
                "robot.goal",
                s.robot_goal.tolist(),
                f"a final robot pose that satisfies {c.name} ({c.description}) with the sheet "
                f"at its goal; its clearance is {M[worst]:+.4f} m",
                src,
            )


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ScenarioError(
            "(file)", str(p), f"a readable scenario file ({exc.strerror})"
        ) from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ScenarioError("(syntax)", str(exc), "valid TOML", str(p)) from None
    return scenario_from_dict(data, source=str(p))


def default_scenario_text() -> str:
    """The embedded default scenario's TOML text."""
    return (
        resources.files("mobipulator")
        .joinpath(f"data/scenarios/{DEFAULT_SCENARIO_NAME}.toml")
        .read_text(encoding="utf-8")
    )


def default_scenario() -> Scenario:
    """The embedded default scenario (same as scenarios/a4-carry.toml in the repository)."""
    data = tomllib.loads(default_scenario_text())
    return scenario_from_dict(data, source=f"<embedded {DEFAULT_SCENARIO_NAME}.toml>")


def scenario_or_default(path: str | Path | None) -> Scenario:
    return default_scenario() if path is None else load_scenario(path)


__all__ = [
    "DEFAULT_SCENARIO_NAME",
    "InvalidValueError",
    "Scenario",
    "check_scenario",
    "default_scenario",
    "load_scenario",
    "scenario_from_dict",
]

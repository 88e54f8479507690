"""Scenario files (TOML, docs/scenario-format.md): robot, desk, sheet start and goal, obstacles.

Bad input is rejected here, where it enters, with an error naming the file, the key, the value and
what is accepted. Nothing below this layer re-validates.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from mobipulator import geometry, se2
from mobipulator.constraints import clearance_matrix, violation_text, worst_constraint
from mobipulator.errors import InvalidValueError, ScenarioError, is_finite_number
from mobipulator.inputs import load_toml
from mobipulator.physics import PHYSICS_KEYS, PhysicsParams
from mobipulator.planning.registry import PLANNERS
from mobipulator.robot import RANGES as ROBOT_RANGES
from mobipulator.robot import Robot, range_text
from mobipulator.se2 import FloatArray
from mobipulator.sensing import SensingConfig, sensing_from_table
from mobipulator.world import Margins, World

DEFAULT_SCENARIO_NAME = "a4-carry"
#: What a scenario file is, for error messages.
SCENARIO_FILE = "a UTF-8 TOML scenario (docs/scenario-format.md)"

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
_PLANNER_KEYS = {"name", "time_budget"}

# Accepted ranges of the physical quantities (docs/scenario-format.md): a desk of 1e308 m is a
# typo, and a number that large would overflow the planner's arithmetic.
#: Desk width and depth [m].
DESK_SIZE_RANGE = (0.05, 100.0)
#: Sheet side lengths [m].
SHEET_SIZE_RANGE = (0.01, 10.0)
#: |x|, |y| of poses and obstacle points [m], |theta| of poses [rad].
COORDINATE_LIMIT = 1000.0
#: Goal tolerance: position [m], angle [rad].
TOLERANCE_RANGES = ((1e-6, 1.0), (1e-6, math.pi))
#: Each clearance margin [m].
MARGIN_RANGE = (0.0, 1.0)
#: Vertices of one obstacle polygon.
MAX_POLYGON_VERTICES = 4096
#: Obstacles of a scenario, and their vertices together: what keeps the clearance checks and
#: the planner's preprocessing within a fraction of a second (``--time-budget`` is kept).
MAX_OBSTACLES = 256
MAX_TOTAL_VERTICES = 4096
#: Largest scenario file [bytes]: 4,096 vertices with comments are about 150 kB.
MAX_SCENARIO_BYTES = 1 << 20
#: [planner] time_budget [s].
TIME_BUDGET_RANGE = (1e-3, 3600.0)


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
        low: float,
        high: float,
        rule: str,
        *,
        default: float | None = None,
    ) -> float:
        """The number at ``key``, finite and in [low, high]; ``rule`` says so to the user."""
        name = key.split(".")[-1]
        if name not in data:
            if default is not None:
                return default
            raise self.error(key, None, f"{rule} (missing)")
        v = data[name]
        if not is_finite_number(v) or not low <= v <= high:
            raise self.error(key, v, rule)
        return float(v)

    def maybe_vector(
        self,
        data: Mapping[str, Any],
        key: str,
        n: int,
        what: str,
        ranges: Sequence[tuple[float, float]],
    ) -> FloatArray | None:
        """The list of ``n`` finite numbers at ``key`` (element i in ``ranges[i]``), or None when
        the key is absent."""
        name = key.split(".")[-1]
        if name not in data:
            return None
        v = data[name]
        ok = (
            isinstance(v, list)
            and len(v) == n
            and all(is_finite_number(x) for x in v)
            and all(lo <= x <= hi for x, (lo, hi) in zip(v, ranges, strict=True))
        )
        if not ok:
            raise self.error(key, v, what)
        return np.array(v, dtype=float)

    def vector(
        self,
        data: Mapping[str, Any],
        key: str,
        n: int,
        what: str,
        ranges: Sequence[tuple[float, float]],
    ) -> FloatArray:
        """Like :meth:`maybe_vector` for a required key."""
        v = self.maybe_vector(data, key, n, what, ranges)
        if v is None:
            raise self.error(key, None, f"{what} (missing)")
        return v


#: What a pose in a scenario file is, for error messages, and the range of each element.
_POSE_TEXT = f"[x, y, theta] with finite numbers (m, m, rad), each within +/-{COORDINATE_LIMIT:g}"
_POSE_RANGES = [(-COORDINATE_LIMIT, COORDINATE_LIMIT)] * 3


@dataclass(frozen=True)
class _SheetTable:
    """The [sheet] table read: side lengths [m], start and goal poses on the desk
    (x [m], y [m], theta [rad]), goal tolerance (position [m], angle [rad])."""

    size: FloatArray
    start: FloatArray
    goal: FloatArray
    tolerance: tuple[float, float]


def scenario_from_dict(data: Mapping[str, Any], source: str = "<scenario>") -> Scenario:
    """Build and validate a scenario from parsed TOML.

    The tables are read in a fixed order (top level, robot, desk, sheet, margins, obstacles,
    planner, physics, sensing), so a file with several mistakes is refused for the first one;
    then the task itself is checked (:func:`check_scenario`).
    """
    r = _Reader(source)
    name, description = _header(r, data, source)
    robot, robot_start, robot_goal = _robot_table(r, data)
    desk_size = _desk_table(r, data)
    sheet = _sheet_table(r, data)
    margins = _margins_table(r, data)
    obstacles = _obstacles(r, data)
    planner = _planner_table(r, data)
    physics = _physics(r, data, robot)
    sensing = _sensing(r, data)
    world = World(desk_size=desk_size, sheet_size=sheet.size, obstacles=obstacles, margins=margins)
    scenario = Scenario(
        name=name,
        robot=robot,
        world=world,
        robot_start=robot_start,
        sheet_start=sheet.start,
        sheet_goal=sheet.goal,
        tolerance=sheet.tolerance,
        robot_goal=robot_goal,
        planner=dict(planner),
        physics=physics,
        sensing=sensing,
        description=description,
        source=source,
    )
    check_scenario(scenario)
    return scenario


def _header(r: _Reader, data: Mapping[str, Any], source: str) -> tuple[str, str]:
    """The top level: a table of known keys; its ``name`` (default the file's stem) and
    ``description``."""
    if not isinstance(data, Mapping):
        raise r.error("(top level)", type(data).__name__, "a table of scenario keys")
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
    return name, description


def _robot_table(
    r: _Reader, data: Mapping[str, Any]
) -> tuple[Robot, FloatArray, FloatArray | None]:
    """The [robot] table: the dimensions [m] (defaults :class:`Robot`'s), the start pose and
    the optional final pose of the robot on the desk (x [m], y [m], theta [rad])."""
    rt = r.table(data, "robot", _ROBOT_KEYS)
    defaults = Robot()
    robot_args = {
        f.name: r.number(
            rt,
            f"robot.{f.name}",
            ROBOT_RANGES[f.name][0],
            ROBOT_RANGES[f.name][1],
            range_text(*ROBOT_RANGES[f.name]),
            default=getattr(defaults, f.name),
        )
        for f in fields(Robot)
    }
    robot = Robot(**robot_args)
    robot_start = r.vector(rt, "robot.start", 3, _POSE_TEXT, _POSE_RANGES)
    robot_goal = r.maybe_vector(rt, "robot.goal", 3, _POSE_TEXT, _POSE_RANGES)
    return robot, robot_start, robot_goal


def _desk_table(r: _Reader, data: Mapping[str, Any]) -> FloatArray:
    """The [desk] table: its ``size`` (width, depth) [m]."""
    dt = r.table(data, "desk", _DESK_KEYS)
    lo, hi = DESK_SIZE_RANGE
    return r.vector(
        dt, "desk.size", 2, f"[width, depth] with numbers in [{lo:g}, {hi:g}] m", [(lo, hi)] * 2
    )


def _sheet_table(r: _Reader, data: Mapping[str, Any]) -> _SheetTable:
    """The [sheet] table: ``size`` [m] or a ``preset`` name, ``start``, ``goal`` and the
    optional ``tolerance`` (default 5 mm, 2 deg)."""
    st = r.table(data, "sheet", _SHEET_KEYS)
    if "preset" in st:
        preset = st["preset"]
        if not isinstance(preset, str) or preset not in geometry.SHEET_PRESETS:
            raise r.error("sheet.preset", preset, f"one of {sorted(geometry.SHEET_PRESETS)}")
        if "size" in st:
            raise r.error("sheet.size", st["size"], "either sheet.size or sheet.preset, not both")
        size = np.array(geometry.SHEET_PRESETS[preset], dtype=float)
    else:
        lo, hi = SHEET_SIZE_RANGE
        size = r.vector(
            st,
            "sheet.size",
            2,
            f"[length_x, length_y] with numbers in [{lo:g}, {hi:g}] m, or sheet.preset",
            [(lo, hi)] * 2,
        )
    start = r.vector(st, "sheet.start", 3, _POSE_TEXT, _POSE_RANGES)
    goal = r.vector(st, "sheet.goal", 3, _POSE_TEXT, _POSE_RANGES)
    (p_lo, p_hi), (a_lo, a_hi) = TOLERANCE_RANGES
    tol = r.maybe_vector(
        st,
        "sheet.tolerance",
        2,
        f"[position, angle] with position in [{p_lo:g}, {p_hi:g}] m and angle in "
        f"[{a_lo:g}, {a_hi:.4f}] rad",
        TOLERANCE_RANGES,
    )
    tolerance = (0.005, math.radians(2.0)) if tol is None else (float(tol[0]), float(tol[1]))
    return _SheetTable(size, start, goal, tolerance)


def _margins_table(r: _Reader, data: Mapping[str, Any]) -> Margins:
    """The optional [margins] table: each clearance margin [m] (defaults :class:`Margins`')."""
    mt = r.table(data, "margins", {f.name for f in fields(Margins)}, required=False)
    md = Margins()
    m_lo, m_hi = MARGIN_RANGE
    return Margins(
        **{
            f.name: r.number(
                mt,
                f"margins.{f.name}",
                m_lo,
                m_hi,
                f"a finite number >= 0, at most {m_hi:g} m",
                default=getattr(md, f.name),
            )
            for f in fields(Margins)
        }
    )


def _obstacles(r: _Reader, data: Mapping[str, Any]) -> tuple[FloatArray, ...]:
    """The [[obstacles]] array: each a simple polygon, (P, 2) [m] on the desk; their count and
    their vertices together are bounded first (:data:`MAX_OBSTACLES`,
    :data:`MAX_TOTAL_VERTICES`)."""
    raw_obs = data.get("obstacles", [])
    if not isinstance(raw_obs, list):
        raise r.error("obstacles", raw_obs, "an array of [[obstacles]] tables")
    if len(raw_obs) > MAX_OBSTACLES:
        raise r.error(
            "obstacles", f"{len(raw_obs)} obstacles", f"at most {MAX_OBSTACLES} obstacles"
        )
    total_vertices = sum(
        len(ob["polygon"])
        for ob in raw_obs
        if isinstance(ob, Mapping) and isinstance(ob.get("polygon"), list)
    )
    if total_vertices > MAX_TOTAL_VERTICES:
        raise r.error(
            "obstacles",
            f"{total_vertices} vertices in {len(raw_obs)} obstacles",
            f"at most {MAX_TOTAL_VERTICES} vertices in all (simplify the polygons)",
        )
    return tuple(_obstacle(r, f"obstacles[{i}]", ob) for i, ob in enumerate(raw_obs))


def is_polygon_points(poly: Any) -> bool:
    """Whether ``poly`` is a list of 3 to :data:`MAX_POLYGON_VERTICES` ``[x, y]`` lists of finite
    numbers [m] within :data:`COORDINATE_LIMIT` (an obstacle's polygon, before its geometry is
    checked); the scenario reader and the console's edits use it."""
    return (
        isinstance(poly, list)
        and 3 <= len(poly) <= MAX_POLYGON_VERTICES
        and all(isinstance(p, list) and len(p) == 2 for p in poly)
        and all(is_finite_number(x) and abs(x) <= COORDINATE_LIMIT for p in poly for x in p)
    )


def _obstacle(r: _Reader, key: str, ob: Any) -> FloatArray:
    """One [[obstacles]] table at ``key``: its ``polygon`` (P, 2) [m], 3 to
    :data:`MAX_POLYGON_VERTICES` points within :data:`COORDINATE_LIMIT`, simple; an optional
    ``name``."""
    if not isinstance(ob, Mapping) or set(ob) - {"polygon", "name"}:
        raise r.error(key, ob, "a table with polygon = [[x, y], ...] (and an optional name)")
    if not isinstance(ob.get("name", ""), str):
        raise r.error(f"{key}.name", ob["name"], "a string")
    poly = ob.get("polygon")
    lim = COORDINATE_LIMIT
    if not is_polygon_points(poly):
        raise r.error(
            f"{key}.polygon",
            poly,
            f"a list of 3 to {MAX_POLYGON_VERTICES} [x, y] points (m, each within +/-{lim:g})",
        )
    arr = np.array(poly, dtype=float)
    if not geometry.is_simple_polygon(arr):
        raise r.error(f"{key}.polygon", poly, "a simple polygon (no crossing edges, area > 0)")
    return arr


def _sensing(r: _Reader, data: Mapping[str, Any]) -> SensingConfig:
    """The optional [sensing] table (the closed loop's simulated camera)."""
    sensing_table = data.get("sensing", {})
    if not isinstance(sensing_table, Mapping):
        raise r.error("sensing", sensing_table, "a [sensing] table")
    try:
        return sensing_from_table(sensing_table)
    except InvalidValueError as exc:
        raise r.error(exc.field, exc.value, exc.accepted) from None


def _planner_table(r: _Reader, data: Mapping[str, Any]) -> dict[str, Any]:
    """The [planner] table: ``name`` (a registered planner) and ``time_budget`` [s], the
    defaults of ``mobipulator plan`` for this scenario."""
    pt = r.table(data, "planner", _PLANNER_KEYS, required=False)
    out: dict[str, Any] = {}
    if "name" in pt:
        name = pt["name"]
        if not isinstance(name, str) or name not in PLANNERS:
            raise r.error("planner.name", name, f"one of {sorted(PLANNERS)}")
        out["name"] = name
    if "time_budget" in pt:
        lo, hi = TIME_BUDGET_RANGE
        out["time_budget"] = r.number(
            pt, "planner.time_budget", lo, hi, f"a number of seconds in [{lo:g}, {hi:g}]"
        )
    return out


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


@dataclass(frozen=True)
class TaskProblem:
    """Why a task cannot be done.

    Attributes:
        key, value: the scenario key to change and its value.
        accepted: what that key would need, for a scenario file's error.
        reason: one sentence for a planning result.
    """

    key: str
    value: list[float]
    accepted: str
    reason: str


def task_problem(s: Scenario) -> TaskProblem | None:
    """The first certain reason the task cannot be done, or None.

    The one copy of the task checks, used by :func:`check_scenario` (a file is refused) and by
    :func:`mobipulator.planning.feasibility.check_task` (a planner answers INFEASIBLE at once).
    Checked in this order: the start breaks a constraint; the sheet at its goal is not wholly on
    the desk (with ``margins.sheet``); it is within ``margins.obstacles`` of an obstacle; the
    optional final robot pose breaks a constraint with the sheet at its goal.
    """
    for check in (_start_problem, _sheet_goal_problem, _robot_goal_problem):
        problem = check(s)
        if problem is not None:
            return problem
    return None


def _start_problem(s: Scenario) -> TaskProblem | None:
    """The start (robot and sheet poses) breaks a constraint."""
    M = clearance_matrix(s.world, s.robot, s.robot_start, s.shape_start)
    c, v = worst_constraint(M)
    if not v < 0:  # (a NaN clearance is no certain reason)
        return None
    # Name the key the constraint depends on: the sheet's own constraints are fixed by moving
    # the sheet, the robot's by moving the robot (hands/feet depend on both: name the robot).
    on_sheet = c.name in ("sheet_on_desk", "sheet_clear_of_obstacles")
    key, pose = ("sheet.start", s.sheet_start) if on_sheet else ("robot.start", s.robot_start)
    why = violation_text(c, v)
    return TaskProblem(
        key,
        pose.tolist(),
        f"a start that satisfies every constraint ({why})",
        f"the start breaks a constraint: {why}",
    )


def _sheet_goal_problem(s: Scenario) -> TaskProblem | None:
    """The sheet at its goal is not wholly on the desk (``margins.sheet`` [m] inside its
    edges) or is within ``margins.obstacles`` [m] of an obstacle."""
    world = s.world
    m = world.margins
    goal = np.asarray(s.sheet_goal, dtype=float)
    corners = geometry.rectangle_corners(goal, world.sheet_size)
    on_desk = geometry.inside_desk(corners, world.desk_size) - m.sheet
    k = int(np.argmin(on_desk))
    if on_desk[k] < 0:
        cx, cy = (float(x) for x in corners[k])
        W, D = (float(x) for x in world.desk_size)
        where = (
            f"corner {geometry.CORNER_NAMES[k]} at ({cx:.3f}, {cy:.3f}) m is {-on_desk[k]:.4f} m "
            f"outside the {W:.2f} x {D:.2f} m desk (sheet margin {m.sheet:.3f} m)"
        )
        return TaskProblem(
            "sheet.goal",
            goal.tolist(),
            f"a goal with the whole sheet on the desk ({where})",
            f"the goal puts the sheet off the desk: {where}",
        )
    for i, ob in enumerate(world.obstacles):
        gap = float(geometry.polygon_clearance(corners, ob))
        if gap < m.obstacles:
            return TaskProblem(
                "sheet.goal",
                goal.tolist(),
                f"a goal with the sheet clear of obstacles[{i}] (clearance {gap:+.4f} m, "
                f"margin {m.obstacles:.3f} m)",
                f"an obstacle is on the goal: the sheet at its goal is {gap:+.4f} m from "
                f"obstacles[{i}] (at least the obstacle margin {m.obstacles:.3f} m is needed)",
            )
    return None


def _robot_goal_problem(s: Scenario) -> TaskProblem | None:
    """The optional final robot pose breaks a constraint with the sheet at its goal."""
    if s.robot_goal is None:
        return None
    S_goal = se2.relative(np.asarray(s.sheet_goal, dtype=float), s.robot_goal)
    c, v = worst_constraint(clearance_matrix(s.world, s.robot, s.robot_goal, S_goal))
    if not v < 0:
        return None
    why = violation_text(c, v)
    return TaskProblem(
        "robot.goal",
        s.robot_goal.tolist(),
        f"a final robot pose that satisfies every constraint with the sheet at its goal ({why})",
        f"the final robot pose breaks a constraint with the sheet at its goal: {why}",
    )


def check_scenario(s: Scenario) -> None:
    """Refuse a start that breaks a constraint and a goal the sheet cannot occupy
    (:func:`task_problem`), naming the key to change."""
    problem = task_problem(s)
    if problem is not None:
        raise ScenarioError(problem.key, problem.value, problem.accepted, s.source)


#: The robot's dimensions a plan must share with the scenario it runs in: wheel speeds mean a
#: motion only for the robot they were computed for, and the margins use the wheel width.
GEOMETRY_FIELDS = ("half_length", "half_width", "wheel_radius", "wheel_width")


def check_plan_robot(scenario: Scenario, plan_robot: Robot, plan_source: str | None = None) -> None:
    """Refuse a plan made for a robot of other dimensions than the scenario's.

    The scenario's robot is the one simulated, checked and driven; a plan records the robot it
    was made for, and one made for other dimensions is refused naming both files and the field.
    (``max_wheel_speed`` may differ: the scenario's limit is the one applied.)
    """
    for name in GEOMETRY_FIELDS:
        a, b = getattr(scenario.robot, name), getattr(plan_robot, name)
        if not math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12):
            raise InvalidValueError(
                f"robot.{name}",
                b,
                f"robot.{name} = {a:g} m of the scenario {scenario.source or scenario.name} "
                "(the plan was made for another robot)",
                plan_source or "plan",
            )


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file."""
    data = load_toml(path, SCENARIO_FILE, ScenarioError, max_bytes=MAX_SCENARIO_BYTES)
    return scenario_from_dict(data, source=str(path))


def default_scenario_text() -> str:
    """The embedded default scenario's TOML text."""
    # The package's data beside its modules (installed as files, as hardware.firmware assumes
    # too), not importlib.resources: that import, with zipfile and tempfile under it, was a
    # tenth of ``mobipulator info``'s start.
    path = Path(__file__).parent / "data" / "scenarios" / f"{DEFAULT_SCENARIO_NAME}.toml"
    return path.read_text(encoding="utf-8")


def default_scenario() -> Scenario:
    """The embedded default scenario (same as scenarios/a4-carry.toml in the repository)."""
    data = tomllib.loads(default_scenario_text())
    return scenario_from_dict(data, source=f"<embedded {DEFAULT_SCENARIO_NAME}.toml>")


__all__ = [
    "DEFAULT_SCENARIO_NAME",
    "InvalidValueError",
    "Scenario",
    "check_plan_robot",
    "check_scenario",
    "default_scenario",
    "load_scenario",
    "scenario_from_dict",
    "task_problem",
]

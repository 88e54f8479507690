"""Witness points: where each constraint's clearance is attained, in the constraints layer and in
the simulator's events, against positions derived by hand and against independent geometry."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mobipulator import geometry, se2
from mobipulator.constraints import CONSTRAINT_INDEX, CONSTRAINTS, clearance_matrix, witness
from mobipulator.errors import InvalidValueError
from mobipulator.robot import DEFAULT_ROBOT
from mobipulator.scenario import Scenario, load_scenario, scenario_from_dict
from mobipulator.schedule import Plan, Segment
from mobipulator.sim import State, simulate
from mobipulator.sim.result import Event
from mobipulator.world import Margins, World

R = DEFAULT_ROBOT  # a = 0.06, b = 0.045, c = 0.0127, wheel width 0.008
HW = 0.5 * R.wheel_width
ROOT = Path(__file__).resolve().parents[1]
#: An event is located within 1e-9 s after the crossing; at the speeds below points move
#: 5e-11 m in that time, and an edge crossing at a shallow angle sits up to ten times deeper.
AT = 1e-8


def scenario(
    robot_start: list[float],
    sheet_start: list[float],
    *,
    obstacles: list[list[list[float]]] | None = None,
    obstacle_margin: float = 0.0,
) -> Scenario:
    data: dict[str, Any] = {
        "name": "witness",
        "robot": {"start": robot_start},
        "desk": {"size": [0.8, 0.6]},
        "sheet": {"size": [0.297, 0.21], "start": sheet_start, "goal": sheet_start},
        "margins": {
            "hands": 0.005,
            "feet": 0.005,
            "desk": 0.01,
            "sheet": 0.0,
            "obstacles": obstacle_margin,
        },
    }
    if obstacles:
        data["obstacles"] = [{"polygon": p} for p in obstacles]
    return scenario_from_dict(data, source="witness.toml")


def plan_of(*segs: tuple[list[float], float]) -> Plan:
    return Plan(
        R, tuple(Segment(np.array(w, dtype=float), d, f"s{i}") for i, (w, d) in enumerate(segs))
    )


def carry(heading: float, w: float) -> tuple[Scenario, np.ndarray, float]:
    """Sheet at (0.40, 0.30, heading), robot 15 cm behind its centre; carry at wheel speed w."""
    sheet_start = [0.40, 0.30, heading]
    robot_start = se2.compose(sheet_start, [-0.15, 0.0, 0.0])
    return scenario(robot_start.tolist(), sheet_start), robot_start, R.c * w


# ---------------------------------------------------------------- events, positions by hand


def test_forward_carry_witness_is_the_leading_sheet_corner() -> None:
    th = 0.1
    sc, _, v = carry(th, 4.0)
    res = simulate(sc, plan_of(([0, 0, 4.0, 4.0], 20.0)))
    e = res.events[0]
    assert e.constraint == "sheet_on_desk" and e.corner == "x+y-" and e.obstacle is None
    # The corner (hx, -hy) has the largest desk x for th > 0; it moves along (cos, sin) at v
    # and meets the desk edge x = 0.8 (sheet margin 0).
    hx, hy = 0.1485, 0.105
    cx = 0.40 + hx * math.cos(th) + hy * math.sin(th)
    cy = 0.30 + hx * math.sin(th) - hy * math.cos(th)
    t = (0.8 - cx) / (v * math.cos(th))
    assert e.time == pytest.approx(t, abs=2e-9)
    np.testing.assert_allclose(e.point_desk, [0.8, cy + v * math.sin(th) * t], atol=AT)
    np.testing.assert_allclose(e.boundary_desk, [0.8, cy + v * math.sin(th) * t], atol=AT)
    assert -1e-9 <= e.clearance <= 0.0
    # The witness corner is the sheet's corner at the event, and it is the one past the edge.
    corners = geometry.rectangle_corners(e.T_desk_sheet, sc.world.sheet_size)
    np.testing.assert_allclose(e.point_desk, corners[3], atol=0)
    assert 0.8 - e.point_desk[0] == pytest.approx(e.clearance, abs=1e-15)
    # The plot used to draw this event at the robot centre, 30 cm away.
    assert np.hypot(*(e.point_desk - e.T_desk_robot[:2])) > 0.25


def test_backward_carry_witness_is_the_leading_foot_contact() -> None:
    th = 0.1
    sc, robot_start, v = carry(th, -4.0)  # v < 0: the robot backs away with the sheet
    res = simulate(sc, plan_of(([0, 0, -4.0, -4.0], 20.0)))
    e = res.events[0]
    assert e.constraint == "wheel_on_desk_3" and e.wheel == 3
    # Foot 3 at (-a, +b) has the smallest desk x for th > 0; it must stay HW + 1 cm inside x = 0.
    x3 = robot_start[0] - R.a * math.cos(th) - R.b * math.sin(th)
    y3 = robot_start[1] - R.a * math.sin(th) + R.b * math.cos(th)
    line = HW + 0.01
    t = (x3 - line) / (-v * math.cos(th))
    assert e.time == pytest.approx(t, abs=2e-9)
    np.testing.assert_allclose(e.point_desk, [line, y3 + v * math.sin(th) * t], atol=AT)
    np.testing.assert_allclose(e.boundary_desk, [0.0, y3 + v * math.sin(th) * t], atol=AT)
    np.testing.assert_allclose(e.point_desk, se2.apply(e.T_desk_robot, [-R.a, R.b]), atol=0)
    assert e.point_desk[0] - HW - 0.01 == pytest.approx(e.clearance, abs=1e-15)
    assert -1e-9 <= e.clearance <= 0.0 and e.obstacle is None and e.corner is None


@pytest.mark.parametrize("tilt", [0.05, -0.03])
def test_slide_back_witness_is_the_foot_contact(tilt: float) -> None:
    """(w, w, 0, 0): the robot stands still and the sheet slides back into a foot."""
    S0 = np.array([-0.16, 0.01, tilt])
    sheet_start = [0.40, 0.30, 0.2]
    robot_start = se2.compose(sheet_start, S0)
    sc = scenario(robot_start.tolist(), sheet_start)
    res = simulate(sc, plan_of(([3.0, 3.0, 0.0, 0.0], 10.0)))
    e = res.events[0]
    # tilt > 0 puts foot 3 (-a, +b) further back on the sheet: foot 4 is nearer the x- edge.
    foot = 4 if tilt > 0 else 3
    assert e.constraint == f"foot_off_sheet_{foot}" and e.wheel == foot
    p_R = R.wheel_positions()[foot - 1]
    np.testing.assert_allclose(e.point_desk, se2.apply(robot_start, p_R), atol=1e-15)
    # In the sheet's frame the foot stands HW + 5 mm behind the x- edge; the boundary point is
    # the foot of the perpendicular on that edge.
    hx = 0.1485
    p_P = se2.apply_inverse(e.T_desk_sheet, e.point_desk)
    b_P = se2.apply_inverse(e.T_desk_sheet, e.boundary_desk)
    assert p_P[0] == pytest.approx(-hx - HW - 0.005, abs=AT)
    np.testing.assert_allclose(b_P, [-hx, p_P[1]], atol=1e-12)
    assert -1e-9 <= e.clearance <= 0.0


def test_robot_backing_into_an_obstacle_vertex() -> None:
    """The robot's rear edge meets the apex of a triangle; a far box comes first in the list."""
    sheet_start = [0.45, 0.31, 0.0]
    robot_start = se2.compose(sheet_start, [-0.15, 0.0, 0.0])  # (0.30, 0.31)
    apex = [0.15, 0.32]
    box = [[0.60, 0.50], [0.65, 0.50], [0.65, 0.55], [0.60, 0.55]]
    sc = scenario(
        robot_start.tolist(),
        sheet_start,
        obstacles=[box, [apex, [0.10, 0.29], [0.10, 0.35]]],
    )
    res = simulate(sc, plan_of(([0, 0, -4.0, -4.0], 10.0)))
    e = res.events[0]
    assert e.constraint == "robot_clear_of_obstacles" and e.obstacle == 1
    hx = R.a + R.c  # the footprint's half length
    t = (robot_start[0] - hx - apex[0]) / (4.0 * R.c)
    assert e.time == pytest.approx(t, abs=2e-9)
    np.testing.assert_allclose(e.point_desk, apex, atol=AT)
    np.testing.assert_allclose(e.boundary_desk, apex, atol=AT)
    ob = sc.world.obstacles[1]
    assert abs(geometry.inside_polygon(e.point_desk, ob)) < 1e-6
    assert -1e-9 <= e.clearance <= 0.0
    d = e.to_dict()
    assert d["obstacle"] == 1 and d["point_desk"] == pytest.approx(apex, abs=AT)


@pytest.mark.parametrize("margin", [0.0, 0.004])
def test_sheet_corner_into_a_wall(margin: float) -> None:
    th = 0.1
    sheet_start = [0.40, 0.30, th]
    robot_start = se2.compose(sheet_start, [-0.15, 0.0, 0.0])
    far = [[0.05, 0.50], [0.10, 0.50], [0.10, 0.55], [0.05, 0.55]]
    wall = [[0.70, 0.05], [0.75, 0.05], [0.75, 0.55], [0.70, 0.55]]
    sc = scenario(robot_start.tolist(), sheet_start, obstacles=[far, wall], obstacle_margin=margin)
    v = 4.0 * R.c
    res = simulate(sc, plan_of(([0, 0, 4.0, 4.0], 20.0)))
    e = res.events[0]
    assert e.constraint == "sheet_clear_of_obstacles" and e.obstacle == 1
    hx, hy = 0.1485, 0.105
    cx = 0.40 + hx * math.cos(th) + hy * math.sin(th)
    cy = 0.30 + hx * math.sin(th) - hy * math.cos(th)
    t = (0.70 - margin - cx) / (v * math.cos(th))
    assert e.time == pytest.approx(t, abs=2e-9)
    y = cy + v * math.sin(th) * t
    np.testing.assert_allclose(e.point_desk, [0.70 - margin, y], atol=AT)
    np.testing.assert_allclose(e.boundary_desk, [0.70, y], atol=AT)
    # The witness lies on the wall's boundary (the margin away from it) and on the sheet's.
    assert abs(geometry.inside_polygon(e.point_desk, sc.world.obstacles[1]) + margin) < 1e-6
    corners = geometry.rectangle_corners(e.T_desk_sheet, sc.world.sheet_size)
    assert abs(geometry.inside_polygon(e.point_desk, corners)) < 1e-6
    assert -1e-9 <= e.clearance <= 0.0


def test_violating_start_has_its_witness() -> None:
    sc, _, _ = carry(0.0, 1.0)
    robot_start = se2.compose(sc.sheet_start, [-0.25, 0.0, 0.0])  # hands behind the sheet
    bad = State(robot_start, np.array([-0.25, 0.0, 0.0]))
    res = simulate(sc, plan_of(([0, 0, 1, 1], 1.0)), start=bad)
    e = res.events[0]
    assert e.time == 0.0 and e.constraint == "hand_on_sheet_1"
    np.testing.assert_allclose(e.point_desk, se2.apply(robot_start, [R.a, R.b]), atol=1e-15)
    # The hand stands 4.15 cm behind the x- edge line of the sheet, level with the sheet's
    # centre line plus b: the nearest sheet point is straight ahead of it.
    np.testing.assert_allclose(e.boundary_desk, [0.40 - 0.1485, 0.30 + R.b], atol=1e-15)
    assert e.clearance == pytest.approx(-(0.25 - R.a - 0.1485) - HW - 0.005, abs=1e-15)


def test_event_dict_keeps_its_keys_and_adds_the_witness() -> None:
    sc, _, _ = carry(0.1, 4.0)
    res = simulate(sc, plan_of(([0, 0, 4.0, 4.0], 20.0)))
    d = res.to_dict()["events"][0]
    assert {
        "kind",
        "time",
        "segment",
        "constraint",
        "wheel",
        "description",
        "robot",
        "sheet",
    } <= set(d)
    e = res.events[0]
    assert d["point_desk"] == e.point_desk.tolist()
    assert d["boundary_desk"] == e.boundary_desk.tolist()
    assert d["obstacle"] is None and d["corner"] == "x+y-" and d["clearance"] == e.clearance
    bare = Event(1.0, 0, "sheet_on_desk", None, "x", np.zeros(3), np.zeros(3))
    b = bare.to_dict()
    assert b["point_desk"] is None and b["boundary_desk"] is None and b["clearance"] is None


# ------------------------------------------------------- the constraints layer, properties


def _obstacle_world() -> World:
    return load_scenario(ROOT / "scenarios" / "a4-obstacle-course.toml").world


def _random_states(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    T = np.column_stack([rng.uniform(0, 0.8, n), rng.uniform(0, 0.6, n), rng.uniform(-3, 3, n)])
    S = np.column_stack(
        [rng.uniform(-0.2, 0.2, n), rng.uniform(-0.15, 0.15, n), rng.uniform(-3, 3, n)]
    )
    return T, S


def _offset(world: World, i: int) -> float:
    """What a clearance subtracts from the plain distance: half the wheel width and a margin."""
    m = world.margins
    name = CONSTRAINTS[i].name
    for prefix, margin in (("hand", m.hands), ("foot", m.feet), ("wheel", m.desk)):
        if name.startswith(prefix):
            return HW + margin
    return m.sheet if name == "sheet_on_desk" else m.obstacles


@pytest.mark.parametrize("i", range(len(CONSTRAINTS)))
def test_witness_attains_the_clearance(i: int) -> None:
    """Batched over random states: the witness's clearance is the clearance matrix's, and the
    witness and boundary points are where they should be, checked point by point."""
    world = _obstacle_world()
    T, S = _random_states(np.random.default_rng(100 + i), 300)
    w = witness(world, R, T, S, i)
    np.testing.assert_allclose(w.clearance, clearance_matrix(world, R, T, S)[:, i], atol=1e-12)
    raw = w.clearance + _offset(world, i)
    np.testing.assert_allclose(
        np.hypot(*(w.point_desk - w.boundary_desk).T), np.abs(raw), atol=1e-12
    )
    info = CONSTRAINTS[i]
    P = se2.compose(T, se2.inverse(S))  # T_desk_sheet, independent of kinematics.desk_sheet
    if info.wheel is not None:
        px, py = R.wheel_positions()[info.wheel - 1]
        c, s = np.cos(T[:, 2]), np.sin(T[:, 2])
        contact = np.column_stack([T[:, 0] + c * px - s * py, T[:, 1] + s * px + c * py])
        np.testing.assert_allclose(w.point_desk, contact, atol=1e-15)
        if info.name.startswith("wheel"):
            x, y = w.boundary_desk.T
            W, D = world.desk_size
            on_edge = np.minimum(np.minimum(x, W - x), np.minimum(y, D - y))
            np.testing.assert_allclose(np.abs(on_edge), 0.0, atol=1e-12)
        else:
            b_P = se2.apply_inverse(P, w.boundary_desk)
            np.testing.assert_allclose(
                geometry.inside_box(b_P, world.sheet_half_extent), 0, atol=1e-12
            )
        assert (w.obstacle == -1).all() and (w.corner == -1).all()
    elif info.name == "sheet_on_desk":
        corners = geometry.rectangle_corners(P, world.sheet_size)
        picked = corners[np.arange(len(T)), w.corner]
        np.testing.assert_allclose(w.point_desk, picked, atol=1e-12)
        sd = geometry.inside_desk(corners, world.desk_size)
        assert (geometry.inside_desk(picked, world.desk_size) <= sd.min(-1) + 1e-12).all()
    else:
        if info.name == "robot_clear_of_obstacles":
            body = se2.apply(T[:, None, :], R.footprint())
        else:
            body = geometry.rectangle_corners(P, world.sheet_size)
        for k in range(len(T)):
            ob = world.obstacles[w.obstacle[k]]
            mine = geometry.polygon_clearance(body[k], ob)
            # the chosen obstacle is the nearest one
            others = [geometry.polygon_clearance(body[k], o) for o in world.obstacles]
            assert mine == pytest.approx(min(others), abs=1e-15)
            in_ob = float(geometry.inside_polygon(w.point_desk[k], ob))
            in_body = float(geometry.inside_polygon(w.point_desk[k], body[k]))
            if raw[k] >= 0:
                # Clear: the point is on the body's boundary, at the clearance from the obstacle.
                assert in_body == pytest.approx(0.0, abs=1e-12)
                assert -in_ob == pytest.approx(raw[k], abs=1e-12)
                assert float(geometry.inside_polygon(w.boundary_desk[k], ob)) == pytest.approx(
                    0.0, abs=1e-12
                )
            else:
                # Overlapping: the point lies in both polygons.
                assert in_ob >= -1e-12 and in_body >= -1e-12


def test_no_closer_point_on_the_body_than_the_witness() -> None:
    """Independent check of the obstacle witness: the body's outline, sampled finely, comes no
    nearer to the obstacle than the witness (for states clear of it)."""
    world = _obstacle_world()
    T, S = _random_states(np.random.default_rng(7), 60)
    i = CONSTRAINT_INDEX["robot_clear_of_obstacles"]
    w = witness(world, R, T, S, i)
    s = np.linspace(0.0, 1.0, 400, endpoint=False)[:, None]
    for k in range(len(T)):
        raw = float(w.clearance[k]) + world.margins.obstacles
        if raw <= 0:
            continue
        body = se2.apply(T[k], R.footprint())
        outline = np.concatenate(
            [a + s * (b - a) for a, b in zip(body, np.roll(body, -1, 0), strict=True)]
        )
        ob = world.obstacles[w.obstacle[k]]
        nearest = float(-geometry.inside_polygon(outline, ob).max())
        assert raw <= nearest + 1e-12
        assert nearest - raw < 1e-3  # the sampling step is below a millimetre


def test_polygon_witness_overlap_cases() -> None:
    B = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    # A small triangle inside B: its deepest vertex, 0.3 from B's x = 0 edge.
    A = np.array([[0.3, 0.65], [0.35, 0.85], [0.25, 0.85]])
    c, p, o = geometry.polygon_witness(A, B)
    assert c == pytest.approx(geometry.polygon_clearance(A, B), abs=1e-15)
    assert c == pytest.approx(-0.3, abs=1e-15)
    np.testing.assert_allclose(p, [0.3, 0.65]) and np.testing.assert_allclose(o, [0.0, 0.65])
    # B inside a large rectangle A: B's vertex (1, 1) is deepest, 1.2 below A's top edge.
    A2 = np.array([[-0.5, -0.7], [3.0, -0.7], [3.0, 2.2], [-0.5, 2.2]])
    c, p, o = geometry.polygon_witness(A2, B)
    assert c == pytest.approx(geometry.polygon_clearance(A2, B), abs=1e-15)
    assert c == pytest.approx(-1.2, abs=1e-12)
    np.testing.assert_allclose(p, [1.0, 1.0], atol=1e-15)
    np.testing.assert_allclose(o, [1.0, 2.2], atol=1e-15)
    # A vertex poking through an edge: the edge crossings, a hypotenuse away from the vertex,
    # are deeper than the vertex itself (polygon_clearance's definition of the depth).
    A3 = np.array([[0.5, 0.9], [0.7, 1.5], [0.3, 1.5]])
    c, p, o = geometry.polygon_witness(A3, B)
    assert c == pytest.approx(geometry.polygon_clearance(A3, B), abs=1e-15)
    assert c == pytest.approx(-math.hypot(0.1, 0.1 / 3), abs=1e-12)
    assert p[1] == pytest.approx(1.0, abs=1e-15) and abs(p[0] - 0.5) == pytest.approx(0.1 / 3)
    np.testing.assert_allclose(o, [0.5, 0.9], atol=1e-15)
    # A thin bar through B, no vertex of either inside the other: the crossing sets the depth.
    bar = np.array([[-0.5, 0.45], [1.5, 0.45], [1.5, 0.55], [-0.5, 0.55]])
    c, p, o = geometry.polygon_witness(bar, B)
    assert c == pytest.approx(geometry.polygon_clearance(bar, B), abs=1e-15)
    assert c == pytest.approx(-0.45, abs=1e-12)  # crossing points 0.45 from B's corners
    assert float(geometry.inside_polygon(p, B)) == pytest.approx(0.0, abs=1e-12)
    assert np.hypot(*(p - o)) == pytest.approx(0.45, abs=1e-12)
    # Batched: the same answers row by row.
    stack = np.stack([A2, bar])
    cb, pb, ob = geometry.polygon_witness(stack, B)
    for k, poly in enumerate((A2, bar)):
        ck, pk, ok = geometry.polygon_witness(poly, B)
        assert cb[k] == ck
        np.testing.assert_array_equal(pb[k], pk)
        np.testing.assert_array_equal(ob[k], ok)


def test_nearest_on_box_boundary() -> None:
    h = [0.2, 0.1]
    pts = np.array([[0.0, 0.05], [0.15, 0.0], [0.5, 0.5], [-0.3, 0.02], [-0.05, -0.095]])
    expect = np.array([[0.0, 0.1], [0.2, 0.0], [0.2, 0.1], [-0.2, 0.02], [-0.05, -0.1]])
    np.testing.assert_allclose(geometry.nearest_on_box_boundary(pts, h), expect, atol=1e-15)
    d = np.hypot(*(geometry.nearest_on_box_boundary(pts, h) - pts).T)
    np.testing.assert_allclose(d, np.abs(geometry.inside_box(pts, h)), atol=1e-15)


def test_no_obstacles_and_bad_index() -> None:
    world = World(np.array([0.8, 0.6]), np.array([0.297, 0.21]), margins=Margins())
    T, S = np.array([0.3, 0.3, 0.0]), np.array([-0.15, 0.0, 0.0])
    w = witness(world, R, T, S, CONSTRAINT_INDEX["sheet_clear_of_obstacles"])
    assert w.clearance == np.inf and np.isnan(w.point_desk).all() and w.obstacle == -1
    for bad in (-1, len(CONSTRAINTS)):
        with pytest.raises(InvalidValueError, match="constraint_index"):
            witness(world, R, T, S, bad)

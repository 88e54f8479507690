"""Signed clearances against hand computations and an independent implementation; triggers."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from mobipulator import se2
from mobipulator.constraints import (
    CONSTRAINT_INDEX,
    CONSTRAINT_NAMES,
    clearance_matrix,
    clearances,
    is_valid,
    switch_triggers,
    violated,
)
from mobipulator.robot import DEFAULT_ROBOT, Robot
from mobipulator.world import Margins, World

R = DEFAULT_ROBOT  # a = 0.06, b = 0.045, c = 0.0127, wheel width 0.008
HW = 0.004  # half the wheel width
SHEET = np.array([0.30, 0.20])
DESK = np.array([0.80, 0.60])
M = Margins(hands=0.005, feet=0.006, desk=0.01, sheet=0.002, obstacles=0.003)
WORLD = World(DESK, SHEET, margins=M)
T_DESK_SHEET = np.array([0.40, 0.30, 0.0])


def state(T_sheet_robot: list[float], T_desk_sheet: np.ndarray = T_DESK_SHEET) -> tuple:
    S = np.array(T_sheet_robot, dtype=float)
    return se2.compose(T_desk_sheet, S), S


# ------------------------------------------------------------ independent implementation


def rot(th: float, p: np.ndarray) -> np.ndarray:
    return np.array(
        [math.cos(th) * p[0] - math.sin(th) * p[1], math.sin(th) * p[0] + math.cos(th) * p[1]]
    )


def box_sd(p: np.ndarray, hx: float, hy: float) -> float:
    """Signed distance to the box |x| <= hx, |y| <= hy, positive inside (case analysis)."""
    x, y = abs(p[0]), abs(p[1])
    if x <= hx and y <= hy:
        return min(hx - x, hy - y)
    dx, dy = max(x - hx, 0.0), max(y - hy, 0.0)
    return -math.hypot(dx, dy)


def reference(world: World, robot: Robot, T: np.ndarray, S: np.ndarray) -> dict[str, float]:
    """All clearances without obstacles, one wheel at a time, desk and sheet frames by hand."""
    m = world.margins
    hw = 0.5 * robot.wheel_width
    hx, hy = 0.5 * world.sheet_size
    W, D = world.desk_size
    a, b = robot.a, robot.b
    out: dict[str, float] = {}
    wheels = {1: (a, b), 2: (a, -b), 3: (-a, b), 4: (-a, -b)}
    for i, (px, py) in wheels.items():
        p_sheet = S[:2] + rot(S[2], np.array([px, py]))
        sd = box_sd(p_sheet, hx, hy)
        if i <= 2:
            out[f"hand_on_sheet_{i}"] = sd - hw - m.hands
        else:
            out[f"foot_off_sheet_{i}"] = -sd - hw - m.feet
        p_desk = T[:2] + rot(T[2], np.array([px, py]))
        out[f"wheel_on_desk_{i}"] = box_sd(p_desk - [W / 2, H := D / 2], W / 2, H) - hw - m.desk
    # Sheet pose on the desk: T * S^-1.
    th = T[2] - S[2]
    centre = T[:2] - rot(th, S[:2])
    corners = [centre + rot(th, np.array([sx * hx, sy * hy])) for sx in (1, -1) for sy in (1, -1)]
    out["sheet_on_desk"] = min(box_sd(c - [W / 2, D / 2], W / 2, D / 2) for c in corners) - m.sheet
    return out


def as_dict(world: World, robot: Robot, T: np.ndarray, S: np.ndarray) -> dict[str, float]:
    return {k: float(v) for k, v in clearances(world, robot, T, S).items()}


# ------------------------------------------------------------ hand-computed states


def test_hand_computed_centred_state() -> None:
    # Robot 15 cm behind the sheet centre, heading along the sheet's x axis, no rotation.
    T, S = state([-0.15, 0.0, 0.0])
    c = as_dict(WORLD, R, T, S)
    # Hands at sheet (-0.09, +-0.045): 0.06 from x-, 0.055 from y+-.
    assert c["hand_on_sheet_1"] == pytest.approx(0.055 - HW - M.hands, abs=1e-12)
    assert c["hand_on_sheet_2"] == pytest.approx(0.055 - HW - M.hands, abs=1e-12)
    # Feet at sheet (-0.21, +-0.045): 0.06 outside the x- edge.
    assert c["foot_off_sheet_3"] == pytest.approx(0.06 - HW - M.feet, abs=1e-12)
    assert c["foot_off_sheet_4"] == pytest.approx(0.06 - HW - M.feet, abs=1e-12)
    # Desk: robot centre at (0.25, 0.30); feet at x = 0.19, hands at x = 0.31, y = 0.30 +- 0.045.
    assert c["wheel_on_desk_3"] == pytest.approx(0.19 - HW - M.desk, abs=1e-12)
    assert c["wheel_on_desk_1"] == pytest.approx(0.255 - HW - M.desk, abs=1e-12)
    # Sheet corners x 0.25..0.55, y 0.20..0.40: 0.20 from the desk's y edges.
    assert c["sheet_on_desk"] == pytest.approx(0.20 - M.sheet, abs=1e-12)
    assert c["robot_clear_of_obstacles"] == math.inf
    assert c["sheet_clear_of_obstacles"] == math.inf
    assert bool(is_valid(WORLD, R, T, S)) and violated(WORLD, R, T, S) == []


def test_hand_computed_rotated_state() -> None:
    # Robot turned +90 deg on the sheet, centre at sheet (0.1, 0.0); sheet turned 30 deg on desk.
    Tds = np.array([0.4, 0.3, math.radians(30)])
    T, S = state([0.1, 0.0, math.pi / 2], Tds)
    c = as_dict(WORLD, R, T, S)
    # Robot axes on the sheet: forward = +y_sheet, left = -x_sheet.
    # hand 1 at (0.1 - 0.045, 0.06) = (0.055, 0.06): 0.04 from y+;
    # hand 2 at (0.145, 0.06): 0.005 from x+.
    assert c["hand_on_sheet_1"] == pytest.approx(0.04 - HW - M.hands, abs=1e-12)
    assert c["hand_on_sheet_2"] == pytest.approx(0.005 - HW - M.hands, abs=1e-12)
    # foot 3 at (0.055, -0.06) inside: 0.04 from y-, so violated by that depth plus the margins.
    assert c["foot_off_sheet_3"] == pytest.approx(-0.04 - HW - M.feet, abs=1e-12)
    # foot 4 at (0.145, -0.06): 0.005 inside x+.
    assert c["foot_off_sheet_4"] == pytest.approx(-0.005 - HW - M.feet, abs=1e-12)
    names = [v.name for v in violated(WORLD, R, T, S)]
    assert names == ["hand_on_sheet_2", "foot_off_sheet_3", "foot_off_sheet_4"]
    assert not bool(is_valid(WORLD, R, T, S))
    ref = reference(WORLD, R, T, S)
    for k, v in ref.items():
        assert c[k] == pytest.approx(v, abs=1e-12), k


def test_every_constraint_violated_by_its_depth() -> None:
    """Negative clearance with magnitude = how far the point is past the line (plus margins)."""
    zero = World(DESK, SHEET, margins=Margins(0, 0, 0, 0, 0))
    # Hand 1 0.01 beyond the sheet's y+ edge: sheet y = 0.11 -> robot centre y = 0.065.
    T, S = state([-0.15, 0.065, 0.0])
    c = as_dict(zero, R, T, S)
    assert c["hand_on_sheet_1"] == pytest.approx(-0.01 - HW, abs=1e-12)
    # Foot 3 0.02 inside the sheet's x- edge: x = -0.13 -> centre x = -0.07.
    T, S = state([-0.07, 0.0, 0.0])
    c = as_dict(zero, R, T, S)
    assert c["foot_off_sheet_3"] == pytest.approx(-0.02 - HW, abs=1e-12)
    # A foot beyond a corner of the desk: desk point (-0.003, -0.004) is 0.005 outside.
    T = np.array([-0.003 + 0.06, -0.004 + 0.045, 0.0])
    S = np.array([-0.15, 0.0, 0.0])
    c = as_dict(zero, R, T, S)
    assert c["wheel_on_desk_4"] == pytest.approx(-0.005 - HW, abs=1e-12)
    # Sheet hanging 0.03 over the desk's x = 0 edge.
    T, S = state([-0.15, 0.0, 0.0], np.array([0.12, 0.3, 0.0]))
    c = as_dict(zero, R, T, S)
    assert c["sheet_on_desk"] == pytest.approx(-0.03, abs=1e-12)


def test_margins_shift_clearances_exactly() -> None:
    rng = np.random.default_rng(11)
    base = World(DESK, SHEET, margins=Margins(0, 0, 0, 0, 0))
    obstacle = np.array([[0.6, 0.5], [0.7, 0.5], [0.7, 0.58], [0.6, 0.58]])
    base = replace(base, obstacles=(obstacle,))
    m = Margins(hands=0.003, feet=0.007, desk=0.011, sheet=0.013, obstacles=0.017)
    shifted = replace(base, margins=m)
    expected_shift = np.array(
        [m.hands] * 2 + [m.feet] * 2 + [m.desk] * 4 + [m.sheet, m.obstacles, m.obstacles]
    )
    S = np.column_stack(
        [rng.uniform(-0.2, 0.1, 50), rng.uniform(-0.1, 0.1, 50), rng.uniform(-1, 1, 50)]
    )
    Tds = np.column_stack(
        [rng.uniform(0.2, 0.6, 50), rng.uniform(0.2, 0.4, 50), rng.uniform(-3, 3, 50)]
    )
    T = se2.compose(Tds, S)
    diff = clearance_matrix(base, R, T, S) - clearance_matrix(shifted, R, T, S)
    np.testing.assert_allclose(diff, np.broadcast_to(expected_shift, diff.shape), atol=1e-15)


def test_random_states_match_independent_implementation() -> None:
    rng = np.random.default_rng(12)
    robots = [R, Robot(0.08, 0.03, 0.02, 0.01, 5.0), Robot(0.05, 0.06, 0.01, 0.004, 8.0)]
    for robot in robots:
        n = 200
        S = np.column_stack([rng.uniform(-0.3, 0.3, (n, 2)), rng.uniform(-7, 7, n)])
        T = np.column_stack(
            [rng.uniform(-0.1, 0.9, n), rng.uniform(-0.1, 0.7, n), rng.uniform(-7, 7, n)]
        )
        C = clearance_matrix(WORLD, robot, T, S)
        assert C.shape == (n, len(CONSTRAINT_NAMES))
        for i in range(n):
            ref = reference(WORLD, robot, T[i], S[i])
            for k, v in ref.items():
                assert C[i, CONSTRAINT_INDEX[k]] == pytest.approx(v, abs=1e-12), k
            # Batched equals scalar.
            np.testing.assert_array_equal(C[i], clearance_matrix(WORLD, robot, T[i], S[i]))


def test_obstacle_clearances() -> None:
    # Robot at desk (0.25, 0.30) heading +x; footprint reaches x = 0.25 - (0.06 + 0.0127).
    T, S = state([-0.15, 0.0, 0.0])
    box = np.array([[0.10, 0.28], [0.15, 0.28], [0.15, 0.32], [0.10, 0.32]])
    w = replace(WORLD, obstacles=(box,))
    c = as_dict(w, R, T, S)
    assert c["robot_clear_of_obstacles"] == pytest.approx(
        0.25 - 0.0727 - 0.15 - M.obstacles, abs=1e-12
    )
    assert c["sheet_clear_of_obstacles"] == pytest.approx(0.25 - 0.15 - M.obstacles, abs=1e-12)
    # An obstacle under the sheet's far corner: 0.02 deep into the sheet's x+ y+ corner.
    tri = np.array([[0.53, 0.38], [0.65, 0.38], [0.65, 0.5]])
    w = replace(WORLD, obstacles=(box, tri))
    c = as_dict(w, R, T, S)
    assert c["sheet_clear_of_obstacles"] == pytest.approx(-0.02 - M.obstacles, abs=1e-12)
    assert c["robot_clear_of_obstacles"] == pytest.approx(
        0.25 - 0.0727 - 0.15 - M.obstacles, abs=1e-12
    )
    # The robot driving onto the box: its rear edge 0.01 into it.
    T2 = T + np.array([-(0.25 - 0.0727 - 0.15) - 0.01, 0.0, 0.0])
    c = as_dict(w, R, T2, S)
    assert c["robot_clear_of_obstacles"] == pytest.approx(-0.01 - M.obstacles, abs=1e-12)


def test_sign_conventions_constraint_by_constraint() -> None:
    """Each constraint depends on what ARCHITECTURE.md says: shape, robot pose, or both."""

    T, S = state([-0.15, 0.0, 0.0])
    base = clearance_matrix(WORLD, R, T, S)
    moved_T = T + np.array([0.05, -0.04, 0.3])  # robot moves on the desk, shape unchanged
    c = clearance_matrix(WORLD, R, moved_T, S)
    shape_only = [
        CONSTRAINT_INDEX[n]
        for n in ("hand_on_sheet_1", "hand_on_sheet_2", "foot_off_sheet_3", "foot_off_sheet_4")
    ]
    np.testing.assert_allclose(c[shape_only], base[shape_only], atol=1e-15)
    assert not np.allclose(
        c[CONSTRAINT_INDEX["wheel_on_desk_1"]], base[CONSTRAINT_INDEX["wheel_on_desk_1"]]
    )


# ------------------------------------------------------------ switch triggers (Figs. 3 and 6)


def test_hand_at_corner_fig3() -> None:
    # Feet off the sheet behind x-; hand 1 (front-left) 0.010 from the x- edge and 0.011 from y+.
    S = np.array([-0.20, 0.044, 0.0])  # hand 1 at sheet (-0.14, 0.089), hand 2 at (-0.14, -0.001)
    fired = switch_triggers(WORLD, R, S, threshold=0.003)
    assert len(fired) == 1
    t = fired[0]
    assert (t.kind, t.wheels, t.where) == ("hand_at_corner", (1,), "x-y+")
    # Clearances to the edges: 0.010 - HW - 0.005 = 0.001 (x-) and 0.011 - 0.009 = 0.002 (y+).
    assert t.clearance == pytest.approx(max(0.001, 0.002) - 0.003, abs=1e-12)
    assert switch_triggers(WORLD, R, S, threshold=0.0019) == []
    # Mirror: hand 2 at the x- y- corner.
    fired = switch_triggers(WORLD, R, S * np.array([1, -1, 1]), threshold=0.003)
    assert [(t.kind, t.wheels, t.where) for t in fired] == [("hand_at_corner", (2,), "x-y-")]


def test_hand_and_foot_at_edge_fig6() -> None:
    # Hand 1 at sheet (-0.042, 0.089): 0.011 inside y+. Foot 3 at (-0.162, 0.089): 0.012 behind
    # x-, so 0.01628 from the y+ edge's end (-0.15, 0.1).
    S = np.array([-0.102, 0.044, 0.0])
    thr = 0.008
    fired = switch_triggers(WORLD, R, S, threshold=thr)
    assert [(t.kind, t.wheels, t.where) for t in fired] == [("hand_and_foot_at_edge", (1, 3), "y+")]
    foot = math.hypot(0.012, 0.011) - HW - M.feet
    hand = 0.011 - HW - M.hands
    assert fired[0].clearance == pytest.approx(max(foot, hand) - thr, abs=1e-12)
    # Rotated sheet frame: the trigger is about the sheet's own edges, not the desk's.
    S_rot = se2.compose([0.0, 0.0, math.pi], S)  # the same stance at the opposite edge
    fired = switch_triggers(WORLD, R, S_rot, threshold=thr)
    assert [(t.kind, t.wheels, t.where) for t in fired] == [("hand_and_foot_at_edge", (1, 3), "y-")]


def test_triggers_all_and_sorted() -> None:
    S = np.array([-0.15, 0.0, 0.0])
    every = switch_triggers(WORLD, R, S, fired_only=False)
    # 2 hands x 4 corners + 2 hands x 2 feet x 4 edges.
    assert len(every) == 8 + 16
    assert [t.clearance for t in every] == sorted(t.clearance for t in every)
    assert switch_triggers(WORLD, R, S) == []

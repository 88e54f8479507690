"""The shortcut pass: biarcs, exact junctions, certified replacements (issue 26)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mobipulator import se2
from mobipulator.kinematics import run_segments
from mobipulator.planning.base import PlanningStatus
from mobipulator.planning.hard_tasks import goal_room, hard_task
from mobipulator.planning.metrics import CostWeights, cost_of
from mobipulator.planning.motion_check import Candidate, MotionChecker
from mobipulator.planning.primitives import carry, hand_pivot, hand_slide
from mobipulator.planning.search import SearchPlanner
from mobipulator.planning.shortcut import biarcs, junctions, merge_repeats, shortcut
from mobipulator.robot import DEFAULT_ROBOT
from mobipulator.schedule import Plan, Segment
from mobipulator.sim import simulate
from mobipulator.world import World
from support import work

R = DEFAULT_ROBOT
W = R.max_wheel_speed


def _unicycle(A: np.ndarray, arcs: tuple[tuple[float, float], ...]) -> np.ndarray:
    """Pose after arcs (signed length, turn) by the SE(2) exponential (independent of the
    chord formula the biarcs are solved with)."""
    P = np.asarray(A, float)
    for ell, phi in arcs:
        P = se2.compose(P, se2.exp(np.array([ell, 0.0, phi])))
    return P


def test_every_biarc_joins_its_poses() -> None:
    rng = np.random.default_rng(4)
    n = 0
    for _ in range(80):
        A = np.r_[rng.uniform(-0.3, 0.3, 2), rng.uniform(-math.pi, math.pi)]
        B = np.r_[rng.uniform(-0.3, 0.3, 2), rng.uniform(-math.pi, math.pi)]
        if rng.random() < 0.2:
            B[2] = A[2]  # parallel headings: the S-curves
        arcs = biarcs(A, B)
        assert arcs
        for ar in arcs:
            end = _unicycle(A, ar)
            assert np.hypot(*(end[:2] - B[:2])) < 1e-9
            assert abs(float(se2.wrap_angle(end[2] - B[2]))) < 1e-9
            n += 1
    assert n > 400


def test_junctions_end_on_the_state_and_keep_the_wheel_limit() -> None:
    rng = np.random.default_rng(5)
    for _ in range(15):
        X0 = (
            np.r_[rng.uniform(0, 0.5, 2), rng.uniform(-3, 3)],
            np.r_[rng.uniform(-0.1, 0.1, 2), 0.3],
        )
        X1 = (X0[0] + rng.normal(0, 0.05, 3), X0[1] + rng.normal(0, 0.03, 3))
        js = junctions(R, X0, X1, W)
        assert js
        for segs in js:
            assert 1 <= len(segs) <= 4
            T, S = run_segments(R, X0[0], X0[1], segs)
            np.testing.assert_allclose(T, X1[0], atol=1e-9)
            np.testing.assert_allclose(S, X1[1], atol=1e-9)
            for sg in segs:
                assert float(np.abs(sg.wheel_speeds).max()) == pytest.approx(W, rel=1e-12)


def test_merge_repeats_is_the_same_motion() -> None:
    a = carry(R, "L", 0.03, 0.1, W)
    b = hand_slide(R, 0.01, W)
    segs = [a, a, a, b, b, a]
    merged = merge_repeats(segs)
    assert len(merged) == 3
    assert merged[0].duration == pytest.approx(3 * a.duration)
    T0, S0 = np.array([0.3, 0.3, 0.2]), np.array([-0.1, 0.0, 0.0])
    for x, y in zip(run_segments(R, T0, S0, segs), run_segments(R, T0, S0, merged), strict=True):
        np.testing.assert_allclose(x, y, atol=1e-12)


def _wiggle() -> tuple[World, np.ndarray, np.ndarray, list[Segment]]:
    """A valid plan of twelve short carries and regrasps on an open desk."""
    sc = hard_task(0, "long").scenario
    world = World(np.array([1.2, 0.8]), sc.world.sheet_size)
    T0 = np.array([0.5, 0.4, 0.3])
    S0 = np.asarray(sc.shape_start, float)
    segs = []
    for k in range(4):
        segs.append(carry(R, "LSR"[k % 3], 0.03, 0.1, W))
        segs.append(hand_pivot(R, 0.05 * (-1) ** k, W))
        segs.append(carry(R, "S", -0.02, 0.1, W))
    return world, T0, S0, segs


def test_shortcut_shortens_a_wiggly_plan_and_keeps_it_valid_and_its_end() -> None:
    world, T0, S0, segs = _wiggle()
    checker = MotionChecker(world, R)
    assert checker.check([Candidate(T0, S0, tuple(segs))])[0]
    w = CostWeights()
    r = shortcut(R, T0, S0, segs, W, checker, w)
    assert len(r.segments) <= 4 < len(segs)
    assert r.cost_after < 0.6 * cost_of(R, segs, w)
    assert r.cost_after == pytest.approx(cost_of(R, list(r.segments), w))
    for x, y in zip(
        run_segments(R, T0, S0, segs), run_segments(R, T0, S0, r.segments), strict=True
    ):
        np.testing.assert_allclose(x, y, atol=1e-8)
    assert checker.check([Candidate(T0, S0, r.segments)])[0]
    # Deterministic, and a zero work limit only merges.
    again = shortcut(R, T0, S0, segs, W, checker, w)
    assert [s.duration for s in again.segments] == [s.duration for s in r.segments]
    none = shortcut(R, T0, S0, segs, W, checker, w, max_checks=0)
    assert none.checks == 0 and len(none.segments) == len(merge_repeats(segs))


def test_shortcut_refuses_junctions_through_obstacles() -> None:
    # Clutter with narrow passages: every junction straight from start to end hits something,
    # so the pass must keep a detour, and what it keeps runs clean in the exact simulator.
    sc = hard_task(0, "clutter-narrow").scenario
    res = SearchPlanner(shortcut_checks=0).plan(sc, **work(5.0))
    assert res.status is PlanningStatus.EXACT
    T0, S0 = np.asarray(sc.robot_start, float), sc.shape_start
    X1 = run_segments(R, T0, S0, res.plan.segments)
    checker = MotionChecker(sc.world, R)
    direct = junctions(R, (T0, S0), X1, W)
    assert direct and not checker.check([Candidate(T0, S0, js) for js in direct]).any()
    r = shortcut(R, T0, S0, res.plan.segments, W, checker, CostWeights())
    assert 2 <= len(r.segments) < len(res.plan.segments) and r.replaced >= 1
    assert simulate(sc, Plan(R, r.segments)).ok
    for x, y in zip(X1, run_segments(R, T0, S0, r.segments), strict=True):
        np.testing.assert_allclose(x, y, atol=1e-8)


def test_planner_returns_the_shortened_plan_simulated() -> None:
    sc = hard_task(1, "clutter").scenario
    res = SearchPlanner().plan(sc, **work(5.0))
    assert res.status is PlanningStatus.EXACT
    info = res.stats["shortcut"]
    assert info["used"] and info["segments_after"] < info["segments_before"]
    assert info["cost_after"] < info["cost_before"]
    assert res.stats["verified_by_simulator"]
    assert simulate(sc, res.plan).ok
    off = SearchPlanner(shortcut_checks=0).plan(sc, **work(5.0))
    assert "shortcut" not in off.stats and len(off.plan.segments) == info["segments_before"]


def test_new_hard_generators_make_what_they_say() -> None:
    for seed in range(2):
        sc = hard_task(seed, "clutter-narrow").scenario
        assert 3 <= len(sc.world.obstacles) <= 6
        assert 0.4 <= float(np.hypot(*(sc.sheet_goal[:2] - sc.sheet_start[:2]))) <= 0.7
        turn = abs(float(se2.wrap_angle(sc.sheet_goal[2] - sc.sheet_start[2])))
        assert turn <= math.pi / 2 + 1e-9
        room = goal_room(np.random.default_rng(0), sc.robot, sc.world, sc.sheet_goal)
        assert room <= 0.03
        sc = hard_task(seed, "cramped-halfturn").scenario
        turn = abs(float(se2.wrap_angle(sc.sheet_goal[2] - sc.sheet_start[2])))
        assert turn >= 0.75 * math.pi - 1e-9
        assert not sc.world.obstacles and sc.world.desk_size[1] < 0.364 + 0.1


def test_benchmark_counts_segments_by_kind() -> None:
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "benchmarks" / "planning.py"
    spec = importlib.util.spec_from_file_location("planning_benchmark", path)
    assert spec is not None and spec.loader is not None
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    kind = bench.segment_kind
    assert kind(carry(R, "L", 0.03, 0.1, W)) == "carry"
    assert kind(hand_pivot(R, 0.1, W)) == "regrasp"
    assert kind(Segment(np.array([1.0, 2.0, 3.0, -1.0]), 1.0)) == "four-wheel"
    assert kind(Segment(np.full(4, 2.0), 1.0, "", "null-space")) == "null-space"
    assert kind(Segment(np.array([1.0, 2.0, 1.0, 2.0]), 1.0, "", "side-drag")) == "side-drag"


def test_scalar_run_is_the_exact_model() -> None:
    from mobipulator.planning.shortcut import run_scalar

    rng = np.random.default_rng(8)
    for _ in range(30):
        T0 = np.r_[rng.uniform(0, 1, 2), rng.uniform(-3, 3)]
        S0 = np.r_[rng.uniform(-0.1, 0.1, 2), rng.uniform(-3, 3)]
        segs = [Segment(rng.uniform(-W, W, 4), float(rng.uniform(0.0, 2.0))) for _ in range(3)]
        for x, y in zip(run_scalar(R, T0, S0, segs), run_segments(R, T0, S0, segs), strict=True):
            np.testing.assert_allclose(x, y, atol=1e-12)


@pytest.mark.parametrize("bad", [-1, 1.5, True, "3"])
def test_bad_shortcut_checks_are_refused(bad: object) -> None:
    from mobipulator.errors import InvalidValueError

    with pytest.raises(InvalidValueError, match="shortcut_checks"):
        SearchPlanner(shortcut_checks=bad)


def test_junctions_keep_the_limits_of_the_run_they_replace() -> None:
    from mobipulator.planning.shortcut import Limits

    # A run of carries on arcs of 0.15 m and a hand pivot: junctions turn the feet no tighter
    # than 0.15 m and never drive feet and hands at once.
    run = [carry(R, "L", 0.05, 0.15, W), hand_pivot(R, 0.2, W), carry(R, "R", 0.05, 0.15, W)]
    lim = Limits.of(R, run)
    assert lim is not None and lim.feet == pytest.approx(1 / 0.15) and not lim.together
    assert math.isinf(lim.hands)  # the pivot turns the hands in place
    T0, S0 = np.array([0.4, 0.3, 0.2]), np.array([-0.1, 0.0, 0.1])
    X1 = run_segments(R, T0, S0, run)
    js = junctions(R, (T0, S0), X1, W, lim)
    assert js
    for segs in js:
        for sg in segs:
            w1, w2, w3, w4 = sg.wheel_speeds
            assert not (abs(w1) + abs(w2) > 0 and abs(w3) + abs(w4) > 0)
            if abs(w3) + abs(w4) > 0:  # feet: curvature (w4 - w3) / (b (w3 + w4))
                assert abs(w4 - w3) <= (1 / 0.15) * R.b * abs(w3 + w4) + 1e-9
    # Unlimited, the same states are also joined by four-wheel junctions.
    assert any(
        abs(sg.wheel_speeds[:2]).sum() > 0 and abs(sg.wheel_speeds[2:]).sum() > 0
        for segs in junctions(R, (T0, S0), X1, W)
        for sg in segs
    )
    assert Limits.of(R, [Segment(np.full(4, 1.0), 1.0, "", "null-space")]) is None


def test_junctions_longer_than_a_plan_segment_may_be_are_left_out() -> None:
    """A junction with a segment that would outlast MAX_SEGMENT_DURATION (a slow wheel, a long
    biarc) is no candidate; the others between the same states stay, each ending on X1."""
    from mobipulator.schedule import MAX_SEGMENT_DURATION

    X0 = (np.array([0.2, 0.2, 0.0]), np.array([0.0, 0.0, 0.3]))
    X1 = (np.array([0.3, 0.25, 0.4]), np.array([0.02, 0.01, 0.3]))
    # [rad] the largest wheel turn of one segment, junction by junction
    turns = sorted(max(sg.duration * W for sg in segs) for segs in junctions(R, X0, X1, W))
    assert turns[0] < turns[-1]
    # A wheel speed at which the junctions with the larger turns would outlast the limit:
    cut = (turns[0] + turns[-1]) / 2.0
    slow = junctions(R, X0, X1, cut / MAX_SEGMENT_DURATION)
    assert len(slow) == sum(t <= cut for t in turns)
    for segs in slow:
        assert all(sg.duration <= MAX_SEGMENT_DURATION for sg in segs)
        T, S = run_segments(R, X0[0], X0[1], segs)
        np.testing.assert_allclose(T, X1[0], atol=1e-9)
        np.testing.assert_allclose(S, X1[1], atol=1e-9)
    assert junctions(R, X0, X1, 0.5 * turns[0] / MAX_SEGMENT_DURATION) == []

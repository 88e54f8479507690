"""The compiled motion checker (_motion_kernel.c) against the numpy checker and the geometry."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from conftest import require_module
from mobipulator.constraints import clearance_matrix
from mobipulator.errors import InvalidValueError
from mobipulator.planning import motion_check
from mobipulator.planning.grasps import random_standings
from mobipulator.planning.hard_tasks import hard_task
from mobipulator.planning.motion_check import Candidate, MotionChecker
from mobipulator.planning.primitives import carry, hand_pivot, hand_slide
from mobipulator.scenario import Scenario, default_scenario
from mobipulator.schedule import Plan, Segment
from mobipulator.sim import simulate


@pytest.fixture(scope="module")
def kernel() -> object:
    """The kernel module; must be built under CI (make test builds it)."""
    module = require_module("mobipulator.planning._motion_kernel")
    assert "c" in motion_check.BACKENDS
    return module


def cluttered() -> Scenario:
    """The default task with a box, a triangle and a non-convex L (vertex counts 4, 3, 6)."""
    sc = default_scenario()
    box = np.array([[0.5, 0.1], [0.6, 0.1], [0.6, 0.2], [0.5, 0.2]])
    tri = np.array([[0.1, 0.5], [0.2, 0.55], [0.12, 0.58]])
    ell = np.array([[0.3, 0.45], [0.42, 0.45], [0.42, 0.49], [0.34, 0.49], [0.34, 0.6], [0.3, 0.6]])
    return dataclasses.replace(sc, world=dataclasses.replace(sc.world, obstacles=(box, tri, ell)))


def random_states(sc: Scenario, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Robot poses anywhere on (and past) the desk and standings near valid ones: both valid
    and broken states, obstacles overlapped deeply and barely."""
    rng = np.random.default_rng(seed)
    w = sc.world
    T = np.c_[
        rng.uniform(-0.05, w.desk_size[0] + 0.05, n),
        rng.uniform(-0.05, w.desk_size[1] + 0.05, n),
        rng.uniform(-4, 4, n),
    ]
    S = random_standings(rng, sc.robot, w.sheet_half_extent, n, w.margins)
    return T, S + rng.normal(0.0, 0.02, S.shape)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kernel_clearances_equal_clearance_matrix(kernel: object, seed: int) -> None:
    sc = cluttered() if seed == 0 else hard_task(seed, "clutter").scenario
    T, S = random_states(sc, 3000, seed)
    got = MotionChecker(sc.world, sc.robot, backend="c").clearances(T, S)
    want = clearance_matrix(sc.world, sc.robot, T, S)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    # Both signs occur in the obstacle columns, deep overlaps too.
    assert (want[:, 9:] < -0.02).sum() > 50 and (want[:, 9:] > 0).sum() > 50


def test_kernel_clearances_shape_only(kernel: object) -> None:
    sc = cluttered()
    T, S = random_states(sc, 500, 4)
    got = MotionChecker(sc.world, sc.robot, shape_only=True, backend="c").clearances(T, S)
    ref = MotionChecker(sc.world, sc.robot, shape_only=True, backend="numpy").clearances(T, S)
    np.testing.assert_allclose(got[:, :4], ref[:, :4], rtol=0, atol=1e-12)
    assert np.all(np.isinf(got[:, 4:])) and np.all(np.isinf(ref[:, 4:]))


def random_candidates(sc: Scenario, n: int, seed: int) -> list[Candidate]:
    """Carries (some far, some into obstacles), hand pivots and slides, arbitrary wheel speeds;
    one to three segments each, some with none."""
    rng = np.random.default_rng(seed)
    robot = sc.robot
    T0, S0 = np.asarray(sc.robot_start, float), np.asarray(sc.shape_start, float)
    out = []
    for i in range(n):
        segs: list[Segment] = []
        for _ in range(int(rng.integers(0, 4)) if i % 7 else 0):
            pick = rng.integers(4)
            if pick == 0:
                kind = str(rng.choice(["L", "S", "R"]))
                segs.append(carry(robot, kind, float(rng.uniform(-0.2, 0.4)), 0.1, 6.0))
            elif pick == 1:
                segs.append(hand_pivot(robot, float(rng.uniform(-0.8, 0.8)), 4.0))
            elif pick == 2:
                segs.append(hand_slide(robot, float(rng.uniform(-0.05, 0.05)), 4.0))
            else:
                segs.append(Segment(rng.uniform(-6, 6, 4), float(rng.uniform(0, 0.4))))
        out.append(Candidate(T0, S0, tuple(segs)))
    return out


@pytest.mark.parametrize("refute_first", [False, True])
def test_kernel_check_agrees_with_numpy_checker(kernel: object, refute_first: bool) -> None:
    sc = cluttered()
    cands = random_candidates(sc, 300, 11)
    fast = MotionChecker(sc.world, sc.robot, backend="c")
    ref = MotionChecker(sc.world, sc.robot, backend="numpy")
    a = fast.check(cands, refute_first=refute_first)
    b = ref.check(cands, refute_first=refute_first)
    # Exact obstacle clearances are no smaller than the numpy broad phase's lower bounds: the
    # kernel accepts everything the numpy checker accepts (and, on this seeded set, no more).
    assert not np.any(b & ~a)
    assert np.array_equal(a, b)
    assert a.sum() >= 40 and (~a).sum() >= 40
    assert fast.states_checked > 0


@pytest.mark.parametrize("task", ["cluttered", "clutter-narrow-3"])
def test_kernel_capped_obstacle_columns_decide_as_exact_ones(kernel: object, task: str) -> None:
    # The kernel computes an obstacle's clearance only below a cap just above the sample step;
    # every answer and the count of states must equal those of the exact columns.
    sc = cluttered() if task == "cluttered" else hard_task(3, "clutter-narrow").scenario
    cands = random_candidates(sc, 400, 17)
    for refute_first in (False, True):
        capped = MotionChecker(sc.world, sc.robot, backend="c")
        exact = MotionChecker(sc.world, sc.robot, backend="c")
        exact._exact_obstacles = True
        a = capped.check(cands, refute_first=refute_first)
        b = exact.check(cands, refute_first=refute_first)
        assert np.array_equal(a, b)
        assert capped.states_checked == exact.states_checked > 0
        assert a.sum() >= 20 and (~a).sum() >= 20
    one = [capped.check_one(c.T_desk_robot, c.T_sheet_robot, c.segments) for c in cands]
    ref = [exact.check_one(c.T_desk_robot, c.T_sheet_robot, c.segments) for c in cands]
    assert one == ref and capped.states_checked == exact.states_checked


def test_kernel_check_never_accepts_what_the_simulator_refuses(kernel: object) -> None:
    sc = cluttered()
    cands = [c for c in random_candidates(sc, 70, 5) if c.segments]
    ok = MotionChecker(sc.world, sc.robot, backend="c").check(cands)
    sim_ok = np.array([simulate(sc, Plan(sc.robot, c.segments)).ok for c in cands])
    assert not np.any(ok & ~sim_ok)
    assert ok.sum() >= 10 and (~sim_ok).sum() >= 10
    assert ok.sum() >= 0.8 * sim_ok.sum()


def test_kernel_chains_segments_like_the_numpy_checker(kernel: object) -> None:
    # Many segments per candidate and many candidates per call: segment starts chained in C.
    sc = default_scenario()
    robot = sc.robot
    rng = np.random.default_rng(2)
    cands = []
    for _ in range(40):
        segs = tuple(
            carry(robot, str(rng.choice(["L", "S", "R"])), float(rng.uniform(-0.04, 0.06)), 0.1, 6)
            for _ in range(6)
        )
        cands.append(Candidate(sc.robot_start, sc.shape_start, segs))
    a = MotionChecker(sc.world, robot, backend="c").check(cands)
    b = MotionChecker(sc.world, robot, backend="numpy").check(cands)
    assert np.array_equal(a, b) and 5 <= a.sum() <= 35


def test_backend_names_are_checked() -> None:
    sc = default_scenario()
    with pytest.raises(InvalidValueError, match="backend"):
        MotionChecker(sc.world, sc.robot, backend="fortran")


def test_kernel_refuses_malformed_buffers(kernel: object) -> None:
    sc = cluttered()
    checker = MotionChecker(sc.world, sc.robot, backend="c")
    k = motion_check._kernel
    assert k is not None
    T = np.zeros((2, 3))
    with pytest.raises(ValueError, match="out"):
        k.clearances(checker._c_world, checker._c_obstacles, T, T, np.zeros(5))
    with pytest.raises(ValueError, match="world"):
        k.clearances(checker._c_world[:-1], checker._c_obstacles, T, T, np.zeros(22))
    with pytest.raises(ValueError, match="obstacles"):
        k.clearances(checker._c_world, checker._c_obstacles[:-1], T, T, np.zeros(22))
    with pytest.raises(TypeError, match="float64"):
        k.clearances(checker._c_world, checker._c_obstacles, T.astype(np.float32), T, np.zeros(22))
    ok = np.ones(2)
    W, dur = np.zeros((1, 4)), np.ones(1)
    with pytest.raises(ValueError, match="owner"):  # owner out of range
        k.check(
            checker._c_world,
            checker._c_obstacles,
            np.array([2.0]),
            T,
            T,
            W,
            dur,
            np.zeros(1),
            0.01,
            True,
            0.0,
            8,
            1e-9,
            ok,
        )
    with pytest.raises(ValueError, match="modes"):  # a mode code that is none of 0, 1, 2
        k.check(
            checker._c_world,
            checker._c_obstacles,
            np.array([0.0]),
            T,
            T,
            W,
            dur,
            np.array([3.0]),
            0.01,
            True,
            0.0,
            8,
            1e-9,
            ok,
        )
    with pytest.raises(ValueError, match="resolution"):
        k.check(
            checker._c_world,
            checker._c_obstacles,
            np.array([0.0]),
            T,
            T,
            W,
            dur,
            np.zeros(1),
            0.0,
            True,
            0.0,
            8,
            1e-9,
            ok,
        )


@pytest.mark.parametrize("with_box", [False, True])
def test_kernel_checks_contact_modes_as_the_numpy_checker(kernel: object, with_box: bool) -> None:
    # From the state of test_moveset (the robot straddling a sheet corner, a null-space slide
    # away from the side-drag contacts): random chains of null-space slides, side drags,
    # carries and hand pivots, checked by both backends.
    from test_moveset import WORLD, R, _start

    from mobipulator.planning.primitives import null_slide, side_drag

    box = np.array([[0.5, 0.1], [0.6, 0.1], [0.6, 0.2], [0.5, 0.2]])
    world = dataclasses.replace(WORLD, obstacles=(box,) if with_box else ())
    rng = np.random.default_rng(3)
    T0, S0 = _start()
    cands = []
    for _ in range(150):
        segs: list[Segment] = []
        for _ in range(int(rng.integers(1, 4))):
            pick = rng.integers(4)
            if pick == 0:
                segs.append(null_slide(R, float(rng.uniform(-0.1, 0.1)), 4.0, "x", "null-space"))
            elif pick == 1:
                d = rng.uniform(-0.05, 0.05, 2)
                segs.append(side_drag(R, float(d[0]), float(d[1]), 4.0))
            elif pick == 2:
                segs.append(carry(R, "L", float(rng.uniform(-0.1, 0.1)), 0.1, 4.0))
            else:
                segs.append(hand_pivot(R, float(rng.uniform(-0.5, 0.5)), 4.0))
        cands.append(Candidate(T0, S0, tuple(segs)))
    a = MotionChecker(world, R, backend="c").check(cands)
    b = MotionChecker(world, R, backend="numpy").check(cands)
    assert np.array_equal(a, b)
    assert a.sum() >= 15 and (~a).sum() >= 15
    # Some accepted motions use the side-drag contacts.
    dragged = [any(s.mode == "side-drag" for s in c.segments) for c in cands]
    assert np.any(a & np.array(dragged))

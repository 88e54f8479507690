"""The sheet-space search's compiled kernel (_sheet_kernel.c) against its numpy reference: the
same steps, nodes, order and plans, to the bit."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from mobipulator.planning import sheet_search as ss
from mobipulator.planning import sheet_track as st
from mobipulator.planning.budget import SECONDS_PER_UNIT, Clock, now
from mobipulator.planning.hard_tasks import hard_task
from mobipulator.planning.motion_check import MotionChecker
from mobipulator.planning.search import SearchOptions
from mobipulator.robot import Robot
from mobipulator.scenario import Scenario
from mobipulator.schedule import Plan, Segment
from mobipulator.sim import simulate
from support import require_module


@pytest.fixture(autouse=True)
def _kernel_built() -> None:
    require_module("mobipulator.planning._sheet_kernel")


def test_kernel_steps_equal_numpy_sheet_steps_to_the_bit() -> None:
    robot = Robot(half_length=0.07, half_width=0.04, wheel_radius=0.015)
    assert st.kernel_robot(robot) is not None  # the kernel agrees with numpy on this machine
    rng = np.random.default_rng(3)
    for _ in range(400):
        n = int(rng.integers(2, 50))
        T = rng.uniform(-1.0, 1.0, 3) * [1.0, 1.0, 7.0]
        S = rng.uniform(-0.3, 0.3, 3) * [1.0, 1.0, 20.0]
        # Zero rows (dropped), tiny ones and zero null-space speeds among them.
        V = rng.normal(0.0, 0.01, (n, 3)) * rng.choice([0.0, 1.0, 1e-9], (n, 3))
        lam = rng.normal(0.0, 2.0, n) * rng.choice([0.0, 1.0], n)
        got = st.sheet_steps(robot, T, S, V, lam, 2.5)
        want = st.numpy_sheet_steps(robot, T, S, V, lam, 2.5)
        assert len(got[0]) == len(want[0])
        for g, w in zip(got, want, strict=True):
            assert g.tobytes() == w.tobytes()


@functools.cache
def _task(category: str, seed: int) -> tuple[Scenario, ss.CostToGo]:
    """A hard task's scenario and its sheet cost-to-go (made once per test process)."""
    sc = hard_task(seed, category).scenario
    return sc, ss.cost_to_go(sc.world, np.asarray(sc.sheet_goal, float))


def _search(category: str, seed: int, units: int, fine: bool, kernel: bool):  # type: ignore[no-untyped-def]
    """One sheet-space search under a work budget of ``units``: (result, tree, states
    checked, clock reads); the kernel's or numpy's (``kernel``)."""
    sc, ctg = _task(category, seed)
    wheel = SearchOptions().speed_fraction * sc.robot.max_wheel_speed
    goal = np.asarray(sc.sheet_goal, float)
    checker = MotionChecker(sc.world, sc.robot)
    step_pos, step_ang = (0.005, math.radians(2.0)) if fine else (0.015, math.radians(6.0))
    T = np.asarray(sc.robot_start, float)
    r = st.kernel_robot(sc.robot)
    assert r is not None
    clock = Clock(600.0, units)
    with clock.active():
        pb = ss._Problem(
            sc.robot,
            T,
            np.asarray(sc.shape_start, float),
            goal,
            sc.tolerance,
            wheel,
            now() + units * SECONDS_PER_UNIT,
            checker,
            ctg,
            8.0,
            step_pos,
            step_ang,
            0.02,
            (-1.5, -0.5, 0.0, 0.5, 1.5),
            (-sc.robot.a, sc.robot.a),
        )
        res, tree = ss._kernel_search(r, pb) if kernel else ss._numpy_search(pb)
    return sc, res, tree, checker.states_checked, clock.count


def _numpy_nodes(tree: ss._SheetTree) -> np.ndarray:
    """The numpy tree's nodes in the kernel's ``Tree.nodes`` layout."""
    rows = []
    for i in range(len(tree.Ts)):
        m = tree.motion[i]
        if m is None:
            w, d = np.zeros(4), 0.0
        elif isinstance(m, Segment):
            w, d = m.wheel_speeds, m.duration
        else:
            w, d = m[0], m[1]
        head = [tree.Ts[i], tree.Ss[i], tree.Ps[i], [tree.hs[i], tree.gs[i], tree.parent[i]]]
        rows.append(np.concatenate([*head, w, [d], tree.ks[i]]))
    return np.array(rows)


@pytest.mark.parametrize(
    ("category", "seed", "units", "fine"),
    [
        ("cramped-halfturn", 5, 500, False),
        ("cramped-halfturn", 2, 300, True),
        ("clutter-narrow", 1, 150, False),
    ],
)
def test_kernel_search_makes_the_numpy_search_nodes_in_its_order(
    category: str, seed: int, units: int, fine: bool
) -> None:
    # Every node (states, sheet pose, cost-to-go, cost so far, parent, motion, closed-set key)
    # in the same order, the same result, the same motion checks and clock reads: the same
    # work-budget answers.
    sc, ref, ref_tree, ref_states, ref_reads = _search(category, seed, units, fine, False)
    _, res, tree, states, reads = _search(category, seed, units, fine, True)
    want = _numpy_nodes(ref_tree)
    got = np.empty((tree.size, ss._sheet_kernel.NODE_LEN))  # type: ignore[union-attr]
    tree.nodes(got)
    assert len(want) > 200 and got.shape == want.shape
    assert got.tobytes() == want.tobytes()
    assert (states, reads) == (ref_states, ref_reads)
    assert (res.reached, res.expansions, res.why, res.closest) == (
        ref.reached,
        ref.expansions,
        ref.why,
        ref.closest,
    )
    assert res.T_desk_robot.tobytes() == ref.T_desk_robot.tobytes()
    assert res.T_sheet_robot.tobytes() == ref.T_sheet_robot.tobytes()
    assert [(s.wheel_speeds.tobytes(), s.duration, s.label) for s in res.segments] == [
        (s.wheel_speeds.tobytes(), s.duration, s.label) for s in ref.segments
    ]
    # The kernel's moves run in the exact simulator without an event, to its predicted state.
    sim = simulate(sc, Plan(sc.robot, res.segments))
    assert sim.ok
    np.testing.assert_allclose(sim.final.T_desk_robot, res.T_desk_robot, atol=1e-9)
    np.testing.assert_allclose(sim.final.T_sheet_robot, res.T_sheet_robot, atol=1e-9)


def test_kernel_search_reaches_the_goal_as_numpy_does() -> None:
    # small-13 with coarse steps reaches its goal: the found node and its path are the same.
    _, ref, *_ = _search("small", 13, 4000, False, False)
    sc, res, *_ = _search("small", 13, 4000, False, True)
    assert ref.reached and res.reached and res.why == "reached the goal"
    assert res.expansions == ref.expansions
    assert [s.wheel_speeds.tobytes() for s in res.segments] == [
        s.wheel_speeds.tobytes() for s in ref.segments
    ]
    sim = simulate(sc, Plan(sc.robot, res.segments))
    assert sim.ok and sim.goal_error()[0] <= sc.tolerance[0]


def test_without_the_kernel_sheet_search_runs_numpy(monkeypatch: pytest.MonkeyPatch) -> None:
    robot = Robot()
    monkeypatch.setattr(st, "KERNEL", False)
    assert st.kernel_robot(robot) is None
    calls: list[str] = []
    real = ss._numpy_search

    def spy(*args, **kwargs):  # type: ignore[no-untyped-def]
        calls.append("numpy")
        return real(*args, **kwargs)

    monkeypatch.setattr(ss, "_numpy_search", spy)
    sc, ctg = _task("small", 13)
    with Clock(60.0, 20).active():
        res = ss.sheet_search(
            sc.robot,
            sc.world,
            np.asarray(sc.robot_start, float),
            sc.shape_start,
            np.asarray(sc.sheet_goal, float),
            sc.tolerance,
            1.0,
            now() + 20 * SECONDS_PER_UNIT,
            MotionChecker(sc.world, sc.robot),
            ctg=ctg,
        )
    assert calls == ["numpy"] and res.expansions >= 1


def test_kernel_refuses_malformed_buffers() -> None:
    kernel = ss._sheet_kernel
    assert kernel is not None
    q = np.zeros(kernel.PARAMS_LEN)
    with pytest.raises(ValueError, match="params of"):
        kernel.Tree(q[:-1], np.zeros(5), np.zeros(8), 2, 2, 2)
    with pytest.raises(ValueError, match="table of nx"):
        kernel.Tree(q, np.zeros(5), np.zeros(7), 2, 2, 2)
    with pytest.raises(TypeError, match="float64"):
        kernel.Tree(q, np.zeros(5, np.float32), np.zeros(8), 2, 2, 2)
    tree = kernel.Tree(q, np.zeros(5), np.zeros(8), 2, 2, 2)
    assert tree.pop() == -1  # empty
    with pytest.raises(IndexError, match="node 0"):
        tree.motion(0, np.zeros(11))
    with pytest.raises(ValueError, match="steps: expected"):
        kernel.steps(
            np.zeros(3),
            np.zeros(3),
            np.zeros(3),
            np.zeros(6),
            np.zeros(2),
            1.0,
            np.zeros(8),
            np.zeros(2),
            np.zeros(6),
            np.zeros(6),
        )

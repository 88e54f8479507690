"""The search's hot paths in the C kernels against their Python references, bit for bit.

The heuristic (:meth:`search._Run.heuristic`), the analytic expansion's Reeds-Shepp words
(:meth:`search._HybridAStar.carry_words`), the children's poses and closed-set cells
(:meth:`search._HybridAStar.compose`, :meth:`~search._HybridAStar.keys`): each against the numpy
or public function it replaces, and whole plans with every kernel path against every reference.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from conftest import require_module
from mobipulator import se2
from mobipulator.planning import search
from mobipulator.planning.budget import now
from mobipulator.planning.hard_tasks import hard_task
from support import work


@pytest.fixture(scope="module")
def kernels() -> None:
    require_module("mobipulator.planning._rs_kernel")
    require_module("mobipulator.planning._motion_kernel")
    assert search._rs_c is not None and search._mk is not None, "kernels built before 26d"


def _prepared(category: str, seed: int) -> search._Run:
    sc = hard_task(seed, category).scenario
    run_ = search._Run(search.SearchOptions(), sc, 600.0, now())
    assert run_.prepare() is None
    return run_


def _both(monkeypatch: pytest.MonkeyPatch, flag: str, f: Any, *args: Any) -> tuple[Any, Any]:
    """``f(*args)`` with the kernel path (``search.<flag>`` True), then with the reference."""
    monkeypatch.setattr(search, flag, True)
    fast = f(*args)
    monkeypatch.setattr(search, flag, False)
    return fast, f(*args)


def test_heuristic_in_the_kernel_equals_numpy(
    kernels: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Estimates and goal orders equal the numpy reference at every level, ties included (two
    equal goals and unreachable ones: the order is numpy's stable one)."""
    run_ = _prepared("clutter-narrow", 0)
    rng = np.random.default_rng(3)
    K = run_.roadmap.hcost.shape[0]
    for level in search._levels(run_.o, run_.robot.b):
        run_.set_level(level)
        for _ in range(25):
            n = int(rng.integers(1, 25))
            Ts = np.c_[rng.uniform(-0.1, 1.3, n), rng.uniform(-0.1, 0.9, n), rng.uniform(-7, 7, n)]
            ks = rng.integers(0, K, n).tolist()
            (h, o), (h_ref, o_ref) = _both(monkeypatch, "_HEURISTIC_KERNEL", run_.heuristic, Ts, ks)
            assert h.tobytes() == h_ref.tobytes() and np.array_equal(o, o_ref)
    # Ties: goals 0 and 1 made equal, goal 2 unreachable from every shape node.
    run_.goal_Q = np.ascontiguousarray(np.r_[run_.goal_Q[:1], run_.goal_Q])
    hc = np.c_[run_.goal_hcost[:, :1], run_.goal_hcost]
    hc[:, 2] = math.inf
    run_.goal_hcost = np.ascontiguousarray(hc)
    run_.goals = [run_.goals[0], *run_.goals]
    Ts = np.c_[rng.uniform(0, 1.2, 30), rng.uniform(0, 0.8, 30), rng.uniform(-4, 4, 30)]
    ks = rng.integers(0, K, 30).tolist()
    (h, o), (h_ref, o_ref) = _both(monkeypatch, "_HEURISTIC_KERNEL", run_.heuristic, Ts, ks)
    assert h.tobytes() == h_ref.tobytes() and np.array_equal(o, o_ref)
    assert np.isfinite(h).all()
    # Each row has goal 1 right after its equal twin, goal 0 (the stable order).
    m = o.shape[1]
    assert np.array_equal(np.flatnonzero(o == 1) % m, np.flatnonzero(o == 0) % m + 1)


def test_carry_words_in_the_kernel_equal_the_public_function(
    kernels: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Words and signed lengths equal reeds_shepp.shortest_and_cheapest_words', float for
    float, at the three levels' radii and cusp weights, for far goals and goals within 1e-9."""
    run_ = _prepared("corner2", 1)
    astar = search._HybridAStar(run_)
    rng = np.random.default_rng(5)
    words = 0
    for level in search._levels(run_.o, run_.robot.b):
        run_.set_level(level)
        for i in range(400):
            Q0 = np.array([rng.uniform(0, 1), rng.uniform(0, 1), rng.uniform(-7, 7)])
            scale = (1.0, 1e-3, 1e-9)[i % 3]
            Q1 = Q0 + scale * rng.normal(size=3)
            fast, ref = _both(monkeypatch, "_HEURISTIC_KERNEL", astar.carry_words, Q0, Q1)
            assert repr(fast) == repr(ref)
            words += len(ref)
    assert words > 1300  # the shortest and the cheapest differ in some


def test_children_poses_and_cells_in_the_kernel_equal_the_reference(
    kernels: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Composed poses equal se2.compose's bit for bit; cells equal key's, on cell boundaries
    (halves round to even) and at headings of +-pi and beyond."""
    run_ = _prepared("clutter-narrow", 0)
    rng = np.random.default_rng(7)
    for level in search._levels(run_.o, run_.robot.b):
        run_.set_level(level)
        astar = search._HybridAStar(run_)
        for _ in range(60):
            T = np.array([rng.uniform(-1, 2), rng.uniform(-1, 2), rng.uniform(-9, 9)])
            fast, ref = _both(monkeypatch, "_CHILD_KERNEL", astar.compose, T, astar.all_moves)
            assert fast.tobytes() == ref.tobytes()
        n = 400
        half = (rng.integers(-60, 60, n) + 0.5) * level.xy
        th = np.r_[
            (rng.integers(-30, 30, n // 2) + 0.5) * level.heading,
            rng.choice([math.pi, -math.pi, 3 * math.pi, 0.0, -0.0], n - n // 2),
        ]
        Ts = np.c_[half, rng.uniform(-1, 2, n), th]
        kids = [
            (T, int(k), (), None, off)
            for T, k, off in zip(Ts, range(n), [0.0, 0.01] * 200, strict=True)
        ]
        fast, ref = _both(monkeypatch, "_CHILD_KERNEL", astar.keys, Ts, kids)
        assert fast == ref
        n_h = round(2 * math.pi / level.heading)
        assert {c[2] for c in ref} <= set(range(n_h)) and len({c[2] for c in ref}) >= n_h // 2
    assert se2.compose(np.zeros(3), np.zeros((1, 3))).shape == (1, 3)


def test_plans_equal_with_every_reference_path(
    kernels: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Under a work budget, the plans of the kernel paths and of the references are the same,
    byte for byte, with the same expansions, states checked and cost: a forward plan on a
    cluttered desk, and a timeout on a small desk through every stage (the finer levels with
    half-length carries and repositioning, the sheet stages)."""

    def plan(category: str, seed: int, seconds: float) -> tuple[object, ...]:
        res = search.SearchPlanner().plan(hard_task(seed, category).scenario, **work(seconds))
        segs = [(s.wheel_speeds.tobytes(), s.duration, s.label, s.mode) for s in res.plan.segments]
        st = res.stats
        return res.status.value, segs, st["expansions"], st["states_checked"], st["cost"]

    tasks = [("clutter-narrow", 0, 1.0), ("small", 3, 0.4)]
    fast = [plan(*t) for t in tasks]
    for flag in ("_HEURISTIC_KERNEL", "_CHILD_KERNEL"):
        monkeypatch.setattr(search, flag, False)
    assert [plan(*t) for t in tasks] == fast
    assert [p[0] for p in fast] == ["exact", "timeout"]
    assert all(int(p[2]) > 20 for p in fast)


def test_the_search_loop_restores_the_cyclic_collector() -> None:
    """The collector paused for the search loop is running again after a plan, and one paused
    by the caller stays paused."""
    import gc

    sc = hard_task(0, "corner2").scenario
    assert gc.isenabled()
    res = search.SearchPlanner().plan(sc, **work(0.2))
    assert gc.isenabled() and res.stats["expansions"] > 0
    gc.disable()
    try:
        search.SearchPlanner().plan(sc, **work(0.2))
        assert not gc.isenabled()
    finally:
        gc.enable()

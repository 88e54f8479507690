"""Scalar fast paths of the search against the array implementations they replaced."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import require_module
from mobipulator import se2
from mobipulator.kinematics import robot_twist, robot_twist_relative_to_sheet, sheet_twist_at_robot
from mobipulator.planning import reeds_shepp as rs
from mobipulator.planning.metrics import segment_counts
from mobipulator.planning.reachability import separated
from mobipulator.robot import DEFAULT_ROBOT, Robot
from mobipulator.schedule import PlanFormatError, Segment
from mobipulator.world import World
from support import work

_TINY = 1e-12


def _sign_changes(values: np.ndarray) -> int:
    s = np.sign(values[np.abs(values) > _TINY])
    return int(np.count_nonzero(s[1:] != s[:-1]))


def segment_counts_numpy(robot: Robot, segments: list[Segment]) -> dict[str, float]:
    """The array implementation segment_counts had before its scalar loop."""
    if not segments:
        return {"duration": 0.0, "switches": 0, "reversals": 0, "rotation": 0.0, "together": 0.0}
    W = np.stack([s.wheel_speeds for s in segments])
    dur = np.array([s.duration for s in segments])
    moving = dur > 0
    W, dur = W[moving], dur[moving]
    xi = robot_twist(robot, W)
    xs = sheet_twist_at_robot(robot, W)
    xr = robot_twist_relative_to_sheet(robot, W)
    r_mov = np.abs(xi).max(-1) > _TINY
    s_mov = np.abs(xs).max(-1) > _TINY
    mode = r_mov.astype(int) + 2 * s_mov.astype(int)
    m = mode[mode > 0]
    return {
        "duration": float(dur.sum()),
        "switches": int(np.count_nonzero(m[1:] != m[:-1])),
        "reversals": _sign_changes(xi[:, 0]) + _sign_changes(xr[:, 0]),
        "rotation": float(np.sum(np.abs(xi[:, 2]) * dur)),
        "together": float(np.sum(dur[r_mov & s_mov])),
    }


def test_segment_counts_equal_the_array_implementation() -> None:
    rng = np.random.default_rng(4)
    # Wheel-speed patterns: carries (feet only), regrasps (hands only), null-space slides (all
    # equal), still segments, and arbitrary speeds; some of zero duration.
    patterns = [
        lambda: np.r_[0.0, 0.0, rng.uniform(-6, 6, 2)],
        lambda: np.r_[rng.uniform(-6, 6, 2), 0.0, 0.0],
        lambda: np.full(4, rng.uniform(-6, 6)),
        lambda: np.zeros(4),
        lambda: rng.uniform(-6, 6, 4),
    ]
    for _ in range(300):
        n = int(rng.integers(0, 14))
        segs = [
            Segment(
                patterns[int(rng.integers(len(patterns)))](),
                float(rng.choice([0.0, rng.uniform(0, 2)])),
            )
            for _ in range(n)
        ]
        got, want = segment_counts(DEFAULT_ROBOT, segs), segment_counts_numpy(DEFAULT_ROBOT, segs)
        assert got.keys() == want.keys()
        for key in ("switches", "reversals"):
            assert got[key] == want[key]
        for key in ("duration", "rotation", "together"):
            assert got[key] == pytest.approx(want[key], rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("bad", [np.nan, np.inf, 1e5, -1e5])
def test_segment_refuses_bad_wheel_speeds(bad: float) -> None:
    with pytest.raises(PlanFormatError, match="wheel_speeds"):
        Segment(np.array([0.0, bad, 0.0, 0.0]), 1.0)


def test_weighted_shortest_path_is_the_first_cheapest_of_all_paths() -> None:
    rng = np.random.default_rng(9)
    for _ in range(150):
        q0 = rng.uniform(-1, 1, 3)
        q1 = rng.uniform(-1, 1, 3)
        # Nonzero weights (with none, shortest_path takes the lengths-only kernel).
        w_rev, w_cusp = float(rng.choice([0.0, 0.5])), float(rng.choice([0.05, 0.3]))
        kw = {"reverse_cost_per_m": w_rev, "cusp_cost": w_cusp}
        got = rs.shortest_path(q0, q1, 0.1, **kw)
        want = rs.all_paths(q0, q1, 0.1, **kw)[0]
        assert (got.word, got.lengths, got.cost) == (want.word, want.lengths, want.cost)


def test_reachability_straight_line_and_flood_fill_agree() -> None:
    # A wall across a 1.2 x 0.6 desk with a 0.3 m gap; the sheet (A5: its centre needs 0.148 m)
    # crosses it from (0.3, y0) to (1.0, y1). Straight through the gap: the line test decides;
    # from below to above the gap: only the flood fill can tell, and must say connected too.
    # A gap too narrow: separated either way.
    size = np.array([0.21, 0.148])
    for gap, ys, want in (
        (0.3, (0.3, 0.3), None),
        (0.3, (0.08, 0.52), None),
        (0.12, (0.3, 0.3), "another free region"),
    ):
        lo, hi = 0.3 - gap / 2, 0.3 + gap / 2
        walls = (
            np.array([[0.6, -0.1], [0.62, -0.1], [0.62, lo], [0.6, lo]]),
            np.array([[0.6, hi], [0.62, hi], [0.62, 0.7], [0.6, 0.7]]),
        )
        world = World(np.array([1.2, 0.6]), size, walls)
        got = separated(world, np.array([0.3, ys[0], 0.0]), np.array([1.0, ys[1], 0.0]))
        assert (got is None) if want is None else (want in got)


@pytest.mark.parametrize("backend", ["c", "numpy"])
def test_shortest_and_cheapest_are_the_shortest_and_the_cheapest(
    backend: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    if backend == "c":
        require_module("mobipulator.planning._rs_kernel")
        assert "c" in rs.BATCH_BACKENDS
    monkeypatch.setattr(rs, "BATCH_BACKEND", backend)
    rng = np.random.default_rng(12)
    for _ in range(300):
        q0, q1 = rng.uniform(-0.5, 0.5, 3), rng.uniform(-0.5, 0.5, 3)
        q1[2] = rng.uniform(-np.pi, np.pi)
        w_rev, w_cusp = float(rng.choice([0.0, 0.5])), float(rng.choice([0.0, 0.05, 0.3]))
        short, cheap = rs.shortest_and_cheapest(
            q0, q1, 0.1, reverse_cost_per_m=w_rev, cusp_cost=w_cusp
        )
        assert short.length == pytest.approx(rs.distance(q0, q1, 0.1), rel=1e-9, abs=1e-9)
        ref = rs.all_paths(q0, q1, 0.1, reverse_cost_per_m=w_rev, cusp_cost=w_cusp)[0]
        assert cheap.cost == pytest.approx(ref.cost, rel=1e-12, abs=1e-12)
        for path in (short, cheap):
            np.testing.assert_allclose(rs.end_pose(path, q0)[:2], q1[:2], atol=1e-9)
            dth = (rs.end_pose(path, q0)[2] - q1[2] + np.pi) % (2 * np.pi) - np.pi
            assert abs(dth) < 1e-9


def test_shortest_and_cheapest_c_kernel_equals_its_python_twin() -> None:
    kernel = require_module("mobipulator.planning._rs_kernel")
    rng = np.random.default_rng(13)
    for _ in range(2000):
        x, y = rng.uniform(-8, 8, 2)
        phi = float(rng.uniform(-np.pi, np.pi))
        w_rev, w_cusp = float(rng.choice([0.0, 0.5])), float(rng.choice([0.0, 0.5, 3.0]))
        got = kernel.shortest_and_cheapest(x, y, phi, w_rev, w_cusp, rs.GEAR_TOL)
        want = rs._shortest_and_cheapest(x, y, phi, w_rev, w_cusp)
        assert got[0] == want[0] and got[2] == want[2]
        np.testing.assert_allclose(got[1], want[1], rtol=0, atol=1e-13)
        np.testing.assert_allclose(got[3], want[3], rtol=0, atol=1e-13)


def test_shortest_and_cheapest_words_are_the_paths_words_and_lengths() -> None:
    rng = np.random.default_rng(14)
    for _ in range(300):
        q0, q1 = rng.uniform(-0.5, 0.5, 3), rng.uniform(-0.5, 0.5, 3)
        w_cusp = float(rng.choice([0.0, 0.05, 0.3]))
        paths = rs.shortest_and_cheapest(q0, q1, 0.1, cusp_cost=w_cusp)
        words = rs.shortest_and_cheapest_words(q0, q1, 0.1, cusp_cost=w_cusp)
        assert words == tuple((p.word, p.lengths) for p in paths)


def _builders(robot: Robot) -> list[Segment]:
    """One segment of every builder of primitives, at assorted signs and sizes."""
    from mobipulator.planning import primitives as pr

    w = 0.8 * robot.max_wheel_speed
    out: list[Segment] = []
    for s in (1.0, -1.0):
        out += [pr.carry(robot, kind, s * 0.07, r, w) for kind in pr.KINDS for r in (0.04, 0.1)]
        out += [
            pr.turn_in_place(robot, s * 0.3, w),
            pr.hand_pivot(robot, s * 0.2, w),
            pr.single_hand_pivot(robot, 1, s * 0.2, w),
            pr.single_hand_pivot(robot, 2, s * 0.2, w),
            pr.hand_slide(robot, s * 0.01, w),
            pr.null_slide(robot, s * 0.02, w),
            pr.null_slide(robot, s * 0.02, w, mode="null-space"),
        ]
    return out + list(pr.reverse(out))


def test_primitives_make_the_segments_the_checked_constructor_makes() -> None:
    robot = DEFAULT_ROBOT
    for sg in _builders(robot):
        ref = Segment(np.array(sg.wheel_speeds), sg.duration, sg.label, sg.mode)
        assert sg.wheel_speeds.tobytes() == ref.wheel_speeds.tobytes()
        assert (sg.duration, sg.label, sg.mode) == (ref.duration, ref.label, ref.mode)
        assert type(sg.duration) is float and not sg.wheel_speeds.flags.writeable
        assert np.abs(sg.wheel_speeds).max() <= 0.8 * robot.max_wheel_speed * (1 + 1e-12)


@pytest.mark.parametrize("speed", [np.nan, np.inf, 1e5])
def test_primitives_refuse_what_the_segment_refuses(speed: float) -> None:
    from mobipulator.planning import primitives as pr

    with pytest.raises(PlanFormatError):
        pr.hand_pivot(DEFAULT_ROBOT, 0.2, speed)
    with pytest.raises(PlanFormatError):
        pr.carry(DEFAULT_ROBOT, "L", np.nan, 0.1, 4.0)


def test_check_one_equals_the_batch_check() -> None:
    from mobipulator.planning.hard_tasks import hard_task
    from mobipulator.planning.motion_check import Candidate, MotionChecker

    require_module("mobipulator.planning._motion_kernel")
    sc = hard_task(3, "clutter-narrow").scenario
    checker = MotionChecker(sc.world, sc.robot, 0.008)
    assert checker.backend == "c"
    motions = [(sg,) for sg in _builders(sc.robot)]
    rng = np.random.default_rng(15)
    got = []
    for _ in range(200):
        segs = motions[int(rng.integers(len(motions)))]
        # Standings near the sheet's start (some valid, many not).
        S = np.array([rng.uniform(-0.12, 0.0), rng.uniform(-0.03, 0.03), rng.uniform(-0.3, 0.3)])
        T = sc.sheet_start + np.r_[rng.uniform(-0.05, 0.05, 2), rng.uniform(-0.5, 0.5)]
        T = se2.compose(T, S)
        want = bool(checker.check([Candidate(T, S, segs)])[0])
        assert checker.check_one(T, S, segs) is want
        got.append(want)
    assert 0 < sum(got) < len(got)  # both answers tested


def test_search_plans_equal_with_the_checked_paths(monkeypatch: pytest.MonkeyPatch) -> None:
    """The search's fast paths (unchecked segment building, cached kernel arrays) give the
    same plan, byte for byte, as the checked constructor and the batch check under a work
    budget (machine-independent)."""
    from mobipulator.planning import primitives as pr
    from mobipulator.planning.hard_tasks import hard_task
    from mobipulator.planning.motion_check import Candidate, MotionChecker
    from mobipulator.planning.search import SearchPlanner

    require_module("mobipulator.planning._motion_kernel")
    sc = hard_task(0, "corner2").scenario

    def plan() -> tuple[str, list[tuple[bytes, float, str, str]], int]:
        res = SearchPlanner().plan(sc, **work(1.0))
        segs = [(s.wheel_speeds.tobytes(), s.duration, s.label, s.mode) for s in res.plan.segments]
        return res.status.value, segs, int(res.stats["expansions"])

    fast = plan()
    monkeypatch.setattr(
        pr, "made_segment", lambda w, d, label, mode="dual": Segment(w, d, label, mode)
    )
    monkeypatch.setattr(
        MotionChecker,
        "check_one",
        lambda self, T, S, segs: bool(self.check([Candidate(T, S, segs)])[0]),
    )
    checked = plan()
    assert fast == checked
    assert fast[0] == "exact" and fast[2] > 20


def test_rear_axle_pose_is_the_composition_to_the_bit() -> None:
    from mobipulator.planning.primitives import rear_axle_pose

    rng = np.random.default_rng(16)
    T = rng.uniform(-4, 4, (5000, 3))
    T[::5] = 0.0
    T[1::5, 2] = -0.0
    T[2::5] = -0.0
    T[3::5, 2] = np.pi
    offset = np.array([-DEFAULT_ROBOT.a, 0.0, 0.0])
    assert rear_axle_pose(DEFAULT_ROBOT, T).tobytes() == se2.compose(T, offset).tobytes()
    for row in T[:20]:
        assert rear_axle_pose(DEFAULT_ROBOT, row).tobytes() == se2.compose(row, offset).tobytes()


def test_analytic_carries_in_the_kernel_equal_the_python_reference() -> None:
    """MotionChecker.check_carries (segments made and checked in C) against the search's
    Python path (segments from primitives.carry, the end test, the batch check), motion by
    motion: the same kept motions, the same answers, the same states counted; carries that
    miss their goal and motions with no segment included."""
    from mobipulator.planning.hard_tasks import hard_task
    from mobipulator.planning.motion_check import Candidate, MotionChecker
    from mobipulator.planning.primitives import carry, hand_pivot, rear_axle_pose
    from mobipulator.planning.search import _carry_end

    require_module("mobipulator.planning._motion_kernel")
    sc = hard_task(3, "clutter-narrow").scenario
    robot, r, wheel = sc.robot, 0.1, 5.0
    fast = MotionChecker(sc.world, robot, 0.008)
    ref = MotionChecker(sc.world, robot, 0.008)
    rng = np.random.default_rng(21)
    kept_all, ok_all = [], []
    for trial in range(60):
        # From the start state (valid), and from standings near it (many not).
        S = np.asarray(sc.shape_start, float)
        if trial % 2:
            S = S + np.r_[rng.uniform(-0.02, 0.02, 2), rng.uniform(-0.2, 0.2)]
        T = se2.compose(sc.sheet_start, S)
        heads, froms, goals, words = [], [], [], []
        for j in range(4):
            head = () if j == 0 else (hand_pivot(robot, float(rng.uniform(-0.3, 0.3)), wheel),)
            Q0 = rear_axle_pose(robot, T)
            Qg = se2.compose(Q0, np.r_[rng.uniform(-0.05, 0.1, 2), rng.uniform(-0.8, 0.8)])
            if trial % 10 == 0 and j == 0:
                Qg = Q0.copy()  # no carry at all: a motion of no segment
            word = rs.shortest_and_cheapest_words(Q0, Qg, r)[j % 2]
            if j == 3:
                Qg = Qg + np.array([0.0, 1e-5, 0.0])  # a carry that misses its goal
            heads.append(head)
            froms.append(T)
            goals.append(Qg)
            words.append(word)
        got = fast.check_carries(T, S, heads, np.array(froms), np.array(goals), words, r, wheel)
        assert got is not None
        kept, ok = got
        want_kept, motions = [], []
        for head, Tf, Qg, word in zip(heads, froms, goals, words, strict=True):
            tail = tuple(
                carry(robot, k, v, r, wheel) for k, v in zip(*word, strict=True) if abs(v) > 1e-12
            )
            end = se2.compose(Tf, np.zeros(3))
            for sg in tail:  # the scalar carry end of the search
                end = np.array(_carry_end(robot, end, (sg,)))
            Q_end = rear_axle_pose(robot, end)
            miss = float(np.hypot(*(Q_end[:2] - Qg[:2])))
            good_end = miss <= 1e-7 and abs(float(se2.wrap_angle(Q_end[2] - Qg[2]))) <= 1e-7
            want_kept.append(good_end)
            if good_end:
                motions.append(Candidate(T, S, head + tail))
        want_ok = ref.check(motions, refute_first=True)
        assert kept.tolist() == want_kept
        assert ok[kept].tolist() == want_ok.tolist() and not ok[~kept].any()
        assert fast.states_checked == ref.states_checked
        kept_all += kept.tolist()
        ok_all += ok[kept].tolist()
    assert 0 < sum(ok_all) < len(ok_all) and 0 < sum(kept_all) < len(kept_all)


def test_search_plans_equal_with_the_python_analytic_expansion(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The analytic expansion made and checked in the kernel gives the same plan, byte for
    byte, and the same counts as its Python reference, under a work budget."""
    from mobipulator.planning import search
    from mobipulator.planning.hard_tasks import hard_task

    require_module("mobipulator.planning._motion_kernel")

    def plan(category: str, seed: int) -> tuple[object, ...]:
        res = search.SearchPlanner().plan(hard_task(seed, category).scenario, **work(1.0))
        segs = [(s.wheel_speeds.tobytes(), s.duration, s.label, s.mode) for s in res.plan.segments]
        st = res.stats
        return res.status.value, segs, st["expansions"], st["states_checked"], st["cost"]

    tasks = [("clutter-narrow", 0), ("corner2", 1)]
    fast = [plan(*t) for t in tasks]
    monkeypatch.setattr(search, "_ANALYTIC_KERNEL", False)
    assert [plan(*t) for t in tasks] == fast
    assert all(p[0] == "exact" and int(p[2]) > 20 for p in fast)

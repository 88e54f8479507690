"""Best-first search in the sheet's space, over four-wheel sheet moves (a planner stage).

The sheet is holonomic under four driving wheels (:mod:`mobipulator.planning.sheet_track`), so its
own path problem is a shortest path in its free space (poses ``(x, y, theta)`` with every corner on
the desk and clear of obstacles; a grid cell counts as free where some pose inside it may be, and
as blocked by an obstacle only where the sheet's inscribed disk touches it, so that the heuristic
stays optimistic, cheap, and connected through passages narrower than a cell). :func:`cost_to_go`
solves it once on a grid (1 cm, 5 degrees on desks up to 0.5 x 0.4 m, coarser on larger ones; a
Dijkstra from the goal cell over the 26-neighbourhood, an angular cell costing as much as a
positional one) and is the heuristic.
:func:`sheet_search` is a weighted A* over the full state ``(T_desk_robot, T_sheet_robot)``:
children are short sheet moves -- the heuristic's descent direction, the six axis directions and
the step straight to the goal (the whole of it within one step's reach: the goal region), each
with five null-space speeds (where the robot stands afterwards) -- each a constant-wheel-speed
segment, exact, checked when popped by the certified motion validator; the closed set is a grid
over the sheet's pose and the robot's standing on it, so that where one standing runs out (the
robot walked into a sheet corner, or against the desk's edge) the search goes on with others.
Where the greedy tracker of :mod:`~mobipulator.planning.sheet_track` gets stuck, this backs up.
"""

from __future__ import annotations

import heapq
import itertools
import math
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

from mobipulator import se2
from mobipulator.geometry import inside_desk, rectangle_clearance, rectangle_corners
from mobipulator.kinematics import (
    desk_sheet,
)
from mobipulator.planning.budget import now
from mobipulator.planning.motion_check import Candidate, MotionChecker
from mobipulator.planning.sheet_track import LABEL, kernel_robot, scaled_step, sheet_steps
from mobipulator.robot import Robot
from mobipulator.schedule import Segment
from mobipulator.se2 import FloatArray
from mobipulator.world import World

# The compiled node work (setup.py builds it where a C compiler is present; optional).
_sheet_kernel: ModuleType | None
try:
    from mobipulator.planning import _sheet_kernel
except ImportError:
    _sheet_kernel = None


@dataclass(frozen=True)
class CostToGo:
    """The sheet's holonomic cost-to-go [m; an angular cell ``dth`` counts as a positional cell
    ``dxy``] on a grid, to one goal."""

    table: FloatArray  # (nx, ny, nt); inf where the goal cannot be reached or the cell is not free
    dxy: float
    dth: float
    goal: FloatArray

    def __call__(self, P: FloatArray) -> FloatArray:
        """Cost-to-go of sheet poses ``P`` (n, 3): the grid's value, but no less than the exact
        distance to the goal (the grid cannot guide within its cell)."""
        P = np.atleast_2d(P)
        nx, ny, nt = self.table.shape
        with np.errstate(invalid="ignore"):
            i = np.clip(np.rint(P[:, 0] / self.dxy), 0, nx - 1).astype(int)
            j = np.clip(np.rint(P[:, 1] / self.dxy), 0, ny - 1).astype(int)
        k = np.rint(np.mod(P[:, 2], 2 * math.pi) / self.dth).astype(int) % nt
        g = self.goal
        turn = np.abs(np.mod(P[:, 2] - g[2] + math.pi, 2 * math.pi) - math.pi)
        exact = np.hypot(P[:, 0] - g[0], P[:, 1] - g[1]) + turn * self.dxy / self.dth
        return np.maximum(self.table[i, j, k] - 1.5 * self.dxy, exact)


def grid_growth(world: World, cells: int = 160_000) -> float:
    """The factor by which :func:`cost_to_go`'s default grid grows from 1 cm x 5 degrees so that
    it has at most ``cells`` cells (1 up to a 0.5 x 0.4 m desk)."""
    width, depth = float(world.desk_size[0]), float(world.desk_size[1])

    def n_cells(grow: float) -> int:  # of the grid 1 cm x 5 degrees times grow
        return (
            (int(width / (0.01 * grow)) + 1) * (int(depth / (0.01 * grow)) + 1) * round(72 / grow)
        )

    grow = 1.0
    while n_cells(grow) > cells:
        grow *= 1.02
    return grow


def cost_to_go(
    world: World,
    goal: FloatArray,
    dxy: float | None = None,
    dth: float | None = None,
    cells: int = 160_000,
) -> CostToGo:
    """The sheet's cost-to-go to ``goal`` over its free poses on the desk (see the module).

    The grid is 1 cm x 5 degrees (``dxy`` [m], ``dth`` [rad]) where that makes at most ``cells``
    cells (a 0.5 x 0.4 m desk); on larger desks both grow by one factor until it does.
    """
    from scipy.sparse import coo_matrix  # scipy.sparse takes a third of a second to import
    from scipy.sparse.csgraph import dijkstra

    grow = grid_growth(world, cells)
    dxy = 0.01 * grow if dxy is None else dxy
    nt = round(2 * math.pi / (math.radians(5.0) * grow if dth is None else dth))
    dth = 2 * math.pi / nt
    desk = np.asarray(world.desk_size, float)
    nx, ny = int(desk[0] / dxy) + 1, int(desk[1] / dxy) + 1
    X, Y, TH = np.meshgrid(
        np.arange(nx) * dxy, np.arange(ny) * dxy, np.arange(nt) * dth, indexing="ij"
    )
    P = np.stack([X, Y, TH], -1).reshape(-1, 3)
    size = np.asarray(world.sheet_size, float)
    # A cell is free when some pose inside it may be: a pose within half a cell moves a corner by
    # at most half the cell's diagonal plus the half-diagonal of the sheet times half its turn.
    # Optimistic, so the cost-to-go stays a lower bound and a free passage narrower than a cell
    # (a tilted sheet that just fits the desk) stays connected.
    slack = 0.5 * math.hypot(dxy, dxy) + 0.5 * float(np.hypot(*size)) * 0.5 * dth
    free = inside_desk(rectangle_corners(P, size), desk).min(-1) >= world.margins.sheet - slack
    if world.obstacles:
        # Obstacles block the cells whose sheet surely touches one at every heading: the centre
        # nearer than the sheet's inscribed radius. Optimistic elsewhere (the exact test on every
        # cell costs about a second per obstacle), so the cost-to-go stays a lower bound.
        XY = np.stack([X[:, :, 0], Y[:, :, 0], np.zeros((nx, ny))], -1).reshape(-1, 3)
        near = 0.5 * float(size.min()) + world.margins.obstacles
        point = np.full(2, 1e-9)
        blocked = np.zeros(nx * ny, bool)
        for ob in world.obstacles:
            blocked |= rectangle_clearance(XY, point, ob) < near
        free &= ~np.repeat(blocked, nt)
    idx = np.arange(nx * ny * nt).reshape(nx, ny, nt)
    flat = free.reshape(-1)
    rows, cols, cost = [], [], []
    for d in itertools.product((-1, 0, 1), repeat=3):
        if d == (0, 0, 0):
            continue
        # Cells (i, j, k) -> (i + dx, j + dy, k + dt mod nt); x and y do not wrap.
        xs = slice(max(0, -d[0]), nx - max(0, d[0]))
        ys = slice(max(0, -d[1]), ny - max(0, d[1]))
        a = idx[xs, ys, :]
        b = np.roll(idx, (-d[0], -d[1], -d[2]), axis=(0, 1, 2))[xs, ys, :]
        a, b = a.ravel(), b.ravel()
        m = flat[a] & flat[b]
        rows.append(a[m])
        cols.append(b[m])
        cost.append(np.full(int(m.sum()), math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)))
    n = nx * ny * nt
    G = coo_matrix((np.concatenate(cost), (np.concatenate(rows), np.concatenate(cols))), (n, n))
    g = np.asarray(goal, float)
    gi = (
        int(np.clip(round(g[0] / dxy), 0, nx - 1)),
        int(np.clip(round(g[1] / dxy), 0, ny - 1)),
        round(float(np.mod(g[2], 2 * math.pi)) / dth) % nt,
    )
    D = dijkstra(G.tocsr(), indices=int(idx[gi])).reshape(nx, ny, nt) * dxy
    return CostToGo(D, dxy, dth, g)


@dataclass(frozen=True)
class SheetSearchResult:
    """What :func:`sheet_search` found: the segments to the goal (``reached``) or to the state
    closest to it by the cost-to-go, that state, and the expansions made."""

    segments: tuple[Segment, ...]
    T_desk_robot: FloatArray
    T_sheet_robot: FloatArray
    reached: bool
    expansions: int
    why: str
    #: the cost-to-go of the sheet's pose at the end [m]
    closest: float = math.inf


class _SheetTree:
    """The nodes of one :func:`sheet_search`, by index: state, sheet pose, cost-to-go [m],
    closed-set key, cost so far [s], parent index (-1 at the root) and the motion from it:
    wheel speeds [rad/s] and duration [s], made a segment only when it is needed (most nodes
    are never popped, and a segment costs more to make than the rest of a node)."""

    def __init__(self) -> None:
        #: closed-set cell: sheet pose (1 cm, 5 degrees), standing (1 cm, 10 degrees)
        self.cell = np.array([0.01, 0.01, math.radians(5.0), 0.01, 0.01, math.radians(10.0)])
        self.Ts: list[FloatArray] = []
        self.Ss: list[FloatArray] = []
        self.Ps: list[FloatArray] = []
        self.hs: list[float] = []
        self.ks: list[tuple[int, ...]] = []
        self.gs: list[float] = []
        self.parent: list[int] = []
        self.motion: list[tuple[FloatArray, float] | Segment | None] = []

    def keys(self, Ss: FloatArray, Ps: FloatArray) -> list[tuple[int, ...]]:
        """Closed-set keys of the standings ``Ss`` on sheets at poses ``Ps`` (n, 3); the two
        fix the robot's pose."""
        Z = np.concatenate([Ps, Ss], -1)
        Z[:, 2] = np.mod(Z[:, 2], 2 * math.pi)
        Z[:, 5] = np.mod(Z[:, 5], 2 * math.pi)
        return [tuple(r) for r in np.round(Z / self.cell).astype(np.int64).tolist()]

    def add(
        self,
        T: FloatArray,
        S: FloatArray,
        P: FloatArray,
        h: float,
        key: tuple[int, ...],
        g: float,
        parent: int,
        motion: tuple[FloatArray, float] | None,
    ) -> int:
        """Add a node; its index."""
        self.Ts.append(T)
        self.Ss.append(S)
        self.Ps.append(P)
        self.hs.append(h)
        self.ks.append(key)
        self.gs.append(g)
        self.parent.append(parent)
        self.motion.append(motion)
        return len(self.Ts) - 1

    def segment(self, n: int) -> Segment:
        """The segment from node ``n``'s parent (not the root's), made once."""
        m = self.motion[n]
        assert m is not None
        if isinstance(m, Segment):
            return m
        sg = self.motion[n] = Segment(m[0], m[1], LABEL)
        return sg

    def motion_ok(self, n: int, checker: MotionChecker) -> bool:
        """Node ``n``'s segment from its parent is valid (True at the root)."""
        if self.parent[n] < 0:
            return True
        p = self.parent[n]
        cand = Candidate(self.Ts[p], self.Ss[p], (self.segment(n),))
        return bool(checker.check([cand])[0])

    def path(self, end: int) -> tuple[Segment, ...]:
        """The segments from the root to node ``end``."""
        path: list[Segment] = []
        j = end
        while self.parent[j] >= 0:
            path.append(self.segment(j))
            j = self.parent[j]
        return tuple(reversed(path))


def _axis_steps(step_pos: float, step_ang: float) -> FloatArray:
    """The six sheet steps along the axes (x, y, theta; each way), (6, 3) [m], [rad]."""
    axes = np.zeros((6, 3))
    for ax in range(3):
        axes[2 * ax, ax] = step_pos if ax < 2 else step_ang
        axes[2 * ax + 1, ax] = -axes[2 * ax, ax]
    return axes


def _step_directions(
    h: CostToGo,
    T: FloatArray,
    P: FloatArray,
    goal: FloatArray,
    axes: FloatArray,
    pivots: FloatArray,
    step_pos: float,
    step_ang: float,
) -> FloatArray:
    """The sheet steps tried from pose ``P`` with the robot at ``T``: the heuristic's descent
    direction scaled to one step (where it has one), the six axis steps, a turn each way about
    each of the ``pivots`` (points ``(x, 0)`` of the robot's axis [m]), and the step straight to
    the goal (whole when it is within one step: the goal region)."""
    Hn = h(P[None] + axes)
    with np.errstate(invalid="ignore"):
        desc = -(Hn[0::2] - Hn[1::2])
    rows = [axes]
    for x in pivots:
        c = se2.apply(T, np.array([x, 0.0]))
        # The sheet origin's velocity when the sheet turns at unit rate about the pivot.
        turn = np.array([-(P[1] - c[1]), P[0] - c[0], 1.0])
        rows += [scaled_step(turn * sign, step_pos, step_ang)[None] for sign in (1.0, -1.0)]
    rows.append(scaled_step(goal - P, step_pos, step_ang, whole=True)[None])
    if np.all(np.isfinite(desc)) and np.any(desc != 0):
        rows.insert(0, scaled_step(desc, step_pos, step_ang)[None])
    return np.vstack(rows)


def _sheet_children(
    robot: Robot,
    checker: MotionChecker,
    T: FloatArray,
    S: FloatArray,
    dirs: FloatArray,
    lams: FloatArray,
    wheel: float,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray] | None:
    """The sheet moves from ``(T, S)`` by each step of ``dirs`` with each null-space speed of
    ``lams`` whose end state is clear: wheel speeds, durations [s], end states and sheet poses;
    None when no end state is clear (the motions are checked when popped)."""
    V = np.repeat(dirs, len(lams), 0)
    lam = np.tile(lams, len(dirs))
    W, dur, T1, S1 = sheet_steps(robot, T, S, V, lam, wheel)
    ok = np.flatnonzero(checker.clearances(T1, S1).min(-1) >= 0.0)
    if ok.size == 0:
        return None
    T1, S1, W, dur = T1[ok], S1[ok], W[ok], dur[ok]
    return W, dur, T1, S1, desk_sheet(T1, S1)


def sheet_search(
    robot: Robot,
    world: World,
    T: FloatArray,
    S: FloatArray,
    goal: FloatArray,
    tolerance: tuple[float, float],
    wheel: float,
    deadline: float,
    checker: MotionChecker,
    ctg: CostToGo | None = None,
    weight: float = 8.0,
    step_pos: float = 0.005,
    step_ang: float = math.radians(2.0),
    speed: float = 0.02,
    null_speeds: tuple[float, ...] = (-1.5, -0.5, 0.0, 0.5, 1.5),
    pivots: tuple[float, ...] = (-1.0, 1.0),
) -> SheetSearchResult:
    """Search from ``(T, S)`` until the sheet is within ``tolerance`` (m, rad) of ``goal``.

    ``weight`` inflates the heuristic (cost-to-go over ``speed`` [m/s], against the plan's
    seconds); every segment runs its fastest wheel at ``wheel`` [rad/s] and moves the sheet by at
    most ``step_pos`` [m] and ``step_ang`` [rad]; ``null_speeds`` (in units of ``wheel``) are the
    null-space speeds tried with each sheet step; ``pivots`` (in units of the robot's half
    length ``a``: -1 the rear axle's midpoint, 1 the front one's) are the points of the robot's
    axis the sheet is also turned about, a step each way: about the rear axle the standing
    stays (a carry turning in place), about the front one the robot stays (the hands turn the
    sheet), so the search can steer where the robot stands as the sheet turns, which decides
    the turns of cramped desks. Deterministic. The node work runs in the
    compiled kernel where it is built (:func:`_kernel_search`), else in numpy
    (:func:`_numpy_search`, the reference it equals to the bit).
    """
    pb = _Problem(
        robot,
        np.asarray(T, float),
        np.asarray(S, float),
        np.asarray(goal, float),
        tolerance,
        wheel,
        deadline,
        checker,
        cost_to_go(world, goal) if ctg is None else ctg,
        weight,
        step_pos,
        step_ang,
        speed,
        null_speeds,
        tuple(p * robot.a for p in pivots),
    )
    r = kernel_robot(robot)
    if r is not None and len(null_speeds) <= _MAX_LAMS and len(pivots) <= _MAX_PIVOTS:
        return _kernel_search(r, pb)[0]
    return _numpy_search(pb)[0]


@dataclass(frozen=True)
class _Problem:
    """One :func:`sheet_search`'s arguments (``pivots`` in metres, the cost-to-go made)."""

    robot: Robot
    T: FloatArray
    S: FloatArray
    goal: FloatArray
    tolerance: tuple[float, float]
    wheel: float
    deadline: float
    checker: MotionChecker
    h: CostToGo
    weight: float
    step_pos: float
    step_ang: float
    speed: float
    null_speeds: tuple[float, ...]
    pivots: tuple[float, ...]


def _numpy_search(pb: _Problem) -> tuple[SheetSearchResult, _SheetTree]:
    """:func:`sheet_search` in numpy (the reference), and its tree."""
    robot, goal, wheel, checker, h = pb.robot, pb.goal, pb.wheel, pb.checker, pb.h
    weight, step_pos, step_ang, speed = pb.weight, pb.step_pos, pb.step_ang, pb.speed
    tol_p, tol_a = 0.98 * pb.tolerance[0], 0.98 * pb.tolerance[1]
    axes = _axis_steps(step_pos, step_ang)
    pivot_x = np.array(pb.pivots, dtype=float)
    lams = np.array(pb.null_speeds) * wheel
    tree = _SheetTree()
    T, S = pb.T, pb.S
    P0 = desk_sheet(T, S)
    h0 = float(h(P0)[0])
    tree.add(T, S, P0, h0, tree.keys(S[None], P0[None])[0], 0.0, -1, None)
    count = itertools.count()
    open_: list[tuple[float, int, int]] = [(weight * h0 / speed, next(count), 0)]
    closed: set[tuple[int, ...]] = set()
    closest = (h0, 0)
    expansions = 0
    why = "the time ran out"
    found = -1
    while open_:
        if now() > pb.deadline:
            break
        _, _, n = heapq.heappop(open_)
        if tree.ks[n] in closed:
            continue
        T, S, P = tree.Ts[n], tree.Ss[n], tree.Ps[n]
        if not tree.motion_ok(n, checker):
            continue  # checked when popped: most children never are
        closed.add(tree.ks[n])
        expansions += 1
        dpos, dth = se2.distance(P, goal)
        if float(dpos) <= tol_p and float(dth) <= tol_a:
            found = n
            why = "reached the goal"
            break
        if tree.hs[n] < closest[0]:
            closest = (tree.hs[n], n)
        dirs = _step_directions(h, T, P, goal, axes, pivot_x, step_pos, step_ang)
        kids = _sheet_children(robot, checker, T, S, dirs, lams, wheel)
        if kids is None:
            continue
        W, dur, T1, S1, P1 = kids
        H = h(P1)
        g0 = tree.gs[n]
        for i, k1 in enumerate(tree.keys(S1, P1)):
            if k1 in closed or not np.isfinite(H[i]):
                continue
            g1 = g0 + float(dur[i])
            m = tree.add(T1[i], S1[i], P1[i], float(H[i]), k1, g1, n, (W[i], float(dur[i])))
            heapq.heappush(open_, (g1 + weight * tree.hs[m] / speed, next(count), m))
    else:
        why = "ran out of states"
    end = found if found >= 0 else closest[1]
    res = SheetSearchResult(
        tree.path(end), tree.Ts[end], tree.Ss[end], found >= 0, expansions, why, tree.hs[end]
    )
    return res, tree


#: The most null-space speeds and pivots the kernel takes.
_MAX_LAMS = 16 if _sheet_kernel is None else int(_sheet_kernel.MAX_LAMS)
_MAX_PIVOTS = 4 if _sheet_kernel is None else int(_sheet_kernel.MAX_PIVOTS)


def _kernel_params(r: FloatArray, pb: _Problem) -> FloatArray:
    """The kernel's search parameters (the Q_* layout of ``_sheet_kernel.c``): the robot block
    ``r`` (:func:`~mobipulator.planning.sheet_track.kernel_robot`), then the search's."""
    q = [*r, pb.wheel, pb.step_pos, pb.step_ang, pb.weight, pb.speed]
    q += [0.98 * pb.tolerance[0], 0.98 * pb.tolerance[1], *pb.goal, pb.h.dxy, pb.h.dth]
    q += [*_SheetTree().cell, len(pb.pivots), *pb.pivots, *[0.0] * (_MAX_PIVOTS - len(pb.pivots))]
    return np.array(q, dtype=float)


def _kernel_search(r: FloatArray, pb: _Problem) -> tuple[SheetSearchResult, Any]:
    """:func:`sheet_search` with the node work in the compiled kernel (its ``Tree``: node
    table, closed set, open list, children and their cost-to-go), and the tree. The loop, the
    clock reads (one per pop, as in :func:`_numpy_search`) and the motion checks stay here."""
    assert _sheet_kernel is not None
    checker = pb.checker
    q = _kernel_params(r, pb)
    lams = np.array(pb.null_speeds) * pb.wheel
    table = np.ascontiguousarray(pb.h.table, dtype=float)
    tree = _sheet_kernel.Tree(q, lams, table, *table.shape)
    tree.root(pb.T, pb.S)
    kids = int(_sheet_kernel.MAX_KIDS)
    T1, S1 = np.empty((kids, 3)), np.empty((kids, 3))
    motion = np.empty(11)
    why = "the time ran out"
    found = -1
    while True:
        if now() > pb.deadline:
            break
        n = tree.pop()
        if n == -1:
            why = "ran out of states"
            break
        if n == -2:
            continue  # closed
        p = tree.motion(n, motion)
        if p >= 0:
            seg = Segment(motion[6:10].copy(), float(motion[10]), LABEL)
            if not checker.check([Candidate(motion[0:3].copy(), motion[3:6].copy(), (seg,))])[0]:
                continue  # checked when popped: most children never are
        m = tree.expand(n, T1, S1)
        if m == -1:
            found = n
            why = "reached the goal"
            break
        if m > 0:
            tree.push(checker.clearances(T1[:m], S1[:m]))
    end = found if found >= 0 else tree.closest
    segs = tuple(Segment(np.array(w[:4]), w[4], LABEL) for w in tree.path(end))
    state = np.empty(6)
    h_end = tree.state(end, state)
    res = SheetSearchResult(
        segs, state[:3].copy(), state[3:].copy(), found >= 0, tree.expansions, why, h_end
    )
    return res, tree

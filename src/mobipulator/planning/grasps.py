"""Where the robot can stand on the sheet (grasps) and hands-only motions between them.

A *grasp* is a shape ``T_sheet_robot`` that keeps the hands inside the sheet and the feet outside:
the robot straddles one of the sheet's edges, facing inwards. In the frame of an edge (origin at
its midpoint, x along the inward normal, y along the edge) a shape is given by the front-axle
midpoint ``H`` at ``(depth, lateral)`` and the robot's ``tilt`` from the inward normal.

The regrasp graph has, per edge, a grasp at the middle and one at each end; an end grasp has its
``H`` at the same depth from both edges that meet at the corner, so a hand pivot of 90 degrees
about ``H`` turns it into the end grasp of the neighbouring edge (the robot walks round the
corner). Grasps of one edge are joined by a sideways *zigzag* of hand pivots and hand slides:
pivot by ``beta``, slide ``delta``, pivot by ``-2 beta``, slide back ``delta``, pivot by ``beta``
shifts ``H`` by ``2 delta sin(beta)`` along the edge. These motions are hands-only: the robot
stays put on the desk and the sheet moves under it. Their validity for the hands and feet
depends on the shape alone, so the graph is checked once per robot, sheet size and margins.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from mobipulator import se2
from mobipulator.geometry import EDGE_NAMES
from mobipulator.planning.budget import now, uncounted
from mobipulator.planning.motion_check import Candidate, MotionChecker
from mobipulator.planning.primitives import (
    hand_pivot,
    hand_slide,
    reverse,
    run,
    single_hand_pivot,
)
from mobipulator.robot import Robot
from mobipulator.schedule import Segment
from mobipulator.se2 import FloatArray
from mobipulator.world import Margins, World

#: A move of the hands: ("pivot", angle [rad]) about their midpoint, ("pivot1" / "pivot2",
#: angle [rad]) about hand 1 / hand 2 (the other hand alone turns), or ("slide", distance [m]).
Move = tuple[str, float]

_BETAS = tuple(math.radians(d) for d in (15.0, 22.0, 30.0))
_MAX_CYCLES = 5


@dataclass(frozen=True)
class Grasp:
    """A named shape of the regrasp graph.

    Attributes:
        name: ``"<edge>:<where>"`` with where ``mid``, ``lo`` or ``hi`` (the end at negative or
            positive lateral offset).
        edge: name from geometry.EDGE_NAMES.
        T_sheet_robot: the shape (robot pose in the sheet frame) [m, m, rad].
    """

    name: str
    edge: str
    T_sheet_robot: FloatArray


def edge_frame(edge: str, half_extent: ArrayLike) -> tuple[FloatArray, float, float]:
    """(midpoint (2,) in the sheet frame [m], inward heading [rad], half length [m]) of an edge."""
    hx, hy = (float(v) for v in np.asarray(half_extent, float))
    table = {
        "x+": ((hx, 0.0), math.pi, hy),
        "y+": ((0.0, hy), -0.5 * math.pi, hx),
        "x-": ((-hx, 0.0), 0.0, hy),
        "y-": ((0.0, -hy), 0.5 * math.pi, hx),
    }
    mid, psi, half = table[edge]
    return np.array(mid), psi, half


def shape_on_edge(
    robot: Robot, edge: str, half_extent: ArrayLike, depth: float, lateral: float, tilt: float
) -> FloatArray:
    """The shape with ``H`` at ``depth`` inside ``edge``, ``lateral`` along it, tilted ``tilt``."""
    mid, psi, _ = edge_frame(edge, half_extent)
    n = np.array([math.cos(psi), math.sin(psi)])
    t = np.array([-n[1], n[0]])
    H = mid + depth * n + lateral * t
    heading = psi + tilt
    R = H - robot.a * np.array([math.cos(heading), math.sin(heading)])
    return np.array([R[0], R[1], heading])


def edge_coordinates(
    robot: Robot, edge: str, half_extent: ArrayLike, T_sheet_robot: ArrayLike
) -> tuple[float, float, float]:
    """(depth [m], lateral [m], tilt [rad]) of a shape in the frame of ``edge``."""
    mid, psi, _ = edge_frame(edge, half_extent)
    S = np.asarray(T_sheet_robot, float)
    H = se2.apply(S, np.array([robot.a, 0.0]))
    n = np.array([math.cos(psi), math.sin(psi)])
    t = np.array([-n[1], n[0]])
    d = H - mid
    return float(d @ n), float(d @ t), float(se2.wrap_angle(S[2] - psi))


def moves_to_segments(
    robot: Robot, moves: Sequence[Move], wheel_speed: float
) -> tuple[Segment, ...]:
    """Hands-only segments for a list of moves; adjacent moves of one kind are merged."""
    merged: list[tuple[str, float]] = []
    for kind, value in moves:
        if abs(value) < 1e-12:
            continue
        if merged and merged[-1][0] == kind:
            merged[-1] = (kind, merged[-1][1] + value)
        else:
            merged.append((kind, value))
    out: list[Segment] = []
    for kind, v in merged:
        if abs(v) < 1e-12:
            continue
        if kind == "pivot":
            out.append(hand_pivot(robot, v, wheel_speed))
        elif kind in ("pivot1", "pivot2"):
            out.append(single_hand_pivot(robot, int(kind[-1]), v, wheel_speed))
        else:
            out.append(hand_slide(robot, v, wheel_speed))
    return tuple(out)


def zigzag_options(lateral: float) -> list[list[list[Move]]]:
    """Candidate zigzags that shift ``H`` by ``lateral`` [m] along the edge, depth unchanged.

    Grouped by the number of cycles (fewest first): the planner takes the quickest valid option
    of the first group that has one.
    """
    if abs(lateral) < 1e-9:
        return [[[]]]
    sigma = math.copysign(1.0, lateral)
    groups: list[list[list[Move]]] = []
    for n in range(1, _MAX_CYCLES + 1):
        group: list[list[Move]] = []
        for beta in _BETAS:
            delta = abs(lateral) / (2 * n * math.sin(beta))
            for first in (1.0, -1.0):  # deeper first, or shallower first
                b = first * sigma * beta
                cycle: list[Move] = [
                    ("pivot", b),
                    ("slide", first * delta),
                    ("pivot", -2 * b),
                    ("slide", -first * delta),
                    ("pivot", b),
                ]
                group.append(cycle * n)
        groups.append(group)
    return groups


class BudgetExceeded(Exception):
    """Raised inside the regrasp code when the caller's deadline has passed."""


def _check_deadline(deadline: float | None) -> None:
    if deadline is not None and now() > deadline:
        raise BudgetExceeded


def _shape_world(world_sheet_size: ArrayLike, margins: Margins) -> tuple[World, FloatArray]:
    """A world where only the hand and foot constraints can bind, and the robot pose used in it."""
    desk = 1000.0
    world = World(
        desk_size=np.array([desk, desk]),
        sheet_size=np.asarray(world_sheet_size, float),
        margins=margins,
    )
    return world, np.array([0.5 * desk, 0.5 * desk, 0.0])


class ShapeChecker:
    """Validity of hands-only motions for the hand and foot constraints alone."""

    def __init__(self, robot: Robot, sheet_size: ArrayLike, margins: Margins) -> None:
        self.robot = robot
        world, self._T = _shape_world(sheet_size, margins)
        self.half_extent = world.sheet_half_extent
        self._checker = MotionChecker(world, robot, resolution=0.004, shape_only=True)

    def valid(self, start: FloatArray, motions: Sequence[tuple[Segment, ...]]) -> np.ndarray:
        cands = [Candidate(self._T, np.asarray(start, float), tuple(m)) for m in motions]
        return self._checker.check(cands)

    def best(
        self,
        start: FloatArray,
        groups: Sequence[list[list[Move]]],
        wheel_speed: float,
        deadline: float | None = None,
    ) -> tuple[Segment, ...] | None:
        """The quickest valid option of the first group that has one; None when none does."""
        for options in groups:
            _check_deadline(deadline)
            segs = [moves_to_segments(self.robot, o, wheel_speed) for o in options]
            ok = self.valid(start, segs)
            best: tuple[Segment, ...] | None = None
            best_t = math.inf
            for s, good in zip(segs, ok, strict=True):
                t = sum(x.duration for x in s)
                if good and t < best_t:
                    best, best_t = s, t
            if best is not None:
                return best
        return None


def connector_options(
    robot: Robot, half_extent: ArrayLike, start: FloatArray, edge: str, depth: float, lateral: float
) -> list[list[list[Move]]]:
    """Candidate hands-only moves from the shape ``start`` to the untilted grasp at
    (``depth``, ``lateral``) of ``edge``, grouped as :func:`zigzag_options`: turn square and slide
    to the depth (in either order), then zigzag sideways."""
    d0, s0, tilt = edge_coordinates(robot, edge, half_extent, start)
    if abs(tilt) > math.radians(80.0):
        return []
    head: list[Move] = [("pivot", -tilt), ("slide", depth - d0)]
    dist = (depth - d0) / math.cos(tilt)
    head2: list[Move] = [("slide", dist), ("pivot", -tilt)]
    first = zigzag_options(lateral - s0)
    second = zigzag_options(lateral - (s0 + dist * math.sin(tilt)))
    groups: list[list[list[Move]]] = []
    for i in range(max(len(first), len(second))):
        group = [head + z for z in (first[i] if i < len(first) else [])]
        group += [head2 + z for z in (second[i] if i < len(second) else [])]
        groups.append(group)
    return groups


@dataclass(frozen=True)
class GraspGraph:
    """Grasps and the hands-only motions that join them (both directions stored).

    Attributes:
        grasps: the nodes.
        links: ``(i, j) -> segments`` taking grasp i to grasp j.
        depth: [m] of ``H`` inside the edge at every grasp of the first layer.
        anchors: the first ``anchors`` grasps are the ones :func:`connect` joins a shape to
            (the others are reached from them along links); None: all.
    """

    grasps: tuple[Grasp, ...]
    links: dict[tuple[int, int], tuple[Segment, ...]]
    depth: float
    anchors: int | None = None


def _build(
    robot: Robot,
    sheet_size: tuple[float, float],
    margins: Margins,
    wheel_speed: float,
    deadline: float | None,
) -> GraspGraph:
    checker = ShapeChecker(robot, sheet_size, margins)
    half = checker.half_extent
    hand_in = 0.5 * robot.wheel_width + margins.hands
    foot_in = 0.5 * robot.wheel_width + margins.feet
    d_lo = robot.b + hand_in
    d_hi = 2 * robot.a - foot_in
    best: GraspGraph | None = None
    for f in (0.3, 0.45, 0.15, 0.6):
        depth = d_lo + f * (d_hi - d_lo)
        g = _build_at(robot, checker, half, depth, wheel_speed, deadline)
        if best is None or len(g.links) > len(best.links):
            best = g
        if _complete(g):
            break
    assert best is not None
    return best


def _complete(g: GraspGraph) -> bool:
    """Every edge's grasps are joined and every corner pivot is possible."""
    per_edge = {e: sum(1 for x in g.grasps if x.edge == e) for e in EDGE_NAMES}
    need = sum(2 * (n - 1) for n in per_edge.values()) + 2 * 4
    return len(g.grasps) >= 8 and len(g.links) >= need


def _build_at(
    robot: Robot,
    checker: ShapeChecker,
    half: FloatArray,
    depth: float,
    wheel_speed: float,
    deadline: float | None,
) -> GraspGraph:
    grasps: list[Grasp] = []
    for edge in EDGE_NAMES:
        _, _, L = edge_frame(edge, half)
        end = L - depth
        places = [("mid", 0.0)]
        if end >= 0.0:
            places = [("lo", -end), ("hi", end)] + ([("mid", 0.0)] if end >= 0.01 else [])
        for where, lateral in places:
            S = shape_on_edge(robot, edge, half, depth, lateral, 0.0)
            if checker.valid(S, [()])[0]:
                grasps.append(Grasp(f"{edge}:{where}", edge, S))
    links: dict[tuple[int, int], tuple[Segment, ...]] = {}

    def add(i: int, j: int, segs: tuple[Segment, ...]) -> None:
        links[(i, j)] = segs
        links[(j, i)] = reverse(segs)

    order = {"lo": 0, "mid": 1, "hi": 2}
    for edge in EDGE_NAMES:
        idx = sorted(
            (i for i, g in enumerate(grasps) if g.edge == edge),
            key=lambda i: order[grasps[i].name.split(":")[1]],
        )
        for i, j in itertools.pairwise(idx):
            _, si, _ = edge_coordinates(robot, edge, half, grasps[i].T_sheet_robot)
            _, sj, _ = edge_coordinates(robot, edge, half, grasps[j].T_sheet_robot)
            segs = checker.best(
                grasps[i].T_sheet_robot, zigzag_options(sj - si), wheel_speed, deadline
            )
            if segs is not None:
                add(i, j, segs)
    # Corner pivots: end grasps of neighbouring edges that share H.
    for i, gi in enumerate(grasps):
        for j, gj in enumerate(grasps):
            if j <= i or gi.edge == gj.edge:
                continue
            Hi = se2.apply(gi.T_sheet_robot, np.array([robot.a, 0.0]))
            Hj = se2.apply(gj.T_sheet_robot, np.array([robot.a, 0.0]))
            if np.hypot(*(Hi - Hj)) > 1e-9:
                continue
            turn = float(se2.wrap_angle(gj.T_sheet_robot[2] - gi.T_sheet_robot[2]))
            segs = moves_to_segments(robot, [("pivot", turn)], wheel_speed)
            if checker.valid(gi.T_sheet_robot, [segs])[0]:
                add(i, j, segs)
    return GraspGraph(tuple(grasps), links, depth)


_CACHE: dict[tuple[Robot, tuple[float, float], Margins, float], GraspGraph] = {}


def grasp_graph(
    robot: Robot, world: World, wheel_speed: float, deadline: float | None = None
) -> GraspGraph:
    """The regrasp graph for this robot, sheet size and margins (cached per process).

    Raises :class:`BudgetExceeded` when ``deadline`` (a :func:`~mobipulator.planning.budget.now`
    value) passes while the graph is built; nothing is cached then.
    """
    key = (
        robot,
        (float(world.sheet_size[0]), float(world.sheet_size[1])),
        world.margins,
        float(wheel_speed),
    )
    if key not in _CACHE:
        # Not counted against a work budget: a later plan in this process finds it cached.
        with uncounted():
            _CACHE[key] = _build(robot, key[1], world.margins, key[3], deadline)
    return _CACHE[key]


def connect(
    robot: Robot,
    world: World,
    shape: FloatArray,
    graph: GraspGraph,
    wheel_speed: float,
    deadline: float | None = None,
) -> dict[int, tuple[Segment, ...]]:
    """Hands-only motions from ``shape`` to each grasp it can reach directly (by index)."""
    checker = ShapeChecker(robot, world.sheet_size, world.margins)
    out = _connect_from(robot, checker, shape, graph, wheel_speed, deadline, ())
    # A start across a corner or near an edge may need to move along its own axis first
    # (turning square there would sweep a foot over the sheet or a hand off it).
    if out:
        return out
    firsts = [moves_to_segments(robot, pre, wheel_speed) for pre in _PRE_MOVES]
    ok = checker.valid(shape, firsts)
    for first, good in zip(firsts, ok, strict=True):
        if not good:
            continue
        _check_deadline(deadline)
        moved = _shape_after(robot, shape, first)
        out = _connect_from(robot, checker, moved, graph, wheel_speed, deadline, first, 2)
        if out:
            break
    return out


#: Hands-only moves tried before connecting a start that cannot connect as it is: slides along
#: the robot's axis [m], then a slide and a pivot [rad], then a pivot alone.
_PRE_MOVES: tuple[list[Move], ...] = (
    *([("slide", d)] for d in (-0.015, 0.015, -0.03, 0.03, -0.05, 0.05)),
    *(
        [("slide", d), ("pivot", p)]
        for d in (0.02, -0.02, 0.04, -0.04)
        for p in (0.3, -0.3, 0.6, -0.6)
    ),
    *([("pivot", p)] for p in (0.2, -0.2, 0.4, -0.4)),
    *([(k, p)] for k in ("pivot1", "pivot2") for p in (0.2, -0.2, 0.4, -0.4, 0.6, -0.6)),
    *(
        [(k, p), ("slide", d)]
        for k in ("pivot1", "pivot2")
        for p in (0.3, -0.3)
        for d in (0.02, -0.02)
    ),
)


def _shape_after(robot: Robot, shape: FloatArray, segs: tuple[Segment, ...]) -> FloatArray:
    """The shape after hands-only segments (the robot kept still at the origin)."""
    return run(robot, np.zeros(3), shape, segs)[1]


def _connect_from(
    robot: Robot,
    checker: ShapeChecker,
    shape: FloatArray,
    graph: GraspGraph,
    wheel_speed: float,
    deadline: float | None,
    prefix: tuple[Segment, ...],
    max_groups: int | None = None,
) -> dict[int, tuple[Segment, ...]]:
    """Connector motions from ``shape`` to every grasp it reaches (prefixed by ``prefix``): per
    grasp the quickest valid option of the first group that has one (as
    :meth:`ShapeChecker.best`), the options of one group for all grasps checked in one call."""
    half = checker.half_extent
    out: dict[int, tuple[Segment, ...]] = {}
    pending: dict[int, list[list[list[Move]]]] = {}
    for i, g in enumerate(graph.grasps):
        if np.allclose(g.T_sheet_robot, shape, atol=1e-12):
            out[i] = prefix
            continue
        if graph.anchors is not None and i >= graph.anchors:
            continue
        if not g.edge:
            continue  # an extra standing: reached through the graph's own grasps
        d_t, s_t, _ = edge_coordinates(robot, g.edge, half, g.T_sheet_robot)
        opts = connector_options(robot, half, shape, g.edge, d_t, s_t)
        if opts:
            pending[i] = opts
    n_groups = max((len(o) for o in pending.values()), default=0)
    if max_groups is not None:
        n_groups = min(n_groups, max_groups)
    for gi in range(n_groups):
        _check_deadline(deadline)
        owners, motions = [], []
        for i, groups in pending.items():
            if i in out or gi >= len(groups):
                continue
            for option in groups[gi]:
                owners.append(i)
                motions.append(moves_to_segments(robot, option, wheel_speed))
        if not motions:
            break
        ok = checker.valid(shape, motions)
        best_t: dict[int, float] = {}
        for i, segs, good in zip(owners, motions, ok, strict=True):
            t = sum(x.duration for x in segs)
            if good and t < best_t.get(i, math.inf):
                best_t[i] = t
                out[i] = prefix + segs
    return out


def random_standings(
    rng: np.random.Generator, robot: Robot, half_extent: ArrayLike, n: int, margins: Margins
) -> FloatArray:
    """``n`` random shapes ``T_sheet_robot`` (n, 3) across the sheet's edges: any edge, the
    front axle's depth between half the hands' track and the feet's limit, any lateral offset
    along the edge, tilt up to 45 degrees. Most satisfy the hand and foot constraints; the
    caller checks them."""
    half = np.asarray(half_extent, float)
    d_lo = 0.5 * robot.b
    d_hi = 2 * robot.a - 0.5 * robot.wheel_width - margins.feet
    out = np.empty((n, 3))
    for i in range(n):
        e = EDGE_NAMES[int(rng.integers(4))]
        L = half[1] if e in ("x+", "x-") else half[0]
        out[i] = shape_on_edge(
            robot,
            e,
            half,
            float(rng.uniform(d_lo, d_hi)),
            float(rng.uniform(-L, L)),
            float(rng.uniform(-math.pi / 4, math.pi / 4)),
        )
    return out


def with_extra_grasps(
    robot: Robot,
    world: World,
    graph: GraspGraph,
    shapes: Sequence[FloatArray],
    wheel_speed: float,
    deadline: float | None = None,
) -> GraspGraph:
    """``graph`` with the shapes added as grasps (``"extra:<i>"``), each joined to the graph's
    grasps it reaches by hands-only motions (:func:`connect`); shapes joined to none are left
    out. The graph's own grasps keep their indices."""
    grasps = list(graph.grasps)
    links = dict(graph.links)
    for i, S in enumerate(shapes):
        _check_deadline(deadline)
        found = connect(robot, world, np.asarray(S, float), graph, wheel_speed, deadline)
        found = {j: segs for j, segs in found.items() if j < len(graph.grasps)}
        if not found:
            continue
        k = len(grasps)
        grasps.append(Grasp(f"extra:{i}", "", np.asarray(S, float)))
        for j, segs in found.items():
            links[(k, j)] = segs
            links[(j, k)] = reverse(segs)
    return GraspGraph(tuple(grasps), links, graph.depth, graph.anchors)


def deep_grasp_graph(
    robot: Robot, world: World, wheel_speed: float, deadline: float | None = None
) -> GraspGraph:
    """:func:`grasp_graph` with a second layer of grasps as deep as the feet allow.

    A deep grasp (``H`` ``2a - foot limit - 4 mm`` inside its edge) leaves the feet just outside
    the sheet: the robot sticks out of the sheet least, which is what fits on a small desk or near
    its edges, and on the long edges of a sheet narrower than ``2 * depth`` its ``H`` is near the
    sheet's centre, so a hand pivot there turns the sheet about its centre. Each deep grasp
    (``"<edge>:<where>:deep"``) is joined to the other deep grasps of its edge (zigzags, corner
    pivots, as the first layer) and to the first layer's grasp of the same edge and place by a
    hand slide along the robot's axis (the depth change) where both have the same lateral offset.
    Then every grasp gets its tilted versions (:data:`TILTS`). Cached per process like the first
    layer (and like it not counted against a work budget); the first layer's grasps keep their
    indices.
    """
    with uncounted():
        return _deep_grasp_graph(robot, world, wheel_speed, deadline)


def _deep_grasp_graph(
    robot: Robot, world: World, wheel_speed: float, deadline: float | None
) -> GraspGraph:
    base = grasp_graph(robot, world, wheel_speed, deadline)
    key = (
        robot,
        (float(world.sheet_size[0]), float(world.sheet_size[1])),
        world.margins,
        float(wheel_speed),
    )
    hit = _DEEP_CACHE.get(key)
    if hit is not None:
        return hit
    checker = ShapeChecker(robot, key[1], world.margins)
    half = checker.half_extent
    depth = 2 * robot.a - 0.5 * robot.wheel_width - world.margins.feet - 0.004
    if depth <= base.depth + 0.01:
        _DEEP_CACHE[key] = base
        return base
    deep = _build_at(robot, checker, half, depth, wheel_speed, deadline)
    n0 = len(base.grasps)
    grasps = list(base.grasps) + [
        Grasp(f"{g.name}:deep", g.edge, g.T_sheet_robot) for g in deep.grasps
    ]
    links = dict(base.links)
    for (i, j), segs in deep.links.items():
        links[(n0 + i, n0 + j)] = segs
    by_name = {g.name: i for i, g in enumerate(base.grasps)}
    for j, g in enumerate(deep.grasps):
        _check_deadline(deadline)
        if g.name not in by_name:
            continue
        i = by_name[g.name]
        _, s_deep, _ = edge_coordinates(robot, g.edge, half, g.T_sheet_robot)
        _, s_base, _ = edge_coordinates(robot, g.edge, half, base.grasps[i].T_sheet_robot)
        if abs(s_deep - s_base) > 1e-9:
            continue  # an end grasp (at another lateral offset): reached along its own edge
        slide = moves_to_segments(robot, [("slide", depth - base.depth)], wheel_speed)
        if checker.valid(base.grasps[i].T_sheet_robot, [slide])[0]:
            links[(i, n0 + j)] = slide
            links[(n0 + j, i)] = reverse(slide)
    _add_tilts(robot, checker, grasps, links, wheel_speed, deadline)
    out = GraspGraph(tuple(grasps), links, base.depth, len(base.grasps))
    _DEEP_CACHE[key] = out
    return out


#: Tilts [rad] of the tilted grasps, each sign in turn (smallest first): every grasp's ``H``
#: with the robot turned about it.
TILTS = tuple(math.radians(d) for d in (12.0, 24.0))


def _add_tilts(
    robot: Robot,
    checker: ShapeChecker,
    grasps: list[Grasp],
    links: dict[tuple[int, int], tuple[Segment, ...]],
    wheel_speed: float,
    deadline: float | None,
) -> None:
    """Add the tilted versions (:data:`TILTS`, both signs) of every grasp in place, each joined
    to its neighbour in tilt (the untilted grasp first) by a hand pivot about ``H``: the robot
    stays put and the sheet turns about ``H`` (about the sheet's centre when ``H`` is there). A
    chain stops at its first tilt whose pivot is not valid. One batched check per tilt and sign.
    """
    n = len(grasps)
    for sign in (1.0, -1.0):
        heads: list[int | None] = list(range(n))  # each chain's last grasp; None: stopped
        done = 0.0
        for tilt in TILTS:
            _check_deadline(deadline)
            segs = moves_to_segments(robot, [("pivot", sign * (tilt - done))], wheel_speed)
            live = [i for i in range(n) if heads[i] is not None]
            cands = [
                Candidate(checker._T, grasps[h].T_sheet_robot, segs)
                for h in (heads[i] for i in live)
                if h is not None
            ]
            ok = checker._checker.check(cands)
            for i, good in zip(live, ok, strict=True):
                prev = heads[i]
                assert prev is not None
                if not good:
                    heads[i] = None
                    continue
                g = grasps[i]
                k = len(grasps)
                S = _pivoted(robot, g.T_sheet_robot, sign * tilt)
                grasps.append(Grasp(f"{g.name}:tilt{math.degrees(sign * tilt):+.0f}", g.edge, S))
                links[(prev, k)] = segs
                links[(k, prev)] = reverse(segs)
                heads[i] = k
            done = tilt


def _pivoted(robot: Robot, shape: FloatArray, angle: float) -> FloatArray:
    """The shape turned by ``angle`` about its ``H`` (a hand pivot)."""
    return se2.compose(
        shape,
        se2.compose(np.array([robot.a, 0.0, angle]), np.array([-robot.a, 0.0, 0.0])),
    )


_DEEP_CACHE: dict[tuple[Robot, tuple[float, float], Margins, float], GraspGraph] = {}

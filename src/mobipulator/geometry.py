"""Planar geometry on numpy arrays: rectangles, polygons and signed distances.

Signed distances here are positive inside a region and negative outside, in metres; they are
1-Lipschitz in the point's position, which the simulator's event search relies on.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from mobipulator import se2
from mobipulator.se2 import FloatArray

#: Sheet presets, (length_x, length_y) in metres: the sheet's x axis along its long side.
SHEET_PRESETS: dict[str, tuple[float, float]] = {
    "A4": (0.297, 0.210),
    "A5": (0.210, 0.148),
    "Letter": (0.2794, 0.2159),
}

#: Edges of a rectangle in its own frame, counter-clockwise from the +x edge.
EDGE_NAMES = ("x+", "y+", "x-", "y-")
#: Corners, each between two consecutive edges of EDGE_NAMES.
CORNER_NAMES = ("x+y+", "x-y+", "x-y-", "x+y-")


def rectangle_corners(T: ArrayLike, size: ArrayLike) -> FloatArray:
    """Corners (..., 4, 2) of a rectangle of ``size`` (length_x, length_y) centred at pose ``T``.

    Order: CORNER_NAMES (counter-clockwise).
    """
    hx, hy = 0.5 * np.asarray(size, dtype=float)
    local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    Tp = se2.as_pose(T)
    return se2.apply(Tp[..., None, :], local)


def inside_box(points: ArrayLike, half_extent: ArrayLike) -> FloatArray:
    """Signed distance (positive inside) of local points (..., 2) to the box |x|<=hx, |y|<=hy."""
    P = np.abs(np.asarray(points, dtype=float))
    h = np.asarray(half_extent, dtype=float)
    q = P - h
    outside = np.hypot(np.maximum(q[..., 0], 0.0), np.maximum(q[..., 1], 0.0))
    inside = np.minimum(np.maximum(q[..., 0], q[..., 1]), 0.0)
    return -(outside + inside)


def inside_desk(points: ArrayLike, desk_size: ArrayLike) -> FloatArray:
    """Signed distance (positive inside) of desk points (..., 2) to the desk [0, W] x [0, D]."""
    size = np.asarray(desk_size, dtype=float)
    return inside_box(np.asarray(points, dtype=float) - 0.5 * size, 0.5 * size)


def nearest_on_box_boundary(points: ArrayLike, half_extent: ArrayLike) -> FloatArray:
    """The point (..., 2) of the boundary of the box |x|<=hx, |y|<=hy nearest to local points.

    Its distance to the point is ``abs(inside_box(points, half_extent))``: outside the box the
    point clamped to it, inside the foot of the perpendicular on the nearest edge.
    """
    P = np.asarray(points, dtype=float)
    hx, hy = np.asarray(half_extent, dtype=float)
    x, y = P[..., 0], P[..., 1]
    gx, gy = hx - np.abs(x), hy - np.abs(y)  # room to the x and the y edge lines
    inside = (gx >= 0) & (gy >= 0)
    to_x = inside & (gx <= gy)
    to_y = inside & ~to_x
    bx = np.where(to_x, np.copysign(hx, x), np.clip(x, -hx, hx))
    by = np.where(to_y, np.copysign(hy, y), np.clip(y, -hy, hy))
    return np.stack([bx, by], -1)


def nearest_on_desk_boundary(points: ArrayLike, desk_size: ArrayLike) -> FloatArray:
    """The point (..., 2) of the desk's edge [0, W] x [0, D] nearest to desk points (..., 2)."""
    half = 0.5 * np.asarray(desk_size, dtype=float)
    return nearest_on_box_boundary(np.asarray(points, dtype=float) - half, half) + half


def edge_distances(points: ArrayLike, half_extent: ArrayLike) -> FloatArray:
    """Signed distances (..., 4) of local points to the lines of the box's edges (EDGE_NAMES).

    Positive on the inner side of each edge line.
    """
    P = np.asarray(points, dtype=float)
    hx, hy = np.asarray(half_extent, dtype=float)
    return np.stack([hx - P[..., 0], hy - P[..., 1], hx + P[..., 0], hy + P[..., 1]], -1)


def _segment_distance(points: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """Distance from points (..., 2) to each segment a[k]-b[k]: result (..., K)."""
    ab = b - a  # (K, 2)
    ap = points[..., None, :] - a  # (..., K, 2)
    denom = np.maximum((ab * ab).sum(-1), 1e-300)
    t = np.clip((ap * ab).sum(-1) / denom, 0.0, 1.0)
    d = ap - t[..., None] * ab
    return np.hypot(d[..., 0], d[..., 1])


def point_in_polygon(points: ArrayLike, polygon: ArrayLike) -> np.ndarray:
    """Even-odd rule: True where points (..., 2) are inside the simple polygon (K, 2)."""
    P = np.asarray(points, dtype=float)
    V = np.asarray(polygon, dtype=float)
    a, b = V, np.roll(V, -1, axis=0)
    px, py = P[..., None, 0], P[..., None, 1]
    crosses = (a[:, 1] > py) != (b[:, 1] > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = a[:, 0] + (py - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
    hits = crosses & (px < x_at)
    return np.asarray(hits.sum(-1) % 2 == 1, dtype=bool)


def inside_polygon(points: ArrayLike, polygon: ArrayLike) -> FloatArray:
    """Signed distance (positive inside) of points (..., 2) to a simple polygon (K, 2)."""
    P = np.asarray(points, dtype=float)
    V = np.asarray(polygon, dtype=float)
    dist = _segment_distance(P, V, np.roll(V, -1, axis=0)).min(-1)
    return np.where(point_in_polygon(P, V), dist, -dist)


def _orient(p: FloatArray, q: FloatArray, r: FloatArray) -> FloatArray:
    """Twice the signed area of the triangle p, q, r (positive counter-clockwise)."""
    return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (
        r[..., 0] - p[..., 0]
    )


def _orientations(
    a0: FloatArray, a1: FloatArray, b0: FloatArray, b1: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Orientations of every edge pair of a (..., Ka, 2) and b (Kb, 2): four (..., Ka, Kb)."""
    A0, A1 = a0[..., :, None, :], a1[..., :, None, :]
    return _orient(A0, A1, b0), _orient(A0, A1, b1), _orient(b0, b1, A0), _orient(b0, b1, A1)


def _segments_cross(a0: FloatArray, a1: FloatArray, b0: FloatArray, b1: FloatArray) -> np.ndarray:
    """Proper crossing of segments a (..., Ka, 2) with b (Kb, 2): any crossing, shape (...)."""
    o1, o2, o3, o4 = _orientations(a0, a1, b0, b1)
    return np.asarray((((o1 * o2) < 0) & ((o3 * o4) < 0)).any(axis=(-1, -2)), dtype=bool)


def _crossing_depth(a0: FloatArray, a1: FloatArray, b0: FloatArray, b1: FloatArray) -> FloatArray:
    """How deep edges of A (..., Ka, 2) cross edges of B (Kb, 2) [m], shape (...).

    For every proper crossing: the distance from the crossing point to the nearer end of the edge
    of A, or of the edge of B, whichever is smaller; the largest such value. It is 0 when no edges
    cross and tends to 0 as a crossing appears or vanishes (the crossing point then reaches an
    edge's end), so it is continuous.
    """

    o1, o2, o3, o4 = _orientations(a0, a1, b0, b1)
    cross = ((o1 * o2) < 0) & ((o3 * o4) < 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(cross, o3 / (o3 - o4), 0.0)  # crossing point along the edge of A
        u = np.where(cross, o1 / (o1 - o2), 0.0)  # and along the edge of B
    len_a = np.hypot(*np.moveaxis(a1 - a0, -1, 0))[..., :, None]
    len_b = np.hypot(*np.moveaxis(b1 - b0, -1, 0))
    d = np.minimum(np.minimum(t, 1.0 - t) * len_a, np.minimum(u, 1.0 - u) * len_b)
    return np.asarray(np.where(cross, d, 0.0).max(axis=(-1, -2)), dtype=float)


def polygon_clearance(A: ArrayLike, B: ArrayLike) -> FloatArray:
    """Signed clearance [m] between polygons A (..., Ka, 2) and a fixed polygon B (Kb, 2).

    Positive: the Euclidean distance between disjoint polygons (attained between a vertex of one
    and an edge of the other). Negative: they overlap, and the magnitude is a penetration depth
    that is continuous through contact: the deepest vertex of either polygon inside the other, or,
    when edges cross with no vertex inside (a thin polygon through another), how far the deepest
    edge crossing lies from the ends of its edges (:func:`_crossing_depth`). Degenerate contact
    along collinear edges (two equal squares shifted along a shared edge line) reads as touching.
    """
    PA = np.asarray(A, dtype=float)
    PB = np.asarray(B, dtype=float)
    batch = PA.shape[:-2]
    PA = PA.reshape(-1, *PA.shape[-2:])  # (M, Ka, 2)
    a0, a1 = PA, np.roll(PA, -1, axis=-2)
    b0, b1 = PB, np.roll(PB, -1, axis=0)
    dA = _min_distance_to_segments(PA, b0, b1)  # (M, Ka): A's vertices to B's edges
    dB = _min_distance_to_segments(PB, a0, a1)  # (M, Kb): B's vertices to A's edges
    gap = np.minimum(dA.min(-1), dB.min(-1))
    # Only polygons whose bounding circles meet can overlap: the (costlier) depth terms are
    # computed for those alone.
    cA = PA.mean(-2)
    rA = np.sqrt(((PA - cA[:, None, :]) ** 2).sum(-1).max(-1))
    cB = PB.mean(0)
    rB = float(np.sqrt(((PB - cB) ** 2).sum(-1).max()))
    near = np.flatnonzero(np.hypot(*(cA - cB).T) <= rA + rB)
    depth = np.zeros(PA.shape[0])
    if near.size:
        inA = point_in_polygon(PA[near], PB)  # (m, Ka)
        inB = _points_in_batched_polygon(PB, PA[near])  # (m, Kb)
        depth[near] = np.maximum.reduce(
            [
                np.where(inA, dA[near], 0.0).max(-1),
                np.where(inB, dB[near], 0.0).max(-1),
                _crossing_depth(a0[near], a1[near], b0, b1),
            ]
        )
    return np.where(depth > 0, -depth, gap).reshape(batch)


def _nearest_on_segments(
    points: FloatArray, s0: FloatArray, s1: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Distance (M, Kp) from each point (M, Kp, 2) to the nearest segment s0[k]-s1[k]
    (M or 1, Ks, 2), and that segment's nearest point (M, Kp, 2).

    The distances are computed as :func:`_min_distance_to_segments` computes them.
    """
    px, py = points[..., :, None, 0], points[..., :, None, 1]
    ax, ay = s0[..., None, :, 0], s0[..., None, :, 1]
    abx, aby = s1[..., None, :, 0] - ax, s1[..., None, :, 1] - ay
    apx, apy = px - ax, py - ay
    denom = np.maximum(abx * abx + aby * aby, 1e-300)
    t = np.minimum(np.maximum((apx * abx + apy * aby) / denom, 0.0), 1.0)
    dx, dy = apx - t * abx, apy - t * aby
    d2 = dx * dx + dy * dy  # (M, Kp, Ks)
    M, Kp = d2.shape[:2]
    mi, pi = np.arange(M)[:, None], np.arange(Kp)[None, :]
    k = np.argmin(d2, axis=-1)
    q = np.stack([(px - dx)[mi, pi, k], (py - dy)[mi, pi, k]], -1)
    return np.sqrt(d2[mi, pi, k]), q


def polygon_witness(A: ArrayLike, B: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Where :func:`polygon_clearance` of polygons A (..., Ka, 2) and B (Kb, 2) is attained.

    Returns ``(clearance, point, other)``: the clearance (...) [m] and two points (..., 2) with
    ``|point - other| = |clearance|``. Disjoint polygons: ``point`` is the point of A nearest
    to B and ``other`` the point of B nearest to it. Overlapping polygons: ``point`` is the
    deepest point of the overlap that sets the depth (a vertex of A inside B, a vertex of B
    inside A, or an edge crossing) and ``other`` the nearest point of the boundary it is deep
    behind (of B, of A, or the nearer end of the crossing edges).
    """
    PA = np.asarray(A, dtype=float)
    PB = np.asarray(B, dtype=float)
    batch = PA.shape[:-2]
    PA = PA.reshape(-1, *PA.shape[-2:])  # (M, Ka, 2)
    M, Ka = PA.shape[:2]
    Kb = PB.shape[0]
    mi = np.arange(M)
    a0, a1 = PA, np.roll(PA, -1, axis=-2)
    b0, b1 = PB, np.roll(PB, -1, axis=0)
    vB = np.broadcast_to(PB, (M, Kb, 2))
    dA, nA = _nearest_on_segments(PA, b0[None], b1[None])  # A's vertices, nearest on B
    dB, nB = _nearest_on_segments(vB, a0, a1)  # B's vertices, nearest on A
    # Clear: the smallest vertex-to-edge distance, either way round.
    gap_d = np.concatenate([dA, dB], -1)
    g = np.argmin(gap_d, -1)
    gap = gap_d[mi, g]
    g_p = np.concatenate([PA, nB], -2)[mi, g]
    g_o = np.concatenate([nA, vB], -2)[mi, g]
    # Overlap: the deepest of the depth terms of polygon_clearance, with their points.
    inA = point_in_polygon(PA, PB)
    inB = _points_in_batched_polygon(PB, PA)
    o1, o2, o3, o4 = _orientations(a0, a1, b0, b1)  # (M, Ka, Kb)
    cross = ((o1 * o2) < 0) & ((o3 * o4) < 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(cross, o3 / (o3 - o4), 0.0)
        u = np.where(cross, o1 / (o1 - o2), 0.0)
    ea = (a1 - a0)[:, :, None, :]  # (M, Ka, 1, 2)
    len_a = np.hypot(ea[..., 0], ea[..., 1])
    len_b = np.hypot(*(b1 - b0).T)  # (Kb,)
    at = a0[:, :, None, :] + t[..., None] * ea  # crossing points (M, Ka, Kb, 2)
    to_end = np.stack([t * len_a, (1.0 - t) * len_a, u * len_b, (1.0 - u) * len_b], -1)
    e = np.argmin(to_end, -1)[..., None]  # which end is nearest: a0, a1, b0, b1
    shape = (M, Ka, Kb, 2)
    end = np.where(
        e == 0,
        np.broadcast_to(a0[:, :, None, :], shape),
        np.where(
            e == 1,
            np.broadcast_to(a1[:, :, None, :], shape),
            np.where(e == 2, np.broadcast_to(b0, shape), np.broadcast_to(b1, shape)),
        ),
    )
    cd = np.where(cross, to_end.min(-1), 0.0)
    deep_d = np.concatenate(
        [np.where(inA, dA, 0.0), np.where(inB, dB, 0.0), cd.reshape(M, Ka * Kb)], -1
    )
    j = np.argmax(deep_d, -1)
    depth = deep_d[mi, j]
    d_p = np.concatenate([PA, vB, at.reshape(M, Ka * Kb, 2)], -2)[mi, j]
    d_o = np.concatenate([nA, nB, end.reshape(M, Ka * Kb, 2)], -2)[mi, j]
    over = depth > 0
    clearance = np.where(over, -depth, gap)
    point = np.where(over[:, None], d_p, g_p)
    other = np.where(over[:, None], d_o, g_o)
    return clearance.reshape(batch), point.reshape(*batch, 2), other.reshape(*batch, 2)


def rectangle_clearance(T: ArrayLike, size: ArrayLike, B: ArrayLike) -> FloatArray:
    """:func:`polygon_clearance` of the rectangle of ``size`` at poses ``T`` (..., 3) and B (Kb, 2).

    The same values, faster: in the rectangle's own frame the distance of B's vertices to its
    boundary, and whether they lie inside, is the box's signed distance (:func:`inside_box`).
    """
    Tp = se2.as_pose(T)
    batch = Tp.shape[:-1]
    Tp = Tp.reshape(-1, 3)
    PB = np.asarray(B, dtype=float)
    h = 0.5 * np.asarray(size, dtype=float)
    PA = rectangle_corners(Tp, size)  # (M, 4, 2)
    b0, b1 = PB, np.roll(PB, -1, axis=0)
    dA = _min_distance_to_segments(PA, b0, b1)  # (M, 4)
    sdB = inside_box(se2.apply_inverse(Tp[:, None, :], PB), h)  # (M, Kb), positive inside A
    gap = np.minimum(dA.min(-1), np.abs(sdB).min(-1))
    cB = PB.mean(0)
    rB = float(np.sqrt(((PB - cB) ** 2).sum(-1).max()))
    near = np.flatnonzero(np.hypot(*(Tp[:, :2] - cB).T) <= float(np.hypot(*h)) + rB)
    depth = np.zeros(Tp.shape[0])
    if near.size:
        a0 = PA[near]
        inA = point_in_polygon(a0, PB)
        depth[near] = np.maximum.reduce(
            [
                np.where(inA, dA[near], 0.0).max(-1),
                np.maximum(sdB[near], 0.0).max(-1),
                _crossing_depth(a0, np.roll(a0, -1, axis=-2), b0, b1),
            ]
        )
    return np.where(depth > 0, -depth, gap).reshape(batch)


def rectangle_clearance_pairs(T: ArrayLike, size: ArrayLike, B: ArrayLike) -> FloatArray:
    """:func:`rectangle_clearance` row by row: rectangle ``i`` at pose ``T[i]`` (N, 3) against
    its own polygon ``B[i]`` (N, K, 2); result (N,) [m].

    For checking many (state, obstacle) pairs in one call: obstacles with fewer vertices are
    padded by repeating their last vertex (a zero-length edge changes no term of the clearance).
    """
    Tp = np.asarray(T, dtype=float).reshape(-1, 3)
    PB = np.asarray(B, dtype=float).reshape(Tp.shape[0], -1, 2)
    h = 0.5 * np.asarray(size, dtype=float)
    PA = rectangle_corners(Tp, size)  # (N, 4, 2)
    b0, b1 = PB, np.roll(PB, -1, axis=-2)
    # Corner-to-edge distances (N, 4) and B's vertices in the rectangle's frame (N, K).
    dA = _min_distance_to_segments(PA, b0, b1)
    sdB = inside_box(se2.apply_inverse(Tp[:, None, :], PB), h)
    gap = np.minimum(dA.min(-1), np.abs(sdB).min(-1))
    # Even-odd test of the rectangle's corners against each row's polygon: (N, 4).
    ay, by = b0[:, None, :, 1], b1[:, None, :, 1]
    px, py = PA[..., None, 0], PA[..., None, 1]
    crosses = (ay > py) != (by > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = b0[:, None, :, 0] + (py - ay) * (b1[:, None, :, 0] - b0[:, None, :, 0]) / (by - ay)
    inA = (crosses & (px < x_at)).sum(-1) % 2 == 1
    depth = np.maximum.reduce(
        [
            np.where(inA, dA, 0.0).max(-1),
            np.maximum(sdB, 0.0).max(-1),
            _crossing_depth(PA, np.roll(PA, -1, axis=-2), b0[:, None], b1[:, None]),
        ]
    )
    return np.asarray(np.where(depth > 0, -depth, gap), dtype=float)


def _min_distance_to_segments(points: FloatArray, s0: FloatArray, s1: FloatArray) -> FloatArray:
    """Distance from each point (..., Kp, 2) to the nearest segment s0[k]-s1[k] (..., Ks, 2).

    Leading dimensions broadcast (a fixed polygon against a batch, or the other way round).
    """
    # Components kept apart: numpy reduces a length-2 last axis slowly.
    px, py = points[..., :, None, 0], points[..., :, None, 1]  # (..., Kp, 1)
    ax, ay = s0[..., None, :, 0], s0[..., None, :, 1]  # (..., 1, Ks)
    abx, aby = s1[..., None, :, 0] - ax, s1[..., None, :, 1] - ay
    apx, apy = px - ax, py - ay
    denom = np.maximum(abx * abx + aby * aby, 1e-300)
    t = np.minimum(np.maximum((apx * abx + apy * aby) / denom, 0.0), 1.0)
    dx, dy = apx - t * abx, apy - t * aby
    return np.asarray(np.sqrt((dx * dx + dy * dy).min(-1)), dtype=float)


def _points_in_batched_polygon(points: FloatArray, polys: FloatArray) -> np.ndarray:
    """Even-odd test of fixed points (Kb, 2) against batched polygons (..., Ka, 2) -> (..., Kb)."""
    a = polys[..., None, :, :]
    b = np.roll(polys, -1, axis=-2)[..., None, :, :]
    px, py = points[:, None, 0], points[:, None, 1]
    crosses = (a[..., 1] > py) != (b[..., 1] > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = a[..., 0] + (py - a[..., 1]) * (b[..., 0] - a[..., 0]) / (b[..., 1] - a[..., 1])
    hits = crosses & (px < x_at)
    return np.asarray(hits.sum(-1) % 2 == 1)


def polygon_area(polygon: ArrayLike) -> float:
    """Signed area [m^2] (positive for counter-clockwise vertices)."""
    V = np.asarray(polygon, dtype=float)
    x, y = V[:, 0], V[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def is_simple_polygon(polygon: ArrayLike) -> bool:
    """True when no two non-adjacent edges of the polygon cross and it has area.

    Every pair of edges is tested, vectorised in blocks of rows so that memory stays at about a
    million pairs: 1,000 vertices take milliseconds (scenario files allow 4,096).
    """
    V = np.asarray(polygon, dtype=float)
    n = len(V)
    if n < 3 or abs(polygon_area(V)) < 1e-12:
        return False
    a0, a1 = V, np.roll(V, -1, axis=0)
    cols = np.arange(n)
    block = max(1, 1_000_000 // n)
    for i0 in range(0, n, block):
        rows = np.arange(i0, min(n, i0 + block))
        o1, o2, o3, o4 = _orientations(a0[rows], a1[rows], a0, a1)
        cross = ((o1 * o2) < 0) & ((o3 * o4) < 0)
        # Each pair once (j > i), neighbours excluded: j = i + 1, and the first with the last.
        pair = cols[None, :] >= rows[:, None] + 2
        pair &= ~((rows[:, None] == 0) & (cols[None, :] == n - 1))
        if bool((cross & pair).any()):
            return False
    return True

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


def _segments_cross(a0: FloatArray, a1: FloatArray, b0: FloatArray, b1: FloatArray) -> np.ndarray:
    """Proper crossing of segments a (..., Ka, 2) with b (Kb, 2): any crossing, shape (...)."""

    def orient(p: FloatArray, q: FloatArray, r: FloatArray) -> FloatArray:
        return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (
            r[..., 0] - p[..., 0]
        )

    A0, A1 = a0[..., :, None, :], a1[..., :, None, :]
    o1 = orient(A0, A1, b0)
    o2 = orient(A0, A1, b1)
    o3 = orient(b0, b1, A0)
    o4 = orient(b0, b1, A1)
    return np.asarray((((o1 * o2) < 0) & ((o3 * o4) < 0)).any(axis=(-1, -2)), dtype=bool)


def polygon_clearance(A: ArrayLike, B: ArrayLike) -> FloatArray:
    """Signed clearance [m] between polygons A (..., Ka, 2) and a fixed polygon B (Kb, 2).

    Positive: the Euclidean distance between disjoint polygons (attained between a vertex of one
    and an edge of the other). Negative: they overlap, and the magnitude is the deepest vertex of
    either polygon inside the other -- a penetration depth that is continuous through contact.
    """
    PA = np.asarray(A, dtype=float)
    PB = np.asarray(B, dtype=float)
    a0, a1 = PA, np.roll(PA, -1, axis=-2)
    b0, b1 = PB, np.roll(PB, -1, axis=0)
    sd_a_in_b = inside_polygon(PA, PB)  # (..., Ka)
    # Distances from B's vertices to A's edges, and whether they lie inside A.
    dB = np.hypot(*np.moveaxis(_pt_to_batched_segments(PB, a0, a1), -1, 0))  # (..., Kb)
    inB = _points_in_batched_polygon(PB, PA)  # (..., Kb)
    depth = np.maximum(
        np.where(sd_a_in_b > 0, sd_a_in_b, 0.0).max(-1), np.where(inB, dB, 0.0).max(-1)
    )
    gap = np.minimum(np.abs(sd_a_in_b).min(-1), dB.min(-1))
    overlapping = (depth > 0) | _segments_cross(a0, a1, b0, b1)
    return np.where(overlapping, -depth, gap)


def _pt_to_batched_segments(points: FloatArray, a0: FloatArray, a1: FloatArray) -> FloatArray:
    """Vector from the nearest point of the batched polygon edges to fixed points.

    points (Kb, 2); a0, a1 (..., Ka, 2). Returns (..., Kb, 2) for the nearest edge of each batch.
    """
    ab = a1 - a0  # (..., Ka, 2)
    ap = points[:, None, :] - a0[..., None, :, :]  # (..., Kb, Ka, 2)
    denom = np.maximum((ab * ab).sum(-1), 1e-300)[..., None, :]
    t = np.clip((ap * ab[..., None, :, :]).sum(-1) / denom, 0.0, 1.0)
    d = ap - t[..., None] * ab[..., None, :, :]
    n = np.hypot(d[..., 0], d[..., 1])  # (..., Kb, Ka)
    idx = n.argmin(-1)
    return np.take_along_axis(d, idx[..., None, None], axis=-2)[..., 0, :]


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
    """True when no two non-adjacent edges of the polygon cross and it has area."""
    V = np.asarray(polygon, dtype=float)
    n = len(V)
    if n < 3 or abs(polygon_area(V)) < 1e-12:
        return False
    a0, a1 = V, np.roll(V, -1, axis=0)
    for i in range(n):
        for j in range(i + 2, n):
            if i == 0 and j == n - 1:
                continue
            if _segments_cross(
                a0[None, i : i + 1], a1[None, i : i + 1], a0[j : j + 1], a1[j : j + 1]
            )[0]:
                return False
    return True

"""Signed distances and polygon clearance against brute-force implementations written here."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mobipulator import geometry

SEED = 7


# ------------------------------------------------------------------ independent references


def seg_point(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Distance from p to segment ab by projection, one point at a time."""
    ab = b - a
    L2 = float(ab @ ab)
    t = 0.0 if L2 == 0 else min(1.0, max(0.0, float((p - a) @ ab) / L2))
    return float(np.linalg.norm(p - (a + t * ab)))


def winding_inside(p: np.ndarray, poly: np.ndarray) -> bool:
    """Winding number (sum of signed angles) != 0: an implementation unlike the even-odd rule."""
    total = 0.0
    n = len(poly)
    for i in range(n):
        u = poly[i] - p
        v = poly[(i + 1) % n] - p
        total += math.atan2(u[0] * v[1] - u[1] * v[0], float(u @ v))
    return abs(total) > math.pi


def boundary_distance(p: np.ndarray, poly: np.ndarray) -> float:
    n = len(poly)
    return min(seg_point(p, poly[i], poly[(i + 1) % n]) for i in range(n))


def segments_intersect(p1, p2, q1, q2) -> bool:  # type: ignore[no-untyped-def]
    def cross(o, a, b):  # type: ignore[no-untyped-def]
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    d1, d2 = cross(q1, q2, p1), cross(q1, q2, p2)
    d3, d4 = cross(p1, p2, q1), cross(p1, p2, q2)
    return (d1 * d2 < 0) and (d3 * d4 < 0)


def seg_seg(p1, p2, q1, q2) -> float:  # type: ignore[no-untyped-def]
    if segments_intersect(p1, p2, q1, q2):
        return 0.0
    return min(
        seg_point(p1, q1, q2), seg_point(p2, q1, q2), seg_point(q1, p1, p2), seg_point(q2, p1, p2)
    )


def exact_gap(A: np.ndarray, B: np.ndarray) -> float:
    """Euclidean distance between the boundaries: min over all pairs of edges."""
    na, nb = len(A), len(B)
    return min(
        seg_seg(A[i], A[(i + 1) % na], B[j], B[(j + 1) % nb]) for i in range(na) for j in range(nb)
    )


def sampled_overlap(A: np.ndarray, B: np.ndarray, n: int = 120) -> bool:
    """True when a dense grid over A's bounding box has a point inside both polygons."""
    lo, hi = A.min(0), A.max(0)
    xs = np.linspace(lo[0], hi[0], n)
    ys = np.linspace(lo[1], hi[1], n)
    X, Y = np.meshgrid(xs, ys)
    P = np.column_stack([X.ravel(), Y.ravel()])

    # Vectorised winding number for speed, still independent of geometry.py.
    def winding(poly: np.ndarray) -> np.ndarray:
        total = np.zeros(len(P))
        for i in range(len(poly)):
            u = poly[i] - P
            v = poly[(i + 1) % len(poly)] - P
            total += np.arctan2(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0], (u * v).sum(1))
        return np.abs(total) > math.pi

    return bool((winding(A) & winding(B)).any())


def random_rectangle(rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    T = np.array([*rng.uniform(-1.2, 1.2, 2), rng.uniform(-math.pi, math.pi)])
    size = rng.uniform(0.1, 1.2, 2) * scale
    return geometry.rectangle_corners(T, size)


def random_star(rng: np.random.Generator, k: int | None = None) -> np.ndarray:
    """A simple (star-shaped, often non-convex) polygon, counter-clockwise."""
    k = k or int(rng.integers(4, 9))

    def gaps(a: np.ndarray) -> np.ndarray:
        return np.diff(np.concatenate([a, [a[0] + 2 * math.pi]]))

    # Angular gaps below pi keep the centre in the polygon's kernel, so it is simple.
    ang = np.sort(rng.uniform(0, 2 * math.pi, k))
    while gaps(ang).min() < 0.2 or gaps(ang).max() > math.pi - 0.2:
        ang = np.sort(rng.uniform(0, 2 * math.pi, k))
    r = rng.uniform(0.3, 1.0, k)
    c = rng.uniform(-0.5, 0.5, 2)
    return c + np.column_stack([r * np.cos(ang), r * np.sin(ang)])


# ------------------------------------------------------------------ tests


def test_sheet_presets() -> None:
    assert geometry.SHEET_PRESETS["A4"] == (0.297, 0.210)
    assert geometry.SHEET_PRESETS["A5"] == (0.210, 0.148)
    assert geometry.SHEET_PRESETS["Letter"] == pytest.approx((11 * 0.0254, 8.5 * 0.0254))


def test_rectangle_corners_order_and_pose() -> None:
    C = geometry.rectangle_corners([1.0, 2.0, math.pi / 2], [4.0, 2.0])
    # x+y+ corner (2, 1) rotated by 90 deg -> (-1, 2), plus the centre.
    np.testing.assert_allclose(C, [[0.0, 4.0], [0.0, 0.0], [2.0, 0.0], [2.0, 4.0]], atol=1e-12)
    batch = geometry.rectangle_corners(np.zeros((5, 3)), [1.0, 1.0])
    assert batch.shape == (5, 4, 2)


def test_inside_box_vs_brute_force() -> None:
    rng = np.random.default_rng(SEED)
    h = np.array([0.15, 0.1])
    box = np.array([[h[0], h[1]], [-h[0], h[1]], [-h[0], -h[1]], [h[0], -h[1]]])
    P = rng.uniform(-0.4, 0.4, (400, 2))
    got = geometry.inside_box(P, h)
    for p, g in zip(P, got, strict=True):
        d = boundary_distance(p, box)
        expected = d if (abs(p[0]) < h[0] and abs(p[1]) < h[1]) else -d
        assert g == pytest.approx(expected, abs=1e-12)


def test_inside_desk_vs_brute_force() -> None:
    rng = np.random.default_rng(SEED + 1)
    size = np.array([0.8, 0.6])
    desk = np.array([[0, 0], [0.8, 0], [0.8, 0.6], [0, 0.6]], float)
    P = rng.uniform(-0.3, 1.1, (400, 2))
    got = geometry.inside_desk(P, size)
    for p, g in zip(P, got, strict=True):
        inside = 0 < p[0] < 0.8 and 0 < p[1] < 0.6
        d = min(p[0], 0.8 - p[0], p[1], 0.6 - p[1]) if inside else boundary_distance(p, desk)
        assert g == pytest.approx(d if inside else -d, abs=1e-12)


def test_edge_distances() -> None:
    d = geometry.edge_distances(np.array([[0.1, -0.05], [0.3, 0.0]]), [0.2, 0.1])
    np.testing.assert_allclose(d, [[0.1, 0.15, 0.3, 0.05], [-0.1, 0.1, 0.5, 0.1]])


def test_inside_polygon_vs_winding_number() -> None:
    rng = np.random.default_rng(SEED + 2)
    for _ in range(30):
        poly = random_star(rng)
        P = rng.uniform(-1.6, 1.6, (60, 2))
        got = geometry.inside_polygon(P, poly)
        for p, g in zip(P, got, strict=True):
            d = boundary_distance(p, poly)
            if d < 1e-9:
                continue
            assert g == pytest.approx(d if winding_inside(p, poly) else -d, abs=1e-12)


def test_polygon_clearance_vs_independent_estimates() -> None:
    """Sign always right; gap exact for disjoint polygons; batched equals one at a time."""
    rng = np.random.default_rng(SEED + 3)
    decided = disjoint = overlapping = 0
    for _ in range(300):
        B = random_star(rng)
        A = random_rectangle(rng, scale=0.8 if rng.random() < 0.5 else 0.2)
        c = float(geometry.polygon_clearance(A, B))
        gap = exact_gap(A, B)
        if gap > 1e-9:
            # Boundaries apart: either disjoint, or one inside the other.
            nested = winding_inside(A[0], B) or winding_inside(B[0], A)
            if nested:
                assert c < 0
                overlapping += 1
            else:
                assert c == pytest.approx(gap, abs=1e-12)
                disjoint += 1
            decided += 1
        elif sampled_overlap(A, B):
            assert c < 0, (A, B)
            overlapping += 1
            decided += 1
        # Batched over a leading axis gives the same numbers.
        both = geometry.polygon_clearance(np.stack([A, A + 5.0]), B)
        assert both[0] == c and both[1] == pytest.approx(exact_gap(A + 5.0, B), abs=1e-12)
    assert decided >= 280 and disjoint > 50 and overlapping > 50


def test_thin_polygon_through_another_is_an_overlap() -> None:
    """A plus sign: edges cross but no vertex lies inside the other polygon."""
    bar = np.array([[2.0, 0.5], [-2.0, 0.5], [-2.0, -0.5], [2.0, -0.5]])
    post = np.array([[0.5, 2.0], [-0.5, 2.0], [-0.5, -2.0], [0.5, -2.0]])
    assert sampled_overlap(bar, post)
    assert float(geometry.polygon_clearance(bar, post)) < 0
    assert float(geometry.polygon_clearance(post, bar)) < 0
    # A thin sliver of the robot crossing the tip of a triangle.
    tri = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 1.0]])
    rod = geometry.rectangle_corners([0.5, 0.8, 0.0], [2.0, 0.01])
    assert float(geometry.polygon_clearance(rod, tri)) < 0


def test_polygon_clearance_known_values() -> None:
    B = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    A = geometry.rectangle_corners([1.5, 0.5, 0.0], [0.6, 0.2])  # right of B by 0.2
    assert float(geometry.polygon_clearance(A, B)) == pytest.approx(0.2, abs=1e-12)
    A = geometry.rectangle_corners([1.2, 0.5, 0.0], [0.6, 0.2])  # 0.1 deep into B
    assert float(geometry.polygon_clearance(A, B)) == pytest.approx(-0.1, abs=1e-12)
    A = geometry.rectangle_corners([2.0, 2.0, 0.0], [0.2, 0.2])  # corner to corner
    assert float(geometry.polygon_clearance(A, B)) == pytest.approx(math.sqrt(2) * 0.9, abs=1e-12)


def test_polygon_clearance_is_continuous_through_contact() -> None:
    """Sweep a rotated rectangle through a non-convex polygon: no jumps, sign follows overlap."""
    rng = np.random.default_rng(SEED + 4)
    B = random_star(rng, 7)
    xs = np.linspace(-3.0, 3.0, 3001)
    poses = np.column_stack([xs, np.full_like(xs, 0.1), np.full_like(xs, 0.4)])
    A = geometry.rectangle_corners(poses, [0.5, 0.05])
    c = geometry.polygon_clearance(A, B)
    step = xs[1] - xs[0]
    assert np.max(np.abs(np.diff(c))) <= 1.01 * step * 2  # Lipschitz in the offset
    assert (c < 0).any() and (c > 0).any()
    for i in range(0, 3001, 50):
        if abs(c[i]) > 2 * step:
            assert (c[i] < 0) == sampled_overlap(A[i], B, n=80)


def test_is_simple_polygon() -> None:
    assert geometry.is_simple_polygon([[0, 0], [1, 0], [1, 1], [0, 1]])
    assert not geometry.is_simple_polygon([[0, 0], [1, 1], [1, 0], [0, 1]])  # bow tie
    assert not geometry.is_simple_polygon([[0, 0], [1, 0], [2, 0]])  # no area
    assert not geometry.is_simple_polygon([[0, 0], [1, 0]])
    rng = np.random.default_rng(SEED + 5)
    for _ in range(20):
        assert geometry.is_simple_polygon(random_star(rng))


def test_polygon_area_sign() -> None:
    sq = np.array([[0, 0], [2, 0], [2, 1], [0, 1]], float)
    assert geometry.polygon_area(sq) == pytest.approx(2.0)
    assert geometry.polygon_area(sq[::-1]) == pytest.approx(-2.0)


def test_rectangle_clearance_equals_polygon_clearance() -> None:
    rng = np.random.default_rng(SEED + 6)
    T = np.column_stack([rng.uniform(-1.5, 1.5, (400, 2)), rng.uniform(-4, 4, 400)])
    for size in ([0.5, 0.2], [2.0, 0.05], [0.05, 0.05]):
        B = random_star(rng)
        fast = geometry.rectangle_clearance(T, size, B)
        slow = geometry.polygon_clearance(geometry.rectangle_corners(T, size), B)
        np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-14)
        assert np.array_equal(fast < 0, slow < 0)
        assert (fast < 0).any() and (fast > 0).any()
    assert geometry.rectangle_clearance(T[0], [0.5, 0.2], B).shape == ()
    assert geometry.rectangle_clearance(T.reshape(20, 20, 3), [0.5, 0.2], B).shape == (20, 20)

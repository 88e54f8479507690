"""Reeds-Shepp state space: against OMPL 2.0.1, against an independent integrator, metric axioms.

Lengths are compared with OMPL's ``ReedsSheppStateSpace.distance`` (metres). Every path found is
driven with a separate SE(2) integrator (complex exponentials, written here, not the module's
closed forms) and must end at the goal. Where we and OMPL disagree, ours must be shorter and
still reach the goal: TOOLCHAIN-NOTES.md explains OMPL's -10 eps acceptance test.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import require_module
from mobipulator.errors import InvalidValueError
from mobipulator.planning import reeds_shepp as rs

SEED = 20240531
N_RANDOM = 10_000


# --- an independent integrator -------------------------------------------------------------


def integrate(q0: np.ndarray, words: list[str], lengths: np.ndarray, radius: np.ndarray):
    """End poses of P paths: q0 (P, 3), words, lengths (P, 5) zero-padded (m), radius (P,).

    Complex position z, heading th. An arc of curvature k and signed length l maps
    z -> z + (exp(i(th + k l)) - exp(i th)) / (i k); a straight z -> z + l exp(i th).
    """
    z = q0[:, 0] + 1j * q0[:, 1]
    th = q0[:, 2].astype(float).copy()
    for j in range(lengths.shape[1]):
        kind = np.array([w[j] if j < len(w) else "S" for w in words])
        k = np.where(kind == "L", 1.0, np.where(kind == "R", -1.0, 0.0)) / radius
        ln = lengths[:, j]
        arc = k != 0.0
        dth = k * ln
        kk = np.where(arc, k, 1.0)
        z = z + np.where(
            arc,
            (np.exp(1j * (th + dth)) - np.exp(1j * th)) / (1j * kk),
            ln * np.exp(1j * th),
        )
        th = th + dth
    return np.stack([z.real, z.imag, th], axis=1)


def pose_error(end: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position error (m) and heading error (rad, modulo 2 pi)."""
    dpos = np.hypot(end[:, 0] - goal[:, 0], end[:, 1] - goal[:, 1])
    dth = np.abs(np.remainder(end[:, 2] - goal[:, 2] + np.pi, 2 * np.pi) - np.pi)
    return dpos, dth


def assert_reach_goal(q0, q1, paths, radius) -> None:
    """Every path, driven from q0, ends at q1 within 1e-9 relative (1e-7 absolute floor)."""
    words = [p.word for p in paths]
    lengths = np.zeros((len(paths), 5))
    for i, p in enumerate(paths):
        lengths[i, : len(p.lengths)] = p.lengths
    end = integrate(np.asarray(q0, float), words, lengths, np.asarray(radius, float))
    dpos, dth = pose_error(end, np.asarray(q1, float))
    total = np.abs(lengths).sum(axis=1)
    r = np.asarray(radius, float)
    assert np.all(dpos <= 1e-9 * (r + total) + 1e-7 * np.minimum(r, 1.0)), dpos.max()
    assert np.all(dth <= 1e-9 * (1.0 + total / r) + 1e-7), dth.max()


# --- queries ---------------------------------------------------------------------------------


RADII = np.array([0.05, 0.3, 1.0, 2.5])


def random_queries(n: int, seed: int = SEED):
    """Start poses, goal poses and radii (from RADII): offsets log-uniform from 1e-3 r to 30 r;
    one in five a short straight move along the start heading, forwards or backwards, half of
    them exactly straight (the case OMPL gets wrong) and half with a small turn."""
    rng = np.random.default_rng(seed)
    radius = rng.choice(RADII, n)
    q0 = np.column_stack([rng.uniform(-2, 2, n), rng.uniform(-2, 2, n), rng.uniform(-4, 4, n)])
    dist = radius * 10.0 ** rng.uniform(-3, math.log10(30), n)
    ang = rng.uniform(-np.pi, np.pi, n)
    dth = rng.uniform(-np.pi, np.pi, n)
    straight = rng.random(n) < 0.2
    ns = int(straight.sum())
    exact = rng.random(ns) < 0.5
    ang[straight] = rng.choice([0.0, np.pi], ns) + np.where(exact, 0.0, rng.normal(0, 1e-3, ns))
    dth[straight] = np.where(exact, 0.0, rng.normal(0, 1e-3, ns))
    dist[straight] = radius[straight] * rng.uniform(1e-4, 0.1, ns)
    q1 = np.column_stack(
        [
            q0[:, 0] + dist * np.cos(q0[:, 2] + ang),
            q0[:, 1] + dist * np.sin(q0[:, 2] + ang),
            q0[:, 2] + dth,
        ]
    )
    return q0, q1, radius


def degenerate_queries():
    """(name, q0, q1, radius, expected length or None)."""
    out = []
    for r in (0.05, 1.0, 3.0):
        out += [
            ("identical", (0.3, -0.2, 1.0), (0.3, -0.2, 1.0), r, 0.0),
            ("identical, theta pi vs -pi", (1.0, 2.0, np.pi), (1.0, 2.0, -np.pi), r, 0.0),
            ("identical, theta + 2 pi", (1.0, 2.0, 0.5), (1.0, 2.0, 0.5 + 2 * np.pi), r, 0.0),
            (
                "pure reversal",
                (0.0, 0.0, 0.7),
                (-0.4 * math.cos(0.7), -0.4 * math.sin(0.7), 0.7),
                r,
                0.4,
            ),
            (
                "pure forward",
                (0.0, 0.0, -2.0),
                (0.9 * math.cos(-2.0), 0.9 * math.sin(-2.0), -2.0),
                r,
                0.9,
            ),
            ("short straight", (0.0, 0.0, 0.0), (0.01 * r, 0.0, 0.0), r, 0.01 * r),
            ("short reversal", (0.0, 0.0, 0.0), (-0.02 * r, 0.0, 0.0), r, 0.02 * r),
            ("rotation in place pi/2", (0.0, 0.0, 0.0), (0.0, 0.0, np.pi / 2), r, None),
            ("rotation in place pi", (0.0, 0.0, 0.0), (0.0, 0.0, np.pi), r, None),
            ("rotation in place -pi", (0.0, 0.0, np.pi), (0.0, 0.0, 0.0), r, None),
            ("rotation in place small", (0.0, 0.0, 0.0), (0.0, 0.0, 1e-3), r, None),
            ("theta at pi", (0.0, 0.0, np.pi), (-1.0, 0.5, -np.pi), r, None),
            ("theta at -pi", (0.0, 0.0, -np.pi), (1.0, -0.5, np.pi), r, None),
            ("sideways", (0.0, 0.0, 0.0), (0.0, 2.0 * r, 0.0), r, None),
            ("quarter turn", (0.0, 0.0, 0.0), (r, r, np.pi / 2), r, 0.5 * np.pi * r),
            ("half turn", (0.0, 0.0, 0.0), (0.0, 2 * r, np.pi), r, np.pi * r),
            ("separation 1e-9 ahead", (0.0, 0.0, 0.0), (1e-9, 0.0, 0.0), r, 1e-9),
            ("separation 1e-9", (0.1, 0.2, 0.3), (0.1 + 1e-9, 0.2, 0.3), r, None),
            ("separation 1e-9 sideways", (0.1, 0.2, 0.3), (0.1, 0.2 + 1e-9, 0.3), r, None),
            ("separation 1e-9 turned", (0.1, 0.2, 0.3), (0.1, 0.2, 0.3 + 1e-9), r, None),
            ("separation 1e4", (0.0, 0.0, 0.0), (1e4, 0.0, 0.0), r, 1e4),
            ("separation 1e4 turned", (0.0, 0.0, 0.0), (-3e3, 7e3, 2.0), r, None),
        ]
    return out


# --- OMPL ----------------------------------------------------------------------------------


def ompl_distances(q0: np.ndarray, q1: np.ndarray, radius: np.ndarray) -> np.ndarray:
    ob = require_module("ompl.base")
    spaces: dict[float, object] = {}
    a_state: dict[float, object] = {}
    b_state: dict[float, object] = {}
    out = np.empty(len(q0))
    for i, (a, b, r) in enumerate(zip(q0.tolist(), q1.tolist(), radius.tolist(), strict=True)):
        sp = spaces.get(r)
        if sp is None:
            sp = spaces[r] = ob.ReedsSheppStateSpace(r)
            a_state[r] = sp.allocState()
            b_state[r] = sp.allocState()
        sa, sb = a_state[r], b_state[r]
        sa.setXY(a[0], a[1])
        sa.setYaw(a[2])
        sb.setXY(b[0], b[1])
        sb.setYaw(b[2])
        out[i] = sp.distance(sa, sb)
    return out


@pytest.fixture(scope="module")
def queries():
    q0, q1, radius = random_queries(N_RANDOM)
    paths = [rs.shortest_path(a, b, r) for a, b, r in zip(q0, q1, radius, strict=True)]
    ours = np.array([p.length for p in paths])
    return q0, q1, radius, paths, ours


def test_matches_ompl_on_random_queries(queries) -> None:
    q0, q1, radius, paths, ours = queries
    theirs = ompl_distances(q0, q1, radius)
    tol = 1e-9 * (radius + theirs)
    # Never longer than OMPL.
    assert np.all(ours <= theirs + tol), np.max(ours - theirs)
    shorter = ours < theirs - tol
    # Agreement everywhere except where OMPL's acceptance test drops the shortest word.
    assert shorter.mean() < 0.05
    np.testing.assert_allclose(ours[~shorter], theirs[~shorter], rtol=1e-9, atol=1e-12)
    # Where we disagree, ours is valid: it reaches the goal.
    idx = np.flatnonzero(shorter)
    assert_reach_goal(q0[idx], q1[idx], [paths[i] for i in idx], radius[idx])


def test_ompl_short_straight_move_is_too_long() -> None:
    """The TOOLCHAIN-NOTES case: a short straight move, where OMPL returns a detour.

    Example (r = 1): from (1.9614683222557434, 1.2490979694288624, -2.836855168807067) to
    (2.004742729861405, 1.2627092729477558, -2.836855168807067), a 0.0454 m reversal; OMPL
    says 0.1095 m (2.41x).
    """
    rng = np.random.default_rng(SEED + 7)
    n = 2000
    r = 1.0
    q0 = np.column_stack([rng.uniform(-2, 2, (n, 2)), rng.uniform(-4, 4, n)])
    d = rng.uniform(1e-4, 0.1, n) * rng.choice([-1.0, 1.0], n)
    q1 = q0 + np.column_stack([d * np.cos(q0[:, 2]), d * np.sin(q0[:, 2]), np.zeros(n)])
    paths = [rs.shortest_path(a, b, r) for a, b in zip(q0, q1, strict=True)]
    ours = np.array([p.length for p in paths])
    theirs = ompl_distances(q0, q1, np.full(n, r))
    np.testing.assert_allclose(ours, np.abs(d), rtol=1e-9)
    assert {p.signed_word for p in paths} == {"S+", "S-"}
    assert_reach_goal(q0, q1, paths, np.full(n, r))
    ratio = theirs / ours
    # OMPL misses the straight line on some of these (measured: 1 + sqrt 2 = 2.41x too long).
    assert np.sum(ratio > 1 + 1e-6) >= 3, "OMPL now accepts short straight moves: update the docs"
    assert ratio.max() == pytest.approx(1 + math.sqrt(2), rel=0.05)


def test_shortest_paths_reach_goal(queries) -> None:
    q0, q1, radius, paths, _ = queries
    assert_reach_goal(q0, q1, paths, radius)


def test_every_candidate_reaches_goal_and_contains_shortest(queries) -> None:
    q0, q1, radius, _, ours = queries
    n = 1500
    starts, goals, radii, cands = [], [], [], []
    for i in range(n):
        paths = rs.all_paths(q0[i], q1[i], radius[i])
        assert paths, "a Reeds-Shepp path always exists"
        lengths = [p.length for p in paths]
        assert lengths == sorted(lengths)
        assert paths[0].length == pytest.approx(ours[i], rel=1e-9, abs=1e-12)
        for p in paths:
            starts.append(q0[i])
            goals.append(q1[i])
            radii.append(radius[i])
            cands.append(p)
    assert_reach_goal(np.array(starts), np.array(goals), cands, np.array(radii))


@pytest.mark.parametrize(("name", "q0", "q1", "r", "expected"), degenerate_queries())
def test_degenerate_queries(name, q0, q1, r, expected) -> None:
    path = rs.shortest_path(q0, q1, r)
    theirs = ompl_distances(np.array([q0]), np.array([q1]), np.array([r]))[0]
    scale = r + theirs
    assert path.length <= theirs + 1e-9 * scale
    # Tiny moves are ill-conditioned (the length goes as the square root of the offset).
    assert path.length == pytest.approx(theirs, rel=1e-9, abs=1e-7 * min(r, 1.0))
    if expected is not None:
        assert path.length == pytest.approx(expected, rel=1e-9, abs=1e-15)
    assert_reach_goal(np.array([q0]), np.array([q1]), [path], [r])
    for p in rs.all_paths(q0, q1, r):
        assert_reach_goal(np.array([q0]), np.array([q1]), [p], [r])
    # The batch kernel rounds differently; tiny moves amplify that (square-root conditioning).
    assert rs.path_lengths(q0, q1, r)[0] == pytest.approx(path.length, rel=1e-11, abs=1e-9 * r)


def test_pure_reversal_is_one_reversing_straight() -> None:
    path = rs.shortest_path((0.0, 0.0, 0.7), (-0.4 * math.cos(0.7), -0.4 * math.sin(0.7), 0.7), 1.0)
    moving = [s for s in path.segments if abs(s.length) > 1e-12]
    assert [(s.kind, s.reversing) for s in moving] == [("S", True)]
    assert path.reverse_length == pytest.approx(0.4)
    assert path.cusps == 0


# --- metric properties ---------------------------------------------------------------------


def test_metric_axioms(backend) -> None:
    rng = np.random.default_rng(SEED + 1)
    n = 3000
    pts = np.column_stack([rng.uniform(-3, 3, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    a, b, c = pts[: n // 3], pts[n // 3 : 2 * n // 3], pts[2 * n // 3 :]
    r = 0.7
    # d(q, q) = 0; with theta + 2 pi, (theta + 2 pi) - theta is 2 pi only to an ulp, so the
    # length is of the order of that ulp times r (the scalar distance gives the same).
    assert np.all(rs.path_lengths(a, a.copy(), r, backend=backend) == 0.0)
    same = rs.path_lengths(a, a + np.array([0.0, 0.0, 2 * np.pi]), r, backend=backend)
    assert np.all(same <= 2e-15 * r)
    # Symmetry.
    np.testing.assert_allclose(
        rs.path_lengths(a, b, r, backend=backend),
        rs.path_lengths(b, a, r, backend=backend),
        rtol=1e-12,
    )
    # Triangle inequality.
    ab, bc, ac = (rs.path_lengths(p, q, r, backend=backend) for p, q in ((a, b), (b, c), (a, c)))
    assert np.all(ac <= ab + bc + 1e-12)
    # Positive off the diagonal, and at least the Euclidean distance.
    assert np.all(ab > 0)
    assert np.all(ab >= np.hypot(*(b - a)[:, :2].T) - 1e-12)
    # Scaling with the radius: scale positions and radius together, the length scales.
    for k in (1e-3, 0.37, 12.0):
        sa, sb = a * [k, k, 1.0], b * [k, k, 1.0]
        np.testing.assert_allclose(
            rs.path_lengths(sa, sb, k * r, backend=backend), k * ab, rtol=1e-11
        )


def test_length_is_invariant_to_the_frame() -> None:
    rng = np.random.default_rng(SEED + 2)
    n = 2000
    a = np.column_stack([rng.uniform(-2, 2, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    b = np.column_stack([rng.uniform(-2, 2, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    th, dx, dy = 1.1, 0.3, -4.0
    c, s = math.cos(th), math.sin(th)

    def move(q):
        return np.column_stack(
            [c * q[:, 0] - s * q[:, 1] + dx, s * q[:, 0] + c * q[:, 1] + dy, q[:, 2] + th]
        )

    np.testing.assert_allclose(
        rs.path_lengths(move(a), move(b), 0.5), rs.path_lengths(a, b, 0.5), rtol=1e-10
    )


# --- batch equals scalar --------------------------------------------------------------------


def test_batch_equals_scalar(queries) -> None:
    q0, q1, radius, _, ours = queries
    batch = np.empty(len(q0))
    for r in np.unique(radius):
        m = radius == r
        batch[m] = rs.path_lengths(q0[m], q1[m], r)
    np.testing.assert_allclose(batch, ours, rtol=1e-12, atol=1e-12 * radius.max())
    # One start broadcast against many goals, and one goal against many starts.
    r = 0.8
    many = q1[:500]
    one = q0[0]
    np.testing.assert_allclose(
        rs.path_lengths(one, many, r),
        [rs.distance(one, g, r) for g in many],
        rtol=1e-12,
        atol=1e-14,
    )
    np.testing.assert_allclose(
        rs.path_lengths(many, one, r),
        [rs.distance(g, one, r) for g in many],
        rtol=1e-12,
        atol=1e-14,
    )


# --- batch backends: the C kernel and the numpy kernel ---------------------------------------


@pytest.fixture(params=["c", "numpy"])
def backend(request) -> str:
    """Each batch backend; the C kernel must be built under CI (make test builds it)."""
    if request.param == "c":
        require_module("mobipulator.planning._rs_kernel")
        assert "c" in rs.BATCH_BACKENDS, "the C kernel was built with another tolerance"
    return request.param


@pytest.fixture
def c_kernel():
    """The C kernel module; must be built under CI."""
    module = require_module("mobipulator.planning._rs_kernel")
    assert "c" in rs.BATCH_BACKENDS, "the C kernel was built with another tolerance"
    return module


@pytest.fixture(scope="module")
def scalar_distances(queries) -> np.ndarray:
    q0, q1, radius, _, _ = queries
    return np.array([rs.distance(a, b, r) for a, b, r in zip(q0, q1, radius, strict=True)])


def batch_by_radius(q0, q1, radius, backend: str) -> np.ndarray:
    out = np.empty(len(q0))
    for r in np.unique(radius):
        m = radius == r
        out[m] = rs.path_lengths(q0[m], q1[m], r, backend=backend)
    return out


def test_backends_equal_scalar_distance(queries, scalar_distances, backend) -> None:
    """Both kernels against the scalar `distance` on the 10,000 queries: 1e-12 relative, with
    an absolute floor of 1e-12 r for the goals within a few 1e-3 r of the start, where the
    length is ill-conditioned (measured: C 8e-14 r, numpy 7e-13 r)."""
    q0, q1, radius, _, _ = queries
    batch = batch_by_radius(q0, q1, radius, backend)
    err = np.abs(batch - scalar_distances)
    assert np.all(err <= 1e-12 * scalar_distances + 1e-12 * radius), np.max(err / radius)
    far = scalar_distances >= 0.1 * radius
    assert far.sum() > 7000
    assert np.max(err[far] / scalar_distances[far]) <= 1e-12


def test_c_kernel_equals_numpy_kernel(queries, c_kernel) -> None:
    q0, q1, radius, _, _ = queries
    c = batch_by_radius(q0, q1, radius, "c")
    npy = batch_by_radius(q0, q1, radius, "numpy")
    assert np.all(np.abs(c - npy) <= 1e-12 * npy + 1e-12 * radius)
    # Start and goal swapped: the metric is symmetric, the two kernels see different inputs.
    np.testing.assert_allclose(
        batch_by_radius(q1, q0, radius, "c"), c, rtol=1e-12, atol=1e-12 * radius.max()
    )


@pytest.mark.parametrize(("name", "q0", "q1", "r", "expected"), degenerate_queries())
def test_backends_on_degenerate_queries(name, q0, q1, r, expected, backend) -> None:
    got = rs.path_lengths(q0, q1, r, backend=backend)[0]
    # Tiny moves are ill-conditioned (the length goes as the square root of the offset).
    assert got == pytest.approx(rs.distance(q0, q1, r), rel=1e-12, abs=1e-9 * r)
    if expected is not None:
        assert got == pytest.approx(expected, rel=1e-9, abs=1e-15)


def test_backends_broadcast_and_layouts(queries, scalar_distances, backend) -> None:
    q0, q1, radius, _, _ = queries
    m = radius == 1.0
    a, b, d = q0[m][:300], q1[m][:300], scalar_distances[m][:300]
    exact = rs.path_lengths(a, b, 1.0, backend=backend)
    np.testing.assert_allclose(exact, d, rtol=1e-12, atol=1e-12)
    # Non-contiguous, Fortran-ordered, list and integer inputs give the same numbers.
    np.testing.assert_array_equal(
        rs.path_lengths(np.asfortranarray(a), b[:, :], 1.0, backend=backend), exact
    )
    both = np.concatenate([a, b], axis=1)
    np.testing.assert_array_equal(
        rs.path_lengths(both[:, :3], both[:, 3:], 1.0, backend=backend), exact
    )
    np.testing.assert_array_equal(
        rs.path_lengths(a.tolist(), b.tolist(), 1, backend=backend), exact
    )
    np.testing.assert_allclose(
        rs.path_lengths([[0, 0, 0]], [[5, 0, 0]], 1, backend=backend), [5.0], rtol=1e-15
    )
    # One start against many goals and many starts against one goal.
    np.testing.assert_allclose(
        rs.path_lengths(a[0], b, 1.0, backend=backend),
        [rs.distance(a[0], g, 1.0) for g in b],
        rtol=1e-12,
        atol=1e-12,
    )
    np.testing.assert_allclose(
        rs.path_lengths(a, b[0], 1.0, backend=backend),
        [rs.distance(s, b[0], 1.0) for s in a],
        rtol=1e-12,
        atol=1e-12,
    )
    assert rs.path_lengths(np.zeros((0, 3)), np.zeros((0, 3)), 1.0, backend=backend).shape == (0,)
    assert rs.path_lengths(a[0], a[0], 1.0, backend=backend).shape == (1,)


def test_backend_selection() -> None:
    assert rs.BATCH_BACKEND in rs.BATCH_BACKENDS
    assert rs.BATCH_BACKENDS[-1] == "numpy"
    if os.environ.get(rs.BACKEND_ENV, "") == "":
        assert rs.BATCH_BACKEND == rs.BATCH_BACKENDS[0]
    with pytest.raises(InvalidValueError) as info:
        rs.path_lengths([(0, 0, 0)], [(1, 1, 0)], 1.0, backend="fortran")
    assert info.value.field == "backend"
    assert "numpy" in str(info.value)


def _backend_in_subprocess(value: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, **{rs.BACKEND_ENV: value})
    code = "from mobipulator.planning import reeds_shepp as rs; print(rs.BATCH_BACKEND)"
    return subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
    )


def test_backend_environment_variable(backend) -> None:
    if backend == "c":
        # The default where the kernel is built, and asked for by name.
        assert _backend_in_subprocess("").stdout.strip() == "c"
        assert _backend_in_subprocess("c").stdout.strip() == "c"
    else:
        assert _backend_in_subprocess("numpy").stdout.strip() == "numpy"
        bad = _backend_in_subprocess("fortran")
        assert bad.returncode != 0
        assert "MOBIPULATOR_RS_BACKEND = 'fortran'" in bad.stderr


def test_c_kernel_checks_its_buffers(c_kernel) -> None:
    _rs_kernel = c_kernel
    q = np.zeros((4, 3))
    out = np.empty(4)
    _rs_kernel.path_lengths(q, q + np.array([1.0, 0.0, 0.0]), 1.0, out)
    np.testing.assert_allclose(out, 1.0, rtol=1e-15)
    with pytest.raises(TypeError, match="float64"):
        _rs_kernel.path_lengths(q.astype(np.float32), q, 1.0, out)
    with pytest.raises(ValueError, match="n or 1 poses"):
        _rs_kernel.path_lengths(q[:3], q, 1.0, out)
    with pytest.raises(ValueError, match="radius"):
        _rs_kernel.path_lengths(q, q, 0.0, out)
    with pytest.raises((BufferError, ValueError), match="contiguous"):
        _rs_kernel.path_lengths(q[:, :2], q, 1.0, out)


@pytest.mark.parametrize(("w_rev", "w_cusp"), [(0.0, 0.0), (2.0, 0.0), (0.0, 0.5), (1.0, 3.0)])
def test_batch_costs_equal_scalar(w_rev, w_cusp) -> None:
    q0, q1, _ = random_queries(1500, seed=SEED + 3)
    r = 0.6
    batch = rs.path_costs(q0, q1, r, reverse_cost_per_m=w_rev, cusp_cost=w_cusp)
    scalar = [
        rs.shortest_path(a, b, r, reverse_cost_per_m=w_rev, cusp_cost=w_cusp).cost
        for a, b in zip(q0, q1, strict=True)
    ]
    np.testing.assert_allclose(batch, scalar, rtol=1e-11, atol=1e-12)


# --- costs -----------------------------------------------------------------------------------


def test_cost_weights_select_fewer_reversals_and_cusps() -> None:
    q0, q1, _ = random_queries(3000, seed=SEED + 4)
    r = 0.5
    changed_rev = changed_cusp = 0
    for a, b in zip(q0, q1, strict=True):
        short = rs.shortest_path(a, b, r)
        paths = rs.all_paths(a, b, r)
        assert min(p.length for p in paths) == pytest.approx(short.length, rel=1e-9, abs=1e-12)
        rev = rs.shortest_path(a, b, r, reverse_cost_per_m=10.0)
        cusp = rs.shortest_path(a, b, r, cusp_cost=5.0 * r)
        for p, w in ((rev, dict(reverse_cost_per_m=10.0)), (cusp, dict(cusp_cost=5.0 * r))):
            # It is the cheapest candidate under the weights and no shorter than the shortest.
            costs = [x.cost for x in rs.all_paths(a, b, r, **w)]
            assert p.cost == pytest.approx(min(costs), rel=1e-9, abs=1e-12)
            assert p.length >= short.length - 1e-12
        assert rev.reverse_length <= short.reverse_length + 1e-12
        assert cusp.cusps <= short.cusps
        changed_rev += rev.reverse_length < short.reverse_length - 1e-9
        changed_cusp += cusp.cusps < short.cusps
        assert_reach_goal(np.array([a, a]), np.array([b, b]), [rev, cusp], [r, r])
    # The weights matter on a good share of random queries.
    assert changed_rev > 100
    assert changed_cusp > 100


def test_cost_of_a_known_path() -> None:
    # Parallel shift by one radius: every Reeds-Shepp answer reverses or has a cusp.
    r = 1.0
    p = rs.shortest_path((0, 0, 0), (0, 0.5, 0), r, reverse_cost_per_m=1.5, cusp_cost=0.25)
    assert p.cost == pytest.approx(p.length + 1.5 * p.reverse_length + 0.25 * p.cusps)
    assert (
        rs.shortest_path((0, 0, 0), (0, 0.5, 0), r).cost
        == rs.shortest_path((0, 0, 0), (0, 0.5, 0), r).length
    )


# --- the 48 words --------------------------------------------------------------------------

# Reeds & Shepp (1990), table of section 8: the 48 words with gears, written out here.
_TABLE = {
    # C|C|C, C|CC, CC|C (12)
    "L+R-L+", "L-R+L-", "R+L-R+", "R-L+R-",
    "L+R-L-", "L-R+L+", "R+L-R-", "R-L+R+",
    "L+R+L-", "L-R-L+", "R+L+R-", "R-L-R+",
    # CSC (8)
    "L+S+L+", "L-S-L-", "R+S+R+", "R-S-R-", "L+S+R+", "L-S-R-", "R+S+L+", "R-S-L-",
    # CCu|CuC (4)
    "L+R+L-R-", "L-R-L+R+", "R+L+R-L-", "R-L-R+L+",
    # C|CuCu|C (4)
    "L+R-L-R+", "L-R+L+R-", "R+L-R-L+", "R-L+R+L-",
    # C|C(pi/2)SC (8)
    "L+R-S-L-", "L-R+S+L+", "R+L-S-R-", "R-L+S+R+",
    "L+R-S-R-", "L-R+S+R+", "R+L-S-L-", "R-L+S+L+",
    # CSC(pi/2)|C (8)
    "L-S-R-L+", "L+S+R+L-", "R-S-L-R+", "R+S+L+R-",
    "R-S-R-L+", "R+S+R+L-", "L-S-L-R+", "L+S+L+R-",
    # C|C(pi/2)SC(pi/2)|C (4)
    "L+R-S-L-R+", "L-R+S+L+R-", "R+L-S-R-L+", "R-L+S+R+L-",
}  # fmt: skip


def test_candidates_cover_the_48_words() -> None:
    assert len(_TABLE) == 48
    q0, q1, _ = random_queries(4000, seed=SEED + 5)
    seen: set[str] = set()
    for a, b in zip(q0, q1, strict=True):
        for p in rs.all_paths(a, b, 1.0):
            if all(abs(v) > 1e-6 for v in p.lengths):
                seen.add(p.signed_word)
    assert seen == _TABLE


# --- sampling ----------------------------------------------------------------------------------


def test_sample_includes_endpoints_junctions_and_respects_step(queries) -> None:
    q0, q1, radius, paths, _ = queries
    for i in range(0, 400):
        p = paths[i]
        step = 0.05 * radius[i] + 0.1 * p.length
        pts = rs.sample(p, q0[i], step)
        np.testing.assert_allclose(pts[0, :2], q0[i, :2], atol=1e-12)
        dpos, dth = pose_error(pts[-1:], q1[i : i + 1])
        assert dpos[0] <= 1e-9 * (radius[i] + p.length) + 1e-7 * min(radius[i], 1.0)
        assert dth[0] <= 1e-9 * (1 + p.length / radius[i]) + 1e-7
        np.testing.assert_allclose(pts[-1], p.end_pose(), atol=1e-12)
        np.testing.assert_allclose(pts, p.sample(step), atol=0)
        # Chords are no longer than arcs, and no arc is longer than the step.
        chord = np.hypot(*np.diff(pts[:, :2], axis=0).T)
        assert np.all(chord <= step * (1 + 1e-12))
        # Every segment end is a sample.
        cont = rs.sample(p, q0[i], step, wrap_theta=False)
        assert np.all(np.abs(cont[:, 2]) < 100)
        ends = [q0[i]]
        for s in p.segments:
            last = ends[-1]
            one = rs.ReedsSheppPath(s.kind, (s.length,), p.radius, abs(s.length))
            ends.append(rs.end_pose(one, last))
        for e in ends:
            d, t = pose_error(pts, np.broadcast_to(e, pts.shape))
            assert np.min(d + t) < 1e-9 * (1 + p.length)
        assert np.all(pts[:, 2] > -np.pi) and np.all(pts[:, 2] <= np.pi)


def test_sample_counts() -> None:
    p = rs.shortest_path((0, 0, 0), (1.0, 0, 0), 0.5)
    assert rs.sample(p, (0, 0, 0), 0.25).shape == (5, 3)
    assert rs.sample(p, (0, 0, 0), 0.3).shape == (5, 3)
    np.testing.assert_allclose(rs.sample(p, (0, 0, 0), 0.3)[:, 0], [0, 0.25, 0.5, 0.75, 1.0])
    z = rs.shortest_path((1, 2, 3), (1, 2, 3), 0.5)
    np.testing.assert_allclose(rs.sample(z, (1, 2, 3), 0.1), [[1, 2, 3]])


# --- errors ------------------------------------------------------------------------------------


@pytest.mark.parametrize("radius", [0.0, -1.0, float("nan"), float("inf"), "wide", None])
def test_bad_radius(radius) -> None:
    for call in (
        lambda: rs.shortest_path((0, 0, 0), (1, 1, 0), radius),
        lambda: rs.all_paths((0, 0, 0), (1, 1, 0), radius),
        lambda: rs.distance((0, 0, 0), (1, 1, 0), radius),
        lambda: rs.path_lengths([(0, 0, 0)], [(1, 1, 0)], radius),
        lambda: rs.path_costs([(0, 0, 0)], [(1, 1, 0)], radius),
    ):
        with pytest.raises(InvalidValueError) as info:
            call()
        assert info.value.field == "radius"
        assert "> 0" in str(info.value)


@pytest.mark.parametrize(
    "pose", [(0, 0, float("nan")), (float("inf"), 0, 0), (0, 0), (0, 0, 0, 0), "abc", None]
)
def test_bad_pose(pose) -> None:
    with pytest.raises(InvalidValueError) as info:
        rs.shortest_path((0, 0, 0), pose, 1.0)
    assert info.value.field == "q1"
    with pytest.raises(InvalidValueError) as info:
        rs.shortest_path(pose, (0, 0, 0), 1.0)
    assert info.value.field == "q0"


def test_bad_batches() -> None:
    good = np.zeros((4, 3))
    bad = good.copy()
    bad[2, 1] = np.nan
    with pytest.raises(InvalidValueError) as info:
        rs.path_lengths(good, bad, 1.0)
    assert info.value.field == "Q1[2]"
    with pytest.raises(InvalidValueError) as info:
        rs.path_lengths(np.zeros((4, 2)), good, 1.0)
    assert info.value.field == "Q0"
    with pytest.raises(InvalidValueError) as info:
        rs.path_lengths(np.zeros((3, 3)), good, 1.0)
    assert info.value.field == "Q1"


@pytest.mark.parametrize("name", ["reverse_cost_per_m", "cusp_cost"])
@pytest.mark.parametrize("value", [-0.1, float("nan"), float("inf")])
def test_bad_weights(name, value) -> None:
    with pytest.raises(InvalidValueError) as info:
        rs.shortest_path((0, 0, 0), (1, 1, 0), 1.0, **{name: value})
    assert info.value.field == name
    with pytest.raises(InvalidValueError) as info:
        rs.path_costs([(0, 0, 0)], [(1, 1, 0)], 1.0, **{name: value})
    assert info.value.field == name


@pytest.mark.parametrize("step", [0.0, -1.0, float("nan"), "x"])
def test_bad_step(step) -> None:
    p = rs.shortest_path((0, 0, 0), (1, 1, 0), 1.0)
    with pytest.raises(InvalidValueError) as info:
        rs.sample(p, (0, 0, 0), step)
    assert info.value.field == "step_m"
    with pytest.raises(InvalidValueError) as info:
        rs.ReedsSheppPath("S", (1.0,), 1.0, 1.0).sample(0.1)
    assert info.value.field == "path.start"


# --- a second independent implementation ---------------------------------------------------


def test_never_longer_than_rsplan() -> None:
    rsplan = require_module("rsplan")
    q0, q1, radius = random_queries(150, seed=SEED + 6)
    for a, b, r in zip(q0, q1, radius, strict=True):
        theirs = rsplan.path(tuple(a), tuple(b), r, 0.0, 10.0 * r, length_tolerance=0.0)
        ours = rs.shortest_path(a, b, r).length
        assert ours <= sum(abs(s.length) for s in theirs.segments) + 1e-9 * (r + ours)

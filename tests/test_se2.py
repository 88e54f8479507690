"""SE(2): group laws, exp/log, batching, wrapping, small-angle series, against 3x3 matrices."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mobipulator import se2

RNG_SEED = 20240601


def matrix(T: np.ndarray) -> np.ndarray:
    """Homogeneous 3x3 matrix of a pose, written independently of se2."""
    x, y, th = T
    c, s = math.cos(th), math.sin(th)
    return np.array([[c, -s, x], [s, c, y], [0.0, 0.0, 1.0]])


def pose_of(M: np.ndarray) -> np.ndarray:
    return np.array([M[0, 2], M[1, 2], math.atan2(M[1, 0], M[0, 0])])


def same_pose(A: np.ndarray, B: np.ndarray, tol: float = 1e-12) -> bool:
    d = np.asarray(A) - np.asarray(B)
    return bool(
        abs(d[0]) < tol and abs(d[1]) < tol and abs(math.remainder(float(d[2]), 2 * math.pi)) < tol
    )


def random_poses(rng: np.random.Generator, n: int, scale: float = 2.0) -> np.ndarray:
    return np.column_stack(
        [rng.uniform(-scale, scale, (n, 2)), rng.uniform(-3 * math.pi, 3 * math.pi, n)]
    )


def expm_twist(xi: np.ndarray) -> np.ndarray:
    """Matrix exponential of the twist by scaling and squaring a Taylor series (independent)."""
    vx, vy, om = xi
    X = np.array([[0.0, -om, vx], [om, 0.0, vy], [0.0, 0.0, 0.0]])
    k = 10
    Y = X / 2**k
    E = np.eye(3)
    term = np.eye(3)
    for i in range(1, 20):
        term = term @ Y / i
        E = E + term
    for _ in range(k):
        E = E @ E
    return E


def test_compose_inverse_match_matrices() -> None:
    rng = np.random.default_rng(RNG_SEED)
    for A, B in zip(random_poses(rng, 200), random_poses(rng, 200), strict=True):
        assert same_pose(se2.compose(A, B), pose_of(matrix(A) @ matrix(B)))
        assert same_pose(se2.inverse(A), pose_of(np.linalg.inv(matrix(A))))
        p = rng.uniform(-1, 1, 2)
        q = matrix(A) @ np.array([p[0], p[1], 1.0])
        np.testing.assert_allclose(se2.apply(A, p), q[:2], atol=1e-12)
        np.testing.assert_allclose(se2.apply_inverse(A, q[:2]), p, atol=1e-12)
        assert same_pose(se2.relative(A, B), pose_of(np.linalg.inv(matrix(A)) @ matrix(B)))


def test_group_laws() -> None:
    rng = np.random.default_rng(RNG_SEED + 1)
    A, B, C = (random_poses(rng, 100) for _ in range(3))
    left = se2.compose(se2.compose(A, B), C)
    right = se2.compose(A, se2.compose(B, C))
    np.testing.assert_allclose(left, right, atol=1e-12)
    np.testing.assert_allclose(se2.compose(A, se2.inverse(A)), np.zeros((100, 3)), atol=1e-12)
    np.testing.assert_allclose(se2.compose(se2.inverse(A), A), np.zeros((100, 3)), atol=1e-12)
    np.testing.assert_allclose(se2.inverse(se2.inverse(A)), A, atol=1e-12)


def test_exp_matches_matrix_exponential() -> None:
    rng = np.random.default_rng(RNG_SEED + 2)
    for xi in np.column_stack([rng.uniform(-2, 2, (100, 2)), rng.uniform(-3, 3, 100)]):
        assert same_pose(se2.exp(xi), pose_of(expm_twist(xi)), tol=1e-10)


def test_exp_is_the_constant_twist_flow() -> None:
    """exp(t xi) composed with exp(s xi) is exp((t + s) xi): a one-parameter subgroup."""
    rng = np.random.default_rng(RNG_SEED + 3)
    for xi in np.column_stack([rng.uniform(-1, 1, (50, 2)), rng.uniform(-4, 4, 50)]):
        t, s = rng.uniform(0, 2, 2)
        np.testing.assert_allclose(
            se2.compose(se2.exp(t * xi), se2.exp(s * xi)), se2.exp((t + s) * xi), atol=1e-12
        )


def test_exp_log_round_trips() -> None:
    rng = np.random.default_rng(RNG_SEED + 4)
    xi = np.column_stack([rng.uniform(-1, 1, (500, 2)), rng.uniform(-3.1, 3.1, 500)])
    np.testing.assert_allclose(se2.log(se2.exp(xi)), xi, atol=1e-10)
    T = random_poses(rng, 500)
    back = se2.exp(se2.log(T))
    np.testing.assert_allclose(back[:, :2], T[:, :2], atol=1e-12)
    np.testing.assert_allclose(back[:, 2], se2.wrap_angle(T[:, 2]), atol=1e-12)


def test_log_wraps_its_angle() -> None:
    T = np.array([0.3, -0.2, 2 * math.pi + 0.5])
    xi = se2.log(T)
    assert xi[2] == pytest.approx(0.5, abs=1e-12)
    assert same_pose(se2.exp(xi), T)


def test_batched_equals_scalar() -> None:
    rng = np.random.default_rng(RNG_SEED + 5)
    A, B = random_poses(rng, 64), random_poses(rng, 64)
    P = rng.uniform(-1, 1, (64, 2))
    batched = {
        "compose": se2.compose(A, B),
        "inverse": se2.inverse(A),
        "relative": se2.relative(A, B),
        "exp": se2.exp(B),
        "log": se2.log(A),
        "apply": se2.apply(A, P),
        "apply_inverse": se2.apply_inverse(A, P),
        "wrap_pose": se2.wrap_pose(A),
    }
    for i in range(64):
        scalar = {
            "compose": se2.compose(A[i], B[i]),
            "inverse": se2.inverse(A[i]),
            "relative": se2.relative(A[i], B[i]),
            "exp": se2.exp(B[i]),
            "log": se2.log(A[i]),
            "apply": se2.apply(A[i], P[i]),
            "apply_inverse": se2.apply_inverse(A[i], P[i]),
            "wrap_pose": se2.wrap_pose(A[i]),
        }
        for name, value in scalar.items():
            assert np.array_equal(batched[name][i], value), name
    # Broadcasting: one pose against many, many points against one pose.
    np.testing.assert_array_equal(se2.compose(A[0], B), np.stack([se2.compose(A[0], b) for b in B]))
    np.testing.assert_array_equal(se2.apply(A[0], P), np.stack([se2.apply(A[0], p) for p in P]))
    dpos, dth = se2.distance(A, B)
    for i in range(64):
        dp, dt = se2.distance(A[i], B[i])
        assert dpos[i] == dp and dth[i] == dt


def test_wrap_angle_boundaries() -> None:
    pi = math.pi
    cases = {
        pi: pi,
        -pi: pi,
        3 * pi: pi,
        -3 * pi: pi,
        0.0: 0.0,
        2 * pi: 0.0,
        pi + 0.1: -pi + 0.1,
        -pi + 0.1: -pi + 0.1,
        -pi - 0.1: pi - 0.1,
        7.0: 7.0 - 2 * pi,
    }
    got = se2.wrap_angle(np.array(list(cases)))
    np.testing.assert_allclose(got, np.array(list(cases.values())), atol=1e-12)
    rng = np.random.default_rng(RNG_SEED + 6)
    th = rng.uniform(-50, 50, 10_000)
    w = se2.wrap_angle(th)
    assert np.all(w > -pi) and np.all(w <= pi)
    np.testing.assert_allclose(np.cos(w), np.cos(th), atol=1e-12)
    np.testing.assert_allclose(np.sin(w), np.sin(th), atol=1e-12)


def test_angles_not_wrapped_inside_operations() -> None:
    """compose, inverse and exp keep continuous angles: only log and wrap_* wrap."""
    A = np.array([0.0, 0.0, 3.0])
    B = np.array([0.0, 0.0, 3.0])
    assert se2.compose(A, B)[2] == pytest.approx(6.0)
    assert se2.exp([0.1, 0.0, 5.0])[2] == pytest.approx(5.0)
    assert se2.inverse([0.0, 0.0, 4.0])[2] == pytest.approx(-4.0)
    assert se2.wrap_pose([1.0, 2.0, 4.0])[2] == pytest.approx(4.0 - 2 * math.pi)
    assert se2.log([0.0, 0.0, 4.0])[2] == pytest.approx(4.0 - 2 * math.pi)


def series_v(theta: float) -> tuple[float, float]:
    """(sin t / t, (1 - cos t) / t) by their Taylor series to many terms (reference)."""
    a = sum((-1) ** k * theta ** (2 * k) / math.factorial(2 * k + 1) for k in range(14))
    b = sum((-1) ** k * theta ** (2 * k + 1) / math.factorial(2 * k + 2) for k in range(14))
    return a, b


SMALL_ANGLES = [0.0, 1e-12, -3e-9, 5e-7, -9.99e-7, 1.0001e-6, 2e-6, -1e-4, 1e-2, 0.3]


@pytest.mark.parametrize("theta", SMALL_ANGLES + list(np.linspace(0.9e-6, 1.1e-6, 21)))
def test_small_angle_series_vs_closed_form(theta: float) -> None:
    """Either side of the series/closed-form switch exp and log are accurate to rounding."""
    xi = np.array([0.3, -0.7, theta])
    T = se2.exp(xi)
    a, b = series_v(float(theta))
    np.testing.assert_allclose(T[:2], [a * 0.3 + b * 0.7, b * 0.3 - a * 0.7], rtol=0, atol=2e-16)
    np.testing.assert_allclose(se2.log(T), xi, rtol=0, atol=1e-15)


def test_as_pose_rejects_wrong_shape() -> None:
    with pytest.raises(ValueError, match="last dimension 3"):
        se2.compose([1.0, 2.0], [0.0, 0.0, 0.0])


finite = st.floats(-5, 5, allow_nan=False)
angle = st.floats(-10, 10, allow_nan=False)
poses = st.tuples(finite, finite, angle).map(np.array)


@settings(max_examples=200, deadline=None)
@given(poses, poses)
def test_property_relative_then_compose(A: np.ndarray, B: np.ndarray) -> None:
    assert same_pose(se2.compose(A, se2.relative(A, B)), B, tol=1e-9)


@settings(max_examples=200, deadline=None)
@given(poses, st.tuples(finite, finite).map(np.array))
def test_property_apply_preserves_distances(A: np.ndarray, p: np.ndarray) -> None:
    q = se2.apply(A, p)
    assert math.hypot(*(q - A[:2])) == pytest.approx(math.hypot(*p), abs=1e-9)
    np.testing.assert_allclose(se2.apply_inverse(A, q), p, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(st.tuples(finite, finite, st.floats(-3.14, 3.14)).map(np.array))
def test_property_log_exp(xi: np.ndarray) -> None:
    np.testing.assert_allclose(se2.log(se2.exp(xi)), xi, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(poses, poses)
def test_property_distance_is_symmetric(A: np.ndarray, B: np.ndarray) -> None:
    d1, a1 = se2.distance(A, B)
    d2, a2 = se2.distance(B, A)
    assert d1 == pytest.approx(d2, abs=1e-12)
    assert a1 == pytest.approx(a2, abs=1e-9) or abs(a1 - math.pi) < 1e-9
    assert 0.0 <= a1 <= math.pi

"""SE(2): rigid motions of the plane as ``(x, y, theta)`` arrays.

Every function broadcasts over leading dimensions: a pose is shape ``(3,)``, a batch ``(N, 3)``.
``T_a_b`` is the pose of frame b expressed in frame a; ``compose(T_a_b, T_b_c) = T_a_c``.
Angles are not wrapped inside these functions except where noted (``log`` and ``wrap_angle``):
integrators compose freely and callers wrap at the API boundary.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

# Below this |theta| the series expansions are used: the closed forms divide by theta.
_SMALL_ANGLE = 1e-6


def as_pose(T: ArrayLike) -> FloatArray:
    """Return ``T`` as a float array whose last dimension is 3."""
    arr = np.asarray(T, dtype=float)
    if arr.shape[-1:] != (3,):
        raise ValueError(f"a pose must have last dimension 3, got shape {arr.shape}")
    return arr


def wrap_angle(theta: ArrayLike) -> FloatArray:
    """Wrap angles [rad] to the half-open interval (-pi, pi]."""
    th = np.asarray(theta, dtype=float)
    wrapped = np.mod(th + np.pi, 2.0 * np.pi) - np.pi
    return np.where(wrapped == -np.pi, np.pi, wrapped)


def wrap_pose(T: ArrayLike) -> FloatArray:
    """Return the pose with its angle wrapped to (-pi, pi]."""
    out = np.array(as_pose(T), dtype=float, copy=True)
    out[..., 2] = wrap_angle(out[..., 2])
    return out


def rotation(theta: ArrayLike) -> FloatArray:
    """Rotation matrices Rot(theta), shape (..., 2, 2)."""
    th = np.asarray(theta, dtype=float)
    c, s = np.cos(th), np.sin(th)
    return np.stack([np.stack([c, -s], axis=-1), np.stack([s, c], axis=-1)], axis=-2)


def compose(T_a_b: ArrayLike, T_b_c: ArrayLike) -> FloatArray:
    """Pose of c in a from the pose of b in a and the pose of c in b."""
    A = as_pose(T_a_b)
    B = as_pose(T_b_c)
    c, s = np.cos(A[..., 2]), np.sin(A[..., 2])
    x = A[..., 0] + c * B[..., 0] - s * B[..., 1]
    y = A[..., 1] + s * B[..., 0] + c * B[..., 1]
    return np.stack(np.broadcast_arrays(x, y, A[..., 2] + B[..., 2]), axis=-1)


def inverse(T_a_b: ArrayLike) -> FloatArray:
    """Pose of a in b."""
    A = as_pose(T_a_b)
    c, s = np.cos(A[..., 2]), np.sin(A[..., 2])
    x = -(c * A[..., 0] + s * A[..., 1])
    y = -(-s * A[..., 0] + c * A[..., 1])
    return np.stack([x, y, -A[..., 2]], axis=-1)


def relative(T_a_b: ArrayLike, T_a_c: ArrayLike) -> FloatArray:
    """Pose of c in b: ``compose(inverse(T_a_b), T_a_c)``."""
    return compose(inverse(T_a_b), T_a_c)


def apply(T_a_b: ArrayLike, points_b: ArrayLike) -> FloatArray:
    """Map points (..., 2) given in frame b to frame a. ``T_a_b`` broadcasts against the points."""
    A = as_pose(T_a_b)
    P = np.asarray(points_b, dtype=float)
    c, s = np.cos(A[..., 2]), np.sin(A[..., 2])
    x = A[..., 0] + c * P[..., 0] - s * P[..., 1]
    y = A[..., 1] + s * P[..., 0] + c * P[..., 1]
    return np.stack([x, y], axis=-1)


def apply_inverse(T_a_b: ArrayLike, points_a: ArrayLike) -> FloatArray:
    """Map points (..., 2) given in frame a into frame b."""
    A = as_pose(T_a_b)
    P = np.asarray(points_a, dtype=float)
    c, s = np.cos(A[..., 2]), np.sin(A[..., 2])
    dx = P[..., 0] - A[..., 0]
    dy = P[..., 1] - A[..., 1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)


def _v_coefficients(theta: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(sin(t)/t, (1 - cos(t))/t), with their Taylor series near 0.

    ``1 - cos t`` is evaluated as ``2 sin^2(t/2)``: the direct difference cancels for small t and
    loses up to five digits just above the series threshold.
    """
    small = np.abs(theta) < _SMALL_ANGLE
    safe = np.where(small, 1.0, theta)
    t2 = theta * theta
    a = np.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, np.sin(safe) / safe)
    half_sin = np.sin(0.5 * safe)
    b = np.where(small, theta / 2.0 - theta * t2 / 24.0, 2.0 * half_sin * half_sin / safe)
    return a, b


def exp(xi: ArrayLike) -> FloatArray:
    """SE(2) exponential of a body twist ``xi = (vx, vy, omega) * t`` (m, m, rad).

    Returns the pose reached after moving for unit time with constant body-frame velocity
    ``(vx, vy)`` and rate ``omega``: exact for any arc, not an integration.
    """
    X = as_pose(xi)
    vx, vy, th = X[..., 0], X[..., 1], X[..., 2]
    a, b = _v_coefficients(th)
    x = a * vx - b * vy
    y = b * vx + a * vy
    return np.stack([x, y, th], axis=-1)


def log(T: ArrayLike) -> FloatArray:
    """Inverse of ``exp`` with the angle wrapped to (-pi, pi]: the twist that reaches ``T``."""
    P = as_pose(T)
    th = wrap_angle(P[..., 2])
    a, b = _v_coefficients(th)
    det = a * a + b * b
    vx = (a * P[..., 0] + b * P[..., 1]) / det
    vy = (-b * P[..., 0] + a * P[..., 1]) / det
    return np.stack([vx, vy, th], axis=-1)


def distance(T_a_b: ArrayLike, T_a_c: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Position distance [m] and absolute wrapped angle difference [rad] between two poses."""
    A = as_pose(T_a_b)
    B = as_pose(T_a_c)
    dpos = np.hypot(B[..., 0] - A[..., 0], B[..., 1] - A[..., 1])
    dth = np.abs(wrap_angle(B[..., 2] - A[..., 2]))
    return dpos, dth

"""SE(2) on plain Python floats, for the executor's inner loop.

The same maps as :mod:`mobipulator.se2` (``compose``, ``inverse``, ``exp``) on one pose as a
tuple of three floats: the estimator and the tracking law call them a dozen times per control
step, where numpy's per-call overhead on (3,) arrays dominates. The tests hold them against
:mod:`mobipulator.se2`.
"""

from __future__ import annotations

import math

Pose = tuple[float, float, float]


def compose(a: Pose, b: Pose) -> Pose:
    """Pose of c in a from ``a = T_a_b`` and ``b = T_b_c``."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2])


def inverse(a: Pose) -> Pose:
    """``T_b_a`` from ``a = T_a_b``."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return (-(c * a[0] + s * a[1]), -(-s * a[0] + c * a[1]), -a[2])


def exp(vx: float, vy: float, th: float) -> Pose:
    """SE(2) exponential of the body twist ``(vx, vy, th)`` held for unit time."""
    if abs(th) < 1e-6:
        t2 = th * th
        a = 1.0 - t2 / 6.0
        b = th / 2.0 - th * t2 / 24.0
    else:
        a = math.sin(th) / th
        h = math.sin(0.5 * th)
        b = 2.0 * h * h / th
    return (a * vx - b * vy, b * vx + a * vy, th)


def log(p: Pose) -> Pose:
    """The body twist ``(vx, vy, th)`` whose :func:`exp` is ``p`` (``th`` wrapped)."""
    x, y, th = p[0], p[1], wrap(p[2])
    if abs(th) < 1e-6:
        t2 = th * th
        a = 1.0 - t2 / 6.0
        b = th / 2.0 - th * t2 / 24.0
    else:
        a = math.sin(th) / th
        h = math.sin(0.5 * th)
        b = 2.0 * h * h / th
    det = a * a + b * b  # exp's matrix [[a, -b], [b, a]]
    return ((a * x + b * y) / det, (-b * x + a * y) / det, th)


def step(
    a: float, b: float, c: float, T: Pose, S: Pose, w: tuple[float, ...], t: float
) -> tuple[Pose, Pose]:
    """Exact motion of (``T_desk_robot``, ``T_sheet_robot``) under wheel speeds ``w`` for ``t``
    (KINEMATICS.md §2; robot half-length ``a``, half-width ``b``, wheel radius ``c``)."""
    w1, w2, w3, w4 = w
    om = c / (2 * b) * (w4 - w3)
    T1 = compose(T, exp(0.5 * c * (w3 + w4) * t, a * om * t, om * t))
    om_rel = c / (2 * b) * (w2 - w1)
    S1 = compose(S, exp(0.5 * c * (w1 + w2) * t, -a * om_rel * t, om_rel * t))
    return T1, S1


def wrap(theta: float) -> float:
    """The angle wrapped to (-pi, pi]."""
    w = math.fmod(theta + math.pi, 2.0 * math.pi)
    if w <= 0.0:
        w += 2.0 * math.pi
    return w - math.pi

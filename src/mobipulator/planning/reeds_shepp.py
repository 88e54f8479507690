"""Reeds-Shepp state space: shortest paths of a car that drives forwards and backwards.

A Reeds-Shepp car moves along arcs of one turning radius ``r`` (left "L", right "R") and
straight lines ("S"), forwards or in reverse, and can change gear (a cusp) at no cost. Reeds and
Shepp (1990) showed that a shortest path between two poses is one of 48 words of at most five
segments. This module is "just a state space" in OMPL's sense: distance, shortest path,
enumeration of candidates, sampling; a planner does not need to know it is a car.

Conventions:
    - Poses are (x, y, theta) in metres and radians, in one fixed frame (the desk); a batch is
      (N, 3). theta may be any finite angle on input; returned poses wrap it to (-pi, pi].
    - A segment's ``length`` is signed, in metres: negative means reversing. An arc turns the
      heading by ``length / r`` radians (L) or ``-length / r`` (R).
    - ``radius`` is the turning radius in metres, any finite value > 0.

Entry points: :func:`shortest_path`, :func:`all_paths`, :func:`distance`,
:func:`path_lengths` and :func:`path_costs` (vectorised over (N, 3) arrays), :func:`sample` and
:func:`end_pose`. See docs/reeds-shepp.md.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from mobipulator.errors import InvalidValueError
from mobipulator.planning import reeds_shepp_batch as _batch
from mobipulator.planning.reeds_shepp_words import GENERATORS, TOL, all_candidates, best_candidate
from mobipulator.se2 import FloatArray

__all__ = [
    "BATCH_BACKEND",
    "BATCH_BACKENDS",
    "TOL",
    "ReedsSheppPath",
    "Segment",
    "all_paths",
    "distance",
    "end_pose",
    "path_costs",
    "path_lengths",
    "sample",
    "shortest_and_cheapest",
    "shortest_and_cheapest_words",
    "shortest_path",
]

SegmentKind = Literal["L", "S", "R"]

# Batch backends, registered by try-import: the C kernel is built by `pip install` where a C
# compiler is present (setup.py, optional) and is dropped if it was built with another
# acceptance tolerance (a stale build).
_c_kernel: ModuleType | None
try:
    from mobipulator.planning import _rs_kernel as _c_kernel
except ImportError:
    _c_kernel = None
if _c_kernel is not None and _c_kernel.TOL != TOL:
    _c_kernel = None

BATCH_BACKENDS: tuple[str, ...] = ("c", "numpy") if _c_kernel is not None else ("numpy",)
"""Backends of :func:`path_lengths` in this installation, fastest first."""

BACKEND_ENV = "MOBIPULATOR_RS_BACKEND"
"""Environment variable that picks the default batch backend ("c" or "numpy"), read at import."""


def _default_backend() -> str:
    wanted = os.environ.get(BACKEND_ENV, "")
    if not wanted:
        return BATCH_BACKENDS[0]
    if wanted not in BATCH_BACKENDS:
        hint = "" if _c_kernel is not None else " (the C kernel is not built: reinstall with gcc)"
        raise InvalidValueError(
            BACKEND_ENV, wanted, f"one of {', '.join(BATCH_BACKENDS)}, or unset{hint}"
        )
    return wanted


BATCH_BACKEND: str = _default_backend()
"""The backend :func:`path_lengths` uses by default: "c" if the C kernel is built, else
"numpy"; the environment variable MOBIPULATOR_RS_BACKEND=numpy forces the numpy kernel."""

_TWO_PI = 2.0 * math.pi
GEAR_TOL = 10.0 * TOL
"""Segments shorter than this (units of r) count as no motion when counting cusps."""


@dataclass(frozen=True)
class Segment:
    """One piece of a Reeds-Shepp path.

    Attributes:
        kind: "L" (arc turning left), "S" (straight) or "R" (arc turning right).
        length: signed length in m; negative when the car reverses along the segment.
    """

    kind: SegmentKind
    length: float

    @property
    def reversing(self) -> bool:
        """True if the car drives this segment backwards."""
        return self.length < 0.0


@dataclass(frozen=True)
class ReedsSheppPath:
    """A Reeds-Shepp path: a word and its signed segment lengths.

    Attributes:
        word: the segment letters in driving order, e.g. "LSR" or "LRSLR". Segments of zero
            length are kept, so the word always names the family it came from.
        lengths: signed segment lengths in m, one per letter (negative = reversing).
        radius: turning radius in m.
        cost: the cost the path was selected by, in m: its length plus
            ``reverse_cost_per_m`` times the reversing length plus ``cusp_cost`` per cusp.
        start: the start pose (x, y, theta) in m, m, rad, when known; needed by
            :meth:`sample` and :meth:`end_pose`.
    """

    word: str
    lengths: tuple[float, ...]
    radius: float
    cost: float
    start: tuple[float, float, float] | None = field(default=None)

    @property
    def length(self) -> float:
        """Total driven length in m (sum of absolute segment lengths)."""
        return math.fsum(abs(v) for v in self.lengths)

    @property
    def segments(self) -> tuple[Segment, ...]:
        """The segments in driving order."""
        return tuple(
            Segment(k, v)  # type: ignore[arg-type]
            for k, v in zip(self.word, self.lengths, strict=True)
        )

    @property
    def reverse_length(self) -> float:
        """Length driven in reverse, in m."""
        return math.fsum(-v for v in self.lengths if v < 0.0)

    @property
    def cusps(self) -> int:
        """Number of gear changes between segments longer than GEAR_TOL * radius."""
        return _count_cusps(self.lengths, GEAR_TOL * self.radius)

    @property
    def signed_word(self) -> str:
        """The word with each non-zero segment's gear, e.g. "L+R-L-"; zero segments dropped."""
        tol = GEAR_TOL * self.radius
        return "".join(
            f"{k}{'+' if v > 0 else '-'}"
            for k, v in zip(self.word, self.lengths, strict=True)
            if abs(v) > tol
        )

    def sample(self, step_m: float, *, wrap_theta: bool = True) -> FloatArray:
        """Poses along the path from its start; see :func:`sample`."""
        if self.start is None:
            raise InvalidValueError("path.start", None, "a path that knows its start pose")
        return sample(self, self.start, step_m, wrap_theta=wrap_theta)

    def end_pose(self) -> FloatArray:
        """The pose the path ends at, (3,) in m, m, rad; see :func:`end_pose`."""
        if self.start is None:
            raise InvalidValueError("path.start", None, "a path that knows its start pose")
        return end_pose(self, self.start)


# --- input checks ------------------------------------------------------------------------


def _check_radius(radius: Any) -> float:
    try:
        r = float(radius)
    except (TypeError, ValueError):
        raise InvalidValueError("radius", radius, "a finite turning radius > 0 in m") from None
    if not (math.isfinite(r) and r > 0.0):
        raise InvalidValueError("radius", radius, "a finite turning radius > 0 in m")
    return r


def _check_weight(value: Any, name: str) -> float:
    try:
        w = float(value)
    except (TypeError, ValueError):
        raise InvalidValueError(name, value, "a finite number >= 0") from None
    if not (math.isfinite(w) and w >= 0.0):
        raise InvalidValueError(name, value, "a finite number >= 0")
    return w


def _check_pose(q: Any, name: str) -> tuple[float, float, float]:
    accepted = "a pose (x, y, theta) of 3 finite numbers in m, m, rad"
    if isinstance(q, np.ndarray):
        if q.shape != (3,):
            raise InvalidValueError(name, q, accepted)
        q = q.tolist()
    try:
        x, y, th = q
        x, y, th = float(x), float(y), float(th)
    except (TypeError, ValueError):
        raise InvalidValueError(name, q, accepted) from None
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(th)):
        raise InvalidValueError(name, q, accepted)
    return x, y, th


def _check_poses(q: ArrayLike, name: str) -> FloatArray:
    accepted = "poses (x, y, theta) as an (N, 3) or (3,) array of finite numbers in m, m, rad"
    try:
        a = np.asarray(q, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidValueError(name, q, accepted) from None
    if a.ndim == 1 and a.shape == (3,):
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != 3:
        raise InvalidValueError(name, f"array of shape {a.shape}", accepted)
    if not np.isfinite(a).all():
        i = int(np.flatnonzero(~np.isfinite(a).all(axis=1))[0])
        raise InvalidValueError(f"{name}[{i}]", a[i].tolist(), accepted)
    return a


def _local_goal(
    q0: tuple[float, float, float], q1: tuple[float, float, float], r: float
) -> tuple[float, float, float]:
    """Goal in the start frame divided by r, heading difference wrapped to [-pi, pi]."""
    dx = q1[0] - q0[0]
    dy = q1[1] - q0[1]
    c = math.cos(q0[2])
    s = math.sin(q0[2])
    return (c * dx + s * dy) / r, (c * dy - s * dx) / r, math.remainder(q1[2] - q0[2], _TWO_PI)


def _count_cusps(lengths: tuple[float, ...], tol: float) -> int:
    cusps = 0
    last = 0.0
    for v in lengths:
        if abs(v) > tol:
            if last * v < 0.0:
                cusps += 1
            last = v
    return cusps


def _make_path(
    word: str,
    params: tuple[float, ...],
    r: float,
    start: tuple[float, float, float],
    reverse_cost_per_m: float,
    cusp_cost: float,
) -> ReedsSheppPath:
    lengths = tuple(p * r for p in params)
    cost = math.fsum(abs(v) for v in lengths)
    if reverse_cost_per_m:
        cost += reverse_cost_per_m * math.fsum(-v for v in lengths if v < 0.0)
    if cusp_cost:
        cost += cusp_cost * _count_cusps(lengths, GEAR_TOL * r)
    return ReedsSheppPath(word, lengths, r, cost, start)


# --- scalar API --------------------------------------------------------------------------


def shortest_path(
    q0: ArrayLike,
    q1: ArrayLike,
    radius: float,
    *,
    reverse_cost_per_m: float = 0.0,
    cusp_cost: float = 0.0,
) -> ReedsSheppPath:
    """The cheapest Reeds-Shepp path from pose q0 to pose q1.

    Args:
        q0: start pose (x, y, theta) in m, m, rad.
        q1: goal pose (x, y, theta) in m, m, rad.
        radius: turning radius in m, > 0.
        reverse_cost_per_m: extra cost per metre driven in reverse (dimensionless, >= 0): a
            reversing metre costs 1 + this.
        cusp_cost: extra cost per gear change, in m (>= 0).

    Returns:
        With both weights zero (the default) the shortest path, ``cost == length``. Otherwise
        the candidate of :func:`all_paths` with the smallest cost: the cheapest Reeds-Shepp
        word, which is not necessarily the cheapest path of all shapes under those weights.

    Raises:
        InvalidValueError: a pose is not 3 finite numbers, the radius is not finite and > 0, or
            a weight is negative or not finite.
    """
    a = _check_pose(q0, "q0")
    b = _check_pose(q1, "q1")
    r = _check_radius(radius)
    w_rev = _check_weight(reverse_cost_per_m, "reverse_cost_per_m")
    w_cusp = _check_weight(cusp_cost, "cusp_cost")
    x, y, phi = _local_goal(a, b, r)
    if w_rev == 0.0 and w_cusp == 0.0:
        length, index, params = best_candidate(x, y, phi)
        return ReedsSheppPath(
            GENERATORS[index].word, tuple(p * r for p in params), r, length * r, a
        )
    # The first cheapest candidate (the order of all_paths' stable sort), costed as _make_path
    # costs it; only that one is made into a path.
    best: tuple[float, str, tuple[float, ...]] | None = None
    tol = GEAR_TOL * r
    for g, p in all_candidates(x, y, phi):
        lengths = tuple(v * r for v in p)
        cost = math.fsum(abs(v) for v in lengths)
        if w_rev:
            cost += w_rev * math.fsum(-v for v in lengths if v < 0.0)
        if w_cusp:
            cost += w_cusp * _count_cusps(lengths, tol)
        if best is None or cost < best[0]:
            best = (cost, g.word, p)
    assert best is not None  # some word reaches every goal
    return _make_path(best[1], best[2], r, a, w_rev, w_cusp)


def shortest_and_cheapest(
    q0: ArrayLike,
    q1: ArrayLike,
    radius: float,
    *,
    reverse_cost_per_m: float = 0.0,
    cusp_cost: float = 0.0,
) -> tuple[ReedsSheppPath, ReedsSheppPath]:
    """The shortest candidate path from q0 to q1 and the cheapest under the weights, from one
    evaluation of every candidate (the search's analytic expansion wants both).

    Both are candidates of :func:`all_paths`, the first of least length and the first of least
    cost in its order (lengths summed in plain floating point, not ``math.fsum``, so a tie may
    resolve another way than :func:`shortest_path`, whose lengths-only kernel also rounds
    differently). Evaluated by the C kernel (a port of ``generator_params``) when the batch
    backend is "c", else in Python. Arguments and errors as for :func:`shortest_path`.
    """
    a = _check_pose(q0, "q0")
    b = _check_pose(q1, "q1")
    r = _check_radius(radius)
    w_rev = _check_weight(reverse_cost_per_m, "reverse_cost_per_m")
    w_cusp = _check_weight(cusp_cost, "cusp_cost")
    i, p, j, q = _shortest_and_cheapest_params(a, b, r, w_rev, w_cusp)
    return (
        _make_path(GENERATORS[i].word, p, r, a, w_rev, w_cusp),
        _make_path(GENERATORS[j].word, q, r, a, w_rev, w_cusp),
    )


def shortest_and_cheapest_words(
    q0: ArrayLike, q1: ArrayLike, radius: float, *, cusp_cost: float = 0.0
) -> tuple[tuple[str, tuple[float, ...]], tuple[str, tuple[float, ...]]]:
    """``(word, signed lengths [m])`` of both paths of :func:`shortest_and_cheapest` (no
    reversing weight), without making path objects: the search's analytic expansion asks for
    them at every node and builds its own segments. The lengths are those of the paths."""
    a = _check_pose(q0, "q0")
    b = _check_pose(q1, "q1")
    r = _check_radius(radius)
    w_cusp = _check_weight(cusp_cost, "cusp_cost")
    i, p, j, q = _shortest_and_cheapest_params(a, b, r, 0.0, w_cusp)
    return (
        (GENERATORS[i].word, tuple(v * r for v in p)),
        (GENERATORS[j].word, tuple(v * r for v in q)),
    )


def _shortest_and_cheapest_params(
    a: tuple[float, float, float],
    b: tuple[float, float, float],
    r: float,
    w_rev: float,
    w_cusp: float,
) -> tuple[int, tuple[float, ...], int, tuple[float, ...]]:
    """Generator indices and parameters (units of r) of both paths, in C where built."""
    x, y, phi = _local_goal(a, b, r)
    if BATCH_BACKEND == "c" and _c_kernel is not None:
        out: tuple[int, tuple[float, ...], int, tuple[float, ...]]
        out = _c_kernel.shortest_and_cheapest(x, y, phi, w_rev, w_cusp / r, GEAR_TOL)
        return out
    return _shortest_and_cheapest(x, y, phi, w_rev, w_cusp / r)


def _shortest_and_cheapest(
    x: float, y: float, phi: float, w_rev: float, w_cusp: float
) -> tuple[int, tuple[float, ...], int, tuple[float, ...]]:
    """:func:`shortest_and_cheapest` in units of r, in Python (the C kernel's twin)."""
    best = cheap = math.inf
    out: list[Any] = [-1, (), -1, ()]
    for g, p in all_candidates(x, y, phi):
        length = rev = last = 0.0
        cusps = 0
        for v in p:
            length += abs(v)
            if v < 0.0:
                rev -= v
            if abs(v) > GEAR_TOL:
                if last * v < 0.0:
                    cusps += 1
                last = v
        cost = length + w_rev * rev + w_cusp * cusps
        if length < best:
            best, out[0], out[1] = length, g.index, p
        if cost < cheap:
            cheap, out[2], out[3] = cost, g.index, p
    return out[0], out[1], out[2], out[3]


def _candidates(
    a: tuple[float, float, float],
    x: float,
    y: float,
    phi: float,
    r: float,
    w_rev: float,
    w_cusp: float,
) -> list[ReedsSheppPath]:
    return [_make_path(g.word, p, r, a, w_rev, w_cusp) for g, p in all_candidates(x, y, phi)]


def all_paths(
    q0: ArrayLike,
    q1: ArrayLike,
    radius: float,
    *,
    reverse_cost_per_m: float = 0.0,
    cusp_cost: float = 0.0,
) -> tuple[ReedsSheppPath, ...]:
    """Every candidate Reeds-Shepp path from q0 to q1, cheapest first.

    One path per formula evaluation that exists for this pair of poses (at most 44; the
    candidates cover the 48 words of Reeds and Shepp). Equal costs keep the evaluation order.
    Arguments and errors as for :func:`shortest_path`; ``all_paths(...)[0]`` has the cost of
    ``shortest_path(...)``.
    """
    a = _check_pose(q0, "q0")
    b = _check_pose(q1, "q1")
    r = _check_radius(radius)
    w_rev = _check_weight(reverse_cost_per_m, "reverse_cost_per_m")
    w_cusp = _check_weight(cusp_cost, "cusp_cost")
    x, y, phi = _local_goal(a, b, r)
    paths = _candidates(a, x, y, phi, r, w_rev, w_cusp)
    return tuple(sorted(paths, key=lambda p: p.cost))


def distance(q0: ArrayLike, q1: ArrayLike, radius: float) -> float:
    """Length in m of the shortest Reeds-Shepp path from q0 to q1 (a metric on SE(2))."""
    a = _check_pose(q0, "q0")
    b = _check_pose(q1, "q1")
    r = _check_radius(radius)
    return best_candidate(*_local_goal(a, b, r))[0] * r


# --- batch API ---------------------------------------------------------------------------


def _batch_poses(
    Q0: ArrayLike, Q1: ArrayLike, radius: float
) -> tuple[FloatArray, FloatArray, float]:
    a = _check_poses(Q0, "Q0")
    b = _check_poses(Q1, "Q1")
    r = _check_radius(radius)
    if a.shape[0] != b.shape[0] and 1 not in (a.shape[0], b.shape[0]):
        raise InvalidValueError(
            "Q1", f"{b.shape[0]} poses", f"as many poses as Q0 ({a.shape[0]}), or one"
        )
    return a, b, r


def _batch_local(a: FloatArray, b: FloatArray, r: float) -> tuple[FloatArray, ...]:
    """Goals in the start frames divided by r, headings wrapped to [-pi, pi]: (N,) x, y, phi."""
    dx = b[:, 0] - a[:, 0]
    dy = b[:, 1] - a[:, 1]
    c, s = _batch.cos_sin(a[:, 2])
    x = (c * dx + s * dy) / r
    y = (c * dy - s * dx) / r
    phi = np.remainder(b[:, 2] - a[:, 2] + np.pi, _TWO_PI) - np.pi
    n = max(a.shape[0], b.shape[0])
    return tuple(np.ascontiguousarray(np.broadcast_to(v, (n,))) for v in (x, y, phi))


def path_lengths(
    Q0: ArrayLike, Q1: ArrayLike, radius: float, *, backend: str | None = None
) -> FloatArray:
    """Shortest Reeds-Shepp length in m from each Q0[i] to Q1[i], vectorised.

    Args:
        Q0: start poses, (N, 3) in m, m, rad; or one pose (3,) used for every goal.
        Q1: goal poses, (N, 3); or one pose (3,) used for every start.
        radius: turning radius in m, > 0.
        backend: "c" (the compiled kernel, when built), "numpy", or None for
            :data:`BATCH_BACKEND`. Both evaluate the same 48 words with the same tolerance.

    Returns:
        (N,) lengths in m; equal to :func:`distance` on each pair up to rounding (1e-12
        relative or better; goals within about 1e-7 r of the start are ill-conditioned and
        agree to about 1e-9 r).

    Raises:
        InvalidValueError: as for :func:`shortest_path`, naming the first bad row; an unknown
            or unavailable backend.
    """
    name = BATCH_BACKEND if backend is None else backend
    if name not in BATCH_BACKENDS:
        raise InvalidValueError("backend", backend, f"one of {', '.join(BATCH_BACKENDS)}, or None")
    a, b, r = _batch_poses(Q0, Q1, radius)
    if name == "c" and _c_kernel is not None:
        n = np.broadcast_shapes((a.shape[0],), (b.shape[0],))[0]
        out = np.empty(n)
        _c_kernel.path_lengths(np.ascontiguousarray(a), np.ascontiguousarray(b), r, out)
        return out
    x, y, phi = _batch_local(a, b, r)
    return _batch.lengths(x, y, phi) * r


def path_costs(
    Q0: ArrayLike,
    Q1: ArrayLike,
    radius: float,
    *,
    reverse_cost_per_m: float = 0.0,
    cusp_cost: float = 0.0,
) -> FloatArray:
    """Cost in m of the cheapest Reeds-Shepp word from each Q0[i] to Q1[i], vectorised.

    The batch twin of ``shortest_path(...).cost``; arguments as for :func:`path_lengths` and
    :func:`shortest_path`.
    """
    r = _check_radius(radius)
    w_rev = _check_weight(reverse_cost_per_m, "reverse_cost_per_m")
    w_cusp = _check_weight(cusp_cost, "cusp_cost")
    x, y, phi = _batch_local(*_batch_poses(Q0, Q1, r))
    return _batch.costs(x, y, phi, w_rev, w_cusp / r, GEAR_TOL) * r


# --- integration -------------------------------------------------------------------------


def _segment_ends(
    path: ReedsSheppPath, q0: tuple[float, float, float]
) -> tuple[list[tuple[float, float, float]], list[float]]:
    """Pose at the start of every segment plus the end pose (theta unwrapped)."""
    r = path.radius
    x, y, th = q0
    poses = [(x, y, th)]
    kappas = []
    for kind, v in zip(path.word, path.lengths, strict=True):
        if kind == "S":
            kappa = 0.0
            x += v * math.cos(th)
            y += v * math.sin(th)
        else:
            kappa = 1.0 / r if kind == "L" else -1.0 / r
            th1 = th + kappa * v
            x += (math.sin(th1) - math.sin(th)) / kappa
            y += (math.cos(th) - math.cos(th1)) / kappa
            th = th1
        kappas.append(kappa)
        poses.append((x, y, th))
    return poses, kappas


def _wrap_theta(th: FloatArray) -> FloatArray:
    """Wrap to (-pi, pi]."""
    return np.pi - np.remainder(np.pi - th, _TWO_PI)


def end_pose(path: ReedsSheppPath, q0: ArrayLike) -> FloatArray:
    """The pose reached by driving ``path`` from q0: (3,) in m, m, rad, theta in (-pi, pi]."""
    a = _check_pose(q0, "q0")
    poses, _ = _segment_ends(path, a)
    x, y, th = poses[-1]
    return np.array([x, y, float(_wrap_theta(np.array(th)))])


def sample(
    path: ReedsSheppPath, q0: ArrayLike, step_m: float, *, wrap_theta: bool = True
) -> FloatArray:
    """Poses along ``path`` driven from q0, at most ``step_m`` apart along the path.

    Each segment is cut into equal steps no longer than ``step_m``, so the start, the end and
    every junction between segments (every cusp, where the car reaches furthest) are among the
    samples; zero-length segments add nothing.

    Args:
        path: the path to follow.
        q0: start pose (x, y, theta) in m, m, rad.
        step_m: largest distance between consecutive samples, measured along the path, in m.
        wrap_theta: wrap theta to (-pi, pi] (default); False keeps it continuous from q0's
            theta, which is what an interpolator wants.

    Returns:
        (M, 3) poses in m, m, rad; M >= 1 (a single pose for a path of length zero).
    """
    a = _check_pose(q0, "q0")
    try:
        step = float(step_m)
    except (TypeError, ValueError):
        raise InvalidValueError("step_m", step_m, "a finite step > 0 in m") from None
    if not (math.isfinite(step) and step > 0.0):
        raise InvalidValueError("step_m", step_m, "a finite step > 0 in m")
    poses, kappas = _segment_ends(path, a)
    chunks = [np.array([poses[0]])]
    for i, (kappa, v) in enumerate(zip(kappas, path.lengths, strict=True)):
        x, y, th = poses[i]
        if v == 0.0:
            continue
        n = max(1, math.ceil(abs(v) / step))
        d = v * np.arange(1, n + 1) / n
        if kappa == 0.0:
            seg = np.stack([x + d * math.cos(th), y + d * math.sin(th), np.full(n, th)], axis=1)
        else:
            th1 = th + kappa * d
            seg = np.stack(
                [
                    x + (np.sin(th1) - math.sin(th)) / kappa,
                    y + (math.cos(th) - np.cos(th1)) / kappa,
                    th1,
                ],
                axis=1,
            )
        # The closed-form segment end, so the last sample equals end_pose exactly.
        seg[-1] = poses[i + 1]
        chunks.append(seg)
    out = np.concatenate(chunks)
    if wrap_theta:
        out[:, 2] = _wrap_theta(out[:, 2])
    return out

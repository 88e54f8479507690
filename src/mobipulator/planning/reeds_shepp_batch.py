"""Vectorised Reeds-Shepp kernels: every word for N queries at once, in numpy.

The numpy twin of :func:`mobipulator.planning.reeds_shepp_words.best_candidate`. Inputs are goal
poses in the start frame in units of the turning radius, headings wrapped to [-pi, pi]. The 44
generators are evaluated as stacked arrays: the eight formula points (the "m" and "p" points of
the pose, of its reflection, and of the backwards pose and its reflection) get one ``atan2`` and
one ``sqrt`` call on an (8, N) array; the time flip of a point only negates xi, so its polar
angle is pi - th; what depends on a point's radius only is computed once per point and
broadcast over the point and its flip.

Inside the kernel angles are in turns (1 turn = 2 pi rad), so wrapping to [-1/2, 1/2] is
``a - rint(a)``: two array passes instead of four. Queries are processed in chunks so that the
temporaries stay in cache.
"""

from __future__ import annotations

import itertools
import threading
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from mobipulator.planning.reeds_shepp_words import GENERATORS, TOL, expand
from mobipulator.se2 import FloatArray

BoolArray = NDArray[np.bool_]

_TWO_PI = 2.0 * np.pi
_Q = 1.0 / _TWO_PI  # turns per radian
_TOL_T = TOL * _Q  # the acceptance tolerance in turns
_CHUNK = 2048

N_GENERATORS = len(GENERATORS)

# A word that does not exist gets the length BIG * (how far out of range it is), which is above
# 1e170 for anything beyond the tolerance. Arithmetic instead of np.where or a boolean mask:
# a data-dependent select costs several adds here.
BIG = 1e200
INVALID = 1e100
"""Lengths at or above this mark words that do not exist (units of r)."""


# Layout. A "row" is one base formula at one formula point; each row is evaluated twice, for the
# point and for its time flip (axis 0 of the (2, 22, n) arrays). Formula points: 0-3 are the "m"
# points (xi = X - sin, eta = Y - 1 + cos) of the pose, its reflection, the backwards pose and
# its reflection; 4-7 the "p" points (xi = X + sin, eta = Y - 1 - cos) of the same four.
#
# Every evaluation has one shape: t = wrap(th + beta) must be >= 0; w = wrap(sigma * (t - h) +
# c0), the formula's v or -v, must be >= 0 (except for 8.3, whose v is free); a margin (domain
# or sign of u) must be >= 0 (except for 8.1); length = |t| + |w| + ulen. h is the evaluation's
# heading: +phi for an unreflected point, -phi for a reflected one, negated by the time flip.
# Since t = th + beta up to whole turns, w = wrap(sigma * (th - h) + sigma * beta + c0): the
# first term depends on the point only (psi), the second on the row only (gamma).
_FORMULAS: list[tuple[str, int, list[int], float]] = [
    # (formula, index of its first generator in GENERATORS, formula points, sign of v in w)
    ("8.3", 8, [0, 1, 2, 3], 1.0),  # L+R-L, v free: w = v = u + h - t
    ("8.1", 0, [0, 1], 1.0),  # L+S+L+, v >= 0: w = v = h - t; no margin
    ("8.7", 16, [4, 5], -1.0),  # L+R+u L-u R-, v <= 0: w = -v = h + 2u - t
    ("8.10", 32, [4, 5, 6, 7], -1.0),  # L+R-(pi/2)S-R-, v <= 0: w = -v = h - pi/2 - t
    ("8.9", 24, [0, 1, 2, 3], -1.0),  # L+R-(pi/2)S-L-, v <= 0: w = -v = t - h + pi/2
    ("8.2", 4, [4, 5], 1.0),  # L+S+R+, v >= 0: w = v = t - h
    ("8.8", 20, [4, 5], 1.0),  # L+R-u L-u R+, v >= 0: w = v = t - h
    ("8.11", 40, [4, 5], 1.0),  # L+R-(pi/2)S-L-(pi/2)R+, v >= 0: w = v = t - h
]
_ROWS: dict[str, slice] = {}
_POINTS: dict[str, slice] = {}
_row = 0
for _name, _g0, _points, _vs in _FORMULAS:
    _ROWS[_name] = slice(_row, _row + len(_points))
    _POINTS[_name] = slice(_points[0], _points[-1] + 1)
    _row += len(_points)
_N_ROWS = _row
_SPLIT = _ROWS["8.9"].start  # sigma = -1 before (w = gamma - psi), +1 from here (gamma + psi)
V_SIGN = np.concatenate([np.full(len(p), vs) for _n, _g, p, vs in _FORMULAS])
"""v = V_SIGN * w, per row."""
# Generator index (GENERATORS order) of evaluation (flip, row).
GENERATOR_OF = np.empty((2, _N_ROWS), dtype=np.intp)
for _name, _g0, _points, _vs in _FORMULAS:
    for _k, _r in enumerate(range(_ROWS[_name].start, _ROWS[_name].stop)):
        GENERATOR_OF[0, _r] = _g0 + 2 * _k
        GENERATOR_OF[1, _r] = _g0 + 2 * _k + 1
# The (8.3) rows have no test on w, the (8.1) rows no margin: both lie in the first block.
_NO_W = _ROWS["8.3"]
_NO_MARGIN = _ROWS["8.1"]
_BLOCK_STARTS = [0, 6, 12, 18, _N_ROWS]


class _Block:
    """One pass over (2, rows, n) arrays: which rows, and where their angles come from."""

    def __init__(self, rows: slice) -> None:
        self.rows = rows
        self.n = rows.stop - rows.start
        self.sigma = -1.0 if rows.stop <= _SPLIT else 1.0
        if rows.start < _SPLIT < rows.stop:
            raise RuntimeError("reeds_shepp_batch: a block straddles the sign change")
        # (formula points, rows, block-relative rows), runs merged where both are contiguous.
        parts: list[list[int]] = []
        for name, sl in _ROWS.items():
            lo, hi = max(sl.start, rows.start), min(sl.stop, rows.stop)
            if lo >= hi:
                continue
            p0 = _POINTS[name].start + lo - sl.start
            if parts and parts[-1][1] == p0 and parts[-1][3] == lo:
                parts[-1][1] += hi - lo
                parts[-1][3] = hi
            else:
                parts.append([p0, p0 + hi - lo, lo, hi])
        self.parts = [
            (slice(a, b), slice(c, d), slice(c - rows.start, d - rows.start))
            for a, b, c, d in parts
        ]

        # Block-relative rows: tested on w only, on the margin only, on both.
        def rel(sl: slice) -> slice:
            lo, hi = max(sl.start, rows.start), min(sl.stop, rows.stop)
            return slice(lo - rows.start, max(lo, hi) - rows.start)

        self.no_w = rel(_NO_W)
        self.no_margin = rel(_NO_MARGIN)
        self.both = slice(max(self.no_w.stop, self.no_margin.stop), self.n)
        covered = np.zeros(self.n, dtype=int)
        for sl in (self.no_w, self.no_margin, self.both):
            covered[sl] += 1
        if not np.all(covered == 1):
            raise RuntimeError("reeds_shepp_batch: rows without w or margin tests misplaced")


_BLOCKS = [_Block(slice(a, b)) for a, b in itertools.pairwise(_BLOCK_STARTS)]
_BLOCK_ROWS = max(b.n for b in _BLOCKS)


def cos_sin(angle: FloatArray) -> tuple[FloatArray, FloatArray]:
    """cos and sin of angles in rad, from tan(angle / 2).

    numpy's float64 ``sin`` and ``cos`` are scalar libm calls (about 20 ns an element here);
    its ``tan`` is vectorised (about 3 ns). With t = tan(a / 2): cos a = (1 - t)(1 + t) /
    (1 + t^2) (factored, so cos keeps its relative precision near pi/2), sin a = 2 t / (1 + t^2).
    |t| stays below about 1e19 for finite doubles, so nothing overflows.
    """
    t = np.tan(0.5 * angle)
    d = t * t
    d += 1.0
    np.divide(1.0, d, out=d)
    c = 1.0 - t
    c *= 1.0 + t
    c *= d
    t *= d
    t *= 2.0
    return c, t


class _Work:
    """Scratch arrays for one chunk size, reused across chunks.

    Formula-major: each block's per-row terms are computed just before its evaluation into one
    small scratch, so the whole working set of a chunk stays in the L2 cache.
    """

    def __init__(self, n: int, u: FloatArray | None = None) -> None:
        self.n = n
        self.xi = np.empty((8, n))
        self.eta = np.empty((8, n))
        self.th = np.empty((2, 8, n))  # polar angle of each point and of its flip, turns
        self.psi = np.empty((2, 8, n))  # th - h, turns
        self.rho = np.empty((8, n))
        self.ph = np.empty(n)  # phi in turns
        # Per block: beta (t = wrap(th + beta)), gamma (w = wrap(gamma -+ psi)), ulen (what u
        # and the fixed arcs add to the length), margin (>= -_TOL_T if the word's domain and
        # u-sign tests pass; a strict test x >= 0 is stored as x - _TOL_T). Turns.
        self.terms = np.empty((4, _BLOCK_ROWS, n))
        self.a = np.empty((4, n))
        self.cu = np.empty((4, n))  # cos u of 8.7 and 8.8, then kept for 8.8
        self.su = np.empty((4, n))
        self.uc = np.empty((4, n))  # acos of cu
        self.r6 = np.empty((6, n))
        self.m8 = np.empty((2, n))
        self.b82 = np.empty((2, n))
        # The base parameter u in units of r (22, n), filled for candidates() only.
        self.u = u
        shape = (2, _BLOCK_ROWS, n)
        self.t = np.empty(shape)
        self.w = np.empty(shape)
        self.k = np.empty(shape)
        # Without u (lengths only) t and w are not needed after the length, which reuses t.
        self.length = self.t if u is None else np.empty(shape)
        self.best = np.empty(n)


_local = threading.local()


def _work(n: int) -> _Work:
    """Scratch arrays for n queries, kept per thread: first-touch page faults of fresh arrays
    would cost more than the arithmetic."""
    cache: dict[int, _Work] = _local.__dict__.setdefault("work", {})
    ws = cache.get(n)
    if ws is None:
        if len(cache) > 4:
            cache.clear()
        ws = cache[n] = _Work(n)
    return ws


# sink(rows, t, w, length): (2, len(rows), n) views in turns; t and w are only valid when the
# work keeps u (candidates), otherwise t holds the length.
Sink = Callable[[slice, FloatArray, FloatArray, FloatArray], None]

_BETA_89_82 = np.array([0.5, 0.5, 0.5, 0.5, 0.25, 0.25])[:, None]
_GAMMA_89_82 = np.array([0.25, 0.25, 0.25, 0.25, 0.0, 0.0])[:, None]


def _kernel(x: FloatArray, y: FloatArray, phi: FloatArray, ws: _Work, sink: Sink) -> None:
    """Evaluate all 44 generators for n queries, handing each block of rows to ``sink``.

    ``sink(rows, t, w, length)`` gets (2, len(rows), n) views in turns: the base parameter t,
    w (= V_SIGN * v) and the length (units of r divided by 2 pi), >= INVALID / (2 pi) where the
    word does not exist; u is in ``ws.u`` (units of r) if the work keeps it. ``GENERATOR_OF``
    maps (flip, row) to the generator index. The views are reused.

    The per-formula work fills beta, gamma, the margins and the u term for a block's rows
    (functions of the point's radius only, shared by a point and its time flip); then a few
    in-place passes over (2, rows, n) arrays do the rest: at these sizes numpy's per-call
    overhead and temporaries cost more than the arithmetic.
    """
    c, s = cos_sin(phi)
    xb = x * c + y * s
    yb = x * s - y * c
    xi, eta = ws.xi, ws.eta
    cm1 = c - 1.0
    cp1 = -c - 1.0
    np.subtract(x, s, out=xi[0])
    np.add(y, cm1, out=eta[0])
    np.add(x, s, out=xi[1])
    np.subtract(cm1, y, out=eta[1])
    np.subtract(xb, s, out=xi[2])
    np.add(yb, cm1, out=eta[2])
    np.add(xb, s, out=xi[3])
    np.subtract(cm1, yb, out=eta[3])
    xi[4] = xi[1]
    np.add(y, cp1, out=eta[4])
    xi[5] = xi[0]
    np.subtract(cp1, y, out=eta[5])
    xi[6] = xi[3]
    np.add(yb, cp1, out=eta[6])
    xi[7] = xi[2]
    np.subtract(cp1, yb, out=eta[7])
    # Polar angle of each point and of its time flip (xi negated): 1/2 - th, wrapped later.
    th = ws.th
    np.arctan2(eta, xi, out=th[0])
    th[0] *= _Q
    np.subtract(0.5, th[0], out=th[1])
    # psi = th - h: h = +phi for even points (unreflected), -phi for odd ones, negated by the
    # time flip.
    ph, psi = ws.ph, ws.psi
    np.multiply(phi, _Q, out=ph)
    np.subtract(th[0, 0::2], ph, out=psi[0, 0::2])
    np.add(th[0, 1::2], ph, out=psi[0, 1::2])
    np.add(th[1, 0::2], ph, out=psi[1, 0::2])
    np.subtract(th[1, 1::2], ph, out=psi[1, 1::2])
    xi *= xi
    eta *= eta
    r2 = xi
    r2 += eta
    rho = np.sqrt(r2, out=ws.rho)
    uo = ws.u
    blocks = iter(_BLOCKS)

    # Block 1: 8.3 L+R-L, forward and backwards (rows 0-3), 8.1 L+S+L+ (rows 4-5).
    beta, gamma, ulen, margin = ws.terms[:, :6]
    a = ws.a
    np.multiply(rho[0:4], 0.25, out=a)
    m = margin[0:4]
    np.subtract(1.0, a, out=m)  # rho <= 4 (strict)
    m -= _TOL_T
    np.minimum(a, 1.0, out=a)
    np.arcsin(a, out=a)
    b = beta[0:4]
    np.multiply(a, -_Q, out=b)
    b += 0.5
    np.multiply(a, 2.0 * _Q, out=ulen[0:4])
    # gamma = c0 - beta with c0 = u = -ulen; w only matters modulo whole turns.
    np.subtract(b, 1.0, out=gamma[0:4])
    beta[4:6] = 0.0
    gamma[4:6] = 0.0
    np.multiply(rho[0:2], _Q, out=ulen[4:6])
    if uo is not None:
        np.multiply(a, -2.0, out=uo[_ROWS["8.3"]])
        uo[_ROWS["8.1"]] = rho[0:2]
    _final(next(blocks), th, psi, beta, gamma, ulen, margin, ws, sink)

    # Block 2: 8.7 L+R+u L-u R- (rows 0-1), 8.10 L+R-(pi/2)S-R- (rows 2-5). 8.7 and 8.8 share
    # the acos and sin of their cos u (rows 0-1 and 2-3 of cu).
    cu, su, uc = ws.cu, ws.su, ws.uc
    np.add(rho[4:6], 2.0, out=cu[0:2])
    cu[0:2] *= 0.25
    m = margin[0:2]
    np.subtract(1.0, cu[0:2], out=m)  # cos u <= 1 (strict)
    m -= _TOL_T
    np.subtract(20.0, r2[4:6], out=cu[2:4])
    cu[2:4] *= 1.0 / 16.0
    m8 = ws.m8
    np.subtract(1.0, cu[2:4], out=m8)  # 0 <= cos u <= 1 (strict)
    np.minimum(m8, cu[2:4], out=m8)
    m8 -= _TOL_T
    np.clip(cu, 0.0, 1.0, out=cu)
    np.arccos(cu, out=uc)
    np.multiply(cu, cu, out=su)
    np.subtract(1.0, su, out=su)
    np.sqrt(su, out=su)
    # 8.7: the atan2 of (8.5) is th + alpha(u).
    cu7, su7 = cu[0:2], su[0:2]
    c2u = 2.0 * cu7 * cu7 - 1.0
    alpha = beta[0:2]
    np.arctan2(1.0 + c2u - cu7, su7 - 2.0 * su7 * cu7, out=alpha)
    alpha *= _Q
    alpha += (2.0 * (c2u - 2.0 * cu7) + 3.0 < 0.0) * 0.5
    np.multiply(uc[0:2], 2.0 * _Q, out=ulen[0:2])
    np.subtract(ulen[0:2], alpha, out=gamma[0:2])  # c0 = 2u
    # 8.10: t is the angle of (-eta, xi); u = 2 - rho <= 0.
    beta[2:6] = 0.25
    gamma[2:6] = -0.5  # c0 = -pi/2
    m = margin[2:6]
    np.subtract(rho[4:8], 2.0, out=m)
    m *= _Q
    np.abs(m, out=ulen[2:6])
    ulen[2:6] += 0.25
    if uo is not None:
        uo[_ROWS["8.7"]] = uc[0:2]
        np.subtract(2.0, rho[4:8], out=uo[_ROWS["8.10"]])
    _final(next(blocks), th, psi, beta, gamma, ulen, margin, ws, sink)

    # Block 3: 8.9 L+R-(pi/2)S-L- (points 0-3) and 8.2 L+S+R+ (points 4-5) share sqrt(r2 - 4)
    # and its atan2: atan2(r, -2) = pi - atan2(r, 2), atan2(2, r) = pi/2 - atan2(r, 2), r >= 0.
    r6 = ws.r6
    np.subtract(r2[0:6], 4.0, out=r6)
    np.subtract(r6[4:6], _TOL_T, out=margin[4:6])  # r2 >= 4 (strict)
    np.maximum(r6, 0.0, out=r6)
    np.sqrt(r6, out=r6)
    np.arctan2(r6, 2.0, out=beta)
    beta *= -_Q
    beta += _BETA_89_82
    np.add(beta, _GAMMA_89_82, out=gamma)  # c0 = pi/2 for 8.9, 0 for 8.2
    ws.b82[...] = beta[4:6]
    m = margin[0:4]  # u = 2 - r <= 0
    np.subtract(r6[0:4], 2.0, out=m)
    m *= _Q
    np.abs(m, out=ulen[0:4])
    ulen[0:4] += 0.25
    np.multiply(r6[4:6], _Q, out=ulen[4:6])
    if uo is not None:
        np.subtract(2.0, r6[0:4], out=uo[_ROWS["8.9"]])
        uo[_ROWS["8.2"]] = r6[4:6]
    _final(next(blocks), th, psi, beta, gamma, ulen, margin, ws, sink)

    # Block 4: 8.8 L+R-u L-u R+ (rows 0-1), 8.11 L+R-(pi/2)S-L-(pi/2)R+ (rows 2-3); c0 = 0,
    # so gamma = beta.
    beta, ulen, margin = beta[0:4], ulen[0:4], margin[0:4]
    b = beta[0:2]
    np.arctan2(2.0 - cu[2:4], np.negative(su[2:4]), out=b)
    b *= _Q
    np.multiply(uc[2:4], 2.0 * _Q, out=ulen[0:2])
    margin[0:2] = m8
    # u = 4 - (the straight of 8.2) <= 0, so atan2(4 - u, -2) = that formula's beta + pi/2.
    np.add(ws.b82, 0.25, out=beta[2:4])
    m = margin[2:4]
    np.subtract(r6[4:6], 4.0, out=m)
    m *= _Q
    np.abs(m, out=ulen[2:4])
    ulen[2:4] += 0.5
    if uo is not None:
        np.negative(uc[2:4], out=uo[_ROWS["8.8"]])
        np.subtract(4.0, r6[4:6], out=uo[_ROWS["8.11"]])
    _final(next(blocks), th, psi, beta, beta, ulen, margin, ws, sink)


def _final(
    blk: _Block,
    th: FloatArray,
    psi: FloatArray,
    beta: FloatArray,
    gamma: FloatArray,
    ulen: FloatArray,
    margin: FloatArray,
    ws: _Work,
    sink: Sink,
) -> None:
    """Evaluate one block: t, w, the validity margin and the length of its (2, rows, n) words.

    beta, gamma, ulen and margin are (rows, n), indexed relative to the block.
    """
    nr = blk.n
    t, w, k, length = (a[:, :nr] for a in (ws.t, ws.w, ws.k, ws.length))
    for pts, _rows, rel in blk.parts:
        np.add(th[:, pts], beta[rel], out=t[:, rel])
        if blk.sigma > 0.0:
            np.add(gamma[rel], psi[:, pts], out=w[:, rel])
        else:
            np.subtract(gamma[rel], psi[:, pts], out=w[:, rel])
    np.rint(t, out=k)
    t -= k
    np.rint(w, out=k)
    w -= k
    # The word exists if t, w (where tested) and the margin (where tested) are >= -TOL.
    if blk.no_w.stop > blk.no_w.start:
        sl = blk.no_w
        np.minimum(t[:, sl], margin[sl], out=k[:, sl])
    if blk.no_margin.stop > blk.no_margin.start:
        sl = blk.no_margin
        np.minimum(t[:, sl], w[:, sl], out=k[:, sl])
    if blk.both.stop > blk.both.start:
        sl = blk.both
        np.minimum(t[:, sl], w[:, sl], out=k[:, sl])
        np.minimum(k[:, sl], margin[sl], out=k[:, sl])
    # A word out of range by m gets a length of about BIG * m.
    k += _TOL_T
    k *= -BIG
    np.abs(t, out=length)
    length += ulen
    np.maximum(length, k, out=length)
    np.abs(w, out=k)
    length += k
    sink(blk.rows, t, w, length)


def _chunks(n: int) -> list[slice]:
    return [slice(k, min(k + _CHUNK, n)) for k in range(0, n, _CHUNK)]


def _min_sink(best: FloatArray, scratch: FloatArray) -> Sink:
    """A sink that folds each block's smallest valid length into ``best``."""

    def sink(rows: slice, t: FloatArray, w: FloatArray, length: FloatArray) -> None:
        np.minimum.reduce(length, axis=(0, 1), out=scratch)
        np.minimum(best, scratch, out=best)

    return sink


def lengths(x: FloatArray, y: FloatArray, phi: FloatArray) -> FloatArray:
    """Shortest Reeds-Shepp length for each of N queries (units of r).

    ``x, y, phi`` are (N,) arrays: the goal in the start frame divided by r, phi in [-pi, pi].
    """
    n = x.shape[0]
    out = np.empty(n)
    for sl in _chunks(n):
        m = sl.stop - sl.start
        ws = _work(m)
        best = out[sl]
        best[:] = np.inf
        _kernel(x[sl], y[sl], phi[sl], ws, _min_sink(best, ws.best))
    out *= _TWO_PI
    return out


def candidates(
    x: FloatArray, y: FloatArray, phi: FloatArray
) -> tuple[FloatArray, FloatArray, BoolArray]:
    """Every generator for N queries: lengths (44, N), base parameters (3, 44, N), validity.

    Rows in :data:`GENERATORS` order; units of r. Lengths of words that do not exist are
    >= INVALID (1e100); their parameters are finite but meaningless.
    """
    n = x.shape[0]
    u = np.empty((_N_ROWS, n))
    ws = _Work(n, u)
    lens = np.empty((N_GENERATORS, n))
    params = np.empty((3, N_GENERATORS, n))

    def sink(rows: slice, t: FloatArray, w: FloatArray, length: FloatArray) -> None:
        vs = V_SIGN[rows, None] * _TWO_PI
        for j in (0, 1):
            g = GENERATOR_OF[j, rows]
            # g is an index array, so these are copies into place, not views.
            lens[g] = length[j] * _TWO_PI
            params[0, g] = t[j] * _TWO_PI
            params[1, g] = u[rows]
            params[2, g] = w[j] * vs

    _kernel(x, y, phi, ws, sink)
    return lens, params, lens < INVALID


def segments_of(params: FloatArray) -> FloatArray:
    """Signed segment parameters (44, 5, n) in driving order from base parameters (3, 44, n).

    Zero-padded to five segments; units of r.
    """
    n = params.shape[2]
    segs = np.zeros((N_GENERATORS, 5, n))
    for gen in GENERATORS:
        i = gen.index
        for k, p in enumerate(expand(gen, params[0, i], params[1, i], params[2, i])):
            segs[i, k] = p
    return segs


def costs(
    x: FloatArray,
    y: FloatArray,
    phi: FloatArray,
    reverse_weight: float,
    cusp_weight: float,
    gear_tol: float,
) -> FloatArray:
    """Cheapest cost over the candidate words for each of N queries (units of r).

    cost = length + reverse_weight * reversing length + cusp_weight * cusps, in units of r
    (``cusp_weight`` is the cusp cost divided by r). A cusp is a change of gear between two
    segments longer than ``gear_tol``; shorter segments do not count as driving.
    """
    n = x.shape[0]
    out = np.empty(n)
    for sl in _chunks(n):
        lens, params, _ = candidates(x[sl], y[sl], phi[sl])
        segs = segments_of(params)
        reverse = np.maximum(-segs, 0.0).sum(axis=1)
        gear = np.sign(segs) * (np.abs(segs) > gear_tol)
        last = gear[:, 0]
        cusps = np.zeros_like(last)
        for j in range(1, 5):
            g = gear[:, j]
            cusps += (g * last) < 0.0
            last = np.where(g != 0.0, g, last)
        cost = lens + reverse_weight * reverse + cusp_weight * cusps
        np.minimum.reduce(cost, axis=0, out=out[sl])
    return out

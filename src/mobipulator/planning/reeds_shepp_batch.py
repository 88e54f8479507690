"""Vectorised Reeds-Shepp kernels: every word for N queries at once, in numpy.

The numpy twin of :func:`mobipulator.planning.reeds_shepp_words.best_candidate`. Inputs are goal
poses in the start frame in units of the turning radius, headings wrapped to [-pi, pi]. The 44
generators are evaluated as stacked arrays: the eight formula points (the "m" and "p" points of
the pose, of its reflection, and of the backwards pose and its reflection) get one ``atan2`` and
one ``sqrt`` call on an (8, N) array; the time flip of a point only negates xi, so its polar
angle is pi - th; what depends on a point's radius only is computed once per point and
broadcast over the point and its flip. Validity is a mask; an invalid word has length inf.

Queries are processed in chunks so that the temporaries stay in cache.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from mobipulator.planning.reeds_shepp_words import GENERATORS, TOL, expand

FloatArray = NDArray[np.float64]

_PI = np.pi
_HALF_PI = 0.5 * np.pi
_TWO_PI = 2.0 * np.pi
_CHUNK = 2048

N_GENERATORS = len(GENERATORS)


_INV_TWO_PI = 1.0 / _TWO_PI
# A word that does not exist gets the length BIG * (how far out of range it is), which is above
# 1e180 for anything beyond the tolerance. Arithmetic instead of np.where or a boolean mask:
# a data-dependent select or a bool-to-float cast costs several adds here.
BIG = 1e200
INVALID = 1e100
"""Lengths at or above this mark words that do not exist (units of r)."""


def _wrap(a: FloatArray, scratch: FloatArray) -> None:
    """Wrap angles to [-pi, pi] in place (rad); +-pi stay as they are, as in the scalar kernel."""
    np.multiply(a, _INV_TWO_PI, out=scratch)
    np.rint(scratch, out=scratch)
    scratch *= _TWO_PI
    a -= scratch


# Layout of the stacked evaluation. A "row" is one base formula at one formula point; each row
# is evaluated twice, for the point and for its time flip (axis 0 of the (2, 22, n) arrays).
# Formula points: 0-3 are the "m" points (xi = X - sin, eta = Y - 1 + cos) of the pose, its
# reflection, the backwards pose and its reflection; 4-7 the "p" points (xi = X + sin,
# eta = Y - 1 - cos) of the same four. Rows are grouped so that what differs between formulas
# (the sign of t - heading in v, the sign v must have) is constant over contiguous blocks:
# broadcasting a per-row column costs as much as two whole passes.
_FORMULAS: list[tuple[str, int, list[int]]] = [
    # (formula, index of its first generator in GENERATORS, formula points)
    ("8.3", 8, [0, 1, 2, 3]),  # L+R-L, v free; v = heading - t + u
    ("8.1", 0, [0, 1]),  # L+S+L+, v >= 0; v = heading - t
    ("8.9", 24, [0, 1, 2, 3]),  # L+R-(pi/2)S-L-, v <= 0; v = heading - t - pi/2
    ("8.10", 32, [4, 5, 6, 7]),  # L+R-(pi/2)S-R-, v <= 0; v = t - heading + pi/2
    ("8.7", 16, [4, 5]),  # L+R+u L-u R-, v <= 0; v = t - heading - 2u
    ("8.2", 4, [4, 5]),  # L+S+R+, v >= 0; v = t - heading
    ("8.8", 20, [4, 5]),  # L+R-u L-u R+, v >= 0; v = t - heading
    ("8.11", 40, [4, 5]),  # L+R-(pi/2)S-L-(pi/2)R+, v >= 0; v = t - heading
]
_ROWS: dict[str, slice] = {}
_POINT_OF_ROW_LIST: list[int] = []
for _name, _g0, _points in _FORMULAS:
    _ROWS[_name] = slice(len(_POINT_OF_ROW_LIST), len(_POINT_OF_ROW_LIST) + len(_points))
    _POINT_OF_ROW_LIST += _points
_N_ROWS = len(_POINT_OF_ROW_LIST)
_POINT_OF_ROW = np.array(_POINT_OF_ROW_LIST, dtype=np.intp)
_M_ROWS = slice(0, 10)  # v = heading - t + offset
_P_ROWS = slice(10, _N_ROWS)  # v = t - heading + offset
_V_FREE = slice(0, 4)
_V_NONNEG = (slice(4, 6), slice(16, 22))
_V_NONPOS = slice(6, 16)
# Heading of each evaluation: +phi for a point of an unreflected pose, -phi for a reflected one
# (points 1, 3, 5, 7); the time flip negates it again. _G is that sign times the sign of
# heading in v, for the unflipped evaluation.
_H_SIGN = np.where(_POINT_OF_ROW % 2 == 0, 1.0, -1.0)
_G = np.where(np.arange(_N_ROWS) < _M_ROWS.stop, 1.0, -1.0) * _H_SIGN
# Row of the (16, n) angle table (point angles, then their flips) for evaluation (flip, row).
_TH_INDEX = np.stack([_POINT_OF_ROW, _POINT_OF_ROW + 8])
# Generator index (GENERATORS order) of evaluation (flip, row).
GENERATOR_OF = np.empty((2, _N_ROWS), dtype=np.intp)
for _name, _g0, _points in _FORMULAS:
    for _k, _row in enumerate(range(_ROWS[_name].start, _ROWS[_name].stop)):
        GENERATOR_OF[0, _row] = _g0 + 2 * _k
        GENERATOR_OF[1, _row] = _g0 + 2 * _k + 1


# Blocks of rows for the final pass, small enough that its five (2, rows, n) arrays stay in
# cache at the chunk size: (rows, sign of t in v, [(rows, sign v must have)]).
_BLOCKS: list[tuple[slice, float, list[tuple[slice, float]]]] = [
    (slice(0, 6), -1.0, [(slice(0, 4), 0.0), (slice(4, 6), 1.0)]),
    (slice(6, 10), -1.0, [(slice(6, 10), -1.0)]),
    (slice(10, 16), 1.0, [(slice(10, 16), -1.0)]),
    (slice(16, 22), 1.0, [(slice(16, 22), 1.0)]),
]
_BLOCK_ROWS = max(b[0].stop - b[0].start for b in _BLOCKS)


class _Work:
    """Scratch arrays for one chunk size, reused across chunks."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.xi = np.empty((8, n))
        self.eta = np.empty((8, n))
        self.th2 = np.empty((2, 8, n))
        self.beta = np.empty((_N_ROWS, n))  # added to th to give t
        self.voff = np.empty((2, _N_ROWS, n))  # added to +-t to give v
        self.ulen = np.empty((_N_ROWS, n))  # what u and the fixed arcs add to the length
        # Domain and u-sign margins, >= -TOL if the word exists; strict domain tests (no
        # tolerance, as in the scalar kernel) are stored minus TOL.
        self.dom = np.empty((_N_ROWS, n))
        self.u = np.empty((_N_ROWS, n))
        self.hp = np.empty((_N_ROWS, n))
        shape = (2, _BLOCK_ROWS, n)
        self.t = np.empty(shape)
        self.v = np.empty(shape)
        self.w = np.empty(shape)
        self.k = np.empty(shape)
        self.length = np.empty(shape)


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


Sink = Callable[[slice, FloatArray, FloatArray, FloatArray], None]


def _kernel(x: FloatArray, y: FloatArray, phi: FloatArray, ws: _Work, sink: Sink) -> None:
    """Evaluate all 44 generators for n queries, handing each block of rows to ``sink``.

    ``sink(rows, t, v, length)`` gets (2, len(rows), n) views: the base parameters t and v and
    the lengths in units of r, >= INVALID where the word does not exist (u is in ``ws.u``);
    ``GENERATOR_OF`` maps (flip, row) to the generator index. The views are reused.

    All 44 evaluations share one shape, t = wrap(th + beta), v = wrap(+-(t - heading) + offset),
    t >= 0, a sign on v, a domain test and a length |t| + |v| + (what u contributes). The
    per-formula work fills beta, the offset, the domain margin and the u term for its rows
    (functions of the point's radius only, shared by a point and its time flip), then one pass
    over (2, 22, n) arrays does the rest, in place: at these sizes numpy's per-call overhead and
    temporaries cost more than the arithmetic.
    """
    s = np.sin(phi)
    c = np.cos(phi)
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
    # Polar angle of each point and of its time flip (xi negated): pi - th or -pi - th.
    th1 = ws.th2[0]
    np.arctan2(eta, xi, out=th1)
    np.copysign(_PI, th1, out=ws.th2[1])
    ws.th2[1] -= th1
    xi *= xi
    eta *= eta
    r2 = xi
    r2 += eta
    rho = np.sqrt(r2)

    beta, ulen, dom, uu = ws.beta, ws.ulen, ws.dom, ws.u
    voff = ws.voff[0]
    r2p = r2[4:6]
    rhom = rho[0:4]
    # 8.3 L+R-L, forward and backwards; v is free.
    rw = _ROWS["8.3"]
    u = uu[rw]
    np.multiply(rhom, 0.25, out=u)
    np.minimum(u, 1.0, out=u)
    np.arcsin(u, out=u)
    u *= -2.0
    np.multiply(u, 0.5, out=beta[rw])
    beta[rw] += _PI
    voff[rw] = u
    np.negative(u, out=ulen[rw])
    np.subtract(4.0, rhom, out=dom[rw])
    dom[rw] -= TOL
    # 8.1 L+S+L+: t = th, u = rho, v = heading - t.
    rw = _ROWS["8.1"]
    beta[rw] = 0.0
    voff[rw] = 0.0
    ulen[rw] = rho[0:2]
    dom[rw] = _PI
    uu[rw] = rho[0:2]
    # 8.9 L+R-(pi/2)S-L-, forward and backwards.
    rw = _ROWS["8.9"]
    r_ = np.maximum(r2[0:4] - 4.0, 0.0)
    np.sqrt(r_, out=r_)
    u = uu[rw]
    np.subtract(2.0, r_, out=u)
    np.arctan2(r_, -2.0, out=beta[rw])
    voff[rw] = -_HALF_PI
    np.abs(u, out=ulen[rw])
    ulen[rw] += _HALF_PI
    # u <= 0 implies the domain test rho >= 2.
    np.negative(u, out=dom[rw])
    # 8.10 L+R-(pi/2)S-R-, forward and backwards; t is the angle of (-eta, xi).
    rw = _ROWS["8.10"]
    u = uu[rw]
    np.subtract(2.0, rho[4:8], out=u)
    beta[rw] = _HALF_PI
    voff[rw] = _HALF_PI
    np.abs(u, out=ulen[rw])
    ulen[rw] += _HALF_PI
    np.negative(u, out=dom[rw])
    # 8.7 L+R+u L-u R-: with cos u = rho_, the atan2 of (8.5) is th + alpha(u).
    rw = _ROWS["8.7"]
    rho_ = 0.25 * (2.0 + rho[4:6])
    cu = np.minimum(rho_, 1.0)
    u = uu[rw]
    np.arccos(cu, out=u)
    su = np.sqrt(1.0 - cu * cu)
    c2u = 2.0 * cu * cu - 1.0
    alpha = beta[rw]
    np.arctan2(1.0 + c2u - cu, su - 2.0 * su * cu, out=alpha)
    alpha += (2.0 * (c2u - 2.0 * cu) + 3.0 < 0.0) * _PI
    np.multiply(u, -2.0, out=voff[rw])
    np.multiply(u, 2.0, out=ulen[rw])
    np.subtract(1.0, rho_, out=dom[rw])
    dom[rw] -= TOL
    # 8.2 L+S+R+.
    rw = _ROWS["8.2"]
    u = uu[rw]
    np.subtract(r2p, 4.0, out=u)
    np.subtract(u, TOL, out=dom[rw])
    np.maximum(u, 0.0, out=u)
    np.sqrt(u, out=u)
    np.arctan2(2.0, u, out=beta[rw])
    voff[rw] = 0.0
    ulen[rw] = u
    # 8.8 L+R-u L-u R+.
    rw = _ROWS["8.8"]
    rho_ = (20.0 - r2p) * (1.0 / 16.0)
    cu = np.clip(rho_, 0.0, 1.0)
    u = uu[rw]
    np.arccos(cu, out=u)
    np.negative(u, out=u)
    np.arctan2(2.0 - cu, -np.sqrt(1.0 - cu * cu), out=beta[rw])
    voff[rw] = 0.0
    np.multiply(u, -2.0, out=ulen[rw])
    np.minimum(rho_, 1.0 - rho_, out=dom[rw])
    dom[rw] -= TOL
    # 8.11 L+R-(pi/2)S-L-(pi/2)R+; u <= TOL implies the domain test r2 >= 4.
    rw = _ROWS["8.11"]
    u = uu[rw]
    # 4 - u is the straight of 8.2, so atan2(4 - u, -2) = that formula's beta + pi/2.
    np.subtract(4.0, uu[_ROWS["8.2"]], out=u)
    np.add(beta[_ROWS["8.2"]], _HALF_PI, out=beta[rw])
    voff[rw] = 0.0
    np.abs(u, out=ulen[rw])
    ulen[rw] += _PI
    np.negative(u, out=dom[rw])

    th16 = ws.th2.reshape(16, -1)
    hp = np.multiply.outer(_G, phi, out=ws.hp)
    np.subtract(voff, hp, out=ws.voff[1])
    voff += hp
    for rows, t_sign, reqs in _BLOCKS:
        m = rows.stop - rows.start
        t, v, w, k, length = (a[:, :m] for a in (ws.t, ws.v, ws.w, ws.k, ws.length))
        np.take(th16, _TH_INDEX[:, rows], axis=0, out=t)
        t += beta[rows]
        _wrap(t, k)
        # v = offset +- t; the offsets carry the heading, +-phi per row, negated by the flip.
        if t_sign > 0.0:
            np.add(ws.voff[:, rows], t, out=v)
        else:
            np.subtract(ws.voff[:, rows], t, out=v)
        _wrap(v, k)
        # The smallest margin of t >= 0, the sign of v and the domain: >= -TOL when valid.
        np.minimum(t, dom[rows], out=w)
        for sub, req in reqs:
            part = slice(sub.start - rows.start, sub.stop - rows.start)
            if req > 0.0:
                np.minimum(w[:, part], v[:, part], out=w[:, part])
            elif req < 0.0:
                np.negative(v[:, part], out=k[:, part])
                np.minimum(w[:, part], k[:, part], out=w[:, part])
        np.abs(t, out=length)
        length += ulen[rows]
        length += np.abs(v, out=k)
        # A word out of range by m gets a length of about BIG * m.
        w += TOL
        w *= -BIG
        np.maximum(length, w, out=length)
        sink(rows, t, v, length)


def _chunks(n: int) -> list[slice]:
    return [slice(k, min(k + _CHUNK, n)) for k in range(0, n, _CHUNK)]


def _min_sink(best: FloatArray, scratch: FloatArray) -> Sink:
    """A sink that folds each block's smallest length into ``best``."""

    def sink(rows: slice, t: FloatArray, v: FloatArray, length: FloatArray) -> None:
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
        _kernel(x[sl], y[sl], phi[sl], ws, _min_sink(best, ws.hp[0]))
    return out


def candidates(
    x: FloatArray, y: FloatArray, phi: FloatArray
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Every generator for N queries: lengths (44, N), base parameters (3, 44, N), validity.

    Rows in :data:`GENERATORS` order; units of r. Lengths of words that do not exist are
    >= INVALID (1e100).
    """
    n = x.shape[0]
    ws = _Work(n)
    lens = np.empty((N_GENERATORS, n))
    params = np.empty((3, N_GENERATORS, n))

    def sink(rows: slice, t: FloatArray, v: FloatArray, length: FloatArray) -> None:
        for j in (0, 1):
            g = GENERATOR_OF[j, rows]
            lens[g] = length[j]
            params[0, g] = t[j]
            params[1, g] = ws.u[rows]
            params[2, g] = v[j]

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

"""The Reeds-Shepp words: closed-form segment parameters for a unit turning radius.

Pure-Python kernels (``math`` only) for one query; the vectorised numpy twin is
:mod:`mobipulator.planning.reeds_shepp_batch`. Everything here works in units of the turning
radius: the goal pose ``(x, y, phi)`` is expressed in the start frame and divided by ``r``, and
the returned parameters are signed arc lengths in units of ``r`` (for an arc, also the turned
angle in radians). A negative parameter means the car reverses along that segment.

Formulas and numbering follow Reeds & Shepp, "Optimal paths for a car that goes both forwards and
backwards", Pacific J. Math. 145(2), 1990, section 8, with the corrections OMPL carries for the
printed typos in (8.3)/(8.4) and (8.11). Eight base formulas, each evaluated under the time-flip
``(x, y, phi) -> (-x, y, -phi)`` and reflection ``(x, y, phi) -> (x, -y, -phi)`` symmetries and,
for the CCC and CCSC families, on the "backwards" pose (the goal seen from the start, reversed),
give 44 generators. Because the last arc of CCC may reverse or not, they cover all 48 words of
Reeds and Shepp's table (12 CCC, 8 CSC, 4 CCu|CuC, 4 C|CuCu|C, 16 CCSC, 4 CCSCC).

Acceptance tolerance: a segment parameter that must be >= 0 (or <= 0) is accepted down to
``-TOL`` (up to ``TOL``). Rounding leaves exactly-zero parameters at about -1e-14; OMPL accepts
only >= -10 eps (2.2e-15), rejects the shortest word for a fraction of short straight moves and
returns a path up to 2.4x too long. ``TOL = 1e-10`` is four orders above that rounding noise.
An accepted parameter keeps its value, so the path stays exact (it may hold a reversing piece of
length <= TOL * r). Domain tests (``u1 >= 4`` and the like) are not widened: widening them and
clamping the argument would return paths that miss the goal by about TOL * r, which for goals
closer than that is a false answer; at each domain boundary the neighbouring word takes over
with the same path.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

TOL = 1e-10
"""Acceptance tolerance on segment parameters, in units of the turning radius."""

_PI = math.pi
_atan2 = math.atan2
_sqrt = math.sqrt
_asin = math.asin
_acos = math.acos
_sin = math.sin
_cos = math.cos
_HALF_PI = 0.5 * math.pi
_TWO_PI = 2.0 * math.pi

Params = tuple[float, float, float]
BaseFormula = Callable[[float, float, float, float, float], Params | None]


def mod2pi(a: float) -> float:
    """Wrap an angle to [-pi, pi] (rad); the wrap used inside the formulas, as in the paper."""
    v = math.fmod(a, _TWO_PI)
    if v < -_PI:
        v += _TWO_PI
    elif v > _PI:
        v -= _TWO_PI
    return v


def _tau_omega(u: float, v: float, xi: float, eta: float, phi: float) -> tuple[float, float]:
    """Equation (8.5)/(8.6) helper: the first and last arcs of the CCCC words."""
    delta = mod2pi(u - v)
    a = math.sin(u) - math.sin(delta)
    b = math.cos(u) - math.cos(delta) - 1.0
    t1 = math.atan2(eta * a - xi * b, xi * a + eta * b)
    t2 = 2.0 * (math.cos(delta) - math.cos(v) - math.cos(u)) + 3.0
    tau = mod2pi(t1 + _PI) if t2 < 0.0 else mod2pi(t1)
    return tau, mod2pi(tau - u + v - phi)


# Each base formula takes the goal (x, y, phi) in the start frame in units of r, plus
# s = sin(phi) and c = cos(phi), and returns (t, u, v) or None when the word does not exist.


def lp_sp_lp(x: float, y: float, phi: float, s: float, c: float) -> Params | None:
    """Formula 8.1, L+ S+ L+."""
    xi = x - s
    eta = y - 1.0 + c
    t = math.atan2(eta, xi)
    if t >= -TOL:
        v = mod2pi(phi - t)
        if v >= -TOL:
            return t, math.sqrt(xi * xi + eta * eta), v
    return None


def lp_sp_rp(x: float, y: float, phi: float, s: float, c: float) -> Params | None:
    """Formula 8.2, L+ S+ R+."""
    xi = x + s
    eta = y - 1.0 - c
    u1 = xi * xi + eta * eta
    if u1 >= 4.0:
        u = math.sqrt(u1 - 4.0)
        t = mod2pi(math.atan2(eta, xi) + math.atan2(2.0, u))
        v = mod2pi(t - phi)
        if t >= -TOL and v >= -TOL:
            return t, u, v
    return None


def lp_rm_l(x: float, y: float, phi: float, s: float, c: float) -> Params | None:
    """Formula 8.3/8.4 (corrected), L+ R- L (the last arc of either sign)."""
    xi = x - s
    eta = y - 1.0 + c
    u1 = math.sqrt(xi * xi + eta * eta)
    if u1 <= 4.0:
        u = -2.0 * math.asin(min(0.25 * u1, 1.0))
        t = mod2pi(math.atan2(eta, xi) + 0.5 * u + _PI)
        if t >= -TOL and u <= TOL:
            return t, u, mod2pi(phi - t + u)
    return None


def lp_rup_lum_rm(x: float, y: float, phi: float, s: float, c: float) -> Params | None:
    """Formula 8.7, L+ R+u L-u R- (returns t, u, v; the word is t, u, -u, v)."""
    xi = x + s
    eta = y - 1.0 - c
    rho = 0.25 * (2.0 + math.sqrt(xi * xi + eta * eta))
    if rho <= 1.0:
        u = math.acos(rho)
        t, v = _tau_omega(u, -u, xi, eta, phi)
        if t >= -TOL and v <= TOL:
            return t, u, v
    return None


def lp_rum_lum_rp(x: float, y: float, phi: float, s: float, c: float) -> Params | None:
    """Formula 8.8, L+ R-u L-u R+ (returns t, u, v; the word is t, u, u, v)."""
    xi = x + s
    eta = y - 1.0 - c
    rho = (20.0 - xi * xi - eta * eta) / 16.0
    if 0.0 <= rho <= 1.0:
        u = -math.acos(rho)
        if u >= -_HALF_PI - TOL:
            t, v = _tau_omega(u, u, xi, eta, phi)
            if t >= -TOL and v >= -TOL:
                return t, u, v
    return None


def lp_rm_sm_lm(x: float, y: float, phi: float, s: float, c: float) -> Params | None:
    """Formula 8.9, L+ R-(pi/2) S- L- (returns t, u, v; the word is t, -pi/2, u, v)."""
    xi = x - s
    eta = y - 1.0 + c
    rho = math.sqrt(xi * xi + eta * eta)
    if rho >= 2.0 - TOL:
        r = math.sqrt(max(rho * rho - 4.0, 0.0))
        u = 2.0 - r
        t = mod2pi(math.atan2(eta, xi) + math.atan2(r, -2.0))
        v = mod2pi(phi - _HALF_PI - t)
        if t >= -TOL and u <= TOL and v <= TOL:
            return t, u, v
    return None


def lp_rm_sm_rm(x: float, y: float, phi: float, s: float, c: float) -> Params | None:
    """Formula 8.10, L+ R-(pi/2) S- R- (returns t, u, v; the word is t, -pi/2, u, v)."""
    xi = x + s
    eta = y - 1.0 - c
    rho = math.sqrt(xi * xi + eta * eta)
    if rho >= 2.0 - TOL:
        t = math.atan2(xi, -eta)
        u = 2.0 - rho
        v = mod2pi(t + _HALF_PI - phi)
        if t >= -TOL and u <= TOL and v <= TOL:
            return t, u, v
    return None


def lp_rm_s_lm_rp(x: float, y: float, phi: float, s: float, c: float) -> Params | None:
    """Formula 8.11 (corrected), L+ R-(pi/2) S- L-(pi/2) R+ (word t, -pi/2, u, -pi/2, v)."""
    xi = x + s
    eta = y - 1.0 - c
    rho2 = xi * xi + eta * eta
    if rho2 >= 4.0:
        u = 4.0 - math.sqrt(rho2 - 4.0)
        if u <= TOL:
            t = mod2pi(math.atan2((4.0 - u) * xi - 2.0 * eta, -2.0 * xi + (u - 4.0) * eta))
            v = mod2pi(t - phi)
            if t >= -TOL and v >= -TOL:
                return t, u, v
    return None


@dataclass(frozen=True)
class Generator:
    """One of the 44 ways of evaluating a base formula.

    Attributes:
        index: position in :data:`GENERATORS` (stable; the batch kernel uses the same order).
        family: "CSC", "CCC", "CCCC", "CCSC" or "CCSCC".
        word: the segment letters in driving order, e.g. "LRSL".
        formula: the base formula.
        timeflip: evaluate at (-x, y, -phi) and negate every parameter.
        reflect: evaluate at (x, -y, -phi) and swap L and R.
        backwards: evaluate at the backwards pose and reverse the segment order.
        pattern: how (t, u, v) become the segment parameters, one of "tuv", "tu-uv", "tuuv",
            "t-h-uv" (a fixed -pi/2 arc second), "t-h-u-h-v" (fixed arcs second and fourth).
    """

    index: int
    family: str
    word: str
    formula: BaseFormula
    timeflip: bool
    reflect: bool
    backwards: bool
    pattern: str


def expand(gen: Generator, t: float, u: float, v: float) -> tuple[float, ...]:
    """Segment parameters in driving order from a base formula's (t, u, v) (units of r)."""
    h = -_HALF_PI
    if gen.timeflip:
        t, u, v, h = -t, -u, -v, _HALF_PI
    pattern = gen.pattern
    if pattern == "tuv":
        p: tuple[float, ...] = (t, u, v)
    elif pattern == "tu-uv":
        p = (t, u, -u, v)
    elif pattern == "tuuv":
        p = (t, u, u, v)
    elif pattern == "t-h-uv":
        p = (t, h, u, v)
    else:
        p = (t, h, u, h, v)
    return p[::-1] if gen.backwards else p


def _build_generators() -> tuple[Generator, ...]:
    bases: list[tuple[str, str, BaseFormula, str, bool]] = [
        ("CSC", "LSL", lp_sp_lp, "tuv", False),
        ("CSC", "LSR", lp_sp_rp, "tuv", False),
        ("CCC", "LRL", lp_rm_l, "tuv", True),
        ("CCCC", "LRLR", lp_rup_lum_rm, "tu-uv", False),
        ("CCCC", "LRLR", lp_rum_lum_rp, "tuuv", False),
        ("CCSC", "LRSL", lp_rm_sm_lm, "t-h-uv", True),
        ("CCSC", "LRSR", lp_rm_sm_rm, "t-h-uv", True),
        ("CCSCC", "LRSLR", lp_rm_s_lm_rp, "t-h-u-h-v", False),
    ]
    swap = str.maketrans("LR", "RL")
    gens: list[Generator] = []
    for family, word, formula, pattern, has_backwards in bases:
        for backwards in (False, True) if has_backwards else (False,):
            for reflect in (False, True):
                for timeflip in (False, True):
                    w = word.translate(swap) if reflect else word
                    if backwards:
                        w = w[::-1]
                    gens.append(
                        Generator(
                            len(gens), family, w, formula, timeflip, reflect, backwards, pattern
                        )
                    )
    return tuple(gens)


GENERATORS: tuple[Generator, ...] = _build_generators()
"""The 44 generators in evaluation order."""


def generator_params(gen: Generator, x: float, y: float, phi: float) -> tuple[float, ...] | None:
    """Signed segment parameters (units of r) of one generator for the goal (x, y, phi), or None.

    ``(x, y, phi)`` is the goal in the start frame divided by the turning radius.
    """
    if gen.backwards:
        c0 = math.cos(phi)
        s0 = math.sin(phi)
        x, y = x * c0 + y * s0, x * s0 - y * c0
    if gen.timeflip:
        x = -x
        phi = -phi
    if gen.reflect:
        y = -y
        phi = -phi
    res = gen.formula(x, y, phi, math.sin(phi), math.cos(phi))
    if res is None:
        return None
    return expand(gen, *res)


def all_candidates(x: float, y: float, phi: float) -> list[tuple[Generator, tuple[float, ...]]]:
    """Every generator that yields a path to (x, y, phi) (units of r), with its parameters."""
    out = []
    for gen in GENERATORS:
        p = generator_params(gen, x, y, phi)
        if p is not None:
            out.append((gen, p))
    return out


def _wrap(a: float) -> float:
    """Wrap an angle known to lie in [-3 pi, 3 pi] to [-pi, pi] with one add (rad)."""
    if a > _PI:
        return a - _TWO_PI
    if a < -_PI:
        return a + _TWO_PI
    return a


def _flip(th: float) -> float:
    """atan2(eta, -xi) from th = atan2(eta, xi): the time-flipped point's polar angle."""
    return _PI - th if th >= 0.0 else -_PI - th


# The fast kernels below take the polar angle th of the formula's point (xi, eta) and the
# (transformed) goal heading ph, plus quantities that depend only on the point's radius and so
# are shared between a pose and its time flip. Each returns (t, u, v) or None.


def _lsl(th: float, rho: float, ph: float) -> Params | None:
    if th >= -TOL:
        v = _wrap(ph - th)
        if v >= -TOL:
            return th, rho, v
    return None


def _lrl(th: float, u: float, ph: float) -> Params | None:
    t = _wrap(th + 0.5 * u + _PI)
    if t >= -TOL:
        return t, u, _wrap(ph - t + u)
    return None


def _lrsl(th: float, u: float, beta: float, ph: float) -> Params | None:
    t = _wrap(th + beta)
    if t >= -TOL:
        v = _wrap(ph - _HALF_PI - t)
        if v <= TOL:
            return t, u, v
    return None


def _lsr(th: float, u: float, beta: float, ph: float) -> Params | None:
    t = _wrap(th + beta)
    if t >= -TOL:
        v = _wrap(t - ph)
        if v >= -TOL:
            return t, u, v
    return None


def _lrlr_a(th: float, u: float, alpha: float, ph: float) -> Params | None:
    t = _wrap(th + alpha)
    if t >= -TOL:
        v = _wrap(t - 2.0 * u - ph)
        if v <= TOL:
            return t, u, v
    return None


def _lrlr_b(th: float, u: float, alpha: float, ph: float) -> Params | None:
    t = _wrap(th + alpha)
    if t >= -TOL:
        v = _wrap(t - ph)
        if v >= -TOL:
            return t, u, v
    return None


def _lrsr(th: float, u: float, ph: float) -> Params | None:
    t = _wrap(th + _HALF_PI)
    if t >= -TOL:
        v = _wrap(t + _HALF_PI - ph)
        if v <= TOL:
            return t, u, v
    return None


def _point(xi: float, eta: float) -> tuple[float, float, float]:
    """Polar angle, radius and squared radius of (xi, eta)."""
    r2 = xi * xi + eta * eta
    return _atan2(eta, xi), _sqrt(r2), r2


#: The best word so far: length in units of r, generator index, its (t, u, v).
_Best = tuple[float, int, Params]
#: The four symmetric evaluations of a formula point: (angle, radius or squared radius,
#: heading) for the pose, its time flip, its reflection and the reflection's time flip.
_Points = tuple[tuple[float, float, float], ...]


def _four(th: float, rho: float, th_r: float, rho_r: float, phi: float) -> _Points:
    """The four symmetric evaluations of a formula point of angle ``th`` and radius ``rho``
    whose reflection has ``th_r`` and ``rho_r``: the time flip negates xi (angle pi - th) and
    the heading; the reflection negates the heading."""
    nph = -phi
    return ((th, rho, phi), (_flip(th), rho, nph), (th_r, rho_r, nph), (_flip(th_r), rho_r, phi))


def _csc_lsl(m4: _Points, best: _Best) -> _Best:
    """8.1 L+S+L+, generators 0-3."""
    for i, (th, rho, ph) in enumerate(m4):
        if rho < best[0]:
            r = _lsl(th, rho, ph)
            if r is not None:
                length = abs(r[0]) + r[1] + abs(r[2])
                if length < best[0]:
                    best = (length, i, r)
    return best


def _csc_lsr(p4: _Points, best: _Best) -> _Best:
    """8.2 L+S+R+, generators 4-7 (``p4`` with squared radii)."""
    for i, (th, r2, ph) in enumerate(p4, 4):
        if r2 >= 4.0:
            u = _sqrt(r2 - 4.0)
            if u < best[0]:
                r = _lsr(th, u, _atan2(2.0, u), ph)
                if r is not None:
                    length = abs(r[0]) + u + abs(r[2])
                    if length < best[0]:
                        best = (length, i, r)
    return best


def _ccc(m8: _Points, best: _Best) -> _Best:
    """8.3 L+R-L, forward then backwards, generators 8-15."""
    for i, (th, rho, ph) in enumerate(m8, 8):
        if rho <= 4.0:
            u = -2.0 * _asin(0.25 * rho if rho < 4.0 else 1.0)
            if -u < best[0]:
                r = _lrl(th, u, ph)
                if r is not None:
                    length = abs(r[0]) - u + abs(r[2])
                    if length < best[0]:
                        best = (length, i, r)
    return best


def _cccc_a(p4: _Points, best: _Best) -> _Best:
    """8.7 L+R+u L-u R-, generators 16-19 (``p4`` with squared radii)."""
    for i, (th, r2, ph) in enumerate(p4, 16):
        rho_ = 0.25 * (2.0 + _sqrt(r2))
        if rho_ <= 1.0:
            cu = rho_
            u = _acos(cu)
            if 2.0 * u < best[0]:
                su = _sqrt(1.0 - cu * cu)
                c2u = 2.0 * cu * cu - 1.0
                a = su - 2.0 * su * cu
                b = cu - c2u - 1.0
                alpha = _atan2(-b, a)
                if 2.0 * (c2u - 2.0 * cu) + 3.0 < 0.0:
                    alpha += _PI
                r = _lrlr_a(th, u, alpha, ph)
                if r is not None:
                    length = abs(r[0]) + 2.0 * u + abs(r[2])
                    if length < best[0]:
                        best = (length, i, r)
    return best


def _cccc_b(p4: _Points, best: _Best) -> _Best:
    """8.8 L+R-u L-u R+, generators 20-23 (``p4`` with squared radii)."""
    for i, (th, r2, ph) in enumerate(p4, 20):
        rho_ = (20.0 - r2) / 16.0
        if 0.0 <= rho_ <= 1.0:
            cu = rho_
            u = -_acos(cu)
            if -2.0 * u < best[0]:
                su = -_sqrt(1.0 - cu * cu)
                r = _lrlr_b(th, u, _atan2(2.0 - cu, su), ph)
                if r is not None:
                    length = abs(r[0]) - 2.0 * u + abs(r[2])
                    if length < best[0]:
                        best = (length, i, r)
    return best


def _ccsc_l(m8: _Points, best: _Best) -> _Best:
    """8.9 L+R-(pi/2)S-L-, forward then backwards, generators 24-31."""
    for i, (th, rho, ph) in enumerate(m8, 24):
        if rho >= 2.0 - TOL:
            r_ = _sqrt(rho * rho - 4.0) if rho > 2.0 else 0.0
            u = 2.0 - r_
            if _HALF_PI - u < best[0]:
                r = _lrsl(th, u, _atan2(r_, -2.0), ph)
                if r is not None:
                    length = abs(r[0]) + abs(u) + abs(r[2]) + _HALF_PI
                    if length < best[0]:
                        best = (length, i, r)
    return best


def _ccsc_r(p8: _Points, best: _Best) -> _Best:
    """8.10 L+R-(pi/2)S-R-, forward then backwards, generators 32-39 (``p8`` with radii)."""
    for i, (th, rho, ph) in enumerate(p8, 32):
        if rho >= 2.0 - TOL:
            u = 2.0 - rho
            if _HALF_PI - u < best[0]:
                r = _lrsr(th, u, ph)
                if r is not None:
                    length = abs(r[0]) + abs(u) + abs(r[2]) + _HALF_PI
                    if length < best[0]:
                        best = (length, i, r)
    return best


def _ccscc(p4: _Points, best: _Best) -> _Best:
    """8.11 L+R-(pi/2)S-L-(pi/2)R+, generators 40-43 (``p4`` with squared radii)."""
    for i, (th, r2, ph) in enumerate(p4, 40):
        if r2 >= 4.0:
            u = 4.0 - _sqrt(r2 - 4.0)
            if u <= TOL and _PI - u < best[0]:
                r = _lsr(th, u, _atan2(4.0 - u, -2.0), ph)
                if r is not None:
                    length = abs(r[0]) - u + abs(r[2]) + _PI
                    if length < best[0]:
                        best = (length, i, r)
    return best


def best_candidate(x: float, y: float, phi: float) -> tuple[float, int, tuple[float, ...]]:
    """The shortest word for the goal (x, y, phi) in units of r, phi in [-pi, pi].

    Returns ``(length, generator index, signed parameters)``; length in units of r.

    The same formulas as the base functions above, rearranged so that one polar decomposition
    serves a pose and its time flip (the flip negates xi, so its angle is pi - th), and the
    atan2 of a rotated point in (8.5) and (8.11) becomes th plus an angle that depends on the
    radius only. This is the hot path of ``shortest_path``; candidates are compared in
    :data:`GENERATORS` order so ties resolve as in :func:`all_candidates`.
    """
    s = _sin(phi)
    c = _cos(phi)
    xb = x * c + y * s
    yb = x * s - y * c
    # The formula points: "m" for xi = x - sin, eta = y - 1 + cos (8.1, 8.3, 8.9), "p" for
    # xi = x + sin, eta = y - 1 - cos (8.2, 8.7, 8.8, 8.10, 8.11); suffix r = reflected pose,
    # b = backwards pose. Each serves the pose and its time flip.
    thm, rhom, _ = _point(x - s, y - 1.0 + c)
    thmr, rhomr, _ = _point(x + s, -y - 1.0 + c)
    thp, rhop, r2p = _point(x + s, y - 1.0 - c)
    thpr, rhopr, r2pr = _point(x - s, -y - 1.0 - c)
    m4 = _four(thm, rhom, thmr, rhomr, phi)
    p4 = _four(thp, r2p, thpr, r2pr, phi)
    best: _Best = (math.inf, -1, (0.0, 0.0, 0.0))
    best = _csc_lsl(m4, best)
    best = _csc_lsr(p4, best)
    thmb, rhomb, _ = _point(xb - s, yb - 1.0 + c)
    thmbr, rhombr, _ = _point(xb + s, -yb - 1.0 + c)
    m8 = m4 + _four(thmb, rhomb, thmbr, rhombr, phi)
    best = _ccc(m8, best)
    best = _cccc_a(p4, best)
    best = _cccc_b(p4, best)
    # CCSC: a fixed quarter arc, so nothing shorter than pi/2 can come from here.
    if best[0] > _HALF_PI:
        best = _ccsc_l(m8, best)
        thpb, rhopb, _ = _point(xb + s, yb - 1.0 - c)
        thpbr, rhopbr, _ = _point(xb - s, -yb - 1.0 - c)
        p8 = _four(thp, rhop, thpr, rhopr, phi) + _four(thpb, rhopb, thpbr, rhopbr, phi)
        best = _ccsc_r(p8, best)
    # Two fixed quarter arcs.
    if best[0] > _PI:
        best = _ccscc(p4, best)
    length, index, params = best
    return length, index, expand(GENERATORS[index], *params)

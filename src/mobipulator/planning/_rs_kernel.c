/*
 * Reeds-Shepp shortest-path lengths for a batch of queries, in C.
 *
 * The optional compiled backend of mobipulator.planning.reeds_shepp.path_lengths: the scalar
 * kernel reeds_shepp_words.best_candidate (lengths only) and the frame change of
 * reeds_shepp._local_goal, for many queries. The same 44 formula evaluations (all 48 words),
 * the same acceptance tolerance TOL = 1e-10 (units of r) on segment parameters, the same strict
 * domain tests, the same length sums, and the scalar kernel's one order-dependent rule (CCSCC
 * words count only where every other word is longer than pi).
 *
 * Unlike the scalar kernel it evaluates every word for every query, without branches (a word
 * that does not exist gets length infinity through a select), and uses its own branch-free
 * atan2, so that the compiler vectorises the loop over queries; see docs/reeds-shepp.md,
 * "Batch backends". The frame change uses the C library's cos, sin and remainder, as Python's
 * math module does. Lengths agree with the scalar `distance` to about 1e-15 relative (the
 * atan2 here is within about 2 ulp of the C library's); goals within about 1e-3 r of the start
 * are ill-conditioned and agree to about 1e-13 r.
 *
 * Python interface (no numpy C API: plain buffers of C doubles):
 *     path_lengths(q0, q1, radius, out) -> None
 * q0 and q1 hold n0 and n1 poses (x, y, theta) in m, m, rad as 3 * n0 and 3 * n1 contiguous
 * doubles; out is a writable buffer of n doubles; n0 and n1 are each n or 1 (one pose used for
 * every query). out[i] is the shortest length in m from pose i of q0 to pose i of q1. The
 * caller checks that poses are finite and radius is finite and > 0. The GIL is released while
 * the loop runs.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <string.h>

#define TOL 1e-10

/* The helpers must be inlined into the query loop for it to vectorise. */
#if defined(__GNUC__) || defined(__clang__)
#define INLINE static inline __attribute__((always_inline))
#else
#define INLINE static inline
#endif

static const double PI = 3.141592653589793;      /* math.pi */
static const double HALF_PI = 0.5 * 3.141592653589793;
static const double TWO_PI = 2.0 * 3.141592653589793;

/* Wrap an angle known to lie in [-3 pi, 3 pi] to [-pi, pi] with one add (rad). */
INLINE double wrap(double a)
{
    if (a > PI) {
        return a - TWO_PI;
    }
    if (a < -PI) {
        return a + TWO_PI;
    }
    return a;
}

/* atan2(eta, -xi) from th = atan2(eta, xi): the time-flipped point's polar angle. */
INLINE double flip(double th)
{
    return th >= 0.0 ? PI - th : -PI - th;
}

/*
 * atan2 with an error of about 2 ulp, branch-free so that the query loop vectorises (the C
 * library's atan2 is a call the compiler cannot vectorise and costs about 20 ns here).
 * Reduce to z = min(|x|, |y|) / max(|x|, |y|) in [0, 1]; above tan(pi/8), atan z = pi/4 +
 * atan((z - 1) / (z + 1)), with the ratio formed before the one division. On |w| <= tan(pi/8),
 * atan w = w + w s P(s), s = w^2, P a degree-10 Chebyshev fit (mpmath, relative error 3e-17
 * of P, 5e-18 of the result). Then the octant and quadrant, with pi/4, pi/2 and pi in two
 * parts, and the C library's signed-zero rules (atan2(+-0, -0) = +-pi, atan2(+-0, +0) = +-0).
 */
static const double ATAN_P[11] = {
    -1.9176887119062259e-2, 3.9231658295587191e-2, -5.0854497379402599e-2,
    5.8581489128022099e-2,  -6.664511447381948e-2, 7.6921831908260866e-2,
    -9.0909045781239019e-2, 1.1111111015256362e-1, -1.4285714284666543e-1,
    1.9999999999995521e-1,  -3.333333333333333e-1,
};
#define TAN_PI_8 0.41421356237309503
#define PI_4_HI 0.7853981633974483
#define PI_4_LO 3.061616997868383e-17
#define PI_2_HI 1.5707963267948966
#define PI_2_LO 6.123233995736766e-17
#define PI_HI 3.141592653589793
#define PI_LO 1.2246467991473532e-16

INLINE double atan2_(double y, double x)
{
    double ax = fabs(x), ay = fabs(y);
    int swap = ay > ax;
    double mx = swap ? ay : ax;
    double mn = swap ? ax : ay;
    int big = mn > TAN_PI_8 * mx;
    double num = big ? mn - mx : mn;
    double den = big ? mn + mx : mx;
    double w, s, p, a;
    den = den > 0.0 ? den : 1.0; /* (0, 0): w = 0 */
    w = num / den;
    s = w * w;
    p = ATAN_P[0];
    p = p * s + ATAN_P[1];
    p = p * s + ATAN_P[2];
    p = p * s + ATAN_P[3];
    p = p * s + ATAN_P[4];
    p = p * s + ATAN_P[5];
    p = p * s + ATAN_P[6];
    p = p * s + ATAN_P[7];
    p = p * s + ATAN_P[8];
    p = p * s + ATAN_P[9];
    p = p * s + ATAN_P[10];
    a = w + w * (s * p);
    a = big ? PI_4_HI + (a + PI_4_LO) : a;
    a = swap ? (PI_2_HI - a) + PI_2_LO : a;
    a = copysign(1.0, x) < 0.0 ? (PI_HI - a) + PI_LO : a;
    return copysign(a, y);
}

/* sqrt(1 - z^2) for 0 <= z <= 1, accurate near z = 1. */
INLINE double cosine_of(double z)
{
    return sqrt((1.0 - z) * (1.0 + z));
}

INLINE double min2(double a, double b)
{
    return b < a ? b : a;
}

/* Length if t >= -TOL and v passes its test (v >= -TOL if vpos, v <= TOL otherwise), else
 * infinity. Selects, not branches, so that the query loop vectorises. */
INLINE double word(double length, double t, double v, int vpos)
{
    length = t >= -TOL ? length : INFINITY;
    if (vpos) {
        return v >= -TOL ? length : INFINITY;
    }
    return v <= TOL ? length : INFINITY;
}

/*
 * The words, each evaluated at a formula point (angle th, heading h) and at its time flip
 * (angle flip(th), heading -h); each returns the shorter of the two lengths (units of r) or
 * infinity. Tests, tolerances and length sums as in reeds_shepp_words.best_candidate; the
 * callers apply the domain tests.
 */

/* 8.1 L+S+L+. */
INLINE double w81(double th, double rho, double h)
{
    double tf = flip(th);
    double v0 = wrap(h - th), v1 = wrap(-h - tf);
    return min2(word(fabs(th) + rho + fabs(v0), th, v0, 1),
                word(fabs(tf) + rho + fabs(v1), tf, v1, 1));
}

/* 8.2 L+S+R+ (u = sqrt(r2 - 4), beta = atan2(2, u), ulen = u) and 8.11 L+R-(pi/2)S-L-(pi/2)R+
 * (u = 4 - sqrt(r2 - 4), beta = atan2(4 - u, -2), ulen = -u; the caller adds pi). */
INLINE double w82(double th, double beta, double h, double ulen)
{
    double tf = flip(th);
    double t0 = wrap(th + beta), t1 = wrap(tf + beta);
    double v0 = wrap(t0 - h), v1 = wrap(t1 + h);
    return min2(word(fabs(t0) + ulen + fabs(v0), t0, v0, 1),
                word(fabs(t1) + ulen + fabs(v1), t1, v1, 1));
}

/* 8.3 L+R-L (u = -2 asin(rho / 4)); v is free. */
INLINE double w83(double th, double u, double h)
{
    double tf = flip(th);
    double t0 = wrap(th + 0.5 * u + PI), t1 = wrap(tf + 0.5 * u + PI);
    double v0 = wrap(h - t0 + u), v1 = wrap(-h - t1 + u);
    return min2(word(fabs(t0) - u + fabs(v0), t0, 0.0, 1),
                word(fabs(t1) - u + fabs(v1), t1, 0.0, 1));
}

/* 8.7 L+R+u L-u R- (u = acos(cos u), alpha: the angle of (8.5)). */
INLINE double w87(double th, double u, double alpha, double h)
{
    double tf = flip(th);
    double t0 = wrap(th + alpha), t1 = wrap(tf + alpha);
    double v0 = wrap(t0 - 2.0 * u - h), v1 = wrap(t1 - 2.0 * u + h);
    return min2(word(fabs(t0) + 2.0 * u + fabs(v0), t0, v0, 0),
                word(fabs(t1) + 2.0 * u + fabs(v1), t1, v1, 0));
}

/* 8.8 L+R-u L-u R+ (u = -acos(cos u)). */
INLINE double w88(double th, double u, double beta, double h)
{
    double tf = flip(th);
    double t0 = wrap(th + beta), t1 = wrap(tf + beta);
    double v0 = wrap(t0 - h), v1 = wrap(t1 + h);
    return min2(word(fabs(t0) - 2.0 * u + fabs(v0), t0, v0, 1),
                word(fabs(t1) - 2.0 * u + fabs(v1), t1, v1, 1));
}

/* 8.9 L+R-(pi/2)S-L- (u = 2 - sqrt(rho^2 - 4), beta = atan2(sqrt(rho^2 - 4), -2)). */
INLINE double w89(double th, double u, double beta, double h)
{
    double tf = flip(th);
    double t0 = wrap(th + beta), t1 = wrap(tf + beta);
    double v0 = wrap(h - HALF_PI - t0), v1 = wrap(-h - HALF_PI - t1);
    return min2(word(fabs(t0) + fabs(u) + fabs(v0) + HALF_PI, t0, v0, 0),
                word(fabs(t1) + fabs(u) + fabs(v1) + HALF_PI, t1, v1, 0));
}

/* 8.10 L+R-(pi/2)S-R- (u = 2 - rho). */
INLINE double w810(double th, double u, double h)
{
    double tf = flip(th);
    double t0 = wrap(th + HALF_PI), t1 = wrap(tf + HALF_PI);
    double v0 = wrap(t0 + HALF_PI - h), v1 = wrap(t1 + HALF_PI + h);
    return min2(word(fabs(t0) + fabs(u) + fabs(v0) + HALF_PI, t0, v0, 0),
                word(fabs(t1) + fabs(u) + fabs(v1) + HALF_PI, t1, v1, 0));
}

/* 8.10 with its domain test rho >= 2 - TOL. */
INLINE double w810_at(double th, double rho, double h)
{
    return rho >= 2.0 - TOL ? w810(th, 2.0 - rho, h) : INFINITY;
}

/* The "p" formulas at one point: 8.2, 8.7, 8.8, 8.10; 8.11 into *w811. */
INLINE double p_words(double th, double r2, double rho, double h, double *w811)
{
    double best, cu, cc, su, u, c2u, a, b, alpha;
    /* 8.2 and 8.11 share q = sqrt(r2 - 4) and its angle: 8.2's atan2(2, q) = pi/2 -
     * atan2(q, 2), 8.11's atan2(4 - u, -2) = atan2(q, -2) = pi - atan2(q, 2). */
    double q = sqrt(r2 >= 4.0 ? r2 - 4.0 : 0.0);
    double aq = atan2_(q, 2.0);
    double u11 = 4.0 - q;
    best = r2 >= 4.0 ? w82(th, HALF_PI - aq, h, q) : INFINITY;
    *w811 = r2 >= 4.0 && u11 <= TOL ? w82(th, PI - aq, h, -u11) + PI : INFINITY;
    /* 8.7: cos u = (2 + rho) / 4 <= 1. */
    cu = 0.25 * (2.0 + rho);
    cc = cu <= 1.0 ? cu : 1.0;
    su = cosine_of(cc);
    u = atan2_(su, cc);
    c2u = 2.0 * cc * cc - 1.0;
    a = su - 2.0 * su * cc;
    b = cc - c2u - 1.0;
    alpha = atan2_(-b, a) + (2.0 * (c2u - 2.0 * cc) + 3.0 < 0.0 ? PI : 0.0);
    best = min2(best, cu <= 1.0 ? w87(th, u, alpha, h) : INFINITY);
    /* 8.8: cos u = (20 - r2) / 16 in [0, 1], u <= 0. */
    cu = (20.0 - r2) / 16.0;
    cc = cu >= 0.0 && cu <= 1.0 ? cu : 1.0;
    su = -cosine_of(cc);
    u = -atan2_(-su, cc);
    best = min2(best, cu >= 0.0 && cu <= 1.0 ? w88(th, u, atan2_(2.0 - cc, su), h) : INFINITY);
    return min2(best, w810_at(th, rho, h));
}

/* The "m" formulas at one point: 8.1 (unless no81), 8.3 and 8.9. */
INLINE double m_words(double th, double rho, double h, int no81)
{
    double best = no81 ? INFINITY : w81(th, rho, h);
    /* 8.3: rho <= 4, u = -2 asin(rho / 4). */
    double z = rho <= 4.0 ? 0.25 * rho : 1.0;
    double u3 = -2.0 * atan2_(z, cosine_of(z));
    /* 8.9: rho >= 2 - TOL, r = sqrt(rho^2 - 4), atan2(r, -2) = pi - atan2(r, 2). */
    double r = sqrt(rho * rho - 4.0 > 0.0 ? rho * rho - 4.0 : 0.0);
    best = min2(best, rho <= 4.0 ? w83(th, u3, h) : INFINITY);
    return min2(best, rho >= 2.0 - TOL ? w89(th, 2.0 - r, PI - atan2_(r, 2.0), h) : INFINITY);
}

/* The shortest length (units of r) for n goals (x, y, phi) in the start frame in units of r,
 * phi in [-pi, pi], with s = sin phi and c = cos phi: reeds_shepp_words.best_candidate. */
/* One copy of the query loop per vector width, chosen when the module loads (GCC's function
 * multi-versioning; 8, 4 or 2 queries per instruction with AVX-512, AVX2 or the SSE2 every
 * x86-64 has). The copies run the same operations in the same order, so they return the same
 * bits. */
#ifndef VECTOR_CLONES
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__)
#define VECTOR_CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#else
#define VECTOR_CLONES
#endif
#endif

VECTOR_CLONES
static void best_lengths(const double *restrict X, const double *restrict Y,
                         const double *restrict PHI, const double *restrict S,
                         const double *restrict C, double *restrict out, Py_ssize_t n)
{
    Py_ssize_t j;
    for (j = 0; j < n; j++) {
        double x = X[j], y = Y[j], phi = PHI[j], s = S[j], c = C[j];
        double xb = x * c + y * s;
        double yb = x * s - y * c;
        double best, w11a, w11b, xi, eta, r2;
        /* "m" points: xi = x - sin, eta = y - 1 + cos (8.1, 8.3, 8.9); "p" points: xi = x +
         * sin, eta = y - 1 - cos (8.2, 8.7, 8.8, 8.10, 8.11); reflected points (heading -phi)
         * and the backwards pose xb, yb (8.3, 8.9, 8.10 only). */
#define POINT(XI, ETA)                                                                         \
    xi = (XI);                                                                                 \
    eta = (ETA);                                                                               \
    r2 = xi * xi + eta * eta
        POINT(x - s, y - 1.0 + c);
        best = m_words(atan2_(eta, xi), sqrt(r2), phi, 0);
        POINT(x + s, -y - 1.0 + c);
        best = min2(best, m_words(atan2_(eta, xi), sqrt(r2), -phi, 0));
        POINT(xb - s, yb - 1.0 + c);
        best = min2(best, m_words(atan2_(eta, xi), sqrt(r2), phi, 1));
        POINT(xb + s, -yb - 1.0 + c);
        best = min2(best, m_words(atan2_(eta, xi), sqrt(r2), -phi, 1));
        POINT(x + s, y - 1.0 - c);
        best = min2(best, p_words(atan2_(eta, xi), r2, sqrt(r2), phi, &w11a));
        POINT(x - s, -y - 1.0 - c);
        best = min2(best, p_words(atan2_(eta, xi), r2, sqrt(r2), -phi, &w11b));
        POINT(xb + s, yb - 1.0 - c);
        best = min2(best, w810_at(atan2_(eta, xi), sqrt(r2), phi));
        POINT(xb - s, -yb - 1.0 - c);
        best = min2(best, w810_at(atan2_(eta, xi), sqrt(r2), -phi));
#undef POINT
        /* CCSCC only where every other word is longer than pi: the scalar kernel's rule (a
         * CCSCC word may be up to TOL shorter than pi, so it is a rule, not a bound). */
        out[j] = best > PI ? min2(best, min2(w11a, w11b)) : best;
    }
}

#define BLOCK 256

/* Lengths in m from q0[i * s0] to q1[i * s1] (poses x, y, theta; s0, s1 = 3 or 0), i < n. The
 * frame change is reeds_shepp._local_goal's, with the C library's cos, sin and remainder. */
static void path_lengths(const double *q0, Py_ssize_t s0, const double *q1, Py_ssize_t s1,
                         double r, double *out, Py_ssize_t n)
{
    double x[BLOCK], y[BLOCK], phi[BLOCK], sp[BLOCK], cp[BLOCK];
    Py_ssize_t i0, j, m;
    for (i0 = 0; i0 < n; i0 += BLOCK) {
        m = n - i0 < BLOCK ? n - i0 : BLOCK;
        for (j = 0; j < m; j++) {
            const double *a = q0 + (i0 + j) * s0;
            const double *b = q1 + (i0 + j) * s1;
            double dx = b[0] - a[0];
            double dy = b[1] - a[1];
            double c = cos(a[2]);
            double s = sin(a[2]);
            x[j] = (c * dx + s * dy) / r;
            y[j] = (c * dy - s * dx) / r;
            phi[j] = remainder(b[2] - a[2], TWO_PI);
            sp[j] = sin(phi[j]);
            cp[j] = cos(phi[j]);
        }
        best_lengths(x, y, phi, sp, cp, out + i0, m);
        for (j = 0; j < m; j++) {
            out[i0 + j] *= r;
        }
    }
}

/*
 * Scalar candidates: a port of reeds_shepp_words.generator_params (the eight base formulas with
 * the C library's math, as Python's math module calls it, the time-flip, reflection and
 * backwards transforms, and expand) for one query, for the search's analytic expansion: the
 * first shortest candidate and the first cheapest under reversing and cusp weights, with their
 * parameters. Used through reeds_shepp.shortest_and_cheapest.
 */
static double mod2pi(double a)
{
    double v = fmod(a, TWO_PI);
    if (v < -PI) {
        v += TWO_PI;
    } else if (v > PI) {
        v -= TWO_PI;
    }
    return v;
}

static void tau_omega(double u, double v, double xi, double eta, double phi, double *tau,
                      double *omega)
{
    double delta = mod2pi(u - v);
    double a = sin(u) - sin(delta);
    double b = cos(u) - cos(delta) - 1.0;
    double t1 = atan2(eta * a - xi * b, xi * a + eta * b);
    double t2 = 2.0 * (cos(delta) - cos(v) - cos(u)) + 3.0;
    *tau = t2 < 0.0 ? mod2pi(t1 + PI) : mod2pi(t1);
    *omega = mod2pi(*tau - u + v - phi);
}

/* The base formulas: 1 and (t, u, v) in p when the word exists. */
static int f81(double x, double y, double phi, double s, double c, double *p)
{
    double xi = x - s, eta = y - 1.0 + c;
    double t = atan2(eta, xi);
    if (t >= -TOL) {
        double v = mod2pi(phi - t);
        if (v >= -TOL) {
            p[0] = t;
            p[1] = sqrt(xi * xi + eta * eta);
            p[2] = v;
            return 1;
        }
    }
    return 0;
}

static int f82(double x, double y, double phi, double s, double c, double *p)
{
    double xi = x + s, eta = y - 1.0 - c;
    double u1 = xi * xi + eta * eta;
    if (u1 >= 4.0) {
        double u = sqrt(u1 - 4.0);
        double t = mod2pi(atan2(eta, xi) + atan2(2.0, u));
        double v = mod2pi(t - phi);
        if (t >= -TOL && v >= -TOL) {
            p[0] = t;
            p[1] = u;
            p[2] = v;
            return 1;
        }
    }
    return 0;
}

static int f83(double x, double y, double phi, double s, double c, double *p)
{
    double xi = x - s, eta = y - 1.0 + c;
    double u1 = sqrt(xi * xi + eta * eta);
    if (u1 <= 4.0) {
        double q = 0.25 * u1 < 1.0 ? 0.25 * u1 : 1.0;
        double u = -2.0 * asin(q);
        double t = mod2pi(atan2(eta, xi) + 0.5 * u + PI);
        if (t >= -TOL && u <= TOL) {
            p[0] = t;
            p[1] = u;
            p[2] = mod2pi(phi - t + u);
            return 1;
        }
    }
    return 0;
}

static int f87(double x, double y, double phi, double s, double c, double *p)
{
    double xi = x + s, eta = y - 1.0 - c;
    double rho = 0.25 * (2.0 + sqrt(xi * xi + eta * eta));
    if (rho <= 1.0) {
        double u = acos(rho), t, v;
        tau_omega(u, -u, xi, eta, phi, &t, &v);
        if (t >= -TOL && v <= TOL) {
            p[0] = t;
            p[1] = u;
            p[2] = v;
            return 1;
        }
    }
    return 0;
}

static int f88(double x, double y, double phi, double s, double c, double *p)
{
    double xi = x + s, eta = y - 1.0 - c;
    double rho = (20.0 - xi * xi - eta * eta) / 16.0;
    if (0.0 <= rho && rho <= 1.0) {
        double u = -acos(rho), t, v;
        if (u >= -HALF_PI - TOL) {
            tau_omega(u, u, xi, eta, phi, &t, &v);
            if (t >= -TOL && v >= -TOL) {
                p[0] = t;
                p[1] = u;
                p[2] = v;
                return 1;
            }
        }
    }
    return 0;
}

static int f89(double x, double y, double phi, double s, double c, double *p)
{
    double xi = x - s, eta = y - 1.0 + c;
    double rho = sqrt(xi * xi + eta * eta);
    if (rho >= 2.0 - TOL) {
        double r2 = rho * rho - 4.0;
        double r = sqrt(r2 > 0.0 ? r2 : 0.0);
        double u = 2.0 - r;
        double t = mod2pi(atan2(eta, xi) + atan2(r, -2.0));
        double v = mod2pi(phi - HALF_PI - t);
        if (t >= -TOL && u <= TOL && v <= TOL) {
            p[0] = t;
            p[1] = u;
            p[2] = v;
            return 1;
        }
    }
    return 0;
}

static int f810(double x, double y, double phi, double s, double c, double *p)
{
    double xi = x + s, eta = y - 1.0 - c;
    double rho = sqrt(xi * xi + eta * eta);
    if (rho >= 2.0 - TOL) {
        double t = atan2(xi, -eta);
        double u = 2.0 - rho;
        double v = mod2pi(t + HALF_PI - phi);
        if (t >= -TOL && u <= TOL && v <= TOL) {
            p[0] = t;
            p[1] = u;
            p[2] = v;
            return 1;
        }
    }
    return 0;
}

static int f811(double x, double y, double phi, double s, double c, double *p)
{
    double xi = x + s, eta = y - 1.0 - c;
    double rho2 = xi * xi + eta * eta;
    if (rho2 >= 4.0) {
        double u = 4.0 - sqrt(rho2 - 4.0);
        if (u <= TOL) {
            double t = mod2pi(atan2((4.0 - u) * xi - 2.0 * eta, -2.0 * xi + (u - 4.0) * eta));
            double v = mod2pi(t - phi);
            if (t >= -TOL && v >= -TOL) {
                p[0] = t;
                p[1] = u;
                p[2] = v;
                return 1;
            }
        }
    }
    return 0;
}

typedef int (*base_formula)(double, double, double, double, double, double *);

/* The bases of reeds_shepp_words._build_generators, in order: formula, pattern (0 "tuv",
 * 1 "tu-uv", 2 "tuuv", 3 "t-h-uv", 4 "t-h-u-h-v"), whether it has a backwards variant. */
static const struct {
    base_formula f;
    int pattern;
    int backwards;
} BASES[8] = {
    {f81, 0, 0}, {f82, 0, 0}, {f83, 0, 1}, {f87, 1, 0},
    {f88, 2, 0}, {f89, 3, 1}, {f810, 3, 1}, {f811, 4, 0},
};

#define N_GEN 44

/* Segment parameters (units of r) of every generator in GENERATORS order: n[i] of them in
 * seg[i] (0 where the word does not exist). */
static void all_candidates(double x, double y, double phi, double seg[N_GEN][5], int n[N_GEN])
{
    int g = 0, k, b, back, refl, tf;
    for (k = 0; k < 8; k++) {
        for (back = 0; back <= BASES[k].backwards; back++) {
            for (refl = 0; refl <= 1; refl++) {
                for (tf = 0; tf <= 1; tf++) {
                    double xx = x, yy = y, ph = phi, q[3], t, u, v, h = -HALF_PI;
                    if (back) {
                        double c0 = cos(phi), s0 = sin(phi);
                        xx = x * c0 + y * s0;
                        yy = x * s0 - y * c0;
                    }
                    if (tf) {
                        xx = -xx;
                        ph = -ph;
                    }
                    if (refl) {
                        yy = -yy;
                        ph = -ph;
                    }
                    n[g] = 0;
                    if (BASES[k].f(xx, yy, ph, sin(ph), cos(ph), q)) {
                        double out[5];
                        int m;
                        t = q[0];
                        u = q[1];
                        v = q[2];
                        if (tf) {
                            t = -t;
                            u = -u;
                            v = -v;
                            h = HALF_PI;
                        }
                        switch (BASES[k].pattern) {
                        case 0:
                            m = 3;
                            out[0] = t, out[1] = u, out[2] = v;
                            break;
                        case 1:
                            m = 4;
                            out[0] = t, out[1] = u, out[2] = -u, out[3] = v;
                            break;
                        case 2:
                            m = 4;
                            out[0] = t, out[1] = u, out[2] = u, out[3] = v;
                            break;
                        case 3:
                            m = 4;
                            out[0] = t, out[1] = h, out[2] = u, out[3] = v;
                            break;
                        default:
                            m = 5;
                            out[0] = t, out[1] = h, out[2] = u, out[3] = h, out[4] = v;
                        }
                        for (b = 0; b < m; b++) {
                            seg[g][b] = back ? out[m - 1 - b] : out[b];
                        }
                        n[g] = m;
                    }
                    g++;
                }
            }
        }
    }
}

static PyObject *params_tuple(const double *p, int m)
{
    PyObject *t = PyTuple_New(m);
    int i;
    if (t == NULL) {
        return NULL;
    }
    for (i = 0; i < m; i++) {
        PyObject *v = PyFloat_FromDouble(p[i]);
        if (v == NULL) {
            Py_DECREF(t);
            return NULL;
        }
        PyTuple_SET_ITEM(t, i, v);
    }
    return t;
}

/* shortest_and_cheapest(x, y, phi, reverse_weight, cusp_weight, gear_tol) -> (i, params, j,
 * params): the first candidate of least length and the first of least cost (length +
 * reverse_weight * reversing length + cusp_weight * cusps, a cusp a change of gear between
 * segments longer than gear_tol), all in units of r. */
static void best_two(double x, double y, double phi, double w_rev, double w_cusp,
                     double gear_tol, double seg[N_GEN][5], int n[N_GEN], int *best_out,
                     int *cheap_out)
{
    int i, k, best_i = -1, cheap_i = -1;
    double best = INFINITY, cheap = INFINITY;
    all_candidates(x, y, phi, seg, n);
    for (i = 0; i < N_GEN; i++) {
        double len = 0.0, rev = 0.0, last = 0.0;
        int cusps = 0;
        if (n[i] == 0) {
            continue;
        }
        for (k = 0; k < n[i]; k++) {
            double v = seg[i][k];
            len += fabs(v);
            if (v < 0.0) {
                rev -= v;
            }
            if (fabs(v) > gear_tol) {
                if (last * v < 0.0) {
                    cusps++;
                }
                last = v;
            }
        }
        if (len < best) {
            best = len;
            best_i = i;
        }
        double cost = len + w_rev * rev + w_cusp * cusps;
        if (cost < cheap) {
            cheap = cost;
            cheap_i = i;
        }
    }
    *best_out = best_i;
    *cheap_out = cheap_i;
}

static PyObject *py_shortest_and_cheapest(PyObject *self, PyObject *args)
{
    double x, y, phi, w_rev, w_cusp, gear_tol;
    double seg[N_GEN][5];
    int n[N_GEN], best_i, cheap_i;
    (void)self;
    if (!PyArg_ParseTuple(args, "dddddd:shortest_and_cheapest", &x, &y, &phi, &w_rev, &w_cusp,
                          &gear_tol)) {
        return NULL;
    }
    best_two(x, y, phi, w_rev, w_cusp, gear_tol, seg, n, &best_i, &cheap_i);
    if (best_i < 0) {
        PyErr_SetString(PyExc_ValueError, "shortest_and_cheapest: no word reaches the goal");
        return NULL;
    }
    PyObject *a = params_tuple(seg[best_i], n[best_i]);
    PyObject *b = a == NULL ? NULL : params_tuple(seg[cheap_i], n[cheap_i]);
    if (b == NULL) {
        Py_XDECREF(a);
        return NULL;
    }
    return Py_BuildValue("(iNiN)", best_i, a, cheap_i, b);
}

/* Parameters in units of r scaled to m (v * r, as reeds_shepp.shortest_and_cheapest_words). */
static PyObject *metres_tuple(const double *p, int m, double r)
{
    double v[5];
    int k;
    for (k = 0; k < m; k++) {
        v[k] = p[k] * r;
    }
    return params_tuple(v, m);
}

/* words(x0, y0, th0, x1, y1, th1, radius, cusp_cost, gear_tol) -> (i, lengths, j, lengths):
 * reeds_shepp.shortest_and_cheapest_words from rear-axle pose 0 to pose 1 (m, m, rad) with no
 * reversing weight: the local goal of reeds_shepp._local_goal (the C library's cos, sin and
 * remainder, as Python's math module), then shortest_and_cheapest's candidates with the cusp
 * weight cusp_cost / radius; the signed lengths in m. The caller checks its inputs. */
static PyObject *py_words(PyObject *self, PyObject *args)
{
    double x0, y0, th0, x1, y1, th1, r, cusp, gear_tol;
    double seg[N_GEN][5];
    int n[N_GEN], best_i, cheap_i;
    (void)self;
    if (!PyArg_ParseTuple(args, "ddddddddd:words", &x0, &y0, &th0, &x1, &y1, &th1, &r, &cusp,
                          &gear_tol)) {
        return NULL;
    }
    double dx = x1 - x0, dy = y1 - y0, c = cos(th0), s = sin(th0);
    double x = (c * dx + s * dy) / r, y = (c * dy - s * dx) / r;
    best_two(x, y, remainder(th1 - th0, TWO_PI), 0.0, cusp / r, gear_tol, seg, n, &best_i,
             &cheap_i);
    if (best_i < 0) {
        PyErr_SetString(PyExc_ValueError, "words: no word reaches the goal");
        return NULL;
    }
    PyObject *a = metres_tuple(seg[best_i], n[best_i], r);
    PyObject *b = a == NULL ? NULL : metres_tuple(seg[cheap_i], n[cheap_i], r);
    if (b == NULL) {
        Py_XDECREF(a);
        return NULL;
    }
    return Py_BuildValue("(iNiN)", best_i, a, cheap_i, b);
}

/* A C-contiguous buffer of doubles; its length in doubles in *n. */
static int get_doubles(PyObject *obj, Py_buffer *view, int writable, const char *name,
                       Py_ssize_t *n)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) != 0) {
        return -1;
    }
    /* numpy exports float64 as "<d" (little-endian machines); struct-style "d", "@d", "=d"
     * are native too. */
    const char *f = view->format != NULL ? view->format : "B";
    const char *native = PY_LITTLE_ENDIAN ? "<d" : ">d";
    if (view->itemsize != (Py_ssize_t)sizeof(double) ||
        !(strcmp(f, "d") == 0 || strcmp(f, "@d") == 0 || strcmp(f, "=d") == 0 ||
          strcmp(f, native) == 0)) {
        PyErr_Format(PyExc_TypeError,
                     "%s: expected a contiguous buffer of native float64, got format '%s' "
                     "with item size %zd", name, f, view->itemsize);
        PyBuffer_Release(view);
        return -1;
    }
    *n = view->len / (Py_ssize_t)sizeof(double);
    return 0;
}

static PyObject *py_path_lengths(PyObject *self, PyObject *args)
{
    PyObject *o0, *o1, *oout;
    double r;
    Py_buffer b0, b1, bout;
    Py_ssize_t n0, n1, n;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOdO:path_lengths", &o0, &o1, &r, &oout)) {
        return NULL;
    }
    if (get_doubles(o0, &b0, 0, "q0", &n0) != 0) {
        return NULL;
    }
    if (get_doubles(o1, &b1, 0, "q1", &n1) != 0) {
        PyBuffer_Release(&b0);
        return NULL;
    }
    if (get_doubles(oout, &bout, 1, "out", &n) != 0) {
        PyBuffer_Release(&b0);
        PyBuffer_Release(&b1);
        return NULL;
    }
    if (n0 % 3 != 0 || n1 % 3 != 0 || !(n0 / 3 == n || n0 == 3) || !(n1 / 3 == n || n1 == 3) ||
        !(r > 0.0)) {
        PyErr_Format(PyExc_ValueError,
                     "path_lengths: q0 and q1 must hold n or 1 poses of 3 doubles for out of n = "
                     "%zd doubles, and radius must be > 0 (got %zd and %zd doubles, radius %g)",
                     n, n0, n1, r);
        PyBuffer_Release(&b0);
        PyBuffer_Release(&b1);
        PyBuffer_Release(&bout);
        return NULL;
    }
    Py_BEGIN_ALLOW_THREADS
    path_lengths((const double *)b0.buf, n0 == 3 ? 0 : 3, (const double *)b1.buf,
                 n1 == 3 ? 0 : 3, r, (double *)bout.buf, n);
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&b0);
    PyBuffer_Release(&b1);
    PyBuffer_Release(&bout);
    Py_RETURN_NONE;
}

/* A C-contiguous buffer of 8-byte integers (numpy's intp on 64-bit machines); its length in
 * items in *n. */
static int get_intp(PyObject *obj, Py_buffer *view, int writable, const char *name,
                    Py_ssize_t *n)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) != 0) {
        return -1;
    }
    const char *f = view->format != NULL ? view->format : "B";
    if (f[0] == '<' || f[0] == '@' || f[0] == '=') {
        f++;
    }
    if (view->itemsize != 8 || !(strcmp(f, "l") == 0 || strcmp(f, "q") == 0 ||
                                 strcmp(f, "n") == 0)) {
        PyErr_Format(PyExc_TypeError, "%s: expected a contiguous buffer of int64, got format "
                     "'%s' with item size %zd", name, view->format, view->itemsize);
        PyBuffer_Release(view);
        return -1;
    }
    *n = view->len / 8;
    return 0;
}

/*
 * The search's heuristic (search._Run.heuristic) for n states and m goal grasps: the rear-axle
 * pose of each robot pose (primitives.rear_axle_pose's arithmetic: x + c * -a - s * 0.0, ...),
 * the Reeds-Shepp lengths to every goal's rear-axle pose (the same path_lengths as above, on the
 * same n * m pairs in the same order), H[i, j] = hcost[ks[i], j] + cost_per_m * L[i, j], its row
 * minimum and each row's indices sorted by H, stably (numpy's argsort(kind="stable")). L is
 * scratch of n * m doubles, Q of 6 * n * m.
 */
static void heuristic(const double *T, const Py_ssize_t *ks, Py_ssize_t n, double a,
                      const double *G, Py_ssize_t m, const double *hc, double r, double cpm,
                      double *hmin, Py_ssize_t *order, double *L, double *Q)
{
    Py_ssize_t i, j, p;
    double *Q0 = Q, *Q1 = Q + 3 * n * m;
    for (i = 0; i < n; i++) {
        double c = cos(T[3 * i + 2]), s = sin(T[3 * i + 2]);
        double qx = T[3 * i] + c * -a - s * 0.0;
        double qy = T[3 * i + 1] + s * -a + c * 0.0;
        double qt = T[3 * i + 2] + 0.0;
        for (j = 0; j < m; j++) {
            double *q0 = Q0 + 3 * (i * m + j), *q1 = Q1 + 3 * (i * m + j);
            q0[0] = qx;
            q0[1] = qy;
            q0[2] = qt;
            q1[0] = G[3 * j];
            q1[1] = G[3 * j + 1];
            q1[2] = G[3 * j + 2];
        }
    }
    path_lengths(Q0, 3, Q1, 3, r, L, n * m);
    for (i = 0; i < n; i++) {
        double *h = L + i * m;
        Py_ssize_t *o = order + i * m;
        const double *row = hc + ks[i] * m;
        double lo = INFINITY;
        for (j = 0; j < m; j++) {
            h[j] = row[j] + cpm * h[j];
            if (isnan(h[j])) {
                lo = NAN; /* numpy's min propagates NaN (none arise: hcost is finite or inf) */
            } else if (h[j] < lo) {
                lo = h[j];
            }
        }
        hmin[i] = lo;
        /* Insertion sort: stable, and m is a handful of goal grasps. */
        for (j = 0; j < m; j++) {
            for (p = j; p > 0 && h[o[p - 1]] > h[j]; p--) {
                o[p] = o[p - 1];
            }
            o[p] = j;
        }
    }
}

/* heuristic(T, ks, a, goal_q, hcost, radius, cost_per_m, hmin, order) -> None */
static PyObject *py_heuristic(PyObject *self, PyObject *args)
{
    PyObject *oT, *oks, *oG, *ohc, *ohmin, *oorder;
    double a, r, cpm;
    Py_buffer bT, bks, bG, bhc, bhmin, border;
    Py_ssize_t nT, nks, nG, nhc, nhmin, norder, i;
    PyObject *ret = NULL;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOdOOddOO:heuristic", &oT, &oks, &a, &oG, &ohc, &r, &cpm,
                          &ohmin, &oorder)) {
        return NULL;
    }
    if (get_doubles(oT, &bT, 0, "T", &nT) != 0) {
        return NULL;
    }
    if (get_intp(oks, &bks, 0, "ks", &nks) != 0) {
        goto release_T;
    }
    if (get_doubles(oG, &bG, 0, "goal_q", &nG) != 0) {
        goto release_ks;
    }
    if (get_doubles(ohc, &bhc, 0, "hcost", &nhc) != 0) {
        goto release_G;
    }
    if (get_doubles(ohmin, &bhmin, 1, "hmin", &nhmin) != 0) {
        goto release_hc;
    }
    if (get_intp(oorder, &border, 1, "order", &norder) != 0) {
        goto release_hmin;
    }
    Py_ssize_t n = nks, m = nG / 3;
    int ok = nT == 3 * n && nG % 3 == 0 && m > 0 && nhmin == n && norder == n * m &&
             nhc % m == 0 && r > 0.0;
    for (i = 0; ok && i < n; i++) {
        Py_ssize_t k = ((const Py_ssize_t *)bks.buf)[i];
        ok = k >= 0 && k < nhc / m;
    }
    if (!ok) {
        PyErr_Format(PyExc_ValueError,
                     "heuristic: T must hold 3 doubles per entry of ks (%zd), goal_q 3 per goal, "
                     "hcost a row of one double per goal for every shape node named in ks, hmin "
                     "n and order n * m items, radius > 0 (got %zd, %zd, %zd, %zd, %zd; r = %g)",
                     n, nT, nG, nhc, nhmin, norder, r);
        goto release_all;
    }
    double *scratch = PyMem_Malloc(sizeof(double) * (7 * (size_t)n * (size_t)m + 1));
    if (scratch == NULL) {
        PyErr_NoMemory();
        goto release_all;
    }
    heuristic((const double *)bT.buf, (const Py_ssize_t *)bks.buf, n, a, (const double *)bG.buf,
              m, (const double *)bhc.buf, r, cpm, (double *)bhmin.buf,
              (Py_ssize_t *)border.buf, scratch, scratch + n * m);
    PyMem_Free(scratch);
    Py_INCREF(Py_None);
    ret = Py_None;
release_all:
    PyBuffer_Release(&border);
release_hmin:
    PyBuffer_Release(&bhmin);
release_hc:
    PyBuffer_Release(&bhc);
release_G:
    PyBuffer_Release(&bG);
release_ks:
    PyBuffer_Release(&bks);
release_T:
    PyBuffer_Release(&bT);
    return ret;
}

static PyMethodDef methods[] = {
    {"path_lengths", py_path_lengths, METH_VARARGS,
     "path_lengths(q0, q1, radius, out) -> None\n\n"
     "Shortest Reeds-Shepp lengths in m from the poses in q0 to those in q1 (buffers of 3 * n\n"
     "or 3 float64: x, y, theta in m, m, rad; one pose is used for every query), written into\n"
     "out (a writable buffer of n float64). Poses must be finite and radius (m) > 0."},
    {"shortest_and_cheapest", py_shortest_and_cheapest, METH_VARARGS,
     "shortest_and_cheapest(x, y, phi, reverse_weight, cusp_weight, gear_tol) -> tuple\n\n"
     "For the goal (x, y, phi) in the start frame in units of r: (index, parameters) of the\n"
     "first shortest candidate word and of the first cheapest one under the weights."},
    {"words", py_words, METH_VARARGS,
     "words(x0, y0, th0, x1, y1, th1, radius, cusp_cost, gear_tol) -> tuple\n\n"
     "(index, signed lengths in m) of the first shortest and the first cheapest candidate word\n"
     "from pose 0 to pose 1 (m, m, rad), the cheapest under cusp_cost m per cusp."},
    {"heuristic", py_heuristic, METH_VARARGS,
     "heuristic(T, ks, a, goal_q, hcost, radius, cost_per_m, hmin, order) -> None\n\n"
     "The search planner's cost-to-go for n robot poses T (3 * n float64) on shape nodes ks\n"
     "(n int64): rear-axle poses (axle a m behind), Reeds-Shepp lengths to the m goal rear-axle\n"
     "poses goal_q, H = hcost[ks] + cost_per_m * lengths (hcost: rows of m float64 per shape\n"
     "node); writes each row's minimum into hmin (n float64) and its stable argsort into order\n"
     "(n * m int64)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_rs_kernel",
    "Reeds-Shepp batch lengths in C: the compiled backend of reeds_shepp.path_lengths.", -1,
    methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__rs_kernel(void)
{
    PyObject *m = PyModule_Create(&module);
    if (m == NULL) {
        return NULL;
    }
    /* The acceptance tolerance, so the Python side can check it matches its own. */
    PyObject *tol = PyFloat_FromDouble(TOL);
    if (tol == NULL || PyModule_AddObjectRef(m, "TOL", tol) != 0) {
        Py_XDECREF(tol);
        Py_DECREF(m);
        return NULL;
    }
    Py_DECREF(tol);
    return m;
}

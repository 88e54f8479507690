/*
 * Certified motion checks in C: the compiled backend of
 * mobipulator.planning.motion_check.MotionChecker.
 *
 * The numpy checker spends most of its time in numpy's per-call overhead (a clearance row of a
 * few dozen numbers is a few hundred small array operations). This kernel does the same work
 * per sample in scalar C: the clearances of mobipulator.constraints.clearance_matrix, with the
 * same formulas in the same order (mobipulator.geometry: inside_box, rectangle_corners,
 * rectangle_clearance with its vertex-edge distances, even-odd test and edge-crossing depth),
 * and the certified interval test of motion_check (every column c0 + c1 >= V dt + eps between
 * consecutive samples, else bisection, at most `levels` times). It is exact where the numpy
 * checker uses a broad-phase lower bound: the obstacle columns are the exact minimum over the
 * obstacles, an obstacle skipped only when the rectangle is clear of its bounding circle by no
 * less than the minimum found so far. In check, a column is exact only where it is below a cap
 * a little above the segment's sample step V dt (check_segment says why that changes no answer):
 * obstacles farther than that are not computed.
 *
 * Python interface (no numpy C API: plain buffers of C doubles, as in _rs_kernel.c):
 *     clearances(world, obstacles, T, S, out) -> None
 *     check(world, obstacles, owner, T0, S0, W, dur, modes, resolution, certify, coarse,
 *           levels, eps, ok, exact=False) -> int (states evaluated)
 *     analytic(...) -> int, compose(T, B, out) -> None, cells(T, xy, n_heading, out) -> None
 *           (the search's analytic expansion, children's poses and closed-set cells)
 * world: the WORLD_LEN doubles laid out as the P_* indices below. obstacles: [count, then per
 * obstacle: vertex count K, centre x, centre y, bounding radius, K vertices (x, y)]. T, S: n
 * poses (x, y, theta) of the robot over the desk and over the sheet; out: n * 11 doubles (the
 * columns of CONSTRAINTS; shape-only worlds fill the first 4 and set the rest to +inf).
 * check: segments j = 0..m-1 belong to candidate owner[j] (non-decreasing, as doubles); the
 * first segment of a candidate starts at T0[owner], S0[owner] (one pose per candidate), each
 * later one where the previous ends (SE(2) exponential of its twist times its duration). W:
 * m * 4 wheel speeds [rad/s], dur: m durations [s], modes: m contact-mode codes (0 dual, 1
 * side-drag, 2 null-space, as mobipulator.kinematics numbers them). ok: one double per candidate, 1 on entry
 * for candidates to check; set to 0 where a motion is refused. The GIL is released while the
 * loops run. coarse > 0: an uncertified pass at coarse * resolution first (a sample that breaks
 * a constraint is a proof), the main pass on the candidates it leaves.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* Indices into the world parameter buffer. */
enum {
    P_DESK_W,
    P_DESK_D,
    P_SHEET_HX,
    P_SHEET_HY,
    P_A,
    P_B,
    P_C,
    P_HALF_WIDTH,
    P_M_HANDS,
    P_M_FEET,
    P_M_DESK,
    P_M_SHEET,
    P_M_OBSTACLES,
    P_FP_HX,
    P_FP_HY,
    P_WHEEL_R,
    P_FOOT_R,
    P_SHEET_R,
    P_SHAPE_ONLY,
    WORLD_LEN
};

#define NCOL 11
#define SMALL_ANGLE 1e-6
#define MAX_LEVELS 32

typedef struct {
    double x, y, th;
} Pose;

typedef struct {
    const double *p;    /* world parameters */
    const double *obs;  /* obstacle buffer */
    Py_ssize_t n_obs;
    const double **ob;  /* start of each obstacle's record (K, cx, cy, r, vertices) */
} World;

/* geometry.inside_box of one local point. */
static double inside_box(double px, double py, double hx, double hy)
{
    double qx = fabs(px) - hx;
    double qy = fabs(py) - hy;
    double outside = hypot(qx > 0.0 ? qx : 0.0, qy > 0.0 ? qy : 0.0);
    double m = qx > qy ? qx : qy;
    double inside = m < 0.0 ? m : 0.0;
    return -(outside + inside);
}

/* se2.compose with c = cos(a.th), s = sin(a.th) known (the same values, computed once). */
static Pose compose_cs(Pose a, double c, double s, Pose b)
{
    Pose r;
    r.x = a.x + c * b.x - s * b.y;
    r.y = a.y + s * b.x + c * b.y;
    r.th = a.th + b.th;
    return r;
}

/* se2.inverse with c = cos(a.th), s = sin(a.th) known. */
static Pose inverse_cs(Pose a, double c, double s)
{
    Pose r;
    r.x = -(c * a.x + s * a.y);
    r.y = -(-s * a.x + c * a.y);
    r.th = -a.th;
    return r;
}

/* se2.exp of the twist (vx, vy, om) * t. */
static Pose se2_exp(const double *xi, double t)
{
    double vx = xi[0] * t, vy = xi[1] * t, th = xi[2] * t;
    double a, b;
    if (fabs(th) < SMALL_ANGLE) {
        double t2 = th * th;
        a = 1.0 - t2 / 6.0 + t2 * t2 / 120.0;
        b = th / 2.0 - th * t2 / 24.0;
    } else {
        double hs = sin(0.5 * th);
        a = sin(th) / th;
        b = 2.0 * hs * hs / th;
    }
    Pose r;
    r.x = a * vx - b * vy;
    r.y = b * vx + a * vy;
    r.th = th;
    return r;
}

/* geometry._orient. */
static double orient(double px, double py, double qx, double qy, double rx, double ry)
{
    return (qx - px) * (ry - py) - (qy - py) * (rx - px);
}

/* A number below hypot(m, n) for every n, m >= 0: hypot is within an ulp of the true value,
 * which is at least m, and m * (1 - 1e-15) is below m less an ulp (1e-15 > 4 * 2^-52). The
 * tests against it skip hypot calls whose outcome it already decides, never another one. */
static inline double below_hypot(double m)
{
    return m > 0.0 ? m * (1.0 - 1e-15) : m;
}

/*
 * geometry.rectangle_clearance of the rectangle of half extents (hx, hy) at pose T against
 * one obstacle record (K, cx, cy, r, vertices); c, s: cos and sin of T.th.
 */
static double rectangle_clearance(Pose T, double c, double s, double hx, double hy,
                                  const double *rec)
{
    Py_ssize_t K = (Py_ssize_t)rec[0];
    double cbx = rec[1], cby = rec[2], rb = rec[3];
    const double *V = rec + 4;
    double lx[4] = {hx, -hx, -hx, hx};
    double ly[4] = {hy, hy, -hy, -hy};
    double ax[4], ay[4], dA[4];
    int i;
    Py_ssize_t k;
    for (i = 0; i < 4; i++) {
        ax[i] = T.x + c * lx[i] - s * ly[i];
        ay[i] = T.y + s * lx[i] + c * ly[i];
    }
    /* Corner-to-edge distances (_min_distance_to_segments). */
    for (i = 0; i < 4; i++) {
        double best = INFINITY;
        for (k = 0; k < K; k++) {
            const double *b0 = V + 2 * k;
            const double *b1 = V + 2 * ((k + 1) % K);
            double abx = b1[0] - b0[0], aby = b1[1] - b0[1];
            double apx = ax[i] - b0[0], apy = ay[i] - b0[1];
            double denom = abx * abx + aby * aby;
            if (denom < 1e-300) {
                denom = 1e-300;
            }
            double t = (apx * abx + apy * aby) / denom;
            t = t > 0.0 ? t : 0.0;
            t = t < 1.0 ? t : 1.0;
            double dx = apx - t * abx, dy = apy - t * aby;
            double d2 = dx * dx + dy * dy;
            if (d2 < best) {
                best = d2;
            }
        }
        dA[i] = sqrt(best);
    }
    /* The obstacle's vertices in the rectangle's frame. */
    double gap = INFINITY, sd_max = 0.0;
    for (i = 0; i < 4; i++) {
        if (dA[i] < gap) {
            gap = dA[i];
        }
    }
    for (k = 0; k < K; k++) {
        double dx = V[2 * k] - T.x, dy = V[2 * k + 1] - T.y;
        double px = c * dx + s * dy, py = -s * dx + c * dy;
        /* A vertex outside the rectangle by at least the gap on one axis changes neither gap
         * (its distance, a hypot, is no less than either axis' excess: below_hypot) nor
         * sd_max (it is negative): skip the hypot. */
        double qx = fabs(px) - hx, qy = fabs(py) - hy;
        if (below_hypot(qx > qy ? qx : qy) >= gap) {
            continue;
        }
        double sd = inside_box(px, py, hx, hy);
        if (fabs(sd) < gap) {
            gap = fabs(sd);
        }
        if (sd > sd_max) {
            sd_max = sd;
        }
    }
    double depth = 0.0;
    double reach = hypot(hx, hy) + rb;
    /* Beyond reach on one axis is beyond it (below_hypot). */
    if (below_hypot(fabs(T.x - cbx)) <= reach && below_hypot(fabs(T.y - cby)) <= reach &&
        hypot(T.x - cbx, T.y - cby) <= reach) {
        /* Corners inside the obstacle (even-odd rule of point_in_polygon). */
        for (i = 0; i < 4; i++) {
            int hits = 0;
            for (k = 0; k < K; k++) {
                const double *a = V + 2 * k;
                const double *b = V + 2 * ((k + 1) % K);
                if ((a[1] > ay[i]) != (b[1] > ay[i])) {
                    double x_at = a[0] + (ay[i] - a[1]) * (b[0] - a[0]) / (b[1] - a[1]);
                    if (ax[i] < x_at) {
                        hits++;
                    }
                }
            }
            if ((hits & 1) && dA[i] > depth) {
                depth = dA[i];
            }
        }
        if (sd_max > depth) {
            depth = sd_max;
        }
        /* Edge crossings (_crossing_depth). */
        for (i = 0; i < 4; i++) {
            int i1 = (i + 1) & 3;
            double a0x = ax[i], a0y = ay[i], a1x = ax[i1], a1y = ay[i1];
            double len_a = hypot(a1x - a0x, a1y - a0y);
            for (k = 0; k < K; k++) {
                const double *b0 = V + 2 * k;
                const double *b1 = V + 2 * ((k + 1) % K);
                double o1 = orient(a0x, a0y, a1x, a1y, b0[0], b0[1]);
                double o2 = orient(a0x, a0y, a1x, a1y, b1[0], b1[1]);
                double o3 = orient(b0[0], b0[1], b1[0], b1[1], a0x, a0y);
                double o4 = orient(b0[0], b0[1], b1[0], b1[1], a1x, a1y);
                if ((o1 * o2) < 0 && (o3 * o4) < 0) {
                    double t = o3 / (o3 - o4);
                    double u = o1 / (o1 - o2);
                    double len_b = hypot(b1[0] - b0[0], b1[1] - b0[1]);
                    double ta = (t < 1.0 - t ? t : 1.0 - t) * len_a;
                    double ub = (u < 1.0 - u ? u : 1.0 - u) * len_b;
                    double d = ta < ub ? ta : ub;
                    if (d > depth) {
                        depth = d;
                    }
                }
            }
        }
    }
    return depth > 0 ? -depth : gap;
}

/* The smallest clearance of the rectangle (hx, hy) at T over every obstacle, exact where it is
 * below `cap`, else `cap` or more: an obstacle is skipped when its bounding circle proves its
 * clearance is no less than the minimum found so far or than `cap` (cap = INFINITY: exact);
 * c, s: cos and sin of T.th. */
static double obstacles_clearance(const World *w, Pose T, double c, double s, double hx,
                                  double hy, double cap)
{
    double best = INFINITY;
    Py_ssize_t j;
    for (j = 0; j < w->n_obs; j++) {
        const double *rec = w->ob[j];
        double dx = rec[1] - T.x, dy = rec[2] - T.y;
        /* The gap between the rectangle and the bounding circle: where it is positive the two
         * are disjoint and the clearance (their distance) is at least that gap. (Where they
         * overlap the clearance is a penetration depth that no such bound holds for.) */
        double px = c * dx + s * dy, py = -s * dx + c * dy;
        double thr = best < cap ? best : cap;
        /* Outside the rectangle, -inside_box is hypot(qx+, qy+), above the larger excess
         * (below_hypot; subtraction and comparisons are monotone): where that excess alone
         * skips the obstacle the exact bound would too. */
        double qx = fabs(px) - hx, qy = fabs(py) - hy;
        double lb0 = below_hypot(qx > qy ? qx : qy) - rec[3];
        if (lb0 > 0.0 && lb0 >= thr) {
            continue;
        }
        double lb = -inside_box(px, py, hx, hy) - rec[3];
        if (lb > 0.0 && lb >= thr) {
            continue;
        }
        double v = rectangle_clearance(T, c, s, hx, hy, rec);
        if (v < best) {
            best = v;
        }
    }
    return best;
}

/* One row of clearance_matrix at the robot pose T (desk) and S (sheet) in contact mode `mode`
 * (0 dual, 1 side-drag, 2 null-space: the codes of mobipulator.kinematics); returns its
 * minimum. The mode sets the first four (contact) columns: dual, hands 1, 2 on the sheet and
 * feet 3, 4 off it; side drag, wheels 2, 4 on and 1, 3 off; null space, none (+inf). The two
 * obstacle columns are exact below `cap` [m] and `cap` or more elsewhere (obstacles_clearance;
 * INFINITY: exact). */
static double clearance_row(const World *w, Pose T, Pose S, int mode, double cap, double *out)
{
    const double *p = w->p;
    double a = p[P_A], b = p[P_B], hw = p[P_HALF_WIDTH];
    double wx[4] = {a, a, -a, -a};
    double wy[4] = {b, -b, b, -b};
    double cs = cos(S.th), ss = sin(S.th);
    double ct = cos(T.th), st = sin(T.th);
    double hdx = 0.5 * p[P_DESK_W], hdy = 0.5 * p[P_DESK_D];
    int i;
    double sd[4];
    for (i = 0; i < 4; i++) {
        double px = S.x + cs * wx[i] - ss * wy[i];
        double py = S.y + ss * wx[i] + cs * wy[i];
        sd[i] = inside_box(px, py, p[P_SHEET_HX], p[P_SHEET_HY]);
    }
    if (mode == 1) {
        out[0] = sd[1] - hw - p[P_M_HANDS];
        out[1] = sd[3] - hw - p[P_M_HANDS];
        out[2] = -sd[0] - hw - p[P_M_FEET];
        out[3] = -sd[2] - hw - p[P_M_FEET];
    } else if (mode == 2) {
        for (i = 0; i < 4; i++) {
            out[i] = INFINITY;
        }
    } else {
        for (i = 0; i < 4; i++) {
            out[i] = i < 2 ? sd[i] - hw - p[P_M_HANDS] : -sd[i] - hw - p[P_M_FEET];
        }
    }
    double lo = out[0];
    for (i = 1; i < 4; i++) {
        lo = out[i] < lo ? out[i] : lo;
    }
    if (p[P_SHAPE_ONLY] != 0.0) {
        for (i = 4; i < NCOL; i++) {
            out[i] = INFINITY;
        }
        return lo;
    }
    for (i = 0; i < 4; i++) {
        double ux = T.x + ct * wx[i] - st * wy[i];
        double uy = T.y + st * wx[i] + ct * wy[i];
        out[4 + i] = inside_box(ux - hdx, uy - hdy, hdx, hdy) - hw - p[P_M_DESK];
    }
    Pose D = compose_cs(T, ct, st, inverse_cs(S, cs, ss));
    double cd = cos(D.th), sd_ = sin(D.th);
    double hx = p[P_SHEET_HX], hy = p[P_SHEET_HY];
    double lx[4] = {hx, -hx, -hx, hx};
    double ly[4] = {hy, hy, -hy, -hy};
    double corner_min = INFINITY;
    for (i = 0; i < 4; i++) {
        double x = D.x + cd * lx[i] - sd_ * ly[i];
        double y = D.y + sd_ * lx[i] + cd * ly[i];
        double v = inside_box(x - hdx, y - hdy, hdx, hdy);
        corner_min = v < corner_min ? v : corner_min;
    }
    out[8] = corner_min - p[P_M_SHEET];
    if (w->n_obs > 0) {
        double m_obs = p[P_M_OBSTACLES], cap_obs = cap + m_obs;
        out[9] = obstacles_clearance(w, T, ct, st, p[P_FP_HX], p[P_FP_HY], cap_obs) - m_obs;
        out[10] = obstacles_clearance(w, D, cd, sd_, hx, hy, cap_obs) - m_obs;
    } else {
        out[9] = INFINITY;
        out[10] = INFINITY;
    }
    for (i = 4; i < NCOL; i++) {
        lo = out[i] < lo ? out[i] : lo;
    }
    return lo;
}

typedef struct {
    const World *w;
    Pose T0, S0;
    double cT0, sT0, cS0, sS0; /* cos and sin of T0.th and S0.th */
    double xi[3], xr[3];
    double V;
    double eps;
    int mode;
    int ncol;
    int levels;
    int exact; /* obstacle columns exact (cap INFINITY), not capped per segment */
    double cap;
    long long states;
} Segment;

static double row_at(Segment *g, double t, double *row)
{
    Pose T = compose_cs(g->T0, g->cT0, g->sT0, se2_exp(g->xi, t));
    Pose S = compose_cs(g->S0, g->cS0, g->sS0, se2_exp(g->xr, t));
    g->states++;
    return clearance_row(g->w, T, S, g->mode, g->cap, row);
}

/* True when some column has c0 + c1 < lim. */
static int doubtful(const double *c0, const double *c1, int ncol, double lim)
{
    int i;
    for (i = 0; i < ncol; i++) {
        if (c0[i] + c1[i] < lim) {
            return 1;
        }
    }
    return 0;
}

/* Bisection of the interval [a, b] (clearances c0, c1 at its ends) at `level`; 1 when proved
 * clear. The same tests as MotionChecker._refine: a midpoint with a negative clearance refuses
 * the motion, a half still doubtful after the last level refuses it. */
static int refine(Segment *g, double a, double b, const double *c0, const double *c1, int level)
{
    double cm[NCOL];
    if (level >= g->levels) {
        return 0;
    }
    double mid = 0.5 * (a + b);
    if (row_at(g, mid, cm) < 0.0) {
        return 0;
    }
    double lim = g->V * (0.5 * (b - a)) + g->eps;
    if (doubtful(c0, cm, g->ncol, lim) && !refine(g, a, mid, c0, cm, level + 1)) {
        return 0;
    }
    if (doubtful(cm, c1, g->ncol, lim) && !refine(g, mid, b, cm, c1, level + 1)) {
        return 0;
    }
    return 1;
}

/* Twists over desk and sheet (kinematics.mode_twists: robot_twist and
 * robot_twist_relative_to_sheet of the dual equivalent) and the speed bound of
 * MotionChecker._speed_bound, for wheel speeds w_in in contact mode `mode`. */
static void twists(const double *p, const double *w_in, int mode, double *xi, double *xr,
                   double *V)
{
    double a = p[P_A], b = p[P_B], c = p[P_C];
    /* kinematics.dual_equivalent: in side drag the wheels (w1, w2, w3, w4) move the robot as
     * (w2, w2, w1, w1) do in dual mode. */
    double side[4] = {w_in[1], w_in[1], w_in[0], w_in[0]};
    const double *w = mode == 1 ? side : w_in;
    double diff = w[3] - w[2];
    xi[0] = 0.5 * c * (w[2] + w[3]);
    xi[1] = a * c / (2 * b) * diff;
    xi[2] = c / (2 * b) * diff;
    double diff_r = w[1] - w[0];
    xr[0] = 0.5 * c * (w[0] + w[1]);
    xr[1] = -a * c / (2 * b) * diff_r;
    xr[2] = c / (2 * b) * diff_r;
    double lin = hypot(xi[0], xi[1]), lin_r = hypot(xr[0], xr[1]);
    double om = fabs(xi[2]), om_r = fabs(xr[2]);
    double wr = p[P_WHEEL_R], fr = p[P_FOOT_R], sr = p[P_SHEET_R];
    double v1 = lin_r + om_r * wr;
    if (p[P_SHAPE_ONLY] != 0.0) {
        *V = v1;
        return;
    }
    double v2 = lin + om * (wr > fr ? wr : fr);
    double v3 = lin + om * sr + lin_r + om_r * sr;
    double v = v1 > v2 ? v1 : v2;
    *V = v > v3 ? v : v3;
}

/* One segment sampled at most `resolution` apart; 1 when valid (certified when `certify`). */
static int check_segment(Segment *g, double dur, double resolution, int certify)
{
    double rows[2][NCOL];
    double *prev = rows[0], *cur = rows[1];
    double nd = ceil(g->V * dur / resolution);
    long long n = nd > 1.0 ? (long long)nd : 1;
    long long i;
    double t_prev = 0.0;
    /* The decisions read a clearance only through "< 0" and "c0 + c1 < V dt + eps" with dt no
     * more than a sample step (bisection halves it), on rows with no negative column. So a
     * column of cap or more, with cap above every such limit, decides as its exact value
     * does: an obstacle column is computed exactly only below cap (nearby obstacles), which
     * leaves every answer, and the states counted, as they are with exact columns. */
    g->cap = g->exact ? INFINITY : 1.01 * (g->V * dur / (double)n) + 2.0 * g->eps + 1e-9;
    if (row_at(g, 0.0, prev) < 0.0) {
        return 0;
    }
    for (i = 1; i <= n; i++) {
        double t = (double)i / (double)n * dur;
        if (row_at(g, t, cur) < 0.0) {
            return 0;
        }
        if (certify) {
            double lim = g->V * (t - t_prev) + g->eps;
            if (doubtful(prev, cur, g->ncol, lim) && !refine(g, t_prev, t, prev, cur, 0)) {
                return 0;
            }
        }
        double *swap = prev;
        prev = cur;
        cur = swap;
        t_prev = t;
    }
    return 1;
}

/* One pass over all segments of candidates still ok; returns the states evaluated. */
static long long check_pass(const World *w, const double *owner, const double *T0,
                            const double *S0, const double *W, const double *dur,
                            const double *modes, Py_ssize_t m, double resolution, int certify,
                            int levels, double eps, int exact, double *ok)
{
    Segment g;
    Py_ssize_t j;
    Py_ssize_t last = -1;
    g.w = w;
    g.exact = exact;
    g.eps = eps;
    g.levels = levels;
    g.ncol = w->p[P_SHAPE_ONLY] != 0.0 ? 4 : NCOL;
    g.states = 0;
    for (j = 0; j < m; j++) {
        Py_ssize_t o = (Py_ssize_t)owner[j];
        if (o != last) {
            g.T0.x = T0[3 * o];
            g.T0.y = T0[3 * o + 1];
            g.T0.th = T0[3 * o + 2];
            g.S0.x = S0[3 * o];
            g.S0.y = S0[3 * o + 1];
            g.S0.th = S0[3 * o + 2];
            last = o;
        }
        g.mode = (int)modes[j];
        twists(w->p, W + 4 * j, g.mode, g.xi, g.xr, &g.V);
        g.cT0 = cos(g.T0.th);
        g.sT0 = sin(g.T0.th);
        g.cS0 = cos(g.S0.th);
        g.sS0 = sin(g.S0.th);
        if (ok[o] != 0.0 && !check_segment(&g, dur[j], resolution, certify)) {
            ok[o] = 0.0;
        }
        /* The next segment of the same candidate starts where this one ends. */
        g.T0 = compose_cs(g.T0, g.cT0, g.sT0, se2_exp(g.xi, dur[j]));
        g.S0 = compose_cs(g.S0, g.cS0, g.sS0, se2_exp(g.xr, dur[j]));
    }
    return g.states;
}

/* ----------------------------------------------------------------------------------------- */
/* The search's analytic expansion: Reeds-Shepp carries to goal grasps, made and checked here. */

/* se2.wrap_angle: numpy's floor modulo (fmod, then the divisor added to a negative rest, +0
 * for a zero one), -pi mapped to pi. */
static double wrap_angle(double th)
{
    double two_pi = 2.0 * M_PI;
    double m = fmod(th + M_PI, two_pi);
    if (m != 0.0) {
        if (m < 0.0) {
            m += two_pi;
        }
    } else {
        m = 0.0;
    }
    double w = m - M_PI;
    return w == -M_PI ? M_PI : w;
}

/* primitives.carry: the feet's wheel speeds (w3, w4) and the duration of a carry of `kind`
 * (0 L, 1 S, 2 R) over `length` [m] (< 0 backwards) on an arc of `radius` at `wheel`. */
static void carry_wheels(const double *p, int kind, double length, double radius, double wheel,
                         double *w3, double *w4, double *dur)
{
    double b = p[P_B], c = p[P_C];
    double v = kind == 1 ? c * wheel : c * wheel / (1.0 + b / radius);
    double u = copysign(v, length);
    double om = kind == 0 ? u / radius : (kind == 1 ? 0.0 : -u / radius);
    *w3 = (u - b * om) / c;
    *w4 = (u + b * om) / c;
    *dur = fabs(length) / v;
}

/* search._carry_end: the robot pose after a carry with feet (w3, w4) for dur, in the same
 * scalar arithmetic. */
static Pose carry_end(const double *p, Pose T, double w3, double w4, double t)
{
    double a = p[P_A], b = p[P_B], c = p[P_C];
    double u = 0.5 * c * (w3 + w4) * t, om = c / (2 * b) * (w4 - w3) * t;
    double v = a * om;
    double pp, q;
    if (fabs(om) < 1e-6) {
        pp = 1.0 - om * om / 6.0;
        q = om / 2.0 - pow(om, 3.0) / 24.0; /* Python's om**3 */
    } else {
        double h = sin(0.5 * om);
        pp = sin(om) / om;
        q = 2.0 * h * h / om;
    }
    double dx = pp * u - q * v, dy = q * u + pp * v;
    double cs = cos(T.th), sn = sin(T.th);
    Pose r;
    r.x = T.x + cs * dx - sn * dy;
    r.y = T.y + sn * dx + cs * dy;
    r.th = T.th + om;
    return r;
}

/*
 * The analytic expansion's motions from one node: motion i is its head (hn[i] segments of
 * hW, hdur, hmodes in turn: the regrasp to a goal grasp) then a Reeds-Shepp carry from the
 * pose Tf[i] (pieces pn[i] of kinds pk, signed lengths pl [m], pieces of |length| <= 1e-12
 * skipped) meant to end with the rear axle at Qg[i]. A motion whose carry misses Qg[i] by more
 * than 1e-7 (m, rad) is dropped (keep[i] = 0); the others are checked as MotionChecker.check
 * does with refute_first (a coarse pass first), every one from (T0, S0). keep[i] = 1 and
 * ok[i] = 1 or 0 for them. Returns the states evaluated, or -1 when out of memory.
 */
static long long analytic(const World *w, Pose T0, Pose S0, Py_ssize_t n, const double *hn,
                          const double *hW, const double *hdur, const double *hmodes,
                          const double *Tf, const double *Qg, const double *pn,
                          const double *pk, const double *pl, double radius, double wheel,
                          double resolution, double coarse, int levels, double eps, int exact,
                          double *keep, double *ok)
{
    const double *p = w->p;
    Py_ssize_t total = 0, i, j, h = 0, q = 0, m = 0, kept = 0;
    for (i = 0; i < n; i++) {
        total += (Py_ssize_t)hn[i] + (Py_ssize_t)pn[i];
    }
    size_t cells = (size_t)(total > 0 ? total : 1);
    double *owner = (double *)malloc(sizeof(double) * cells);
    double *W = (double *)malloc(sizeof(double) * 4 * cells);
    double *dur = (double *)malloc(sizeof(double) * cells);
    double *modes = (double *)malloc(sizeof(double) * cells);
    double *T0s = (double *)malloc(sizeof(double) * 3 * (size_t)(n > 0 ? n : 1));
    double *S0s = (double *)malloc(sizeof(double) * 3 * (size_t)(n > 0 ? n : 1));
    double *oks = (double *)malloc(sizeof(double) * (size_t)(n > 0 ? n : 1));
    Py_ssize_t *index = (Py_ssize_t *)malloc(sizeof(Py_ssize_t) * (size_t)(n > 0 ? n : 1));
    long long states = -1, states_still = 0;
    if (!owner || !W || !dur || !modes || !T0s || !S0s || !oks || !index) {
        goto done;
    }
    for (i = 0; i < n; i++) {
        Py_ssize_t nh = (Py_ssize_t)hn[i], np_ = (Py_ssize_t)pn[i], start = m;
        for (j = 0; j < nh; j++, h++, m++) {
            owner[m] = (double)kept;
            memcpy(W + 4 * m, hW + 4 * h, 4 * sizeof(double));
            dur[m] = hdur[h];
            modes[m] = hmodes[h];
        }
        Pose T = {Tf[3 * i], Tf[3 * i + 1], Tf[3 * i + 2]};
        for (j = 0; j < np_; j++, q++) {
            double w3, w4, d;
            if (fabs(pl[q]) <= 1e-12) {
                continue;
            }
            carry_wheels(p, (int)pk[q], pl[q], radius, wheel, &w3, &w4, &d);
            T = carry_end(p, T, w3, w4, d);
            owner[m] = (double)kept;
            W[4 * m] = 0.0;
            W[4 * m + 1] = 0.0;
            W[4 * m + 2] = w3;
            W[4 * m + 3] = w4;
            dur[m] = d;
            modes[m] = 0.0;
            m++;
        }
        double a = p[P_A];
        double dx = T.x - a * cos(T.th) - Qg[3 * i];
        double dy = T.y - a * sin(T.th) - Qg[3 * i + 1];
        double dth = fabs(wrap_angle(T.th - Qg[3 * i + 2]));
        keep[i] = hypot(dx, dy) <= 1e-7 && dth <= 1e-7 ? 1.0 : 0.0;
        ok[i] = 0.0;
        if (keep[i] == 0.0) {
            m = start; /* dropped: its segments are overwritten by the next motion's */
            continue;
        }
        if (m == start) {
            /* No segment: checked at its start only (as MotionChecker.check does). */
            double row[NCOL];
            ok[i] = clearance_row(w, T0, S0, 0, INFINITY, row) >= 0.0 ? 1.0 : 0.0;
            states_still++;
            continue;
        }
        T0s[3 * kept] = T0.x;
        T0s[3 * kept + 1] = T0.y;
        T0s[3 * kept + 2] = T0.th;
        S0s[3 * kept] = S0.x;
        S0s[3 * kept + 1] = S0.y;
        S0s[3 * kept + 2] = S0.th;
        oks[kept] = 1.0;
        index[kept] = i;
        kept++;
    }
    states = states_still;
    if (coarse > 0.0) {
        states += check_pass(w, owner, T0s, S0s, W, dur, modes, m, coarse * resolution, 0,
                             levels, eps, exact, oks);
    }
    states += check_pass(w, owner, T0s, S0s, W, dur, modes, m, resolution, 1, levels, eps,
                         exact, oks);
    for (j = 0; j < kept; j++) {
        ok[index[j]] = oks[j];
    }
done:
    free(owner);
    free(W);
    free(dur);
    free(modes);
    free(T0s);
    free(S0s);
    free(oks);
    free(index);
    return states;
}

/* ----------------------------------------------------------------------------------------- */
/* Python glue */

/* A C-contiguous buffer of doubles; its length in doubles in *n. */
static int get_doubles(PyObject *obj, Py_buffer *view, int writable, const char *name,
                       Py_ssize_t *n)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) != 0) {
        return -1;
    }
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

/* Reads the world and obstacle buffers into *w (w->ob allocated; free with free_world). */
static int make_world(const double *p, Py_ssize_t np_, const double *obs, Py_ssize_t no,
                      World *w)
{
    Py_ssize_t j, at = 1;
    w->p = p;
    w->obs = obs;
    w->ob = NULL;
    w->n_obs = 0;
    if (np_ != WORLD_LEN) {
        PyErr_Format(PyExc_ValueError, "world: expected %d doubles, got %zd", WORLD_LEN, np_);
        return -1;
    }
    if (no < 1 || !(obs[0] >= 0.0) || obs[0] != floor(obs[0])) {
        PyErr_SetString(PyExc_ValueError, "obstacles: expected [count, records...]");
        return -1;
    }
    w->n_obs = (Py_ssize_t)obs[0];
    w->ob = (const double **)malloc(sizeof(double *) * (size_t)(w->n_obs > 0 ? w->n_obs : 1));
    if (w->ob == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    for (j = 0; j < w->n_obs; j++) {
        double k = at < no ? obs[at] : -1.0;
        if (!(k >= 1.0) || k != floor(k) || at + 4 + 2 * (Py_ssize_t)k > no) {
            free((void *)w->ob);
            w->ob = NULL;
            PyErr_Format(PyExc_ValueError, "obstacles: record %zd is malformed", j);
            return -1;
        }
        w->ob[j] = obs + at;
        at += 4 + 2 * (Py_ssize_t)k;
    }
    if (at != no) {
        free((void *)w->ob);
        w->ob = NULL;
        PyErr_SetString(PyExc_ValueError, "obstacles: trailing doubles after the records");
        return -1;
    }
    return 0;
}

static PyObject *py_clearances(PyObject *self, PyObject *args)
{
    PyObject *op, *oo, *oT, *oS, *oout;
    Py_buffer bp, bo, bT, bS, bout;
    Py_ssize_t np_, no, nT, nS, nout, i;
    World w;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOOO:clearances", &op, &oo, &oT, &oS, &oout)) {
        return NULL;
    }
    if (get_doubles(op, &bp, 0, "world", &np_) != 0) {
        return NULL;
    }
    if (get_doubles(oo, &bo, 0, "obstacles", &no) != 0) {
        PyBuffer_Release(&bp);
        return NULL;
    }
    if (get_doubles(oT, &bT, 0, "T", &nT) != 0) {
        PyBuffer_Release(&bp);
        PyBuffer_Release(&bo);
        return NULL;
    }
    if (get_doubles(oS, &bS, 0, "S", &nS) != 0) {
        PyBuffer_Release(&bp);
        PyBuffer_Release(&bo);
        PyBuffer_Release(&bT);
        return NULL;
    }
    if (get_doubles(oout, &bout, 1, "out", &nout) != 0) {
        PyBuffer_Release(&bp);
        PyBuffer_Release(&bo);
        PyBuffer_Release(&bT);
        PyBuffer_Release(&bS);
        return NULL;
    }
    PyObject *result = NULL;
    if (nT % 3 != 0 || nS != nT || nout != nT / 3 * NCOL) {
        PyErr_Format(PyExc_ValueError,
                     "clearances: T and S must hold n poses of 3 doubles and out n * %d doubles "
                     "(got %zd, %zd and %zd doubles)", NCOL, nT, nS, nout);
    } else if (make_world((const double *)bp.buf, np_, (const double *)bo.buf, no, &w) == 0) {
        const double *T = (const double *)bT.buf;
        const double *S = (const double *)bS.buf;
        double *out = (double *)bout.buf;
        Py_BEGIN_ALLOW_THREADS
        for (i = 0; i < nT / 3; i++) {
            Pose t = {T[3 * i], T[3 * i + 1], T[3 * i + 2]};
            Pose s = {S[3 * i], S[3 * i + 1], S[3 * i + 2]};
            clearance_row(&w, t, s, 0, INFINITY, out + NCOL * i);
        }
        Py_END_ALLOW_THREADS
        free((void *)w.ob);
        Py_INCREF(Py_None);
        result = Py_None;
    }
    PyBuffer_Release(&bp);
    PyBuffer_Release(&bo);
    PyBuffer_Release(&bT);
    PyBuffer_Release(&bS);
    PyBuffer_Release(&bout);
    return result;
}

static PyObject *py_check(PyObject *self, PyObject *args)
{
    PyObject *obj[9];
    const char *names[9] = {"world", "obstacles", "owner", "T0", "S0", "W", "dur", "modes", "ok"};
    Py_buffer buf[9];
    Py_ssize_t len[9];
    double resolution, coarse, eps;
    int certify, levels, i, got = 0, exact = 0;
    World w;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOOOOOOdpdidO|p:check", &obj[0], &obj[1], &obj[2], &obj[3],
                          &obj[4], &obj[5], &obj[6], &obj[7], &resolution, &certify, &coarse,
                          &levels, &eps, &obj[8], &exact)) {
        return NULL;
    }
    for (i = 0; i < 9; i++) {
        if (get_doubles(obj[i], &buf[i], i == 8, names[i], &len[i]) != 0) {
            break;
        }
        got++;
    }
    PyObject *result = NULL;
    if (got == 9) {
        Py_ssize_t m = len[2], n = len[8], j;
        const double *modes = (const double *)buf[7].buf;
        int bad = len[3] != 3 * n || len[4] != 3 * n || len[5] != 4 * m || len[6] != m ||
                  len[7] != m ||
                  !(resolution > 0.0) || !(coarse >= 0.0) || levels < 0 || levels > MAX_LEVELS || !(eps >= 0.0);
        const double *owner = (const double *)buf[2].buf;
        for (j = 0; j < m && !bad; j++) {
            double o = owner[j];
            bad = !(o >= 0.0) || !(o < (double)n) || o != floor(o) ||
                  (j > 0 && o < owner[j - 1]) ||
                  !(modes[j] == 0.0 || modes[j] == 1.0 || modes[j] == 2.0);
        }
        if (bad) {
            PyErr_Format(PyExc_ValueError,
                         "check: expected owner of m non-decreasing candidate indices < n, T0 "
                         "and S0 of n poses, W of m * 4, dur of m doubles and modes of m codes "
                         "0, 1 or 2, ok of n doubles, "
                         "resolution > 0, coarse >= 0, 0 <= levels <= %d, eps >= 0 (got m = %zd, n = %zd)",
                         MAX_LEVELS, m, n);
        } else if (make_world((const double *)buf[0].buf, len[0], (const double *)buf[1].buf,
                              len[1], &w) == 0) {
            long long states = 0;
            const double *T0 = (const double *)buf[3].buf;
            const double *S0 = (const double *)buf[4].buf;
            const double *W = (const double *)buf[5].buf;
            const double *dur = (const double *)buf[6].buf;
            double *ok = (double *)buf[8].buf;
            Py_BEGIN_ALLOW_THREADS
            if (coarse > 0.0) {
                /* Coarse, uncertified pass first: a bad sample is a proof. */
                states += check_pass(&w, owner, T0, S0, W, dur, modes, m,
                                     coarse * resolution, 0, levels, eps, exact, ok);
            }
            states += check_pass(&w, owner, T0, S0, W, dur, modes, m, resolution, certify,
                                 levels, eps, exact, ok);
            Py_END_ALLOW_THREADS
            free((void *)w.ob);
            result = PyLong_FromLongLong(states);
        }
    }
    for (i = 0; i < got; i++) {
        PyBuffer_Release(&buf[i]);
    }
    return result;
}

static PyObject *py_analytic(PyObject *self, PyObject *args)
{
    enum { NB = 14 };
    PyObject *obj[NB];
    const char *names[NB] = {"world", "obstacles", "T0", "S0", "hn", "hW", "hdur", "hmodes",
                             "Tf", "Qg", "pn", "pk", "pl", "out"};
    Py_buffer buf[NB];
    Py_ssize_t len[NB];
    double radius, wheel, resolution, coarse, eps;
    int levels, exact, i, got = 0;
    World w;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOOOOddddidpO:analytic", &obj[0], &obj[1], &obj[2],
                          &obj[3], &obj[4], &obj[5], &obj[6], &obj[7], &obj[8], &obj[9],
                          &obj[10], &obj[11], &obj[12], &radius, &wheel, &resolution, &coarse,
                          &levels, &eps, &exact, &obj[13])) {
        return NULL;
    }
    for (i = 0; i < NB; i++) {
        if (get_doubles(obj[i], &buf[i], i == NB - 1, names[i], &len[i]) != 0) {
            break;
        }
        got++;
    }
    PyObject *result = NULL;
    if (got == NB) {
        Py_ssize_t n = len[4], j, nh = 0, np_ = 0;
        const double *hn = (const double *)buf[4].buf, *pn = (const double *)buf[10].buf;
        const double *pk = (const double *)buf[11].buf, *hm = (const double *)buf[7].buf;
        int bad = len[2] != 3 || len[3] != 3 || len[10] != n || len[8] != 3 * n ||
                  len[9] != 3 * n || len[13] != 2 * n || !(radius > 0.0) || !(wheel > 0.0) ||
                  !(resolution > 0.0) || !(coarse >= 0.0) || levels < 0 ||
                  levels > MAX_LEVELS || !(eps >= 0.0);
        for (j = 0; j < n && !bad; j++) {
            bad = !(hn[j] >= 0.0) || hn[j] != floor(hn[j]) || !(pn[j] >= 0.0) ||
                  pn[j] != floor(pn[j]);
            nh += bad ? 0 : (Py_ssize_t)hn[j];
            np_ += bad ? 0 : (Py_ssize_t)pn[j];
        }
        bad = bad || len[5] != 4 * nh || len[6] != nh || len[7] != nh || len[11] != np_ ||
              len[12] != np_;
        for (j = 0; j < nh && !bad; j++) {
            bad = !(hm[j] == 0.0 || hm[j] == 1.0 || hm[j] == 2.0);
        }
        for (j = 0; j < np_ && !bad; j++) {
            bad = !(pk[j] == 0.0 || pk[j] == 1.0 || pk[j] == 2.0);
        }
        if (bad) {
            PyErr_SetString(PyExc_ValueError,
                            "analytic: expected T0, S0 of 3 doubles; n head counts hn and piece "
                            "counts pn (whole numbers >= 0); hW, hdur, hmodes (codes 0, 1, 2) of "
                            "sum(hn) segments; Tf, Qg of n poses; pk (0 L, 1 S, 2 R) and pl of "
                            "sum(pn) pieces; out of 2 n doubles; radius, wheel, resolution > 0, "
                            "coarse >= 0, 0 <= levels <= 32, eps >= 0");
        } else if (make_world((const double *)buf[0].buf, len[0], (const double *)buf[1].buf,
                              len[1], &w) == 0) {
            const double *t0 = (const double *)buf[2].buf, *s0 = (const double *)buf[3].buf;
            Pose T0 = {t0[0], t0[1], t0[2]}, S0 = {s0[0], s0[1], s0[2]};
            double *out = (double *)buf[13].buf;
            long long states;
            Py_BEGIN_ALLOW_THREADS
            states = analytic(&w, T0, S0, n, hn, (const double *)buf[5].buf,
                              (const double *)buf[6].buf, hm, (const double *)buf[8].buf,
                              (const double *)buf[9].buf, pn, pk, (const double *)buf[12].buf,
                              radius, wheel, resolution, coarse, levels, eps, exact, out,
                              out + n);
            Py_END_ALLOW_THREADS
            free((void *)w.ob);
            result = states < 0 ? PyErr_NoMemory() : PyLong_FromLongLong(states);
        }
    }
    for (i = 0; i < got; i++) {
        PyBuffer_Release(&buf[i]);
    }
    return result;
}

/* ----------------------------------------------------------------------------------------- */
/* The search's children: their poses and closed-set cells (search._HybridAStar). */

/* A C-contiguous buffer of 8-byte integers (numpy's int64); its length in items in *n. */
static int get_int64(PyObject *obj, Py_buffer *view, const char *name, Py_ssize_t *n)
{
    if (PyObject_GetBuffer(obj, view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE) != 0) {
        return -1;
    }
    const char *f = view->format != NULL ? view->format : "B";
    if (f[0] == '<' || f[0] == '@' || f[0] == '=') {
        f++;
    }
    if (view->itemsize != 8 || !(strcmp(f, "l") == 0 || strcmp(f, "q") == 0)) {
        PyErr_Format(PyExc_TypeError, "%s: expected a writable contiguous buffer of int64, got "
                     "format '%s' with item size %zd", name, view->format, view->itemsize);
        PyBuffer_Release(view);
        return -1;
    }
    *n = view->len / 8;
    return 0;
}

/* compose(T, B, out): out[i] = se2.compose(T, B[i]) for the n poses of B (its arithmetic:
 * x + c * bx - s * by, y + s * bx + c * by, th + bth, with the C library's cos and sin, which
 * numpy's equal on the machines tested: tests/planning/test_search_kernels.py). */
static PyObject *py_compose(PyObject *self, PyObject *args)
{
    PyObject *oT, *oB, *oout;
    Py_buffer bT, bB, bout;
    Py_ssize_t nT, nB, nout, i;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOO:compose", &oT, &oB, &oout)) {
        return NULL;
    }
    if (get_doubles(oT, &bT, 0, "T", &nT) != 0) {
        return NULL;
    }
    if (get_doubles(oB, &bB, 0, "B", &nB) != 0) {
        PyBuffer_Release(&bT);
        return NULL;
    }
    if (get_doubles(oout, &bout, 1, "out", &nout) != 0) {
        PyBuffer_Release(&bT);
        PyBuffer_Release(&bB);
        return NULL;
    }
    PyObject *ret = Py_None;
    if (nT != 3 || nB % 3 != 0 || nout != nB) {
        PyErr_Format(PyExc_ValueError, "compose: T must hold 3 doubles and out as many as B "
                     "(3 per pose; got %zd, %zd, %zd)", nT, nB, nout);
        ret = NULL;
    } else {
        const double *t = bT.buf, *b = bB.buf;
        double *o = bout.buf;
        Pose a = {t[0], t[1], t[2]};
        double c = cos(a.th), s = sin(a.th);
        for (i = 0; i < nB / 3; i++) {
            Pose q = {b[3 * i], b[3 * i + 1], b[3 * i + 2]};
            Pose r = compose_cs(a, c, s, q);
            o[3 * i] = r.x;
            o[3 * i + 1] = r.y;
            o[3 * i + 2] = r.th;
        }
        Py_INCREF(ret);
    }
    PyBuffer_Release(&bT);
    PyBuffer_Release(&bB);
    PyBuffer_Release(&bout);
    return ret;
}

/* cells(T, xy, n_heading, out): the closed-set cell of each pose (search._HybridAStar.key):
 * round(x / xy), round(y / xy) and round(remainder(th, 2 pi) / (2 pi) * n_heading) modulo
 * n_heading (Python's round: halves to even, as nearbyint in the default rounding mode; its
 * modulo: the sign of the divisor). */
static PyObject *py_cells(PyObject *self, PyObject *args)
{
    PyObject *oT, *oout;
    double xy;
    long long nh;
    Py_buffer bT, bout;
    Py_ssize_t nT, nout, i;
    (void)self;
    if (!PyArg_ParseTuple(args, "OdLO:cells", &oT, &xy, &nh, &oout)) {
        return NULL;
    }
    if (get_doubles(oT, &bT, 0, "T", &nT) != 0) {
        return NULL;
    }
    if (get_int64(oout, &bout, "out", &nout) != 0) {
        PyBuffer_Release(&bT);
        return NULL;
    }
    PyObject *ret = Py_None;
    if (nT % 3 != 0 || nout != nT || !(xy > 0.0) || nh < 1) {
        PyErr_Format(PyExc_ValueError, "cells: out must hold as many items as T (3 per pose), "
                     "xy > 0 and n_heading >= 1 (got %zd, %zd, %g, %lld)", nT, nout, xy, nh);
        ret = NULL;
    } else {
        const double *t = bT.buf;
        long long *o = bout.buf;
        const double two_pi = 2.0 * M_PI;
        for (i = 0; i < nT / 3; i++) {
            long long h = (long long)nearbyint(remainder(t[3 * i + 2], two_pi) / two_pi *
                                               (double)nh);
            o[3 * i] = (long long)nearbyint(t[3 * i] / xy);
            o[3 * i + 1] = (long long)nearbyint(t[3 * i + 1] / xy);
            o[3 * i + 2] = ((h % nh) + nh) % nh;
        }
        Py_INCREF(ret);
    }
    PyBuffer_Release(&bT);
    PyBuffer_Release(&bout);
    return ret;
}

static PyMethodDef methods[] = {
    {"clearances", py_clearances, METH_VARARGS,
     "clearances(world, obstacles, T, S, out) -> None\n\n"
     "Rows of constraints.clearance_matrix (11 columns) at n states into out (n * 11 float64)."},
    {"check", py_check, METH_VARARGS,
     "check(world, obstacles, owner, T0, S0, W, dur, modes, resolution, certify, coarse, "
     "levels, eps, ok, exact=False) -> int\n\n"
     "Certified validity of candidate motions (see the module source); clears ok[i] for the\n"
     "refused ones and returns the number of states evaluated. exact: every obstacle\n"
     "clearance computed exactly (the same answers, slower; for tests)."},
    {"analytic", py_analytic, METH_VARARGS,
     "analytic(world, obstacles, T0, S0, hn, hW, hdur, hmodes, Tf, Qg, pn, pk, pl, radius, "
     "wheel, resolution, coarse, levels, eps, exact, out) -> int\n\n"
     "The search's analytic-expansion motions (regrasp heads, then Reeds-Shepp carries made\n"
     "here) kept where the carry ends on its goal (out[:n]) and checked (out[n:]); returns\n"
     "the number of states evaluated."},
    {"compose", py_compose, METH_VARARGS,
     "compose(T, B, out) -> None\n\n"
     "out[i] = se2.compose(T, B[i]) for one pose T (3 float64) and n poses B (3 * n float64)."},
    {"cells", py_cells, METH_VARARGS,
     "cells(T, xy, n_heading, out) -> None\n\n"
     "Closed-set cells of the search (x, y and heading indices) of n poses T into out (3 * n\n"
     "int64): cells of xy m and n_heading headings per turn."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_motion_kernel",
    "Certified motion checks in C: the compiled backend of motion_check.MotionChecker.", -1,
    methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__motion_kernel(void)
{
    PyObject *m = PyModule_Create(&module);
    if (m == NULL) {
        return NULL;
    }
    if (PyModule_AddIntConstant(m, "WORLD_LEN", WORLD_LEN) != 0 ||
        PyModule_AddIntConstant(m, "NCOL", NCOL) != 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}

/*
 * The sheet-space search's node work in C: the compiled twin of
 * mobipulator.planning.sheet_search (its _SheetTree, _step_directions, _sheet_children and
 * CostToGo) and of mobipulator.planning.sheet_track.sheet_steps.
 *
 * The numpy search spends most of an expansion in numpy's per-call overhead on arrays of a
 * few dozen numbers (a sheet step is some forty small array operations). Here the same
 * arithmetic runs in scalar C, in the order the numpy source writes it, so the results are the
 * same to the bit (compile with -ffp-contract=off: no fused multiply-add unless written):
 *   - numpy's floor modulo (np.mod) is fmod with the divisor added to a rest of the other sign,
 *     +0 for a zero rest; np.rint / np.round are rint (ties to even, the default rounding mode);
 *   - the least-norm wheel speeds X @ pinv.T are a matrix product that numpy hands to BLAS,
 *     whose kernel on this machine sums fma(x2, p2, fma(x1, p1, x0 * p0)) per entry: the same
 *     fma() chain here (fma is exactly rounded, so this kernel gives it on any machine; the
 *     Python side uses the kernel only after checking that numpy's product agrees with it);
 *   - sin, cos, hypot are the C library's, as numpy's float64 loops are.
 * The Python caller keeps the loop and everything that reads the planner's clock or checks a
 * motion (one clock read per pop, the motion check of a popped node, the clearances of the
 * children), so work-unit counts and answers are those of the numpy search.
 *
 * Python interface (no numpy C API: plain buffers of C doubles, as in _motion_kernel.c):
 *     steps(robot, T, S, V, lam, wheel, W, dur, T1, S1) -> int (rows kept)
 *     Tree(params, lams, table, nx, ny, nt): .root(T, S) -> float, .pop() -> int,
 *         .motion(n, out) -> int, .expand(n, T1, S1) -> int, .push(C) -> int,
 *         .path(end) -> list, .state(n, out) -> float, .nodes(out) -> int,
 *         .expansions, .closest (attributes)
 * robot: the R_* doubles below; params: the Q_* doubles below (robot first).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <structmember.h>

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* The robot block (sheet_track.sheet_steps' constants): the twist factors of
 * kinematics.robot_twist (0.5 c, a c / 2b, c / 2b) and of robot_twist_relative_to_sheet
 * (-a c / 2b), then kinematics.pinv_at_robot (4 x 3, row-major). */
enum { R_KU, R_KV, R_KOM, R_KVR, R_PINV, R_LEN = R_PINV + 12 };

/* The search's parameters: the robot block, then sheet_search's. */
enum {
    Q_WHEEL = R_LEN,
    Q_STEP_POS,
    Q_STEP_ANG,
    Q_WEIGHT,
    Q_SPEED,
    Q_TOL_P,
    Q_TOL_A,
    Q_GOAL,                 /* 3 */
    Q_DXY = Q_GOAL + 3,
    Q_DTH,
    Q_CELL,                 /* 6: the closed-set cell */
    Q_N_PIVOTS = Q_CELL + 6, /* how many of the pivots below are used (0 to MAX_PIVOTS) */
    Q_PIVOTS,               /* MAX_PIVOTS: points (x, 0) of the robot's axis [m], robot frame */
    Q_LEN = Q_PIVOTS + 4
};

#define NCOL 11             /* columns of a clearance row (motion_check.clearances) */
#define SMALL_ANGLE 1e-6    /* se2._SMALL_ANGLE */
#define MAX_LAMS 16
#define MAX_PIVOTS 4
#define MAX_DIRS (8 + 2 * MAX_PIVOTS)
#define MAX_KIDS (MAX_DIRS * MAX_LAMS)
#define KEY_LEN 6

typedef struct {
    double x, y, th;
} Pose;

/* ----------------------------------------------------------------------------------------- */
/* numpy's arithmetic */

/* np.mod(a, b) for b > 0: the floor modulo of numpy's npy_divmod. */
static double np_mod(double a, double b)
{
    double m = fmod(a, b);
    if (m != 0.0) {
        if (m < 0.0) {
            m += b;
        }
    } else {
        m = 0.0;
    }
    return m;
}

/* se2.wrap_angle. */
static double wrap_angle(double th)
{
    double w = np_mod(th + M_PI, 2.0 * M_PI) - M_PI;
    return w == -M_PI ? M_PI : w;
}

/* se2.compose with c = cos(a.th), s = sin(a.th) known. */
static Pose compose_cs(Pose a, double c, double s, Pose b)
{
    Pose r;
    r.x = a.x + c * b.x - s * b.y;
    r.y = a.y + s * b.x + c * b.y;
    r.th = a.th + b.th;
    return r;
}

/* se2.inverse. */
static Pose inverse(Pose a)
{
    double c = cos(a.th), s = sin(a.th);
    Pose r;
    r.x = -(c * a.x + s * a.y);
    r.y = -(-s * a.x + c * a.y);
    r.th = -a.th;
    return r;
}

/* se2.exp of the twist t * (vx, vy, om) (t times each component first, as tt * xi). */
static Pose se2_exp(double t, double vx0, double vy0, double om0)
{
    double vx = t * vx0, vy = t * vy0, th = t * om0;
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

/* kinematics.desk_sheet. */
static Pose desk_sheet(Pose T, Pose S)
{
    return compose_cs(T, cos(T.th), sin(T.th), inverse(S));
}

/* ----------------------------------------------------------------------------------------- */
/* sheet_track.sheet_steps */

/* One row of sheet_steps from (T, S) (cT, sT: cos and sin of T.th; rx, ry: kinematics.r_RP_of
 * of S) by the desk displacement V with null-space speed lam: 0 where the row is dropped (no
 * wheel turns), else 1 with its wheel speeds w, duration *dur and end state. */
static int sheet_step(const double *r, double wheel, Pose T, double cT, double sT, Pose S,
                      double cS, double sS, double rx, double ry, const double *V, double lam,
                      double *w, double *dur, Pose *T1, Pose *S1)
{
    /* kinematics.sheet_twist_request */
    double vpx = cT * V[0] + sT * V[1];
    double vpy = -sT * V[0] + cT * V[1];
    double om = V[2];
    double X0 = vpx + om * ry, X1 = vpy - om * rx, X2 = om;
    /* kinematics.least_norm_wheel_speeds: X @ pinv.T (BLAS's fma chain) + lam * 1 */
    double top = 0.0;
    int j;
    for (j = 0; j < 4; j++) {
        const double *p = r + R_PINV + 3 * j;
        w[j] = fma(X2, p[2], fma(X1, p[1], X0 * p[0])) + lam * 1.0;
        double m = fabs(w[j]);
        if (j == 0 || m > top || m != m) {
            top = m;
        }
    }
    if (!(top > 1e-12)) {
        return 0;
    }
    double f = wheel / top;
    for (j = 0; j < 4; j++) {
        w[j] = w[j] * f;
    }
    *dur = 1.0 / f;
    /* kinematics.step in dual mode: robot_twist and robot_twist_relative_to_sheet */
    double d_feet = w[3] - w[2], d_hands = w[1] - w[0];
    Pose E = se2_exp(*dur, r[R_KU] * (w[2] + w[3]), r[R_KV] * d_feet, r[R_KOM] * d_feet);
    Pose F = se2_exp(*dur, r[R_KU] * (w[0] + w[1]), r[R_KVR] * d_hands, r[R_KOM] * d_hands);
    *T1 = compose_cs(T, cT, sT, E);
    *S1 = compose_cs(S, cS, sS, F);
    return 1;
}

/* ----------------------------------------------------------------------------------------- */
/* The search tree */

typedef struct {
    double f;
    long long count;
    Py_ssize_t node;
} HeapItem;

typedef struct {
    PyObject_HEAD
    double q[Q_LEN];
    double lams[MAX_LAMS];
    int n_lams;
    double *table; /* the cost-to-go grid, (nx, ny, nt) C order */
    Py_ssize_t nx, ny, nt;
    /* nodes: state, sheet pose, cost-to-go, cost so far, parent, motion from it, key */
    Py_ssize_t n, cap;
    double *T, *S, *P, *h, *g, *W, *dur;
    Py_ssize_t *parent;
    int64_t *key;
    /* the closed set: an open-addressing table of keys */
    int64_t *slot_key;
    unsigned char *slot_used;
    size_t n_slots, n_closed;
    /* the open list: a binary heap on (f, count) */
    HeapItem *heap;
    Py_ssize_t heap_n, heap_cap;
    long long count;
    /* the children of the last expansion, before their clearances are known */
    Py_ssize_t kid_parent;
    int n_kids;
    double kid_w[4 * MAX_KIDS], kid_dur[MAX_KIDS];
    Pose kid_T[MAX_KIDS], kid_S[MAX_KIDS];
    /* what the search reports */
    Py_ssize_t expansions, closest;
    double closest_h;
} Tree;

/* sheet_search.CostToGo.__call__ of one pose. */
static double cost_to_go(const Tree *t, const double *P)
{
    const double *q = t->q;
    double dxy = q[Q_DXY], dth = q[Q_DTH], two_pi = 2.0 * M_PI;
    double fi = rint(P[0] / dxy), fj = rint(P[1] / dxy);
    if (fi != fi || fj != fj || P[2] != P[2]) {
        return NAN; /* not a pose (numpy would fail to index the grid) */
    }
    fi = fi < 0.0 ? 0.0 : (fi > (double)(t->nx - 1) ? (double)(t->nx - 1) : fi);
    fj = fj < 0.0 ? 0.0 : (fj > (double)(t->ny - 1) ? (double)(t->ny - 1) : fj);
    Py_ssize_t k = (Py_ssize_t)rint(np_mod(P[2], two_pi) / dth) % t->nt;
    const double *g = q + Q_GOAL;
    double turn = fabs(np_mod(P[2] - g[2] + M_PI, two_pi) - M_PI);
    double exact = hypot(P[0] - g[0], P[1] - g[1]) + turn * dxy / dth;
    double grid = t->table[((Py_ssize_t)fi * t->ny + (Py_ssize_t)fj) * t->nt + k] - 1.5 * dxy;
    if (grid != grid || exact != exact) {
        return grid != grid ? grid : exact; /* np.maximum propagates NaN */
    }
    return grid >= exact ? grid : exact;
}

/* sheet_track.scaled_step of d (x, y, theta), in place. */
static void scaled_step(double *d, double step_pos, double step_ang, int whole)
{
    d[2] = wrap_angle(d[2]);
    double lin = hypot(d[0], d[1]), ang = fabs(d[2]);
    double k1 = step_pos / (1e-12 > lin ? 1e-12 : lin);
    double k2 = step_ang / (1e-12 > ang ? 1e-12 : ang);
    double k = k2 < k1 ? k2 : k1;
    if (whole) {
        k = 1.0 < k ? 1.0 : k;
    }
    d[0] = d[0] * k;
    d[1] = d[1] * k;
    d[2] = d[2] * k;
}

/* sheet_search._step_directions from robot pose T and sheet pose P into dirs; their number. */
static int step_directions(const Tree *t, Pose T, const double *P, double dirs[MAX_DIRS][3])
{
    const double *q = t->q;
    double sp = q[Q_STEP_POS], sa = q[Q_STEP_ANG];
    double axes[6][3];
    double Hn[6], desc[3];
    int a, nd = 0, finite = 1, nonzero = 0;
    memset(axes, 0, sizeof(axes));
    for (a = 0; a < 3; a++) {
        axes[2 * a][a] = a < 2 ? sp : sa;
        axes[2 * a + 1][a] = -axes[2 * a][a];
    }
    for (a = 0; a < 6; a++) {
        double Q[3] = {P[0] + axes[a][0], P[1] + axes[a][1], P[2] + axes[a][2]};
        Hn[a] = cost_to_go(t, Q);
    }
    for (a = 0; a < 3; a++) {
        desc[a] = -(Hn[2 * a] - Hn[2 * a + 1]);
        finite &= isfinite(desc[a]) ? 1 : 0;
        nonzero |= desc[a] != 0.0 ? 1 : 0;
    }
    if (finite && nonzero) {
        memcpy(dirs[nd], desc, sizeof(desc));
        scaled_step(dirs[nd++], sp, sa, 0);
    }
    for (a = 0; a < 6; a++) {
        memcpy(dirs[nd++], axes[a], sizeof(axes[a]));
    }
    /* Turns of the sheet about points of the robot's axis, each way (se2.apply of the pivot). */
    double cT = cos(T.th), sT = sin(T.th);
    int np_ = (int)q[Q_N_PIVOTS];
    for (a = 0; a < np_; a++) {
        double xc = q[Q_PIVOTS + a];
        double cx = T.x + cT * xc - sT * 0.0, cy = T.y + sT * xc + cT * 0.0;
        int k;
        for (k = 0; k < 2; k++) {
            double sign = k == 0 ? 1.0 : -1.0;
            dirs[nd][0] = -(P[1] - cy) * sign;
            dirs[nd][1] = (P[0] - cx) * sign;
            dirs[nd][2] = 1.0 * sign;
            scaled_step(dirs[nd++], sp, sa, 0);
        }
    }
    const double *g = q + Q_GOAL;
    dirs[nd][0] = g[0] - P[0];
    dirs[nd][1] = g[1] - P[1];
    dirs[nd][2] = g[2] - P[2];
    scaled_step(dirs[nd++], sp, sa, 1);
    return nd;
}

/* _SheetTree.keys of standing S on a sheet at P. */
static void make_key(const Tree *t, Pose P, Pose S, int64_t *key)
{
    const double *cell = t->q + Q_CELL;
    double two_pi = 2.0 * M_PI;
    double z[KEY_LEN] = {P.x, P.y, np_mod(P.th, two_pi), S.x, S.y, np_mod(S.th, two_pi)};
    int i;
    for (i = 0; i < KEY_LEN; i++) {
        key[i] = (int64_t)rint(z[i] / cell[i]);
    }
}

static size_t key_hash(const int64_t *key)
{
    uint64_t h = 1469598103934665603ULL;
    int i;
    for (i = 0; i < KEY_LEN; i++) {
        h ^= (uint64_t)key[i];
        h *= 1099511628211ULL;
        h ^= h >> 29;
    }
    return (size_t)h;
}

/* The slot of key in the closed set: where it is, else the empty slot where it would go. */
static size_t find_slot(const Tree *t, const int64_t *key)
{
    size_t mask = t->n_slots - 1, i = key_hash(key) & mask;
    while (t->slot_used[i] && memcmp(t->slot_key + KEY_LEN * i, key, sizeof(int64_t) * KEY_LEN)) {
        i = (i + 1) & mask;
    }
    return i;
}

static int is_closed(const Tree *t, const int64_t *key)
{
    return t->slot_used[find_slot(t, key)];
}

static int close_key(Tree *t, const int64_t *key)
{
    if (2 * (t->n_closed + 1) > t->n_slots) {
        size_t old = t->n_slots, i;
        int64_t *ok = t->slot_key;
        unsigned char *ou = t->slot_used;
        t->n_slots = 2 * old;
        t->slot_key = (int64_t *)malloc(sizeof(int64_t) * KEY_LEN * t->n_slots);
        t->slot_used = (unsigned char *)calloc(t->n_slots, 1);
        if (t->slot_key == NULL || t->slot_used == NULL) {
            free(t->slot_key);
            free(t->slot_used);
            t->slot_key = ok;
            t->slot_used = ou;
            t->n_slots = old;
            return -1;
        }
        for (i = 0; i < old; i++) {
            if (ou[i]) {
                size_t s = find_slot(t, ok + KEY_LEN * i);
                t->slot_used[s] = 1;
                memcpy(t->slot_key + KEY_LEN * s, ok + KEY_LEN * i, sizeof(int64_t) * KEY_LEN);
            }
        }
        free(ok);
        free(ou);
    }
    size_t s = find_slot(t, key);
    if (!t->slot_used[s]) {
        t->slot_used[s] = 1;
        memcpy(t->slot_key + KEY_LEN * s, key, sizeof(int64_t) * KEY_LEN);
        t->n_closed++;
    }
    return 0;
}

static int heap_less(const HeapItem *a, const HeapItem *b)
{
    return a->f < b->f || (a->f == b->f && a->count < b->count);
}

static int heap_push(Tree *t, double f, Py_ssize_t node)
{
    if (t->heap_n == t->heap_cap) {
        Py_ssize_t cap = t->heap_cap ? 2 * t->heap_cap : 1024;
        HeapItem *h = (HeapItem *)realloc(t->heap, sizeof(HeapItem) * (size_t)cap);
        if (h == NULL) {
            return -1;
        }
        t->heap = h;
        t->heap_cap = cap;
    }
    HeapItem it = {f, t->count++, node};
    Py_ssize_t i = t->heap_n++;
    while (i > 0) {
        Py_ssize_t up = (i - 1) / 2;
        if (!heap_less(&it, &t->heap[up])) {
            break;
        }
        t->heap[i] = t->heap[up];
        i = up;
    }
    t->heap[i] = it;
    return 0;
}

static Py_ssize_t heap_pop(Tree *t)
{
    HeapItem top = t->heap[0], last = t->heap[--t->heap_n];
    Py_ssize_t i = 0, n = t->heap_n;
    while (2 * i + 1 < n) {
        Py_ssize_t c = 2 * i + 1;
        if (c + 1 < n && heap_less(&t->heap[c + 1], &t->heap[c])) {
            c++;
        }
        if (!heap_less(&t->heap[c], &last)) {
            break;
        }
        t->heap[i] = t->heap[c];
        i = c;
    }
    if (n > 0) {
        t->heap[i] = last;
    }
    return top.node;
}

static int grow_nodes(Tree *t, Py_ssize_t need)
{
    if (need <= t->cap) {
        return 0;
    }
    Py_ssize_t cap = t->cap ? t->cap : 4096;
    while (cap < need) {
        cap *= 2;
    }
    size_t c = (size_t)cap;
    double **d[7] = {&t->T, &t->S, &t->P, &t->h, &t->g, &t->W, &t->dur};
    size_t w[7] = {3, 3, 3, 1, 1, 4, 1};
    int i;
    for (i = 0; i < 7; i++) {
        double *p = (double *)realloc(*d[i], sizeof(double) * w[i] * c);
        if (p == NULL) {
            return -1;
        }
        *d[i] = p;
    }
    Py_ssize_t *par = (Py_ssize_t *)realloc(t->parent, sizeof(Py_ssize_t) * c);
    if (par == NULL) {
        return -1;
    }
    t->parent = par;
    int64_t *k = (int64_t *)realloc(t->key, sizeof(int64_t) * KEY_LEN * c);
    if (k == NULL) {
        return -1;
    }
    t->key = k;
    t->cap = cap;
    return 0;
}

/* _SheetTree.add; the node's index, -1 when out of memory. */
static Py_ssize_t add_node(Tree *t, Pose T, Pose S, Pose P, double h, const int64_t *key,
                           double g, Py_ssize_t parent, const double *w, double dur)
{
    if (grow_nodes(t, t->n + 1) != 0) {
        return -1;
    }
    Py_ssize_t i = t->n++;
    double *Ti = t->T + 3 * i, *Si = t->S + 3 * i, *Pi = t->P + 3 * i;
    Ti[0] = T.x, Ti[1] = T.y, Ti[2] = T.th;
    Si[0] = S.x, Si[1] = S.y, Si[2] = S.th;
    Pi[0] = P.x, Pi[1] = P.y, Pi[2] = P.th;
    t->h[i] = h;
    t->g[i] = g;
    t->parent[i] = parent;
    memcpy(t->key + KEY_LEN * i, key, sizeof(int64_t) * KEY_LEN);
    if (w != NULL) {
        memcpy(t->W + 4 * i, w, sizeof(double) * 4);
    } else {
        memset(t->W + 4 * i, 0, sizeof(double) * 4);
    }
    t->dur[i] = dur;
    return i;
}

static Pose pose_at(const double *p)
{
    Pose r = {p[0], p[1], p[2]};
    return r;
}

/* _SheetTree's root and sheet_search's first push; the root's cost-to-go. */
static double tree_root(Tree *t, Pose T, Pose S)
{
    Pose P = desk_sheet(T, S);
    double Pv[3] = {P.x, P.y, P.th};
    double h = cost_to_go(t, Pv);
    int64_t key[KEY_LEN];
    make_key(t, P, S, key);
    if (add_node(t, T, S, P, h, key, 0.0, -1, NULL, 0.0) < 0 ||
        heap_push(t, t->q[Q_WEIGHT] * h / t->q[Q_SPEED], 0) != 0) {
        return NAN;
    }
    t->closest = 0;
    t->closest_h = h;
    return h;
}

/* The expansion of node n up to its children's clearances (sheet_search's loop body after the
 * motion check): n closed and counted; -1 when its sheet is at the goal, else the number of
 * children made (their end states into T1, S1). */
static int tree_expand(Tree *t, Py_ssize_t n, double *T1, double *S1)
{
    const double *q = t->q;
    if (close_key(t, t->key + KEY_LEN * n) != 0) {
        return -2;
    }
    t->expansions++;
    const double *P = t->P + 3 * n, *g = q + Q_GOAL;
    double dpos = hypot(g[0] - P[0], g[1] - P[1]);
    double dth = fabs(wrap_angle(g[2] - P[2]));
    if (dpos <= q[Q_TOL_P] && dth <= q[Q_TOL_A]) {
        return -1;
    }
    if (t->h[n] < t->closest_h) {
        t->closest_h = t->h[n];
        t->closest = n;
    }
    double dirs[MAX_DIRS][3];
    Pose T = pose_at(t->T + 3 * n), S = pose_at(t->S + 3 * n);
    int nd = step_directions(t, T, P, dirs), i, j, m = 0;
    double cT = cos(T.th), sT = sin(T.th), cS = cos(S.th), sS = sin(S.th);
    Pose r = inverse(S);
    for (i = 0; i < nd; i++) {
        for (j = 0; j < t->n_lams; j++) {
            Pose *a = &t->kid_T[m], *b = &t->kid_S[m];
            if (sheet_step(q, q[Q_WHEEL], T, cT, sT, S, cS, sS, r.x, r.y, dirs[i], t->lams[j],
                           t->kid_w + 4 * m, t->kid_dur + m, a, b)) {
                T1[3 * m] = a->x, T1[3 * m + 1] = a->y, T1[3 * m + 2] = a->th;
                S1[3 * m] = b->x, S1[3 * m + 1] = b->y, S1[3 * m + 2] = b->th;
                m++;
            }
        }
    }
    t->kid_parent = n;
    t->n_kids = m;
    return m;
}

/* sheet_search's pushes of the last expansion's children with clearance rows C (n_kids x
 * NCOL): those clear of every constraint, not closed, with a finite cost-to-go. The number
 * pushed, -1 when out of memory. */
static int tree_push(Tree *t, const double *C)
{
    const double *q = t->q;
    Py_ssize_t n = t->kid_parent;
    int i, j, pushed = 0;
    for (i = 0; i < t->n_kids; i++) {
        int clear = 1;
        for (j = 0; j < NCOL; j++) {
            clear &= C[NCOL * i + j] >= 0.0 ? 1 : 0;
        }
        if (!clear) {
            continue;
        }
        Pose P = desk_sheet(t->kid_T[i], t->kid_S[i]);
        double Pv[3] = {P.x, P.y, P.th};
        double h = cost_to_go(t, Pv);
        int64_t key[KEY_LEN];
        make_key(t, P, t->kid_S[i], key);
        if (is_closed(t, key) || !isfinite(h)) {
            continue;
        }
        double g1 = t->g[n] + t->kid_dur[i];
        Py_ssize_t m = add_node(t, t->kid_T[i], t->kid_S[i], P, h, key, g1, n,
                                t->kid_w + 4 * i, t->kid_dur[i]);
        if (m < 0 || heap_push(t, g1 + q[Q_WEIGHT] * h / q[Q_SPEED], m) != 0) {
            return -1;
        }
        pushed++;
    }
    t->n_kids = 0;
    return pushed;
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

/* get_doubles of count objects; on failure the ones taken are released. */
static int get_all(PyObject **obj, Py_buffer *buf, Py_ssize_t *len, const int *writable,
                   const char **names, int count)
{
    int i, j;
    for (i = 0; i < count; i++) {
        if (get_doubles(obj[i], &buf[i], writable[i], names[i], &len[i]) != 0) {
            for (j = 0; j < i; j++) {
                PyBuffer_Release(&buf[j]);
            }
            return -1;
        }
    }
    return 0;
}

static void release_all(Py_buffer *buf, int count)
{
    int i;
    for (i = 0; i < count; i++) {
        PyBuffer_Release(&buf[i]);
    }
}

static PyObject *py_steps(PyObject *self, PyObject *args)
{
    PyObject *obj[9];
    const char *names[9] = {"robot", "T", "S", "V", "lam", "W", "dur", "T1", "S1"};
    const int writable[9] = {0, 0, 0, 0, 0, 1, 1, 1, 1};
    Py_buffer buf[9];
    Py_ssize_t len[9], i, m = 0;
    double wheel;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOOOdOOOO:steps", &obj[0], &obj[1], &obj[2], &obj[3],
                          &obj[4], &wheel, &obj[5], &obj[6], &obj[7], &obj[8])) {
        return NULL;
    }
    if (get_all(obj, buf, len, writable, names, 9) != 0) {
        return NULL;
    }
    Py_ssize_t n = len[4];
    if (len[0] != R_LEN || len[1] != 3 || len[2] != 3 || len[3] != 3 * n || len[5] < 4 * n ||
        len[6] < n || len[7] < 3 * n || len[8] < 3 * n) {
        release_all(buf, 9);
        PyErr_Format(PyExc_ValueError,
                     "steps: expected robot of %d doubles, T and S of 3, V of 3 n, lam of n, "
                     "W of 4 n, dur of n, T1 and S1 of 3 n doubles", R_LEN);
        return NULL;
    }
    const double *r = (const double *)buf[0].buf, *V = (const double *)buf[3].buf;
    const double *lam = (const double *)buf[4].buf;
    double *W = (double *)buf[5].buf, *dur = (double *)buf[6].buf;
    double *T1 = (double *)buf[7].buf, *S1 = (double *)buf[8].buf;
    Pose T = pose_at((const double *)buf[1].buf), S = pose_at((const double *)buf[2].buf);
    double cT = cos(T.th), sT = sin(T.th), cS = cos(S.th), sS = sin(S.th);
    Pose rr = inverse(S);
    for (i = 0; i < n; i++) {
        Pose a, b;
        if (sheet_step(r, wheel, T, cT, sT, S, cS, sS, rr.x, rr.y, V + 3 * i, lam[i],
                       W + 4 * m, dur + m, &a, &b)) {
            T1[3 * m] = a.x, T1[3 * m + 1] = a.y, T1[3 * m + 2] = a.th;
            S1[3 * m] = b.x, S1[3 * m + 1] = b.y, S1[3 * m + 2] = b.th;
            m++;
        }
    }
    release_all(buf, 9);
    return PyLong_FromSsize_t(m);
}

static void Tree_dealloc(Tree *t)
{
    free(t->table);
    free(t->T);
    free(t->S);
    free(t->P);
    free(t->h);
    free(t->g);
    free(t->W);
    free(t->dur);
    free(t->parent);
    free(t->key);
    free(t->slot_key);
    free(t->slot_used);
    free(t->heap);
    Py_TYPE(t)->tp_free((PyObject *)t);
}

static int Tree_init(Tree *t, PyObject *args, PyObject *kwds)
{
    PyObject *obj[3];
    const char *names[3] = {"params", "lams", "table"};
    const int writable[3] = {0, 0, 0};
    Py_buffer buf[3];
    Py_ssize_t len[3];
    (void)kwds;
    if (t->table != NULL) {
        PyErr_SetString(PyExc_RuntimeError, "Tree: already initialised");
        return -1;
    }
    if (!PyArg_ParseTuple(args, "OOOnnn:Tree", &obj[0], &obj[1], &obj[2], &t->nx, &t->ny,
                          &t->nt)) {
        return -1;
    }
    if (get_all(obj, buf, len, writable, names, 3) != 0) {
        return -1;
    }
    if (len[0] != Q_LEN || len[1] < 1 || len[1] > MAX_LAMS || t->nx < 1 || t->ny < 1 ||
        t->nt < 1 || len[2] != t->nx * t->ny * t->nt) {
        release_all(buf, 3);
        PyErr_Format(PyExc_ValueError,
                     "Tree: expected params of %d doubles, 1 to %d null-space speeds and a "
                     "table of nx * ny * nt doubles", Q_LEN, MAX_LAMS);
        return -1;
    }
    memcpy(t->q, buf[0].buf, sizeof(double) * Q_LEN);
    if (!(t->q[Q_N_PIVOTS] >= 0.0 && t->q[Q_N_PIVOTS] <= MAX_PIVOTS)) {
        release_all(buf, 3);
        PyErr_Format(PyExc_ValueError, "Tree: expected 0 to %d pivots", MAX_PIVOTS);
        return -1;
    }
    memcpy(t->lams, buf[1].buf, sizeof(double) * (size_t)len[1]);
    t->n_lams = (int)len[1];
    t->table = (double *)malloc(sizeof(double) * (size_t)len[2]);
    t->n_slots = 4096;
    t->slot_key = (int64_t *)malloc(sizeof(int64_t) * KEY_LEN * t->n_slots);
    t->slot_used = (unsigned char *)calloc(t->n_slots, 1);
    if (t->table == NULL || t->slot_key == NULL || t->slot_used == NULL) {
        release_all(buf, 3);
        PyErr_NoMemory();
        return -1;
    }
    memcpy(t->table, buf[2].buf, sizeof(double) * (size_t)len[2]);
    release_all(buf, 3);
    t->closest = -1;
    t->closest_h = INFINITY;
    return 0;
}

static int check_node(const Tree *t, Py_ssize_t n)
{
    if (n < 0 || n >= t->n) {
        PyErr_Format(PyExc_IndexError, "node %zd: the tree has %zd nodes", n, t->n);
        return -1;
    }
    return 0;
}

static PyObject *Tree_root(Tree *t, PyObject *args)
{
    PyObject *obj[2];
    const char *names[2] = {"T", "S"};
    const int writable[2] = {0, 0};
    Py_buffer buf[2];
    Py_ssize_t len[2];
    if (!PyArg_ParseTuple(args, "OO:root", &obj[0], &obj[1])) {
        return NULL;
    }
    if (t->table == NULL || t->n != 0) {
        PyErr_SetString(PyExc_RuntimeError, "root: the tree is not new");
        return NULL;
    }
    if (get_all(obj, buf, len, writable, names, 2) != 0) {
        return NULL;
    }
    if (len[0] != 3 || len[1] != 3) {
        release_all(buf, 2);
        PyErr_SetString(PyExc_ValueError, "root: expected T and S of 3 doubles");
        return NULL;
    }
    double h = tree_root(t, pose_at((const double *)buf[0].buf),
                         pose_at((const double *)buf[1].buf));
    release_all(buf, 2);
    if (t->n == 0) {
        return PyErr_NoMemory();
    }
    return PyFloat_FromDouble(h);
}

static PyObject *Tree_pop(Tree *t, PyObject *noargs)
{
    (void)noargs;
    if (t->heap_n == 0) {
        return PyLong_FromLong(-1);
    }
    Py_ssize_t n = heap_pop(t);
    return PyLong_FromSsize_t(is_closed(t, t->key + KEY_LEN * n) ? -2 : n);
}

static PyObject *Tree_motion(Tree *t, PyObject *args)
{
    Py_ssize_t n, len;
    PyObject *o;
    Py_buffer b;
    if (!PyArg_ParseTuple(args, "nO:motion", &n, &o) || check_node(t, n) != 0 ||
        get_doubles(o, &b, 1, "out", &len) != 0) {
        return NULL;
    }
    if (len != 11) {
        PyBuffer_Release(&b);
        PyErr_SetString(PyExc_ValueError, "motion: expected out of 11 doubles");
        return NULL;
    }
    Py_ssize_t p = t->parent[n];
    double *out = (double *)b.buf;
    if (p >= 0) {
        memcpy(out, t->T + 3 * p, sizeof(double) * 3);
        memcpy(out + 3, t->S + 3 * p, sizeof(double) * 3);
        memcpy(out + 6, t->W + 4 * n, sizeof(double) * 4);
        out[10] = t->dur[n];
    }
    PyBuffer_Release(&b);
    return PyLong_FromSsize_t(p);
}

static PyObject *Tree_expand(Tree *t, PyObject *args)
{
    Py_ssize_t n;
    PyObject *obj[2];
    const char *names[2] = {"T1", "S1"};
    const int writable[2] = {1, 1};
    Py_buffer buf[2];
    Py_ssize_t len[2];
    if (!PyArg_ParseTuple(args, "nOO:expand", &n, &obj[0], &obj[1]) || check_node(t, n) != 0 ||
        get_all(obj, buf, len, writable, names, 2) != 0) {
        return NULL;
    }
    if (len[0] < 3 * MAX_KIDS || len[1] < 3 * MAX_KIDS) {
        release_all(buf, 2);
        PyErr_Format(PyExc_ValueError, "expand: expected T1 and S1 of %d doubles", 3 * MAX_KIDS);
        return NULL;
    }
    int m = tree_expand(t, n, (double *)buf[0].buf, (double *)buf[1].buf);
    release_all(buf, 2);
    if (m == -2) {
        return PyErr_NoMemory();
    }
    return PyLong_FromLong(m);
}

static PyObject *Tree_push(Tree *t, PyObject *args)
{
    PyObject *o;
    Py_buffer b;
    Py_ssize_t len;
    if (!PyArg_ParseTuple(args, "O:push", &o) || get_doubles(o, &b, 0, "C", &len) != 0) {
        return NULL;
    }
    if (len != (Py_ssize_t)t->n_kids * NCOL) {
        PyBuffer_Release(&b);
        PyErr_Format(PyExc_ValueError, "push: expected the %d x %d clearances of the last "
                     "expansion's children, got %zd doubles", t->n_kids, NCOL, len);
        return NULL;
    }
    int m = tree_push(t, (const double *)b.buf);
    PyBuffer_Release(&b);
    if (m < 0) {
        return PyErr_NoMemory();
    }
    return PyLong_FromLong(m);
}

static PyObject *Tree_path(Tree *t, PyObject *args)
{
    Py_ssize_t end, j, depth = 0;
    if (!PyArg_ParseTuple(args, "n:path", &end) || check_node(t, end) != 0) {
        return NULL;
    }
    for (j = end; t->parent[j] >= 0; j = t->parent[j]) {
        depth++;
    }
    PyObject *out = PyList_New(depth);
    if (out == NULL) {
        return NULL;
    }
    for (j = end; t->parent[j] >= 0; j = t->parent[j]) {
        const double *w = t->W + 4 * j;
        PyObject *row = Py_BuildValue("(ddddd)", w[0], w[1], w[2], w[3], t->dur[j]);
        if (row == NULL) {
            Py_DECREF(out);
            return NULL;
        }
        PyList_SET_ITEM(out, --depth, row);
    }
    return out;
}

static PyObject *Tree_state(Tree *t, PyObject *args)
{
    Py_ssize_t n, len;
    PyObject *o;
    Py_buffer b;
    if (!PyArg_ParseTuple(args, "nO:state", &n, &o) || check_node(t, n) != 0 ||
        get_doubles(o, &b, 1, "out", &len) != 0) {
        return NULL;
    }
    if (len != 6) {
        PyBuffer_Release(&b);
        PyErr_SetString(PyExc_ValueError, "state: expected out of 6 doubles");
        return NULL;
    }
    memcpy(b.buf, t->T + 3 * n, sizeof(double) * 3);
    memcpy((double *)b.buf + 3, t->S + 3 * n, sizeof(double) * 3);
    PyBuffer_Release(&b);
    return PyFloat_FromDouble(t->h[n]);
}

/* Columns of Tree.nodes: T, S, P, h, g, parent, W, dur, key. */
#define NODE_LEN (3 + 3 + 3 + 1 + 1 + 1 + 4 + 1 + KEY_LEN)

static PyObject *Tree_nodes(Tree *t, PyObject *args)
{
    Py_ssize_t len, i;
    PyObject *o;
    Py_buffer b;
    if (!PyArg_ParseTuple(args, "O:nodes", &o) || get_doubles(o, &b, 1, "out", &len) != 0) {
        return NULL;
    }
    if (len != t->n * NODE_LEN) {
        PyBuffer_Release(&b);
        PyErr_Format(PyExc_ValueError, "nodes: expected out of %zd x %d doubles", t->n,
                     NODE_LEN);
        return NULL;
    }
    double *out = (double *)b.buf;
    for (i = 0; i < t->n; i++) {
        double *r = out + NODE_LEN * i;
        int k;
        memcpy(r, t->T + 3 * i, sizeof(double) * 3);
        memcpy(r + 3, t->S + 3 * i, sizeof(double) * 3);
        memcpy(r + 6, t->P + 3 * i, sizeof(double) * 3);
        r[9] = t->h[i];
        r[10] = t->g[i];
        r[11] = (double)t->parent[i];
        memcpy(r + 12, t->W + 4 * i, sizeof(double) * 4);
        r[16] = t->dur[i];
        for (k = 0; k < KEY_LEN; k++) {
            r[17 + k] = (double)t->key[KEY_LEN * i + k];
        }
    }
    PyBuffer_Release(&b);
    return PyLong_FromSsize_t(t->n);
}

static PyMethodDef tree_methods[] = {
    {"root", (PyCFunction)Tree_root, METH_VARARGS,
     "root(T, S) -> float: add the root state and push it; its cost-to-go [m]."},
    {"pop", (PyCFunction)Tree_pop, METH_NOARGS,
     "pop() -> int: the next node off the open list; -2 when it is closed, -1 when the list "
     "is empty."},
    {"motion", (PyCFunction)Tree_motion, METH_VARARGS,
     "motion(n, out) -> int: node n's parent (-1 at the root); out (11 doubles): the parent's "
     "T, S, then n's wheel speeds and duration."},
    {"expand", (PyCFunction)Tree_expand, METH_VARARGS,
     "expand(n, T1, S1) -> int: close and count node n; -1 when its sheet is at the goal, "
     "else the children made (end states into T1, S1)."},
    {"push", (PyCFunction)Tree_push, METH_VARARGS,
     "push(C) -> int: push the last expansion's children with clearance rows C; how many."},
    {"path", (PyCFunction)Tree_path, METH_VARARGS,
     "path(end) -> list: (w1, w2, w3, w4, duration) from the root to node end."},
    {"state", (PyCFunction)Tree_state, METH_VARARGS,
     "state(n, out) -> float: node n's T and S into out (6 doubles); its cost-to-go."},
    {"nodes", (PyCFunction)Tree_nodes, METH_VARARGS,
     "nodes(out) -> int: every node's T, S, P, h, g, parent, W, dur, key (23 doubles each)."},
    {NULL, NULL, 0, NULL},
};

static PyMemberDef tree_members[] = {
    {"expansions", T_PYSSIZET, offsetof(Tree, expansions), READONLY, "nodes expanded"},
    {"closest", T_PYSSIZET, offsetof(Tree, closest), READONLY,
     "the expanded node of least cost-to-go"},
    {"size", T_PYSSIZET, offsetof(Tree, n), READONLY, "nodes in the tree"},
    {NULL, 0, 0, 0, NULL},
};

static PyTypeObject TreeType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "mobipulator.planning._sheet_kernel.Tree",
    .tp_basicsize = sizeof(Tree),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The node table, closed set and open list of one sheet-space search.",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Tree_init,
    .tp_dealloc = (destructor)Tree_dealloc,
    .tp_methods = tree_methods,
    .tp_members = tree_members,
};

static PyMethodDef methods[] = {
    {"steps", py_steps, METH_VARARGS,
     "steps(robot, T, S, V, lam, wheel, W, dur, T1, S1) -> int\n\n"
     "sheet_track.sheet_steps: the kept rows' wheel speeds, durations and end states into W,\n"
     "dur, T1, S1; returns how many rows were kept."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_sheet_kernel",
    "The sheet-space search's node work in C (twin of planning.sheet_search).", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__sheet_kernel(void)
{
    if (PyType_Ready(&TreeType) < 0) {
        return NULL;
    }
    PyObject *m = PyModule_Create(&module);
    if (m == NULL) {
        return NULL;
    }
    Py_INCREF(&TreeType);
    if (PyModule_AddObject(m, "Tree", (PyObject *)&TreeType) != 0 ||
        PyModule_AddIntConstant(m, "ROBOT_LEN", R_LEN) != 0 ||
        PyModule_AddIntConstant(m, "PARAMS_LEN", Q_LEN) != 0 ||
        PyModule_AddIntConstant(m, "MAX_LAMS", MAX_LAMS) != 0 ||
        PyModule_AddIntConstant(m, "MAX_KIDS", MAX_KIDS) != 0 ||
        PyModule_AddIntConstant(m, "MAX_PIVOTS", MAX_PIVOTS) != 0 ||
        PyModule_AddIntConstant(m, "NODE_LEN", NODE_LEN) != 0) {
        Py_DECREF(&TreeType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}

/*
 * Reeds-Shepp shortest-path lengths for a batch of queries, in C.
 *
 * The optional compiled backend of mobipulator.planning.reeds_shepp.path_lengths. It is a
 * line-by-line port of the scalar kernel reeds_shepp_words.best_candidate (lengths only) and
 * of the frame change of reeds_shepp._local_goal: the same 44 formula evaluations, the same
 * order of floating-point operations, the same acceptance tolerance TOL = 1e-10 (units of r)
 * on segment parameters, the same strict domain tests and the same pruning of families that
 * cannot beat the best length so far. Built without FMA contraction (-ffp-contract=off) and
 * without -ffast-math, it returns what the scalar `distance` returns, bit for bit where the C
 * library's sin, cos, atan2, asin and acos are the ones Python's math module calls.
 *
 * Only the transcendental calls that depend on a formula point's radius (the asin of 8.3, the
 * acos and atan2 of 8.7 and 8.8, the atan2 of 8.2, 8.9 and 8.11) are shared between the point
 * and its time flip, which has the same radius; the values are the ones the scalar kernel
 * computes twice.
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

static const double PI = 3.141592653589793;      /* math.pi */
static const double HALF_PI = 0.5 * 3.141592653589793;
static const double TWO_PI = 2.0 * 3.141592653589793;

/* Wrap an angle known to lie in [-3 pi, 3 pi] to [-pi, pi] with one add (rad). */
static inline double wrap(double a)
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
static inline double flip(double th)
{
    return th >= 0.0 ? PI - th : -PI - th;
}

/* A formula point: polar angle, radius and squared radius of (xi, eta). */
typedef struct {
    double th, rho, r2;
} point;

static inline point make_point(double xi, double eta)
{
    point p;
    p.r2 = xi * xi + eta * eta;
    p.th = atan2(eta, xi);
    p.rho = sqrt(p.r2);
    return p;
}

/* 8.1 L+S+L+ at angle th, radius rho, heading ph. */
static inline void lsl(double th, double rho, double ph, double *best)
{
    if (th >= -TOL) {
        double v = wrap(ph - th);
        if (v >= -TOL) {
            double length = fabs(th) + rho + fabs(v);
            if (length < *best) {
                *best = length;
            }
        }
    }
}

/* 8.2 L+S+R+ (and 8.11 with its own beta and u): t = th + beta, v = t - ph. */
static inline int lsr_ok(double th, double beta, double ph, double *t, double *v)
{
    *t = wrap(th + beta);
    if (*t >= -TOL) {
        *v = wrap(*t - ph);
        return *v >= -TOL;
    }
    return 0;
}

/* 8.3 L+R-L. */
static inline void lrl(double th, double u, double ph, double *best)
{
    double t = wrap(th + 0.5 * u + PI);
    if (t >= -TOL) {
        double v = wrap(ph - t + u);
        double length = fabs(t) - u + fabs(v);
        if (length < *best) {
            *best = length;
        }
    }
}

/* 8.7 L+R+u L-u R-. */
static inline void lrlr_a(double th, double u, double alpha, double ph, double *best)
{
    double t = wrap(th + alpha);
    if (t >= -TOL) {
        double v = wrap(t - 2.0 * u - ph);
        if (v <= TOL) {
            double length = fabs(t) + 2.0 * u + fabs(v);
            if (length < *best) {
                *best = length;
            }
        }
    }
}

/* 8.8 L+R-u L-u R+. */
static inline void lrlr_b(double th, double u, double beta, double ph, double *best)
{
    double t = wrap(th + beta);
    if (t >= -TOL) {
        double v = wrap(t - ph);
        if (v >= -TOL) {
            double length = fabs(t) - 2.0 * u + fabs(v);
            if (length < *best) {
                *best = length;
            }
        }
    }
}

/* 8.9 L+R-(pi/2)S-L-. */
static inline void lrsl(double th, double u, double beta, double ph, double *best)
{
    double t = wrap(th + beta);
    if (t >= -TOL) {
        double v = wrap(ph - HALF_PI - t);
        if (v <= TOL) {
            double length = fabs(t) + fabs(u) + fabs(v) + HALF_PI;
            if (length < *best) {
                *best = length;
            }
        }
    }
}

/* 8.10 L+R-(pi/2)S-R-. */
static inline void lrsr(double th, double u, double ph, double *best)
{
    double t = wrap(th + HALF_PI);
    if (t >= -TOL) {
        double v = wrap(t + HALF_PI - ph);
        if (v <= TOL) {
            double length = fabs(t) + fabs(u) + fabs(v) + HALF_PI;
            if (length < *best) {
                *best = length;
            }
        }
    }
}

/*
 * The evaluations below visit each formula point twice, as the scalar kernel does: first the
 * point itself with heading ph, then its time flip (angle flip(th)) with heading -ph. An
 * unreflected point has ph = phi, a reflected one ph = -phi. The order of points and of the
 * two visits is the scalar kernel's, so the running best, and with it every pruning decision,
 * is the same.
 */

/* 8.1 at one point and its flip. */
static inline void f81(const point *p, double ph, double *best)
{
    if (p->rho < *best) {
        lsl(p->th, p->rho, ph, best);
    }
    if (p->rho < *best) {
        lsl(flip(p->th), p->rho, -ph, best);
    }
}

/* 8.2 at one point and its flip. */
static inline void f82(const point *p, double ph, double *best)
{
    double t, v;
    if (p->r2 >= 4.0) {
        double u = sqrt(p->r2 - 4.0);
        if (u < *best) {
            double beta = atan2(2.0, u);
            if (lsr_ok(p->th, beta, ph, &t, &v)) {
                double length = fabs(t) + u + fabs(v);
                if (length < *best) {
                    *best = length;
                }
            }
            /* Inside: u >= best at the first visit implies it at the second. */
            if (u < *best && lsr_ok(flip(p->th), beta, -ph, &t, &v)) {
                double length = fabs(t) + u + fabs(v);
                if (length < *best) {
                    *best = length;
                }
            }
        }
    }
}

/* 8.3 at one point and its flip. */
static inline void f83(const point *p, double ph, double *best)
{
    double rho = p->rho;
    if (rho <= 4.0) {
        double u = -2.0 * asin(rho < 4.0 ? 0.25 * rho : 1.0);
        if (-u < *best) {
            lrl(p->th, u, ph, best);
        }
        if (-u < *best) {
            lrl(flip(p->th), u, -ph, best);
        }
    }
}

/* 8.7 at one point and its flip. */
static inline void f87(const point *p, double ph, double *best)
{
    double cu = 0.25 * (2.0 + sqrt(p->r2));
    if (cu <= 1.0) {
        double u = acos(cu);
        if (2.0 * u < *best) {
            double su = sqrt(1.0 - cu * cu);
            double c2u = 2.0 * cu * cu - 1.0;
            double a = su - 2.0 * su * cu;
            double b = cu - c2u - 1.0;
            double alpha = atan2(-b, a);
            if (2.0 * (c2u - 2.0 * cu) + 3.0 < 0.0) {
                alpha += PI;
            }
            lrlr_a(p->th, u, alpha, ph, best);
            if (2.0 * u < *best) {
                lrlr_a(flip(p->th), u, alpha, -ph, best);
            }
        }
    }
}

/* 8.8 at one point and its flip. */
static inline void f88(const point *p, double ph, double *best)
{
    double cu = (20.0 - p->r2) / 16.0;
    if (0.0 <= cu && cu <= 1.0) {
        double u = -acos(cu);
        if (-2.0 * u < *best) {
            double su = -sqrt(1.0 - cu * cu);
            double beta = atan2(2.0 - cu, su);
            lrlr_b(p->th, u, beta, ph, best);
            if (-2.0 * u < *best) {
                lrlr_b(flip(p->th), u, beta, -ph, best);
            }
        }
    }
}

/* 8.9 at one point and its flip. */
static inline void f89(const point *p, double ph, double *best)
{
    double rho = p->rho;
    if (rho >= 2.0 - TOL) {
        double r = rho > 2.0 ? sqrt(rho * rho - 4.0) : 0.0;
        double u = 2.0 - r;
        if (HALF_PI - u < *best) {
            double beta = atan2(r, -2.0);
            lrsl(p->th, u, beta, ph, best);
            if (HALF_PI - u < *best) {
                lrsl(flip(p->th), u, beta, -ph, best);
            }
        }
    }
}

/* 8.10 at one point and its flip. */
static inline void f810(const point *p, double ph, double *best)
{
    double rho = p->rho;
    if (rho >= 2.0 - TOL) {
        double u = 2.0 - rho;
        if (HALF_PI - u < *best) {
            lrsr(p->th, u, ph, best);
        }
        if (HALF_PI - u < *best) {
            lrsr(flip(p->th), u, -ph, best);
        }
    }
}

/* 8.11 at one point and its flip. */
static inline void f811(const point *p, double ph, double *best)
{
    double t, v;
    if (p->r2 >= 4.0) {
        double u = 4.0 - sqrt(p->r2 - 4.0);
        if (u <= TOL && PI - u < *best) {
            double beta = atan2(4.0 - u, -2.0);
            if (lsr_ok(p->th, beta, ph, &t, &v)) {
                double length = fabs(t) - u + fabs(v) + PI;
                if (length < *best) {
                    *best = length;
                }
            }
            if (PI - u < *best && lsr_ok(flip(p->th), beta, -ph, &t, &v)) {
                double length = fabs(t) - u + fabs(v) + PI;
                if (length < *best) {
                    *best = length;
                }
            }
        }
    }
}

/* The shortest length (units of r) to the goal (x, y, phi) in the start frame in units of r,
 * phi in [-pi, pi]: reeds_shepp_words.best_candidate()[0]. */
static double best_length(double x, double y, double phi)
{
    double s = sin(phi);
    double c = cos(phi);
    double xb = x * c + y * s;
    double yb = x * s - y * c;
    double nph = -phi;
    double best = INFINITY;
    /* "m" points: xi = x - sin, eta = y - 1 + cos (8.1, 8.3, 8.9); "p" points: xi = x + sin,
     * eta = y - 1 - cos (8.2, 8.7, 8.8, 8.10, 8.11); r = reflected pose, b = backwards pose. */
    point m = make_point(x - s, y - 1.0 + c);
    point mr = make_point(x + s, -y - 1.0 + c);
    point p = make_point(x + s, y - 1.0 - c);
    point pr = make_point(x - s, -y - 1.0 - c);
    point mb, mbr;

    f81(&m, phi, &best);
    f81(&mr, nph, &best);
    f82(&p, phi, &best);
    f82(&pr, nph, &best);
    mb = make_point(xb - s, yb - 1.0 + c);
    mbr = make_point(xb + s, -yb - 1.0 + c);
    f83(&m, phi, &best);
    f83(&mr, nph, &best);
    f83(&mb, phi, &best);
    f83(&mbr, nph, &best);
    f87(&p, phi, &best);
    f87(&pr, nph, &best);
    f88(&p, phi, &best);
    f88(&pr, nph, &best);
    /* CCSC: a fixed quarter arc, so nothing shorter than pi/2 can come from here. */
    if (best > HALF_PI) {
        point pb, pbr;
        f89(&m, phi, &best);
        f89(&mr, nph, &best);
        f89(&mb, phi, &best);
        f89(&mbr, nph, &best);
        pb = make_point(xb + s, yb - 1.0 - c);
        pbr = make_point(xb - s, -yb - 1.0 - c);
        f810(&p, phi, &best);
        f810(&pr, nph, &best);
        f810(&pb, phi, &best);
        f810(&pbr, nph, &best);
    }
    /* CCSCC: two fixed quarter arcs. */
    if (best > PI) {
        f811(&p, phi, &best);
        f811(&pr, nph, &best);
    }
    return best;
}

/* Shortest length in m from pose a to pose b: reeds_shepp.distance(a, b, r). */
static inline double pose_length(const double *a, const double *b, double r)
{
    double dx = b[0] - a[0];
    double dy = b[1] - a[1];
    double c = cos(a[2]);
    double s = sin(a[2]);
    double x = (c * dx + s * dy) / r;
    double y = (c * dy - s * dx) / r;
    double phi = remainder(b[2] - a[2], TWO_PI);
    return best_length(x, y, phi) * r;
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
    Py_ssize_t n0, n1, n, i;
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
    {
        const double *q0 = (const double *)b0.buf;
        const double *q1 = (const double *)b1.buf;
        double *out = (double *)bout.buf;
        Py_ssize_t s0 = n0 == 3 ? 0 : 3;
        Py_ssize_t s1 = n1 == 3 ? 0 : 3;
        Py_BEGIN_ALLOW_THREADS
        for (i = 0; i < n; i++) {
            out[i] = pose_length(q0 + i * s0, q1 + i * s1, r);
        }
        Py_END_ALLOW_THREADS
    }
    PyBuffer_Release(&b0);
    PyBuffer_Release(&b1);
    PyBuffer_Release(&bout);
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"path_lengths", py_path_lengths, METH_VARARGS,
     "path_lengths(q0, q1, radius, out) -> None\n\n"
     "Shortest Reeds-Shepp lengths in m from the poses in q0 to those in q1 (buffers of 3 * n\n"
     "or 3 float64: x, y, theta in m, m, rad; one pose is used for every query), written into\n"
     "out (a writable buffer of n float64). Poses must be finite and radius (m) > 0."},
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

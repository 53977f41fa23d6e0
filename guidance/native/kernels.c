/* The per-step arithmetic of the guidance slaves in C (docs/native.md).
 *
 * Each function here is the compiled twin of one method of the readable reference in Python,
 * written operation for operation in the same order so that the two agree to the last bit
 * wherever the C library's functions agree with Python's (docs/native.md, "Agreement"); the
 * sections are those of docs/equations.md:
 *
 *   los_publish         guidance.tracking.LOSGuidance._publish                 (§4)
 *   ctrl_publish        guidance.tracking.BacksteppingController._publish      (§5)
 *   particle_eval       guidance.vessels.ParticleVS._evaluate                  (§3a)
 *   synergistic_eval    guidance.vessels.SynergisticVS (UnicycleVS._evaluate)  (§3b)
 *   modified_eval       guidance.modified.ModifiedObstacleVS (the same)        (§3c, §9)
 *   potential_eval      guidance.potential.PotentialVS._evaluate               (§3d)
 *   shipfilter_publish  guidance.shipfilter.ShipFilter._publish                (§12, §11)
 *   plant_step          guidance.plant.ShipPlant._do_step, FMI 2.0 Real ports  (docs/ports.md)
 *
 * The slaves keep their values in Python lists (inputs u, outputs y, state); a kernel reads
 * them, computes in locals and writes back only when it has handled the step.  A case it does
 * not handle (an infeasible QP, a vessel at an obstacle's centre) returns False before
 * writing anything, and the slave runs its Python method for that step instead.
 *
 * Built on first use with the compiler and flags of the plant FMU (no fused multiply-add),
 * cached beside the FMU (guidance/native/__init__.py).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#define TWO_PI (2.0 * M_PI)
#define TOL 1e-10
#define MAX_ROWS 64

/* ------------------------------------------------------------------ list access */
static inline int get(PyObject *list, Py_ssize_t i, double *out)
{
    PyObject *o = PyList_GET_ITEM(list, i);
    if (PyFloat_CheckExact(o)) {
        *out = PyFloat_AS_DOUBLE(o);
        return 0;
    }
    *out = PyFloat_AsDouble(o);
    return (*out == -1.0 && PyErr_Occurred()) ? -1 : 0;
}

static inline int put(PyObject *list, Py_ssize_t i, double v)
{
    PyObject *o = PyFloat_FromDouble(v);
    if (o == NULL)
        return -1;
    PyObject *old = PyList_GET_ITEM(list, i);
    PyList_SET_ITEM(list, i, o);
    Py_XDECREF(old);
    return 0;
}

static int list_of(PyObject *o, Py_ssize_t n, const char *what)
{
    if (!PyList_CheckExact(o) || PyList_GET_SIZE(o) < n) {
        PyErr_Format(PyExc_TypeError, "%s must be a list of at least %zd floats", what, n);
        return -1;
    }
    return 0;
}

static int tuple_of(PyObject *o, Py_ssize_t n, const char *what)
{
    if (!PyTuple_CheckExact(o) || PyTuple_GET_SIZE(o) != n) {
        PyErr_Format(PyExc_TypeError, "%s must be a tuple of %zd floats", what, n);
        return -1;
    }
    return 0;
}

static int unpack(PyObject *tup, double *out, Py_ssize_t n)
{
    for (Py_ssize_t i = 0; i < n; i++) {
        out[i] = PyFloat_AsDouble(PyTuple_GET_ITEM(tup, i));
        if (out[i] == -1.0 && PyErr_Occurred())
            return -1;
    }
    return 0;
}

static int read_n(PyObject *list, double *out, Py_ssize_t n)
{
    for (Py_ssize_t i = 0; i < n; i++)
        if (get(list, i, &out[i]) < 0)
            return -1;
    return 0;
}

static int write_n(PyObject *list, Py_ssize_t at, const double *v, Py_ssize_t n)
{
    for (Py_ssize_t i = 0; i < n; i++)
        if (put(list, at + i, v[i]) < 0)
            return -1;
    return 0;
}

/* math.hypot of two finite floats as CPython 3.11 computes it (Modules/mathmodule.c,
 * vector_norm): scale by the larger magnitude's power of two, then the square root of the
 * sum of squares with one Newton correction.  glibc's hypot rounds differently in the last
 * bit now and then; this keeps the kernels equal to the reference. */
static double py_hypot(double x, double y)
{
    x = fabs(x);
    y = fabs(y);
    double max = x > y ? x : y;
    if (max == 0.0 || isinf(max) || isnan(x) || isnan(y))
        return hypot(x, y);
    int max_e;
    frexp(max, &max_e);
    if (max_e < -1023) { /* subnormal: the reference's own branch */
        return hypot(x, y);
    }
    double vec[2] = {x, y};
    double csum = 1.0, frac1 = 0.0, frac2 = 0.0;
    for (int i = 0; i < 2; i++) {
        double v = ldexp(vec[i], -max_e);
        double x2 = v * v;
        /* dl_mul: the product's exact low part, by Dekker's split */
        double c = 134217729.0 * v; /* 2**27 + 1 */
        double hi = c - (c - v);
        double lo = v - hi;
        double pr_lo = ((hi * hi - x2) + 2.0 * hi * lo) + lo * lo;
        double oldcsum = csum;
        csum += x2;
        frac1 += (oldcsum - csum) + x2;
        frac2 += pr_lo;
    }
    double h = sqrt(csum - 1.0 + (frac1 + frac2));
    /* one correction: h -= (h^2 - sum) / (2 h), the square in two parts */
    double c = 134217729.0 * h;
    double hhi = c - (c - h);
    double hlo = h - hhi;
    double pr_hi = h * h;
    double pr_lo = ((hhi * hhi - pr_hi) + 2.0 * hhi * hlo) + hlo * hlo;
    double x2 = -pr_hi;
    double oldcsum = csum;
    csum += x2;
    frac1 += (oldcsum - csum) + x2;
    frac2 += -pr_lo;
    x2 = csum - 1.0 + (frac1 + frac2);
    h += x2 / (2.0 * h);
    return ldexp(h, max_e);
}

/* ------------------------------------------------------------------ LOS (§4) */
/* los_publish(state, u, y[, t]): state = [Delta, acc_u, acc_v]; u the 15 inputs in the order of
 * guidance.tracking.LOS_IN, y the 9 outputs in the order of LOS_OUT. */
/* (the master's publish(t) passes t last; these laws do not depend on it) */
static PyObject *los_publish(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if ((nargs != 3 && nargs != 4) || list_of(args[0], 3, "state") || list_of(args[1], 15, "u")
        || list_of(args[2], 9, "y")) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_TypeError, "los_publish(state, u, y)");
        return NULL;
    }
    double st[3], in[15];
    if (read_n(args[0], st, 3) || read_n(args[1], in, 15))
        return NULL;
    double Delta = st[0], ud = st[1], vd = st[2];
    double qx = in[0], qy = in[1], Zx = in[2], Zy = in[3], qdx = in[4], qdy = in[5];
    double qddx = in[6], qddy = in[7], omega = in[8];
    double px = in[9], py = in[10], psi = in[11], su = in[12], sv = in[13], r = in[14];
    double c = cos(psi), s = sin(psi);
    double ax = ud - r * sv, ay = vd + r * su;
    double pdx = c * su - s * sv, pdy = s * su + c * sv;
    double pddx = c * ax - s * ay, pddy = s * ax + c * ay;
    double omega_dot = 0.0;
    double SZx = -Zy, SZy = Zx;
    double ex = px - qx, ey = py - qy;
    double edx = pdx - qdx, edy = pdy - qdy;
    double eddx = pddx - qddx, eddy = pddy - qddy;
    double x_e = Zx * ex + Zy * ey;
    double y_e = SZx * ex + SZy * ey;
    double Ze_d = Zx * edx + Zy * edy;
    double y_e_dot = SZx * edx + SZy * edy - omega * x_e;
    double y_e_ddot = (SZx * eddx + SZy * eddy - 2.0 * omega * Ze_d - omega_dot * x_e
                       - omega * omega * y_e);
    double D = Delta * Delta + y_e * y_e;
    double chi = remainder(atan2(Zy, Zx) + atan2(-y_e, Delta), TWO_PI);
    double chi_dot = omega - Delta * y_e_dot / D;
    double chi_ddot = omega_dot - Delta * y_e_ddot / D
                      + 2.0 * Delta * y_e * y_e_dot * y_e_dot / (D * D);
    double rr = sqrt(Delta * Delta + y_e * y_e);
    double a = Delta / rr, b = -y_e / rr;
    double out[9] = {x_e, y_e, chi, chi_dot, chi_ddot, a, b, Zx * a - Zy * b, Zy * a + Zx * b};
    if (write_n(args[2], 0, out, 9))
        return NULL;
    Py_RETURN_NONE;
}

/* los_step(state, prev, u, t, h): LOSGuidance._do_step, the OS acceleration as the backward
 * difference of [u, v] over the step; prev = [u, v, have] (written). */
static PyObject *los_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    double pv[3], su, sv;
    if (nargs != 5 || list_of(args[0], 3, "state") || list_of(args[1], 3, "prev")
        || list_of(args[2], 15, "u")) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_TypeError, "los_step(state, prev, u, t, h)");
        return NULL;
    }
    double h = PyFloat_AsDouble(args[4]);
    if ((h == -1.0 && PyErr_Occurred()) || read_n(args[1], pv, 3) || get(args[2], 12, &su)
        || get(args[2], 13, &sv))
        return NULL;
    if (pv[2] != 0.0) {
        double acc[2] = {(su - pv[0]) / h, (sv - pv[1]) / h};
        if (write_n(args[0], 1, acc, 2))
            return NULL;
    }
    double np[3] = {su, sv, 1.0};
    if (write_n(args[1], 0, np, 3))
        return NULL;
    Py_RETURN_NONE;
}

/* ------------------------------------------------------------------ controller (§5) */
/* ctrl_publish(gains, eI, u, y[, t]): gains = (k1x, k1y, k1p, m1, m2, m3, d1, d2, d3, k21, k22,
 * k23, ki1, ki2, ki3); eI = [eI_x, eI_y, eI_psi]; u the 17 inputs of guidance.tracking.C_IN,
 * y the 13 outputs of C_OUT. */
static PyObject *ctrl_publish(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if ((nargs != 4 && nargs != 5) || tuple_of(args[0], 15, "gains") || list_of(args[1], 3, "eI")
        || list_of(args[2], 17, "u") || list_of(args[3], 13, "y")) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_TypeError, "ctrl_publish(gains, eI, u, y)");
        return NULL;
    }
    double g[15], eI[3], in[17];
    if (unpack(args[0], g, 15) || read_n(args[1], eI, 3) || read_n(args[2], in, 17))
        return NULL;
    double k1x = g[0], k1y = g[1], k1p = g[2], m1 = g[3], m2 = g[4], m3 = g[5];
    double d1 = g[6], d2 = g[7], d3 = g[8], k21 = g[9], k22 = g[10], k23 = g[11];
    double ki1 = g[12], ki2 = g[13], ki3 = g[14];
    double px = in[0], py = in[1], psi = in[2], u = in[3], v = in[4], r = in[5];
    double qx = in[6], qy = in[7], qdx = in[8], qdy = in[9], qddx = in[10], qddy = in[11];
    double chi = in[14], chi_dot = in[15], chi_ddot = in[16];
    double c = cos(psi), s = sin(psi);
    double ex = px - qx, ey = py - qy;
    double z1x = c * ex + s * ey, z1y = -s * ex + c * ey;
    double z1p = remainder(psi - chi, TWO_PI);
    double rqx = c * qdx + s * qdy, rqy = -s * qdx + c * qdy;
    double rqax = c * qddx + s * qddy, rqay = -s * qddx + c * qddy;
    double ax = -k1x * z1x + rqx, ay = -k1y * z1y + rqy;
    double ap = -k1p * z1p + chi_dot;
    double z2u = u - ax, z2v = v - ay, z2r = r - ap;
    double adx = k1x * (-r * z1y - u) + (k1x * rqx + r * rqy) + rqax;
    double ady = k1y * (r * z1x - v) + (k1y * rqy - r * rqx) + rqay;
    double adp = -k1p * (r - chi_dot) + chi_ddot;
    double out[13] = {
        -z1x + d1 * ax + m1 * adx - k21 * z2u - ki1 * eI[0],
        -z1y + d2 * ay + m2 * ady - k22 * z2v - ki2 * eI[1],
        -z1p + d3 * ap + m3 * adp - k23 * z2r - ki3 * eI[2],
        z1x, z1y, z1p, z2u, z2v, z2r,
        0.5 * (z1x * z1x + z1y * z1y + z1p * z1p + m1 * z2u * z2u + m2 * z2v * z2v
               + m3 * z2r * z2r),
        eI[0], eI[1], eI[2]};
    if (write_n(args[3], 0, out, 13))
        return NULL;
    Py_RETURN_NONE;
}

/* ctrl_step(eI, u, y, t, h): BacksteppingController._do_step, e_I += [x_e, y_e, z1_psi] h. */
static PyObject *ctrl_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    double eI[3], xe, ye, zp;
    if (nargs != 5 || list_of(args[0], 3, "eI") || list_of(args[1], 17, "u")
        || list_of(args[2], 13, "y")) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_TypeError, "ctrl_step(eI, u, y, t, h)");
        return NULL;
    }
    double h = PyFloat_AsDouble(args[4]);
    if ((h == -1.0 && PyErr_Occurred()) || read_n(args[0], eI, 3) || get(args[1], 12, &xe)
        || get(args[1], 13, &ye) || get(args[2], 5, &zp))
        return NULL;
    eI[0] += xe * h;
    eI[1] += ye * h;
    eI[2] += zp * h;
    if (write_n(args[0], 0, eI, 3))
        return NULL;
    Py_RETURN_NONE;
}

/* kinematic_step(cfg, y, t, h): KinematicTarget._do_step, the target at t + h; cfg = (x, y,
 * vx, vy, course, speed, Z1, Z2, t_start). */
static PyObject *kinematic_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    double c[9];
    if (nargs != 4 || tuple_of(args[0], 9, "cfg") || unpack(args[0], c, 9)
        || list_of(args[1], 8, "y"))
        return NULL;
    double t = PyFloat_AsDouble(args[2]), h = PyFloat_AsDouble(args[3]);
    if (PyErr_Occurred())
        return NULL;
    double tt = t + h, o[8];
    if (tt >= c[8]) {
        double dt = tt - c[8];
        double v[8] = {c[0] + c[2] * dt, c[1] + c[3] * dt, c[2], c[3], c[4], c[5], c[6], c[7]};
        memcpy(o, v, sizeof o);
    } else {
        double v[8] = {c[0], c[1], 0.0, 0.0, c[4], 0.0, c[6], c[7]};
        memcpy(o, v, sizeof o);
    }
    if (write_n(args[1], 0, o, 8))
        return NULL;
    Py_RETURN_NONE;
}

/* ------------------------------------------------------------------ the 2-D QP (§3a) */
typedef struct {
    double a1, a2, b;
} Row2;

static int feasible2(const Row2 *rows, const double *scale, int n, double x, double y)
{
    for (int i = 0; i < n; i++)
        if (rows[i].a1 * x + rows[i].a2 * y - rows[i].b > TOL * scale[i] * (1.0 + fabs(x) + fabs(y)))
            return 0;
    return 1;
}

/* guidance.qp._qp2 without bounds: 1 and the answer when the exact fast path solves it, 0
 * when the reference must take the soft fallback. */
static int qp2(double v1, double v2, double q11, double q12, double q22, const Row2 *rows,
               int n, double *ux, double *uy)
{
    double det = q11 * q22 - q12 * q12;
    double i11 = q22 / det, i12 = -q12 / det, i22 = q11 / det;
    double scale[MAX_ROWS] = {0.0};
    for (int i = 0; i < n; i++) {
        scale[i] = 1.0 + fabs(rows[i].b);
        if (rows[i].a1 == 0.0 && rows[i].a2 == 0.0 && rows[i].b < 0.0)
            return 0;
    }
    if (feasible2(rows, scale, n, v1, v2)) {
        *ux = v1;
        *uy = v2;
        return 1;
    }
    int found = 0;
    double bx = 0.0, by = 0.0, best = INFINITY;
#define CONSIDER(X, Y)                                                                     \
    do {                                                                                   \
        double x_ = (X), y_ = (Y);                                                         \
        if (feasible2(rows, scale, n, x_, y_)) {                                           \
            double dx_ = x_ - v1, dy_ = y_ - v2;                                           \
            double c_ = q11 * dx_ * dx_ + 2.0 * q12 * dx_ * dy_ + q22 * dy_ * dy_;         \
            if (c_ < best) {                                                               \
                bx = x_; by = y_; best = c_; found = 1;                                    \
            }                                                                              \
        }                                                                                  \
    } while (0)
    for (int i = 0; i < n; i++) {
        double a1 = rows[i].a1, a2 = rows[i].a2, b = rows[i].b;
        double g1 = i11 * a1 + i12 * a2, g2 = i12 * a1 + i22 * a2;
        double den = a1 * g1 + a2 * g2;
        if (den > 0.0) {
            double lam = (a1 * v1 + a2 * v2 - b) / den;
            CONSIDER(v1 - lam * g1, v2 - lam * g2);
        }
    }
    for (int i = 0; i < n; i++) {
        double a1 = rows[i].a1, a2 = rows[i].a2, b = rows[i].b;
        for (int j = i + 1; j < n; j++) {
            double c1 = rows[j].a1, c2 = rows[j].a2, d = rows[j].b;
            double dt = a1 * c2 - a2 * c1;
            if (fabs(dt) > 1e-14 * (fabs(a1 * c2) + fabs(a2 * c1)) && dt != 0.0)
                CONSIDER((b * c2 - a2 * d) / dt, (a1 * d - b * c1) / dt);
        }
    }
#undef CONSIDER
    if (!found)
        return 0;
    *ux = bx;
    *uy = by;
    return 1;
}

/* The outputs every VS has (guidance.vessels.VS_OUT) from the quantities of one evaluation
 * (VirtualVessel._publish_common). */
typedef struct {
    double L, T1, T2, N1, N2, d1x, d1y, d2x, d2y;
} PathC;

static void common_out(const PathC *p, double *o, double qx, double qy, double Zx, double Zy,
                       double qdx, double qdy, double qddx, double qddy, double omega,
                       double U1, double U2, double V1, double V2, double clearance,
                       int active, double jumps, int feasible, double slack)
{
    double ex = qx - p->d1x, ey = qy - p->d1y;
    o[0] = qx;
    o[1] = qy;
    o[2] = atan2(Zy, Zx);
    o[3] = Zx;
    o[4] = Zy;
    o[5] = qdx;
    o[6] = qdy;
    o[7] = qddx;
    o[8] = qddy;
    o[9] = omega;
    o[10] = (p->T1 * ex + p->T2 * ey) / p->L;
    o[11] = (p->N1 * ex + p->N2 * ey) / p->L;
    o[12] = p->T1 * ex + p->T2 * ey;
    o[13] = p->T1 * qdx + p->T2 * qdy;
    o[14] = py_hypot(qx - p->d2x, qy - p->d2y);
    o[15] = U1;
    o[16] = U2;
    o[17] = V1;
    o[18] = V2;
    o[19] = clearance;
    o[20] = active ? 1.0 : 0.0;
    o[21] = feasible ? 1.0 : 0.0;
    o[22] = jumps;
    o[23] = slack;
}

static int path_of(PyObject *tup, PathC *p)
{
    double v[9];
    if (tuple_of(tup, 9, "path") || unpack(tup, v, 9))
        return -1;
    p->L = v[0]; p->T1 = v[1]; p->T2 = v[2]; p->N1 = v[3]; p->N2 = v[4];
    p->d1x = v[5]; p->d1y = v[6]; p->d2x = v[7]; p->d2y = v[8];
    return 0;
}

/* The circles' centres and velocities (lists of [x, y]) and radii (a tuple). */
static int circles(PyObject *c, PyObject *v, PyObject *radii, int n, double *cx, double *cy,
                   double *vx, double *vy, double *r)
{
    if (list_of(c, n, "centres") || list_of(v, n, "velocities") || !PyTuple_CheckExact(radii)
        || PyTuple_GET_SIZE(radii) != n) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_TypeError, "radii must be a tuple, one per centre");
        return -1;
    }
    for (int i = 0; i < n; i++) {
        PyObject *ci = PyList_GET_ITEM(c, i), *vi = PyList_GET_ITEM(v, i);
        if (list_of(ci, 2, "centre") || list_of(vi, 2, "velocity"))
            return -1;
        if (get(ci, 0, &cx[i]) || get(ci, 1, &cy[i]) || get(vi, 0, &vx[i])
            || get(vi, 1, &vy[i]))
            return -1;
        r[i] = PyFloat_AsDouble(PyTuple_GET_ITEM(radii, i));
        if (r[i] == -1.0 && PyErr_Occurred())
            return -1;
    }
    return 0;
}

/* Heading, q_ddot and omega of a VS given by its velocity (VirtualVessel._velocity_rates);
 * prev = [qdx, qdy, psi, have] is read here and written by the caller on success. */
static void velocity_rates(const PathC *p, const double *prev, int have_h, double h,
                           double qdx, double qdy, double *Zx, double *Zy, double *qddx,
                           double *qddy, double *omega, double *psi)
{
    double sp = py_hypot(qdx, qdy);
    if (sp > 0.0) {
        *Zx = qdx / sp;
        *Zy = qdy / sp;
    } else {
        *Zx = p->T1;
        *Zy = p->T2;
    }
    *psi = atan2(*Zy, *Zx);
    if (!have_h || prev[3] == 0.0) {
        *qddx = *qddy = *omega = 0.0;
    } else {
        *qddx = (qdx - prev[0]) / h;
        *qddy = (qdy - prev[1]) / h;
        *omega = remainder(*psi - prev[2], TWO_PI) / h;
    }
}

/* The optional last argument of the VS kernels: the step h of the flow to apply before the
 * evaluation (the VS's _flow, committed at once: a declined evaluation then runs on the
 * flowed state, as the reference's do_step does), or None for no flow. */
static int flow_arg(PyObject *const *args, Py_ssize_t nargs, Py_ssize_t at, double *h)
{
    if (nargs <= at || args[at] == Py_None)
        return 0;
    *h = PyFloat_AsDouble(args[at]);
    return (*h == -1.0 && PyErr_Occurred()) ? -1 : 1;
}

/* The trailing arguments of the particle and potential kernels: the outputs y (24 + 3 n),
 * the step h (None before the first: *have_h 0) and the optional flow step; with a flow,
 * the Euler step pos += vel fh (the particle's xi and U, the potential's q and q_dot), pos
 * written back to its list. */
static int point_args(PyObject *const *args, Py_ssize_t nargs, Py_ssize_t n, PyObject *pos_list,
                      PyObject *vel_list, double *pos, int *have_h, double *h)
{
    if (list_of(args[8], 24 + 3 * n, "y"))
        return -1;
    *have_h = args[9] != Py_None;
    *h = *have_h ? PyFloat_AsDouble(args[9]) : 0.0;
    if (*h == -1.0 && PyErr_Occurred())
        return -1;
    double fh;
    int flow = flow_arg(args, nargs, 10, &fh);
    if (flow < 0)
        return -1;
    if (flow) {
        double v[2];
        if (read_n(vel_list, v, 2))
            return -1;
        pos[0] += v[0] * fh;
        pos[1] += v[1] * fh;
        if (write_n(pos_list, 0, pos, 2))
            return -1;
    }
    return 0;
}

/* UnicycleVS._advance: q += u Z h, Z += S Z omega h renormalized; q, Z written. */
static int unicycle_flow(PyObject *qlist, PyObject *Zlist, double *q, double *Z, double u,
                         double w, double h)
{
    double Zx = Z[0], Zy = Z[1];
    q[0] += u * Zx * h;
    q[1] += u * Zy * h;
    double zx = Zx - Zy * w * h, zy = Zy + Zx * w * h;
    double nz = py_hypot(zx, zy);
    Z[0] = zx / nz;
    Z[1] = zy / nz;
    return (write_n(qlist, 0, q, 2) || write_n(Zlist, 0, Z, 2)) ? -1 : 0;
}

/* particle_eval(path, params, xi, U, rates, c, v, radii, y, h) -> bool
 * path = (L_p, T1, T2, N1, N2, d1x, d1y, d2x, d2y); params = (u_d, k, Q11, Q22, gamma);
 * xi = [xi1, xi2] (read), U = [U1, U2] and rates = [qdx, qdy, psi, have] (written);
 * c, v: the circles' centres and velocities; radii a tuple; h a float or None. */
static PyObject *particle_eval(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 10 && nargs != 11) {
        PyErr_SetString(PyExc_TypeError,
                        "particle_eval(path, params, xi, U, rates, c, v, radii, y, h[, flow])");
        return NULL;
    }
    PathC p;
    double prm[5], xi[2], rates[4];
    if (path_of(args[0], &p) || tuple_of(args[1], 5, "params") || unpack(args[1], prm, 5)
        || list_of(args[2], 2, "xi") || read_n(args[2], xi, 2) || list_of(args[3], 2, "U")
        || list_of(args[4], 4, "rates") || read_n(args[4], rates, 4))
        return NULL;
    Py_ssize_t n = PyTuple_Check(args[7]) ? PyTuple_GET_SIZE(args[7]) : -1;
    if (n < 0 || n > MAX_ROWS)
        Py_RETURN_FALSE;
    double cx[MAX_ROWS], cy[MAX_ROWS], vx[MAX_ROWS], vy[MAX_ROWS], rad[MAX_ROWS];
    double Bs[MAX_ROWS];
    if (circles(args[5], args[6], args[7], (int)n, cx, cy, vx, vy, rad))
        return NULL;
    PyObject *y = args[8];
    int have_h;
    double h;
    if (point_args(args, nargs, n, args[2], args[3], xi, &have_h, &h)) /* ParticleVS._flow */
        return NULL;
    double u_d = prm[0], k = prm[1], Q11 = prm[2], Q22 = prm[3], gamma = prm[4];
    double L = p.L, xi1 = xi[0], xi2 = xi[1];
    double qx = L * (xi1 * p.T1 + xi2 * p.N1) + p.d1x;
    double qy = L * (xi1 * p.T2 + xi2 * p.N2) + p.d1y;
    double ud = u_d / L;
    double V2 = -k * tanh(xi2);
    double m = ud * ud - V2 * V2;
    double V1 = sqrt(m > 0.0 ? m : 0.0);
    Row2 rows[MAX_ROWS];
    double clearance = INFINITY;
    for (int i = 0; i < n; i++) {
        double dx = qx - cx[i], dy = qy - cy[i];
        double rho = py_hypot(dx, dy);
        if (rho == 0.0)
            Py_RETURN_FALSE; /* the reference raises its BarrierError */
        double nx = dx / rho, ny = dy / rho;
        double B = rho - rad[i];
        Bs[i] = B;
        rows[i].a1 = -L * (nx * p.T1 + ny * p.T2);
        rows[i].a2 = -L * (nx * p.N1 + ny * p.N2);
        rows[i].b = gamma * B - (nx * vx[i] + ny * vy[i]);
        double cl = py_hypot(qx - cx[i], qy - cy[i]) - rad[i];
        if (cl < clearance)
            clearance = cl;
    }
    double U1, U2;
    if (!qp2(V1, V2, Q11, 0.0, Q22, rows, (int)n, &U1, &U2))
        Py_RETURN_FALSE; /* the soft fallback: the reference's */
    double qdx = L * (p.T1 * U1 + p.N1 * U2), qdy = L * (p.T2 * U1 + p.N2 * U2);
    double Zx, Zy, qddx, qddy, omega, psi;
    velocity_rates(&p, rates, have_h, h, qdx, qdy, &Zx, &Zy, &qddx, &qddy, &omega, &psi);
    double o[24];
    common_out(&p, o, qx, qy, Zx, Zy, qdx, qdy, qddx, qddy, omega, U1, U2, V1, V2, clearance,
               !(U1 == V1 && U2 == V2), 0.0, 1, 0.0);
    double nU[2] = {U1, U2}, nr[4] = {qdx, qdy, psi, 1.0};
    if (write_n(y, 0, o, 24) || write_n(args[3], 0, nU, 2) || write_n(args[4], 0, nr, 4))
        return NULL;
    for (int i = 0; i < n; i++)
        if (put(y, 24 + 3 * i, Bs[i]))
            return NULL;
    Py_RETURN_TRUE;
}

/* ------------------------------------------------------------------ the unicycles (§3b, §3c) */
/* guidance.qp.solve_1d's exact path: 1 and w when it solves it, 0 for the soft fallback. */
static int qp1(double V, const double *a, const double *b, int n, double lo, double hi,
               double *w)
{
    double L = lo, H = hi, zero_bad = 0.0;
    for (int i = 0; i < n; i++) {
        if (a[i] > 0.0) {
            double x = b[i] / a[i];
            if (x < H) H = x;
        } else if (a[i] < 0.0) {
            double x = b[i] / a[i];
            if (x > L) L = x;
        } else if (b[i] < 0.0) {
            if (-b[i] > zero_bad) zero_bad = -b[i];
        }
    }
    double tol = TOL * (1.0 + fabs(L) + fabs(H));
    if (!(L <= H + tol && zero_bad == 0.0))
        return 0;
    double x = (L <= V && V <= H) ? V : (V < L ? L : H);
    if (lo > x) x = lo; /* min(max(w, lo), hi) */
    if (hi < x) x = hi;
    *w = x;
    return 1;
}

/* guidance.qp._soft_1d: the soft fallback in 1-D, exactly as there: minimize
 * 1/2 (w - V)^2 + rho/2 sum v_i^2 on [lo, hi] piece by piece between the rows' breakpoints
 * (sums in the rows' order, as Python's sum adds them); *margin the largest normalized
 * violation. */
#define SOFT_WEIGHT 1e4
static double soft1_cost(double w, double V, const double *aa, const double *bb, int m)
{
    double pen = 0.0;
    for (int i = 0; i < m; i++) {
        double x = aa[i] * w - bb[i];
        pen += pow(x > 0.0 ? x : 0.0, 2.0);
    }
    return 0.5 * pow(w - V, 2.0) + 0.5 * SOFT_WEIGHT * pen;
}

static int cmp_double(const void *x, const void *y)
{
    double a = *(const double *)x, b = *(const double *)y;
    return (a > b) - (a < b);
}

static void soft1(double V, const double *a, const double *b, int n, double lo, double hi,
                  double *w_out, double *margin)
{
    double rho = SOFT_WEIGHT;
    double aa[MAX_ROWS], bb[MAX_ROWS], pts[MAX_ROWS + 2];
    int m = 0, np = 0;
    for (int i = 0; i < n; i++)
        if (a[i] != 0.0) {
            aa[m] = a[i] / fabs(a[i]);
            bb[m] = b[i] / fabs(a[i]);
            m++;
        }
    /* {lo, hi, *(b/a for ... if lo < b/a < hi)}: a set (the first of equal values kept) */
    double cand[MAX_ROWS + 2];
    int nc = 0;
    cand[nc++] = lo;
    cand[nc++] = hi;
    for (int i = 0; i < m; i++) {
        double x = bb[i] / aa[i];
        if (lo < x && x < hi)
            cand[nc++] = x;
    }
    for (int i = 0; i < nc; i++) {
        int seen = 0;
        for (int j = 0; j < np; j++)
            if (pts[j] == cand[i])
                seen = 1;
        if (!seen)
            pts[np++] = cand[i];
    }
    qsort(pts, (size_t)np, sizeof(double), cmp_double);
    int found = 0;
    double best = 0.0, best_c = INFINITY;
    for (int k = 0; k < np - 1; k++) {
        double L = pts[k], H = pts[k + 1];
        double mid = isfinite(L + H) ? 0.5 * (L + H)
                     : (isfinite(H) ? H - 1.0 : (isfinite(L) ? L + 1.0 : 0.0));
        double sab = 0.0, saa = 0.0;
        for (int i = 0; i < m; i++)
            if (aa[i] * mid - bb[i] > 0.0) {
                sab += aa[i] * bb[i];
                saa += aa[i] * aa[i];
            }
        double num = V + rho * sab, den = 1.0 + rho * saa;
        double w = num / den;
        if (L > w) w = L;
        if (H < w) w = H;
        double c = soft1_cost(w, V, aa, bb, m);
        if (c < best_c) {
            best = w;
            best_c = c;
            found = 1;
        }
    }
    if (!found) {
        best = V;
        if (lo > best) best = lo;
        if (hi < best) best = hi;
    }
    double mg = 0.0;
    for (int i = 0; i < m; i++) {
        double x = aa[i] * best - bb[i];
        if (i == 0 || x > mg)
            mg = x;
    }
    *w_out = best;
    *margin = 0.0 > mg ? 0.0 : mg;
}

/* B0 of guidance.barriers.b0 on the circle (px, py, r): B, L_f B, L_g B; 0 at the centre. */
static int b0(double qx, double qy, double Zx, double Zy, double px, double py, double r,
              double t0, double u_d, double vx, double vy, double *B, double *LfB,
              double *LgB)
{
    double dx = qx - px, dy = qy - py;
    double rho = py_hypot(dx, dy);
    if (rho == 0.0)
        return 0;
    double nx = dx / rho, ny = dy / rho;
    double b = -nx * Zy + ny * Zx;
    if (vx == 0.0 && vy == 0.0) {
        double a = nx * Zx + ny * Zy;
        *B = r - rho - t0 * u_d * a;
        *LfB = -u_d * a - t0 * u_d * u_d * (1.0 - a * a) / rho;
        *LgB = -t0 * u_d * b;
        return 1;
    }
    double wx = u_d * Zx - vx, wy = u_d * Zy - vy;
    double nw = nx * wx + ny * wy;
    *B = r - rho - t0 * nw;
    *LfB = -nw - t0 * (wx * wx + wy * wy - nw * nw) / rho;
    *LgB = -t0 * u_d * b;
    return 1;
}

/* The inline nominals of UnicycleVS._nominal: 0 = "los" (method 1), 1 = "heading". */
static double unicycle_nominal(const PathC *p, int kind, double omega_sat, double Delta,
                               double lam, double qx, double qy, double Zx, double Zy)
{
    if (kind == 1)
        return -(p->N1 * Zx + p->N2 * Zy);
    double e2 = p->N1 * (qx - p->d1x) + p->N2 * (qy - p->d1y);
    double rr = sqrt(Delta * Delta + e2 * e2);
    double a = Delta / rr, b = -e2 / rr;
    double Zdx = p->T1 * a - p->T2 * b, Zdy = p->T2 * a + p->T1 * b;
    double zt1 = Zdx * Zx + Zdy * Zy;
    double zt2 = -Zdy * Zx + Zdx * Zy;
    return -omega_sat * zt2 / sqrt(1.0 - lam * lam * zt1 * zt1);
}

static int long_list(PyObject *o, Py_ssize_t n, const char *what, long *out)
{
    if (list_of(o, n, what))
        return -1;
    for (Py_ssize_t i = 0; i < n; i++) {
        out[i] = PyLong_AsLong(PyList_GET_ITEM(o, i));
        if (out[i] == -1 && PyErr_Occurred())
            return -1;
    }
    return 0;
}

static int doubles_of(PyObject *o, Py_ssize_t n, const char *what, double *out)
{
    PyObject *seq = PySequence_Fast(o, what);
    if (seq == NULL)
        return -1;
    if (PySequence_Fast_GET_SIZE(seq) != n) {
        Py_DECREF(seq);
        PyErr_Format(PyExc_TypeError, "%s needs %zd entries", what, n);
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        out[i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(seq, i));
        if (out[i] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(seq);
            return -1;
        }
    }
    Py_DECREF(seq);
    return 0;
}

/* The unicycle kernels' optional trailing flow argument (at): UnicycleVS._flow before the
 * evaluation, the Euler step at u_d with the omega of the last outputs y[9]; -1 on an error.
 * This and the next are inlined into both kernels: one body, no call in their step. */
static inline __attribute__((always_inline)) int
unicycle_flow_arg(PyObject *const *args, Py_ssize_t nargs, Py_ssize_t at, PyObject *y,
                  double *q, double *Z, double u_d)
{
    double fh, w0;
    int flow = flow_arg(args, nargs, at, &fh);
    if (flow < 0 || (flow && (get(y, 9, &w0) || unicycle_flow(args[2], args[3], q, Z, u_d, w0,
                                                                  fh))))
        return -1;
    return 0;
}

/* The unicycles' 1-D QP on omega over the rows (a, b) with solve_1d's soft fallback, as
 * there, and the 24 common outputs written to y; -1 on an error. */
static inline __attribute__((always_inline)) int
unicycle_solve_out(const PathC *p, PyObject *y, double qx, double qy, double Zx, double Zy,
                   double u_d, double ws, double V1, const double *a, const double *b, int n,
                   double clearance, double jumps)
{
    double w, slack = 0.0;
    int feasible = qp1(V1, a, b, n, -ws, ws, &w);
    if (!feasible)
        soft1(V1, a, b, n, -ws, ws, &w, &slack);
    double o[24];
    common_out(p, o, qx, qy, Zx, Zy, u_d * Zx, u_d * Zy, -u_d * Zy * w, u_d * Zx * w, w, w,
               0.0, V1, 0.0, clearance, feasible ? w != V1 : 1, jumps, feasible, slack);
    return write_n(y, 0, o, 24) ? -1 : 0;
}

/* The head the unicycle kernels' arguments share: the path, params (k numbers), q and Z
 * (lists of 2, read) and the circles (args 5 to 7: centres, velocities, radii; *n of them).
 * Returns -1 on an error (set), 1 when the kernel declines (more than max circles), else 0. */
static int unicycle_head(PyObject *const *args, int k, Py_ssize_t max, PathC *p, double *prm,
                         double *q, double *Z, Py_ssize_t *n, double *cx, double *cy,
                         double *vx, double *vy, double *rad)
{
    if (path_of(args[0], p) || tuple_of(args[1], k, "params") || unpack(args[1], prm, k)
        || list_of(args[2], 2, "q") || read_n(args[2], q, 2) || list_of(args[3], 2, "Z")
        || read_n(args[3], Z, 2))
        return -1;
    *n = PyTuple_Check(args[7]) ? PyTuple_GET_SIZE(args[7]) : -1;
    if (*n < 0 || *n > max)
        return 1;
    return circles(args[5], args[6], args[7], (int)*n, cx, cy, vx, vy, rad) ? -1 : 0;
}

/* modified_eval(path, params, q, Z, l, c, v, radii, sigmas, deltas, fixed, jumps, y)
 *   -> None (the reference takes this step) or the number of logic jumps taken
 * ModifiedObstacleVS._evaluate with an inline nominal: the jumps, the nominal, B0 on each
 * shifted circle and the 1-D QP on omega.  path as particle_eval; params = (u_d, omega_sat,
 * Delta, lam, gamma, t0, nominal: 0 los / 1 heading); q, Z lists of 2 (read); l the logic
 * list of ints (written); jumps the count before this step. */
static PyObject *modified_eval(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 13 && nargs != 14) {
        PyErr_SetString(PyExc_TypeError, "modified_eval(path, params, q, Z, l, c, v, radii, "
                                         "sigmas, deltas, fixed, jumps, y[, flow])");
        return NULL;
    }
    PathC p;
    double prm[7], q[2], Z[2];
    Py_ssize_t n;
    double cx[MAX_ROWS], cy[MAX_ROWS], vx[MAX_ROWS], vy[MAX_ROWS], rad[MAX_ROWS];
    int head = unicycle_head(args, 7, MAX_ROWS, &p, prm, q, Z, &n, cx, cy, vx, vy, rad);
    if (head)
        return head < 0 ? NULL : Py_NewRef(Py_None);
    double sig[MAX_ROWS], del[MAX_ROWS], fix[MAX_ROWS], Bs[MAX_ROWS], a[MAX_ROWS], b[MAX_ROWS];
    long l[MAX_ROWS];
    if (long_list(args[4], n, "l", l) || doubles_of(args[8], n, "sigmas", sig)
        || doubles_of(args[9], n, "deltas", del) || doubles_of(args[10], n, "fixed", fix))
        return NULL;
    long jumps0 = PyLong_AsLong(args[11]);
    if (jumps0 == -1 && PyErr_Occurred())
        return NULL;
    PyObject *y = args[12];
    if (list_of(y, 24 + 3 * n, "y"))
        return NULL;
    double u_d = prm[0], ws = prm[1], Delta = prm[2], lam = prm[3], gamma = prm[4];
    double t0 = prm[5];
    int kind = (int)prm[6];
    if (unicycle_flow_arg(args, nargs, 13, y, q, Z, u_d))
        return NULL;
    double qx = q[0], qy = q[1], Zx = Z[0], Zy = Z[1];
    long jumped = 0;
    for (int i = 0; i < n; i++) { /* ModifiedObstacleVS._jump */
        if (fix[i] != 0.0)
            continue;
        double sl = (double)l[i] * sig[i], sm = (double)(-l[i]) * sig[i];
        double da = py_hypot(qx - (cx[i] + sl * p.N1), qy - (cy[i] + sl * p.N2));
        double db = py_hypot(qx - (cx[i] + sm * p.N1), qy - (cy[i] + sm * p.N2));
        if (da - db <= -del[i]) {
            l[i] = -l[i];
            jumped++;
        }
    }
    double V1 = unicycle_nominal(&p, kind, ws, Delta, lam, qx, qy, Zx, Zy);
    double clearance = INFINITY;
    for (int i = 0; i < n; i++) {
        double sl = (double)l[i] * sig[i];
        double B, LfB, LgB;
        if (!b0(qx, qy, Zx, Zy, cx[i] + sl * p.N1, cy[i] + sl * p.N2, rad[i] + sig[i], t0, u_d,
                vx[i], vy[i], &B, &LfB, &LgB))
            Py_RETURN_NONE; /* the reference raises its BarrierError */
        Bs[i] = B;
        a[i] = LgB;
        b[i] = -gamma * B - LfB;
        double cl = py_hypot(qx - cx[i], qy - cy[i]) - rad[i];
        if (cl < clearance)
            clearance = cl;
    }
    if (unicycle_solve_out(&p, y, qx, qy, Zx, Zy, u_d, ws, V1, a, b, (int)n, clearance,
                           (double)(jumps0 + jumped)))
        return NULL;
    for (int i = 0; i < n; i++) {
        PyObject *li = PyLong_FromLong(l[i]);
        if (li == NULL)
            return NULL;
        PyList_SetItem(args[4], i, li);
        if (put(y, 24 + 3 * i, Bs[i]) || put(y, 25 + 3 * i, 0.0)
            || put(y, 26 + 3 * i, (double)l[i]))
            return NULL;
    }
    return PyLong_FromLong(jumped);
}

/* B1 of guidance.barriers.b1 on the circle (px, py, r) with logic l1: 0 at the centre. */
static int b1(double qx, double qy, double Zx, double Zy, double px, double py, double r,
              double t1, double u_d, double k1, long l1, double vx, double vy, double *B,
              double *LfB, double *LgB)
{
    double dx = qx - px, dy = qy - py;
    double rho = py_hypot(dx, dy);
    if (rho == 0.0)
        return 0;
    double nx = dx / rho, ny = dy / rho;
    double c = cos((double)l1 * k1), s = sin((double)l1 * k1);
    double RZx = c * Zx - s * Zy, RZy = s * Zx + c * Zy;
    double RSZx = -RZy, RSZy = RZx;
    double P = nx * RZx + ny * RZy;
    double LgP = nx * RSZx + ny * RSZy;
    *B = r - rho - t1 * u_d * (P - sin(k1));
    if (vx == 0.0 && vy == 0.0) {
        double a = nx * Zx + ny * Zy;
        double b = -nx * Zy + ny * Zx;
        double LfP = u_d / rho * b * LgP;
        *LfB = -u_d * a - t1 * u_d * LfP;
        *LgB = -t1 * u_d * LgP;
        return 1;
    }
    double wx = u_d * Zx - vx, wy = u_d * Zy - vy;
    double nw = nx * wx + ny * wy;
    double LfP = (wx * RZx + wy * RZy - nw * P) / rho;
    *LfB = -nw - t1 * u_d * LfP;
    *LgB = -t1 * u_d * LgP;
    return 1;
}

/* The four (B, L_f B, L_g B) of Synergistic.evaluate, in the order (0,-1), (0,1), (1,-1),
 * (1,1); 0 at the centre. */
static int synergistic_values(double qx, double qy, double Zx, double Zy, double px,
                              double py, double r, double vx, double vy, double u_d,
                              const double *cb, double val[4][3])
{
    double t0 = cb[0], t1 = cb[1], k1 = cb[2];
    if (!b0(qx, qy, Zx, Zy, px, py, r, t0, u_d, vx, vy, &val[0][0], &val[0][1], &val[0][2]))
        return 0;
    for (int j = 0; j < 3; j++)
        val[1][j] = val[0][j];
    if (!b1(qx, qy, Zx, Zy, px, py, r, t1, u_d, k1, -1, vx, vy, &val[2][0], &val[2][1],
            &val[2][2]))
        return 0;
    if (!b1(qx, qy, Zx, Zy, px, py, r, t1, u_d, k1, 1, vx, vy, &val[3][0], &val[3][1],
            &val[3][2]))
        return 0;
    return 1;
}

static int slot(long l0, long l1) { return 2 * (int)(l0 != 0) + (l1 > 0 ? 1 : 0); }

/* synergistic_eval(path, params, q, Z, l, c, v, radii, cbf, jumps, y)
 *   -> None (the reference takes this step) or the number of logic jumps taken
 * SynergisticVS._evaluate with an inline nominal: per obstacle the four barrier values, the
 * jump map of Synergistic.jump (ties as there), then the nominal and the 1-D QP.  params =
 * (u_d, omega_sat, Delta, lam, gamma, nominal: 0 los / 1 heading); l the list of [l0, l1]
 * lists of ints (written); cbf a tuple of (t0, t1, k1, delta) per obstacle. */
static PyObject *synergistic_eval(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 11 && nargs != 12) {
        PyErr_SetString(PyExc_TypeError, "synergistic_eval(path, params, q, Z, l, c, v, radii, "
                                         "cbf, jumps, y[, flow])");
        return NULL;
    }
    PathC p;
    double prm[6], q[2], Z[2];
    Py_ssize_t n;
    double cx[MAX_ROWS], cy[MAX_ROWS], vx[MAX_ROWS], vy[MAX_ROWS], rad[MAX_ROWS];
    int head = unicycle_head(args, 6, MAX_ROWS, &p, prm, q, Z, &n, cx, cy, vx, vy, rad);
    if (head)
        return head < 0 ? NULL : Py_NewRef(Py_None);
    double cb[4 * MAX_ROWS], Bs[MAX_ROWS], a[MAX_ROWS], b[MAX_ROWS];
    long l0[MAX_ROWS], l1[MAX_ROWS];
    if (doubles_of(args[8], 4 * n, "cbf", cb) || list_of(args[4], n, "l"))
        return NULL;
    for (Py_ssize_t i = 0; i < n; i++) {
        long pair[2];
        if (long_list(PyList_GET_ITEM(args[4], i), 2, "l[i]", pair))
            return NULL;
        l0[i] = pair[0];
        l1[i] = pair[1];
    }
    long jumps0 = PyLong_AsLong(args[9]);
    if (jumps0 == -1 && PyErr_Occurred())
        return NULL;
    PyObject *y = args[10];
    if (list_of(y, 24 + 3 * n, "y"))
        return NULL;
    double u_d = prm[0], ws = prm[1], Delta = prm[2], lam = prm[3], gamma = prm[4];
    int kind = (int)prm[5];
    if (unicycle_flow_arg(args, nargs, 11, y, q, Z, u_d))
        return NULL;
    double qx = q[0], qy = q[1], Zx = Z[0], Zy = Z[1];
    long jumped = 0;
    int changed[MAX_ROWS];
    double val[MAX_ROWS][4][3];
    for (int i = 0; i < n; i++) { /* SynergisticVS._jump */
        changed[i] = 0;
        if (!synergistic_values(qx, qy, Zx, Zy, cx[i], cy[i], rad[i], vx[i], vy[i], u_d,
                                cb + 4 * i, val[i]))
            Py_RETURN_NONE; /* the reference raises its BarrierError */
        double M = val[i][0][0];
        for (int k = 1; k < 4; k++)
            if (val[i][k][0] < M)
                M = val[i][k][0];
        if (M - val[i][slot(l0[i], l1[i])][0] > -cb[4 * i + 3])
            continue;
        const long order[6][2] = {{0, l1[i]}, {1, l1[i]}, {0, 1}, {1, 1}, {0, -1}, {1, -1}};
        for (int k = 0; k < 6; k++) {
            if (val[i][slot(order[k][0], order[k][1])][0] == M) {
                if (order[k][0] != l0[i] || order[k][1] != l1[i]) {
                    l0[i] = order[k][0];
                    l1[i] = order[k][1];
                    changed[i] = 1;
                    jumped++;
                }
                break;
            }
        }
    }
    double V1 = unicycle_nominal(&p, kind, ws, Delta, lam, qx, qy, Zx, Zy);
    double clearance = INFINITY;
    for (int i = 0; i < n; i++) {
        const double *bv = val[i][slot(l0[i], l1[i])];
        Bs[i] = bv[0];
        a[i] = bv[2];
        b[i] = -gamma * bv[0] - bv[1];
        double cl = py_hypot(qx - cx[i], qy - cy[i]) - rad[i];
        if (cl < clearance)
            clearance = cl;
    }
    if (unicycle_solve_out(&p, y, qx, qy, Zx, Zy, u_d, ws, V1, a, b, (int)n, clearance,
                           (double)(jumps0 + jumped)))
        return NULL;
    for (int i = 0; i < n; i++) {
        if (changed[i]) {
            PyObject *pair = Py_BuildValue("[ll]", l0[i], l1[i]);
            if (pair == NULL)
                return NULL;
            PyList_SetItem(args[4], i, pair);
        }
        if (put(y, 24 + 3 * i, Bs[i]) || put(y, 25 + 3 * i, (double)l0[i])
            || put(y, 26 + 3 * i, (double)l1[i]))
            return NULL;
    }
    return PyLong_FromLong(jumped);
}

/* ------------------------------------------------------------------ ship filter (§12) */
/* ship_rhs(P, S, T, DS): the plant's state derivatives, generated from fmus/model.py's
 * equations (the same strings the plant FMU and fmus.oracle evaluate) into ship_rhs.h. */
#include "ship_rhs.h"

/* shipfilter_publish(cfg, P, static, prev, u, y, out) -> bool
 * ShipFilter._publish: cfg = (alpha, M11, M22, Q11, Q22, h or NaN, X_max, Y_max, N_max,
 * X_rate_max, Y_rate_max, N_rate_max, n_targets, r_1 ... r_T); P the design model's
 * parameters in fmus.model.PARAMETERS order; static a tuple of (x, y, r) triples flattened;
 * prev = [X, Y, N, have] the force of the last step; out = [X, Y, N] (written). */
static PyObject *shipfilter_publish(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 7 && nargs != 8) {
        PyErr_SetString(PyExc_TypeError,
                        "shipfilter_publish(cfg, P, static, prev, u, y, out[, t])");
        return NULL;
    }
    double cfg[12 + MAX_ROWS], P[SHIP_NP], st[3 * MAX_ROWS], prev[4];
    Py_ssize_t ncfg = PyTuple_Check(args[0]) ? PyTuple_GET_SIZE(args[0]) : -1;
    Py_ssize_t nst = PyTuple_Check(args[2]) ? PyTuple_GET_SIZE(args[2]) : -1;
    if (ncfg < 13 || ncfg > 12 + MAX_ROWS || nst < 0 || nst % 3 || nst > 3 * MAX_ROWS)
        Py_RETURN_FALSE;
    if (unpack(args[0], cfg, ncfg) || tuple_of(args[1], SHIP_NP, "P")
        || unpack(args[1], P, SHIP_NP) || unpack(args[2], st, nst)
        || list_of(args[3], 4, "prev") || read_n(args[3], prev, 4))
        return NULL;
    int nt = (int)cfg[12], ns = (int)(nst / 3), n = ns + nt;
    if (nt != ncfg - 13 || n > MAX_ROWS - 4)
        Py_RETURN_FALSE;
    double in[9 + 4 * MAX_ROWS];
    if (list_of(args[4], 9 + 4 * nt, "u") || read_n(args[4], in, 9 + 4 * nt)
        || list_of(args[5], 7, "y") || list_of(args[6], 3, "out"))
        return NULL;
    double alpha = cfg[0], M11 = cfg[1], M22 = cfg[2], Q11 = cfg[3], Q22 = cfg[4];
    double hstep = cfg[5];
    double Xc = in[0], Yc = in[1], Nc = in[2];
    double x = in[3], yy = in[4], psi = in[5], u = in[6], v = in[7], r = in[8];
    double S[6] = {x, yy, psi, u, v, r}, T[3] = {0.0, 0.0, 0.0}, DS[6];
    ship_rhs(P, S, T, DS);
    double ud = DS[3], vd = DS[4];
    double a1 = alpha, a2 = alpha;
    double c = cos(psi), sn = sin(psi);
    Row2 rows[MAX_ROWS];
    double h_min = INFINITY;
    for (int j = 0; j < n; j++) {
        double pjx, pjy, vjx = 0.0, vjy = 0.0, rj;
        if (j < ns) {
            pjx = st[3 * j];
            pjy = st[3 * j + 1];
            rj = st[3 * j + 2];
        } else {
            int k = 9 + 4 * (j - ns);
            pjx = in[k];
            pjy = in[k + 1];
            vjx = in[k + 2];
            vjy = in[k + 3];
            rj = cfg[13 + j - ns];
        }
        double ex = x - pjx, ey = yy - pjy;
        double rho = py_hypot(ex, ey);
        if (rho == 0.0)
            Py_RETURN_FALSE; /* the reference's ZeroDivisionError */
        double nx = ex / rho, ny = ey / rho;
        double Vx = c * u - sn * v - vjx, Vy = sn * u + c * v - vjy;
        double hd = nx * Vx + ny * Vy;
        double ax = ud - r * v, ay = vd + r * u;
        double pddx = c * ax - sn * ay, pddy = sn * ax + c * ay;
        double hdd = nx * pddx + ny * pddy + (Vx * Vx + Vy * Vy - hd * hd) / rho;
        double bX = (nx * c + ny * sn) / M11;
        double bY = (-nx * sn + ny * c) / M22;
        double h = rho - rj;
        if (h < h_min)
            h_min = h;
        rows[j].a1 = -bX;
        rows[j].a2 = -bY;
        rows[j].b = hdd + (a1 + a2) * hd + a1 * a2 * h;
    }
    double lo[3], hi[3];
    for (int j = 0; j < 3; j++) { /* ShipFilter._bounds */
        double a = -INFINITY, b = INFINITY;
        double rate = cfg[9 + j], mx = cfg[6 + j];
        if (rate > 0.0 && prev[3] != 0.0 && !isnan(hstep)) {
            a = prev[j] - rate * hstep;
            b = prev[j] + rate * hstep;
        }
        if (mx > 0.0) {
            if (-mx > a) a = -mx;
            if (mx < b) b = mx;
        }
        lo[j] = a;
        hi[j] = b;
    }
    double N = Nc, X = Xc, Y = Yc;
    if (lo[2] > N) N = lo[2];
    if (hi[2] < N) N = hi[2];
    if (lo[0] > X) X = lo[0];
    if (hi[0] < X) X = hi[0];
    if (lo[1] > Y) Y = lo[1];
    if (hi[1] < Y) Y = hi[1];
    int any = 0;
    for (int j = 0; j < n; j++)
        if (rows[j].a1 * X + rows[j].a2 * Y > rows[j].b)
            any = 1;
    if (any) { /* solve_2d((Xc, Yc), Q, rows, lo, hi): the bounds as rows, in its order */
        int m = n;
        for (int k = 0; k < 2; k++) {
            if (isfinite(hi[k])) {
                rows[m].a1 = k == 0 ? 1.0 : 0.0;
                rows[m].a2 = k == 0 ? 0.0 : 1.0;
                rows[m++].b = hi[k];
            }
            if (isfinite(lo[k])) {
                rows[m].a1 = k == 0 ? -1.0 : 0.0;
                rows[m].a2 = k == 0 ? 0.0 : -1.0;
                rows[m++].b = -lo[k];
            }
        }
        if (!qp2(Xc, Yc, Q11, 0.0, Q22, rows, m, &X, &Y))
            Py_RETURN_FALSE; /* the soft fallback: the reference's */
    }
    int active = !(X == Xc && Y == Yc && N == Nc);
    double o[7] = {X, Y, N, active ? 1.0 : 0.0, 0.0, 0.0, isfinite(h_min) ? h_min : 0.0};
    double f[3] = {X, Y, N};
    if (write_n(args[5], 0, o, 7) || write_n(args[6], 0, f, 3))
        return NULL;
    Py_RETURN_TRUE;
}

/* ------------------------------------------------------------------ potential VS (§3d) */
/* potential_eval(path, params, q, qd, rates, l, obst, jumps, y, h)
 *   -> None (the reference takes this step) or the number of logic jumps taken
 * PotentialVS._evaluate: params = (goal x, goal y, N_p x, N_p y, beta_P); q = [x, y] (read);
 * qd = [q_dot x, q_dot y] and rates (written); l the logic list of ints (written); obst a
 * tuple of (x, y, r, sigma, d_lim) per obstacle, flattened. */
static PyObject *potential_eval(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 10 && nargs != 11) {
        PyErr_SetString(PyExc_TypeError,
                        "potential_eval(path, params, q, qd, rates, l, obst, jumps, y, h[, flow])");
        return NULL;
    }
    PathC p;
    double prm[5], q[2], rates[4], ob[5 * MAX_ROWS], Bs[MAX_ROWS];
    long l[MAX_ROWS];
    Py_ssize_t n5 = PyTuple_Check(args[6]) ? PyTuple_GET_SIZE(args[6]) : -1;
    if (n5 < 0 || n5 % 5 || n5 > 5 * MAX_ROWS)
        Py_RETURN_NONE;
    int n = (int)(n5 / 5);
    if (path_of(args[0], &p) || tuple_of(args[1], 5, "params") || unpack(args[1], prm, 5)
        || list_of(args[2], 2, "q") || read_n(args[2], q, 2) || list_of(args[3], 2, "qd")
        || list_of(args[4], 4, "rates") || read_n(args[4], rates, 4)
        || long_list(args[5], n, "l", l) || unpack(args[6], ob, n5))
        return NULL;
    long jumps0 = PyLong_AsLong(args[7]);
    if (jumps0 == -1 && PyErr_Occurred())
        return NULL;
    PyObject *y = args[8];
    int have_h;
    double h;
    if (point_args(args, nargs, n, args[2], args[3], q, &have_h, &h)) /* PotentialVS._flow */
        return NULL;
    double gx = prm[0], gy = prm[1], Npx = prm[2], Npy = prm[3], beta_P = prm[4];
    double qx = q[0], qy = q[1];
    long jumped = 0;
    for (int i = 0; i < n; i++) { /* barriers.potential_switch */
        const double *o = ob + 5 * i;
        double sl = (double)l[i] * o[3];
        double pmx = o[0] + sl * Npx, pmy = o[1] + sl * Npy;
        double mu_P = beta_P * o[3] / py_hypot(pmx - gx, pmy - gy);
        double rx = qx - gx, ry = qy - gy;
        double nq = py_hypot(rx, ry);
        double npm = py_hypot(pmx - gx, pmy - gy);
        double q2 = Npx * rx + Npy * ry;
        if (nq > npm && (double)l[i] * q2 > mu_P * nq) {
            l[i] = -l[i];
            jumped++;
        }
    }
    double grad_x = qx - gx, grad_y = qy - gy;
    int active = 0;
    for (int i = 0; i < n; i++) { /* barriers.barrier_gradient with the log barrier */
        const double *o = ob + 5 * i;
        double sl = (double)l[i] * o[3];
        double pmx = o[0] + sl * Npx, pmy = o[1] + sl * Npy;
        double r_m = o[2] + o[3], d_lim = o[4];
        double dx = qx - pmx, dy = qy - pmy;
        double rho = py_hypot(dx, dy);
        double d = rho - r_m;
        if (!(d > 0.0))
            Py_RETURN_NONE; /* the reference raises its BarrierError */
        double B = 0.0, dB = 0.0;
        if (!(d > d_lim)) {
            double lg = log(d_lim / d);
            B = pow(d - d_lim, 2.0) * lg;
            dB = (d - d_lim) / d * (d_lim - d + 2.0 * d * lg);
        }
        grad_x += dB * dx / rho;
        grad_y += dB * dy / rho;
        Bs[i] = B;
        if (B > 0.0)
            active = 1;
    }
    double qdx = -grad_x, qdy = -grad_y;
    double Zx, Zy, qddx, qddy, omega, psi;
    velocity_rates(&p, rates, have_h, h, qdx, qdy, &Zx, &Zy, &qddx, &qddy, &omega, &psi);
    double clearance = INFINITY; /* over the original circles (VirtualVessel._clearance) */
    for (int i = 0; i < n; i++) {
        double cl = py_hypot(qx - ob[5 * i], qy - ob[5 * i + 1]) - ob[5 * i + 2];
        if (cl < clearance)
            clearance = cl;
    }
    double o[24];
    common_out(&p, o, qx, qy, Zx, Zy, qdx, qdy, qddx, qddy, omega, qdx, qdy, gx - qx, gy - qy,
               clearance, active, (double)(jumps0 + jumped), 1, 0.0);
    double nqd[2] = {qdx, qdy}, nr[4] = {qdx, qdy, psi, 1.0};
    if (write_n(y, 0, o, 24) || write_n(args[3], 0, nqd, 2) || write_n(args[4], 0, nr, 4))
        return NULL;
    for (int i = 0; i < n; i++) {
        PyObject *li = PyLong_FromLong(l[i]);
        if (li == NULL)
            return NULL;
        PyList_SetItem(args[5], i, li);
        if (put(y, 24 + 3 * i, Bs[i]) || put(y, 26 + 3 * i, (double)l[i]))
            return NULL;
    }
    return PyLong_FromLong(jumped);
}

/* ------------------------------------------------------------------ the plant (§1, ports) */
typedef int (*SetRealF)(void *, const unsigned int *, size_t, const double *);
typedef int (*GetRealF)(void *, const unsigned int *, size_t, double *);
typedef int (*DoStepF)(void *, double, double, int);

/* plant_step(raw, io, fu, fy, u, y, prev, t, h) -> code
 * ShipPlant._do_step for an FMI 2.0 FMU with Real ports, body-frame forces and velocities
 * and no allocation (guidance/plant.py): the forces into the FMU's inputs (scale, offset),
 * fmi2SetReal, fmi2DoStep, fmi2GetReal, the logical outputs from the FMU's.  raw = the
 * addresses of FMUSlave.fmi2_fast(); io = (MAX_SPEED, MAX_RATE, MAX_DISTANCE, then index,
 * scale, offset of X, Y, N, x, y, psi, u, v, r, then pairs (i, j) of the outputs passed
 * through); fu, fy the FMU slave's input and output lists; u, y the plant's; prev = [x, y,
 * psi] of the last step (written).  Code 0: done; 10 + status, 20 + status, 30 + status: the
 * set, step or get call failed (nothing after it done); 4: the pose did not change, 5: the
 * states left any ship's range (both done: the caller's guard decides). */
static PyObject *plant_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 9 || !PyTuple_CheckExact(args[0]) || PyTuple_GET_SIZE(args[0]) != 10
        || !PyTuple_CheckExact(args[1])) {
        PyErr_SetString(PyExc_TypeError, "plant_step(raw, io, fu, fy, u, y, prev, t, h)");
        return NULL;
    }
    void *ptr[10];
    for (int i = 0; i < 10; i++) {
        ptr[i] = PyLong_AsVoidPtr(PyTuple_GET_ITEM(args[0], i));
        if (PyErr_Occurred())
            return NULL;
    }
    Py_ssize_t n_in = (Py_ssize_t)PyLong_AsSsize_t(PyTuple_GET_ITEM(args[0], 6));
    Py_ssize_t n_out = (Py_ssize_t)PyLong_AsSsize_t(PyTuple_GET_ITEM(args[0], 9));
    Py_ssize_t nio = PyTuple_GET_SIZE(args[1]);
    double io[30 + 2 * 64];
    if (nio < 30 || (nio - 30) % 2 || nio > 30 + 2 * 64 || unpack(args[1], io, nio))
        return NULL;
    PyObject *fu = args[2], *fy = args[3], *u = args[4], *y = args[5], *prev = args[6];
    double pv[3], in[3];
    if (list_of(fu, n_in, "fu") || list_of(fy, n_out, "fy") || list_of(u, 3, "u")
        || list_of(y, 6, "y") || list_of(prev, 3, "prev") || read_n(prev, pv, 3)
        || read_n(u, in, 3))
        return NULL;
    double t = PyFloat_AsDouble(args[7]), h = PyFloat_AsDouble(args[8]);
    if (PyErr_Occurred())
        return NULL;
    for (int k = 0; k < 3; k++) { /* _forces_to_fmu: (F - offset) / scale */
        const double *f = io + 3 + 3 * k;
        if (put(fu, (Py_ssize_t)f[0], (in[k] - f[2]) / f[1]))
            return NULL;
    }
    double *in_val = (double *)ptr[5], *out_val = (double *)ptr[8];
    for (Py_ssize_t k = 0; k < n_in; k++)
        if (get(fu, k, &in_val[k]))
            return NULL;
    void *comp = ptr[0];
    int st = ((SetRealF)ptr[1])(comp, (const unsigned int *)ptr[4], (size_t)n_in, in_val);
    if (st > 1)
        return PyLong_FromLong(10 + st);
    st = ((DoStepF)ptr[2])(comp, t, h, 1);
    if (st > 1)
        return PyLong_FromLong(20 + st);
    if (n_out) {
        st = ((GetRealF)ptr[3])(comp, (const unsigned int *)ptr[7], (size_t)n_out, out_val);
        if (st > 1)
            return PyLong_FromLong(30 + st);
        if (write_n(fy, 0, out_val, n_out))
            return NULL;
    }
    double o[6];
    for (int k = 0; k < 6; k++) { /* _read("step"): value * scale + offset */
        const double *m = io + 12 + 3 * k;
        o[k] = out_val[(Py_ssize_t)m[0]] * m[1] + m[2];
    }
    int same = o[0] == pv[0] && o[1] == pv[1] && o[2] == pv[2];
    if (write_n(prev, 0, o, 3) || write_n(y, 0, o, 6))
        return NULL;
    for (Py_ssize_t k = 30; k < nio; k += 2)
        if (put(y, (Py_ssize_t)io[k], out_val[(Py_ssize_t)io[k + 1]]))
            return NULL;
    if (same)
        return PyLong_FromLong(4);
    if (!(fabs(o[3]) + fabs(o[4]) < io[0] && fabs(o[5]) < io[1]
          && fabs(o[0]) + fabs(o[1]) < io[2]))
        return PyLong_FromLong(5);
    return PyLong_FromLong(0);
}

/* ------------------------------------------------------------------ variable speed (§10) */
/* speed_filter(path, params, q, Z, l, c, v, radii, sigmas, jumps, y, speed, u_star, V1, h)
 *   -> bool
 * SpeedUnicycleVS._filter: after the jumps and the nominal heading rate V1 (Python: the
 * nominal may be a plug-in), the nominal speed rate, B0 of docs/equations.md §10 on each
 * shifted circle, the speed bounds over the step and the 2-D QP in (omega, a) with its
 * bounds; False (nothing written) when the QP needs the soft fallback or the VS is at a
 * centre.  params = (u_d, u_min, a_max, T_u, omega_sat, gamma, t0, Q11, Q22, filtered). */
static PyObject *speed_filter(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 15) {
        PyErr_SetString(PyExc_TypeError, "speed_filter(path, params, q, Z, l, c, v, radii, "
                                         "sigmas, jumps, y, speed, u_star, V1, h)");
        return NULL;
    }
    PathC p;
    double prm[10], q[2], Z[2];
    Py_ssize_t n;
    double cx[MAX_ROWS], cy[MAX_ROWS], vx[MAX_ROWS], vy[MAX_ROWS], rad[MAX_ROWS];
    int head = unicycle_head(args, 10, MAX_ROWS - 4, &p, prm, q, Z, &n, cx, cy, vx, vy, rad);
    if (head)
        return head < 0 ? NULL : Py_NewRef(Py_False);
    double sig[MAX_ROWS], Bs[MAX_ROWS];
    long l[MAX_ROWS];
    if (long_list(args[4], n, "l", l) || doubles_of(args[8], n, "sigmas", sig))
        return NULL;
    long jumps = PyLong_AsLong(args[9]);
    PyObject *y = args[10];
    double u = PyFloat_AsDouble(args[11]), u_star = PyFloat_AsDouble(args[12]);
    double V1 = PyFloat_AsDouble(args[13]);
    int have_h = args[14] != Py_None;
    double h = have_h ? PyFloat_AsDouble(args[14]) : 0.0;
    if (PyErr_Occurred() || list_of(y, 24 + 3 * n, "y"))
        return NULL;
    double u_d = prm[0], u_min = prm[1], am = prm[2], T_u = prm[3], ws = prm[4];
    double gamma = prm[5], t0 = prm[6], Q11 = prm[7], Q22 = prm[8];
    int filtered = prm[9] != 0.0;
    double qx = q[0], qy = q[1], Zx = Z[0], Zy = Z[1];
    double V2 = (u_star - u) / T_u;
    if (-am > V2) V2 = -am; /* min(max(V2, -am), am) */
    if (am < V2) V2 = am;
    Row2 rows[MAX_ROWS];
    double clearance = INFINITY;
    for (int i = 0; i < n; i++) { /* barriers.b0_speed */
        double sl = sig[i] * (double)l[i];
        double px = cx[i] + sl * p.N1, py = cy[i] + sl * p.N2, r = rad[i] + sig[i];
        double dx = qx - px, dy = qy - py;
        double rho = py_hypot(dx, dy);
        if (rho == 0.0)
            Py_RETURN_FALSE; /* the reference raises its BarrierError */
        double nx = dx / rho, ny = dy / rho;
        double a = nx * Zx + ny * Zy;
        double b = -nx * Zy + ny * Zx;
        double wx = u * Zx - vx[i], wy = u * Zy - vy[i];
        double nw = nx * wx + ny * wy;
        double B = r - rho - t0 * nw;
        double LfB = -nw - t0 * (wx * wx + wy * wy - nw * nw) / rho;
        Bs[i] = B;
        rows[i].a1 = -t0 * u * b;
        rows[i].a2 = -t0 * a;
        rows[i].b = -gamma * B - LfB;
        double cl = py_hypot(qx - cx[i], qy - cy[i]) - rad[i];
        if (cl < clearance)
            clearance = cl;
    }
    double lo_a, hi_a;
    if (!have_h) {
        lo_a = u <= u_min ? 0.0 : -am;
        hi_a = u >= u_d ? 0.0 : am;
    } else {
        double x = (u_min - u) / h, z = (u_d - u) / h;
        lo_a = x > -am ? x : -am; /* max(-am, x) */
        hi_a = z < am ? z : am;   /* min(am, z) */
    }
    if (lo_a > V2) V2 = lo_a; /* min(max(V2, lo_a), hi_a) */
    if (hi_a < V2) V2 = hi_a;
    double w = V1, acc = V2;
    int active = 0;
    if (filtered) {
        int admissible = -ws <= V1 && V1 <= ws;
        for (int i = 0; admissible && i < n; i++)
            if (!(rows[i].a1 * V1 + rows[i].a2 * V2 <= rows[i].b))
                admissible = 0;
        if (!admissible) { /* solve_2d with the bounds as rows, in its order */
            int m = (int)n;
            double lo[2] = {-ws, lo_a}, hi[2] = {ws, hi_a};
            for (int k = 0; k < 2; k++) {
                if (isfinite(hi[k])) {
                    rows[m].a1 = k == 0 ? 1.0 : 0.0;
                    rows[m].a2 = k == 0 ? 0.0 : 1.0;
                    rows[m++].b = hi[k];
                }
                if (isfinite(lo[k])) {
                    rows[m].a1 = k == 0 ? -1.0 : 0.0;
                    rows[m].a2 = k == 0 ? 0.0 : -1.0;
                    rows[m++].b = -lo[k];
                }
            }
            if (!qp2(V1, V2, Q11, 0.0, Q22, rows, m, &w, &acc))
                Py_RETURN_FALSE; /* the soft fallback: the reference's */
            active = !(w == V1 && acc == V2);
        }
    }
    double o[24];
    common_out(&p, o, qx, qy, Zx, Zy, u * Zx, u * Zy, acc * Zx - u * Zy * w,
               acc * Zy + u * Zx * w, w, w, acc, V1, V2, clearance, active, (double)jumps, 1,
               0.0);
    if (write_n(y, 0, o, 24))
        return NULL;
    for (int i = 0; i < n; i++)
        if (put(y, 24 + 3 * i, Bs[i]) || put(y, 25 + 3 * i, 0.0)
            || put(y, 26 + 3 * i, (double)l[i]))
            return NULL;
    Py_RETURN_TRUE;
}

/* ------------------------------------------------------------------ COLREG candidates (§10b) */
/* colreg_scores(out, idx, n, U, cos, sin, q0, q1, psi_los, near, horizon, margin, u, a_max,
 * zx, zy)
 * ColregNominal._scores: for the n candidates idx (addresses of float64 out[n], intp idx[n],
 * float64 U, cos, sin over every candidate), the worst clearance score over the near circles
 * (a tuple of (x, y, r, vx, vy, pass_port) tuples): the least distance of the relative motion
 * over the horizon (two straight legs: the VS at the mean of its speed u and the candidate's
 * until a_max has reached it, then at the candidate's; u NaN: at the candidate's from the
 * start) minus radius and margin, at most -1 for a pass-port target passing on the wrong side
 * while closing and for a heading to port of the course (zx, zy) (NaN: no such course).
 * Element by element as numpy computes it there. */
/* The near circles of the COLREG nominal prepared for scoring (ColregNominal._scores). */
typedef struct {
    Py_ssize_t m;
    double ex[MAX_ROWS], ey[MAX_ROWS], tvx[MAX_ROWS], tvy[MAX_ROWS], rm[MAX_ROWS];
    int port[MAX_ROWS];
    double c, s, horizon, u, a_max, zx, zy;
    const double *U, *co, *si;
} Near;

static int near_of(Near *nr, PyObject *near, double q0, double q1, double psi, double horizon,
                   double margin, double u, double a_max, double zx, double zy)
{
    if (!PyTuple_CheckExact(near)) {
        PyErr_SetString(PyExc_TypeError, "colreg: near must be a tuple");
        return -1;
    }
    Py_ssize_t m = PyTuple_GET_SIZE(near);
    if (m < 1 || m > MAX_ROWS) {
        PyErr_SetString(PyExc_ValueError, "colreg_scores: 1 to 64 near circles");
        return -1;
    }
    nr->m = m;
    for (Py_ssize_t j = 0; j < m; j++) {
        PyObject *cr = PyTuple_GET_ITEM(near, j);
        double v[6];
        if (tuple_of(cr, 6, "near circle") || unpack(cr, v, 6))
            return -1;
        nr->ex[j] = q0 - v[0];
        nr->ey[j] = q1 - v[1];
        nr->rm[j] = v[2] + margin;
        nr->tvx[j] = v[3];
        nr->tvy[j] = v[4];
        nr->port[j] = v[5] != 0.0;
    }
    nr->c = cos(psi);
    nr->s = sin(psi);
    nr->horizon = horizon;
    nr->u = u;
    nr->a_max = a_max;
    nr->zx = zx;
    nr->zy = zy;
    return 0;
}

/* _least: the least squared distance |e + w t|^2 over 0 <= t <= span (ew = e . w). */
static inline double least_d2(double ex, double ey, double wx, double wy, double ew,
                              double span)
{
    double ww = wx * wx + wy * wy + 1e-12;
    double ts = -ew / ww;
    if (ts < 0.0) ts = 0.0; /* np.clip(ts, 0, span) */
    if (ts > span) ts = span;
    return (ex * ex + ey * ey) + ts * (2.0 * ew + ts * ww);
}

/* The worst score of candidate k over the near circles, as numpy computes it in _scores. */
static double near_score(const Near *nr, Py_ssize_t k)
{
    const double *U = nr->U, *co = nr->co, *si = nr->si;
    double c = nr->c, s = nr->s, Uk = U[k];
    double dx = c * co[k] - s * si[k], dy = s * co[k] + c * si[k];
    double u0 = isnan(nr->u) ? Uk : nr->u;
    double tau = fabs(u0 - Uk) / nr->a_max; /* np.minimum(|u0 - U| / a_max, horizon) */
    if (!(tau <= nr->horizon) && !isnan(tau)) tau = nr->horizon;
    double v1 = 0.5 * (u0 + Uk);
    double worst = 0.0;
    for (Py_ssize_t j = 0; j < nr->m; j++) {
        double ex = nr->ex[j], ey = nr->ey[j];
        double wx = v1 * dx - nr->tvx[j], wy = v1 * dy - nr->tvy[j];
        double ew = ex * wx + ey * wy;
        double d1 = least_d2(ex, ey, wx, wy, ew, tau);
        double fx = ex + wx * tau, fy = ey + wy * tau;
        double gx = Uk * dx - nr->tvx[j], gy = Uk * dy - nr->tvy[j];
        double fg = fx * gx + fy * gy;
        double d2 = least_d2(fx, fy, gx, gy, fg, nr->horizon - tau);
        double d = isnan(d1) ? d1 : (isnan(d2) ? d2 : (d2 < d1 ? d2 : d1)); /* np.minimum */
        double sc = sqrt(d > 0.0 || isnan(d) ? d : 0.0) - nr->rm[j]; /* np.maximum */
        /* the side on the first leg that lasts (the second when tau is 0) */
        int first = tau > 0.0;
        double px = first ? wx : gx, py = first ? wy : gy, pe = first ? ew : fg;
        if (nr->port[j] && pe < 0.0 && ey * px - ex * py <= 0.0 && sc > -1.0)
            sc = -1.0;
        if (j == 0 || sc < worst || isnan(sc)) /* score.min(axis=0): a NaN is kept */
            worst = sc;
    }
    /* port_of (zx, zy; NaN: none): no heading to port of that course */
    if (!isnan(nr->zx) && dx * nr->zy - dy * nr->zx > 0.0 && worst > -1.0)
        worst = -1.0;
    return worst;
}

/* colreg_scores(out, idx, n, U, cos, sin, q0, q1, psi_los, near, horizon, margin):
 * ColregNominal._scores, out[i] the worst score of candidate idx[i]. */
static PyObject *colreg_scores(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 16) {
        PyErr_SetString(PyExc_TypeError, "colreg_scores(out, idx, n, U, cos, sin, q0, q1, "
                                         "psi_los, near, horizon, margin, u, a_max, zx, zy)");
        return NULL;
    }
    double *out = (double *)PyLong_AsVoidPtr(args[0]);
    const Py_ssize_t *idx = (const Py_ssize_t *)PyLong_AsVoidPtr(args[1]);
    Py_ssize_t n = PyLong_AsSsize_t(args[2]);
    Near nr;
    nr.U = (const double *)PyLong_AsVoidPtr(args[3]);
    nr.co = (const double *)PyLong_AsVoidPtr(args[4]);
    nr.si = (const double *)PyLong_AsVoidPtr(args[5]);
    double q0 = PyFloat_AsDouble(args[6]), q1 = PyFloat_AsDouble(args[7]);
    double psi = PyFloat_AsDouble(args[8]);
    double horizon = PyFloat_AsDouble(args[10]), margin = PyFloat_AsDouble(args[11]);
    double u = PyFloat_AsDouble(args[12]), a_max = PyFloat_AsDouble(args[13]);
    double zx = PyFloat_AsDouble(args[14]), zy = PyFloat_AsDouble(args[15]);
    if (PyErr_Occurred()
        || near_of(&nr, args[9], q0, q1, psi, horizon, margin, u, a_max, zx, zy))
        return NULL;
    for (Py_ssize_t i = 0; i < n; i++)
        out[i] = near_score(&nr, idx[i]);
    Py_RETURN_NONE;
}

/* colreg_pick(order, chunks, held, hysteresis, cost, n_all, U, cos, sin, q0, q1, psi_los,
 * near, horizon, margin, u, a_max, zx, zy) -> k: ColregNominal._pick, the cheapest admissible candidate of the
 * first chunk of `order` that has one (the held candidate, -1 for none, tried with every
 * chunk at its cost less the hysteresis), else the cheapest of those that violate least. */
static PyObject *colreg_pick(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 19 || !PyTuple_CheckExact(args[1])) {
        PyErr_SetString(PyExc_TypeError, "colreg_pick(order, chunks, held, hysteresis, cost, "
                                         "n_all, U, cos, sin, q0, q1, psi_los, near, horizon, "
                                         "margin, u, a_max, zx, zy)");
        return NULL;
    }
    const Py_ssize_t *order = (const Py_ssize_t *)PyLong_AsVoidPtr(args[0]);
    Py_ssize_t held = PyLong_AsSsize_t(args[2]);
    double hyst = PyFloat_AsDouble(args[3]);
    const double *cost = (const double *)PyLong_AsVoidPtr(args[4]);
    Py_ssize_t n_all = PyLong_AsSsize_t(args[5]);
    Near nr;
    nr.U = (const double *)PyLong_AsVoidPtr(args[6]);
    nr.co = (const double *)PyLong_AsVoidPtr(args[7]);
    nr.si = (const double *)PyLong_AsVoidPtr(args[8]);
    double q0 = PyFloat_AsDouble(args[9]), q1 = PyFloat_AsDouble(args[10]);
    double psi = PyFloat_AsDouble(args[11]);
    double horizon = PyFloat_AsDouble(args[13]), margin = PyFloat_AsDouble(args[14]);
    double u = PyFloat_AsDouble(args[15]), a_max = PyFloat_AsDouble(args[16]);
    double zx = PyFloat_AsDouble(args[17]), zy = PyFloat_AsDouble(args[18]);
    if (PyErr_Occurred()
        || near_of(&nr, args[12], q0, q1, psi, horizon, margin, u, a_max, zx, zy))
        return NULL;
    if (held < -1 || held >= n_all) {
        PyErr_SetString(PyExc_ValueError, "colreg_pick: held out of range");
        return NULL;
    }
    Py_ssize_t nch = PyTuple_GET_SIZE(args[1]);
    for (Py_ssize_t c = 0; c < nch; c++) {
        PyObject *ab = PyTuple_GET_ITEM(args[1], c);
        if (!PyTuple_CheckExact(ab) || PyTuple_GET_SIZE(ab) != 2) {
            PyErr_SetString(PyExc_TypeError, "colreg_pick: chunks are (a, b) pairs");
            return NULL;
        }
        Py_ssize_t a = PyLong_AsSsize_t(PyTuple_GET_ITEM(ab, 0));
        Py_ssize_t b = PyLong_AsSsize_t(PyTuple_GET_ITEM(ab, 1));
        if (PyErr_Occurred())
            return NULL;
        if (a < 0 || b > n_all || a > b) {
            PyErr_SetString(PyExc_ValueError, "colreg_pick: chunk out of range");
            return NULL;
        }
        /* argmin(where(worst >= 0, cost, inf)) over order[a:b] (+ held): the first least */
        Py_ssize_t best = -1;
        double best_cost = INFINITY;
        Py_ssize_t len = b - a + (held >= 0 ? 1 : 0);
        for (Py_ssize_t i = 0; i < len; i++) {
            int is_held = i == b - a;
            Py_ssize_t k = is_held ? held : order[a + i];
            if (!(near_score(&nr, k) >= 0.0))
                continue;
            double ck = is_held ? cost[k] - hyst : cost[k];
            if (best < 0 || ck < best_cost) {
                best = k;
                best_cost = ck;
            }
        }
        if (best >= 0)
            return PyLong_FromSsize_t(best);
    }
    /* none clears everything: argmin(where(worst >= worst.max() - 1e-9, cost, inf)) over
     * every candidate in its own order */
    double *worst = PyMem_Malloc((size_t)(n_all > 0 ? n_all : 1) * sizeof(double));
    if (worst == NULL)
        return PyErr_NoMemory();
    double top = -INFINITY;
    int nan = 0;
    for (Py_ssize_t k = 0; k < n_all; k++) {
        worst[k] = near_score(&nr, k);
        if (isnan(worst[k]))
            nan = 1;
        else if (worst[k] > top)
            top = worst[k];
    }
    Py_ssize_t best = 0;
    double best_cost = INFINITY;
    if (!nan) {  /* numpy's max of an array with a NaN is NaN: nothing compares, index 0 */
        for (Py_ssize_t k = 0; k < n_all; k++) {
            if (worst[k] >= top - 1e-9 && cost[k] < best_cost) {
                best = k;
                best_cost = cost[k];
            }
        }
    }
    PyMem_Free(worst);
    return PyLong_FromSsize_t(best);
}

/* held_nominal(psi, Zx, Zy, omega_sat, lam) -> V1: UnicycleVS._nominal between a plug-in's
 * calls, its held course psi turned into the heading-rate nominal of method 1. */
static PyObject *held_nominal(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 5) {
        PyErr_SetString(PyExc_TypeError, "held_nominal(psi, Zx, Zy, omega_sat, lam)");
        return NULL;
    }
    double v[5];
    for (int i = 0; i < 5; i++) {
        v[i] = PyFloat_AsDouble(args[i]);
        if (v[i] == -1.0 && PyErr_Occurred())
            return NULL;
    }
    double Zdx = cos(v[0]), Zdy = sin(v[0]), Zx = v[1], Zy = v[2], ws = v[3], lam = v[4];
    double zt1 = Zdx * Zx + Zdy * Zy;
    double zt2 = -Zdy * Zx + Zdx * Zy;
    return PyFloat_FromDouble(-ws * zt2 / sqrt(1.0 - lam * lam * zt1 * zt1));
}

/* modified_jumps(path, q, l, c, sigmas, deltas, fixed) -> jumps taken
 * ModifiedObstacleVS._jump for every circle (the variable-speed VS's, whose nominal then runs
 * in Python): l (a list of ints) written. */
static PyObject *modified_jumps(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 7) {
        PyErr_SetString(PyExc_TypeError, "modified_jumps(path, q, l, c, sigmas, deltas, fixed)");
        return NULL;
    }
    PathC p;
    double q[2];
    if (path_of(args[0], &p) || list_of(args[1], 2, "q") || read_n(args[1], q, 2))
        return NULL;
    Py_ssize_t n = PyList_Check(args[3]) ? PyList_GET_SIZE(args[3]) : -1;
    if (n < 0 || n > MAX_ROWS) {
        PyErr_SetString(PyExc_ValueError, "modified_jumps: 0 to 64 circles");
        return NULL;
    }
    long l[MAX_ROWS];
    double sig[MAX_ROWS], del[MAX_ROWS], fix[MAX_ROWS];
    if (long_list(args[2], n, "l", l) || doubles_of(args[4], n, "sigmas", sig)
        || doubles_of(args[5], n, "deltas", del) || doubles_of(args[6], n, "fixed", fix))
        return NULL;
    long jumped = 0;
    for (Py_ssize_t i = 0; i < n; i++) {
        if (fix[i] != 0.0)
            continue;
        PyObject *ci = PyList_GET_ITEM(args[3], i);
        double cx, cy;
        if (list_of(ci, 2, "centre") || get(ci, 0, &cx) || get(ci, 1, &cy))
            return NULL;
        double sl = (double)l[i] * sig[i], sm = (double)(-l[i]) * sig[i];
        double da = py_hypot(q[0] - (cx + sl * p.N1), q[1] - (cy + sl * p.N2));
        double db = py_hypot(q[0] - (cx + sm * p.N1), q[1] - (cy + sm * p.N2));
        if (da - db <= -del[i]) {
            PyObject *li = PyLong_FromLong(-l[i]);
            if (li == NULL)
                return NULL;
            PyList_SetItem(args[2], i, li);
            jumped++;
        }
    }
    return PyLong_FromLong(jumped);
}

/* targets_in(u, c, v, moving): VirtualVessel._publish's copy of the targets' inputs, for each
 * pair (i, k) of the flattened tuple moving: c[i] = [u[k], u[k+1]], v[i] = [u[k+2], u[k+3]]. */
static PyObject *targets_in(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 4 || !PyList_CheckExact(args[0]) || !PyList_CheckExact(args[1])
        || !PyList_CheckExact(args[2]) || !PyTuple_CheckExact(args[3])
        || PyTuple_GET_SIZE(args[3]) % 2) {
        PyErr_SetString(PyExc_TypeError, "targets_in(u, c, v, moving)");
        return NULL;
    }
    PyObject *u = args[0], *c = args[1], *v = args[2];
    Py_ssize_t n = PyTuple_GET_SIZE(args[3]);
    for (Py_ssize_t j = 0; j < n; j += 2) {
        Py_ssize_t i = PyLong_AsSsize_t(PyTuple_GET_ITEM(args[3], j));
        Py_ssize_t k = PyLong_AsSsize_t(PyTuple_GET_ITEM(args[3], j + 1));
        if (PyErr_Occurred())
            return NULL;
        if (i < 0 || i >= PyList_GET_SIZE(c) || i >= PyList_GET_SIZE(v) || k < 0
            || k + 4 > PyList_GET_SIZE(u)) {
            PyErr_SetString(PyExc_IndexError, "targets_in: an index out of range");
            return NULL;
        }
        PyObject *ci = PyList_GET_ITEM(c, i), *vi = PyList_GET_ITEM(v, i);
        if (list_of(ci, 2, "centre") || list_of(vi, 2, "velocity"))
            return NULL;
        PyObject *items[4];
        for (int m = 0; m < 4; m++) {
            items[m] = PyList_GET_ITEM(u, k + m);
            Py_INCREF(items[m]);
        }
        PyObject *old[4] = {PyList_GET_ITEM(ci, 0), PyList_GET_ITEM(ci, 1),
                            PyList_GET_ITEM(vi, 0), PyList_GET_ITEM(vi, 1)};
        PyList_SET_ITEM(ci, 0, items[0]);
        PyList_SET_ITEM(ci, 1, items[1]);
        PyList_SET_ITEM(vi, 0, items[2]);
        PyList_SET_ITEM(vi, 1, items[3]);
        for (int m = 0; m < 4; m++)
            Py_DECREF(old[m]);
    }
    Py_RETURN_NONE;
}

/* unicycle_advance(q, Z, y, u, h[, a, u_min, u_d]): UnicycleVS._advance with omega = y[9]
 * (the VS's omega output, the heading rate it applies over the step); with the speed's rate
 * and bounds, SpeedUnicycleVS._flow: returns the new speed min(max(u + a h, u_min), u_d). */
static PyObject *unicycle_advance(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    double q[2], Z[2], w;
    if ((nargs != 5 && nargs != 8) || list_of(args[0], 2, "q") || list_of(args[1], 2, "Z")
        || list_of(args[2], 10, "y")) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_TypeError, "unicycle_advance(q, Z, y, u, h[, a, u_min, u_d])");
        return NULL;
    }
    double u = PyFloat_AsDouble(args[3]), h = PyFloat_AsDouble(args[4]);
    if (PyErr_Occurred() || read_n(args[0], q, 2) || read_n(args[1], Z, 2) || get(args[2], 9, &w)
        || unicycle_flow(args[0], args[1], q, Z, u, w, h))
        return NULL;
    if (nargs == 5)
        Py_RETURN_NONE;
    double a = PyFloat_AsDouble(args[5]), lo = PyFloat_AsDouble(args[6]);
    double hi = PyFloat_AsDouble(args[7]);
    if (PyErr_Occurred())
        return NULL;
    double x = u + a * h;
    double m = lo > x ? lo : x; /* Python's max(x, lo): x unless lo is greater */
    return PyFloat_FromDouble(hi < m ? hi : m); /* min(m, hi) */
}

/* hypot(x, y): the kernels' math.hypot, exposed so that the tests can hold it to Python's. */
static PyObject *hypot_(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "hypot(x, y)");
        return NULL;
    }
    double x = PyFloat_AsDouble(args[0]), y = PyFloat_AsDouble(args[1]);
    if (PyErr_Occurred())
        return NULL;
    return PyFloat_FromDouble(py_hypot(x, y));
}

static PyMethodDef methods[] = {
    {"hypot", (PyCFunction)(void (*)(void))hypot_, METH_FASTCALL,
     "math.hypot of two floats, as the kernels compute it"},
    {"los_publish", (PyCFunction)(void (*)(void))los_publish, METH_FASTCALL,
     "LOSGuidance._publish (docs/equations.md §4)"},
    {"ctrl_publish", (PyCFunction)(void (*)(void))ctrl_publish, METH_FASTCALL,
     "BacksteppingController._publish (docs/equations.md §5)"},
    {"particle_eval", (PyCFunction)(void (*)(void))particle_eval, METH_FASTCALL,
     "ParticleVS._evaluate (docs/equations.md §3a)"},
    {"synergistic_eval", (PyCFunction)(void (*)(void))synergistic_eval, METH_FASTCALL,
     "SynergisticVS._evaluate with an inline nominal (docs/equations.md §3b)"},
    {"shipfilter_publish", (PyCFunction)(void (*)(void))shipfilter_publish, METH_FASTCALL,
     "ShipFilter._publish (docs/equations.md §12)"},
    {"potential_eval", (PyCFunction)(void (*)(void))potential_eval, METH_FASTCALL,
     "PotentialVS._evaluate (docs/equations.md §3d)"},
    {"speed_filter", (PyCFunction)(void (*)(void))speed_filter, METH_FASTCALL,
     "SpeedUnicycleVS._filter (docs/equations.md §10)"},
    {"colreg_scores", (PyCFunction)(void (*)(void))colreg_scores, METH_FASTCALL,
     "ColregNominal._scores (docs/equations.md §10b)"},
    {"colreg_pick", (PyCFunction)(void (*)(void))colreg_pick, METH_FASTCALL,
     "ColregNominal._pick (docs/equations.md §10b)"},
    {"held_nominal", (PyCFunction)(void (*)(void))held_nominal, METH_FASTCALL,
     "UnicycleVS._nominal with a plug-in's held course (docs/plugins.md)"},
    {"modified_jumps", (PyCFunction)(void (*)(void))modified_jumps, METH_FASTCALL,
     "ModifiedObstacleVS._jump over every circle (docs/equations.md §3c)"},
    {"targets_in", (PyCFunction)(void (*)(void))targets_in, METH_FASTCALL,
     "VirtualVessel._publish's copy of the targets' inputs (docs/equations.md §9)"},
    {"unicycle_advance", (PyCFunction)(void (*)(void))unicycle_advance, METH_FASTCALL,
     "UnicycleVS._advance (docs/equations.md §3b)"},
    {"los_step", (PyCFunction)(void (*)(void))los_step, METH_FASTCALL,
     "LOSGuidance._do_step (docs/equations.md §4)"},
    {"ctrl_step", (PyCFunction)(void (*)(void))ctrl_step, METH_FASTCALL,
     "BacksteppingController._do_step (docs/equations.md §5)"},
    {"kinematic_step", (PyCFunction)(void (*)(void))kinematic_step, METH_FASTCALL,
     "KinematicTarget._do_step (docs/equations.md §9)"},
    {"plant_step", (PyCFunction)(void (*)(void))plant_step, METH_FASTCALL,
     "ShipPlant._do_step for an FMI 2.0 ship with Real ports (guidance/plant.py)"},
    {"modified_eval", (PyCFunction)(void (*)(void))modified_eval, METH_FASTCALL,
     "ModifiedObstacleVS._evaluate with an inline nominal (docs/equations.md §3c)"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_shipcosim_kernels",
                                    "The guidance slaves' per-step arithmetic (docs/native.md)",
                                    -1, methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__shipcosim_kernels(void) { return PyModule_Create(&module); }

/*
 * ccik_qp.c -- Goldfarb-Idnani dual active-set QP solver.  See ccik_qp.h for the API.
 *
 * Notation (Goldfarb & Idnani 1983; quadprog): every active constraint is written as
 * n_k'x >= b_k with n_k = sgn_k * row_k, multiplier u_k (>= 0 for inequalities, free for
 * equalities) and H x + g = sum_k u_k n_k.  With H = L L' and L^-1 N = Q [R; 0],
 * J = L^-T Q = [J1 J2]: J2 J2' is the reduced inverse Hessian (primal step directions) and
 * R^-1 J1' the multiplier directions.  Storage is column-major for J and R (column k of J at
 * J + k*n) because all updates act on columns.
 */
#include "ccik_qp.h"

#include <float.h>
#include <math.h>

/* Precision dispatch: constant conditions, folded by the compiler. */
#define QP_IS_FLOAT (sizeof(ccik_real) == sizeof(float))
#define QP_IS_LONG (sizeof(ccik_real) > sizeof(double))

#ifndef CCIK_QP_TOL_PRIMAL
#define CCIK_QP_TOL_PRIMAL (QP_IS_FLOAT ? 1e-5 : 1e-12)
#endif
#ifndef CCIK_QP_TOL_DEP
#define CCIK_QP_TOL_DEP (QP_IS_FLOAT ? 3e-4 : 1e-10)
#endif
/* Multipliers more negative than this (relative to 1 + max|u|) after refinement mean the
 * iterates drifted; the constraint is then dropped and the method resumed. */
#define QP_TOL_DUAL (QP_IS_FLOAT ? 1e-4 : 1e-10)
#define QP_EPS (QP_IS_FLOAT ? (ccik_real)FLT_EPSILON : (ccik_real)DBL_EPSILON)

#define QP_SKIP 2 /* st[] value of an equality skipped as dependent */

static ccik_real qp_sqrt(ccik_real v)
{
    if (QP_IS_FLOAT) return (ccik_real)sqrtf((float)v);
    if (QP_IS_LONG) return (ccik_real)sqrtl((long double)v);
    return (ccik_real)sqrt((double)v);
}

static ccik_real qp_abs(ccik_real v) { return v < 0 ? -v : v; }

static int qp_isnan(ccik_real v) { return v != v; }

/* finite <=> v - v == 0 (false for NaN and +-Inf). */
static int qp_isfinite(ccik_real v) { return v - v == 0; }

typedef struct {
    int n, meq, mi;
    const ccik_real *H, *g, *lb, *ub, *A, *b, *C, *clo, *chi;
    ccik_real *J, *R, *d, *z, *r, *u, *cinv, *w1, *w2, *w3;
    int *act; /* constraint index at each active position; equalities first */
    int *st;  /* per constraint: 0 inactive, +-1 active with that sign, QP_SKIP */
    int q, qeq, iter, ndep;
    ccik_real tolp, tdep2, inf;
} qp_t;

static ccik_real vdot(const ccik_real *a, const ccik_real *b, int n)
{
    ccik_real s = 0;
    int i;
    for (i = 0; i < n; ++i) s += a[i] * b[i];
    return s;
}

static void vaxpy(ccik_real alpha, const ccik_real *a, ccik_real *y, int n)
{
    int i;
    for (i = 0; i < n; ++i) y[i] += alpha * a[i];
}

/* Row of constraint c, or NULL for a bound (normal e_c). */
static const ccik_real *rowp(const qp_t *p, int c)
{
    if (c < p->n) return 0;
    if (c < p->n + p->meq) return p->A + (size_t)(c - p->n) * (size_t)p->n;
    return p->C + (size_t)(c - p->n - p->meq) * (size_t)p->n;
}

static ccik_real row_dot(const qp_t *p, int c, const ccik_real *x)
{
    const ccik_real *a = rowp(p, c);
    return a ? vdot(a, x, p->n) : x[c];
}

/* Right-hand side b of sgn*row'x >= b (only called for sides that exist). */
static ccik_real row_rhs(const qp_t *p, int c, int sg)
{
    const int n = p->n;
    ccik_real v;
    if (c < n) return sg > 0 ? p->lb[c] : -p->ub[c];
    if (c < n + p->meq) {
        v = p->b ? p->b[c - n] : 0;
        return sg > 0 ? v : -v;
    }
    c -= n + p->meq;
    return sg > 0 ? p->clo[c] : -p->chi[c];
}

/* d = J' (sg * row_c): O(n) for a bound, O(n^2) for a row. */
static void compute_d(qp_t *p, int c, int sg)
{
    const int n = p->n;
    const ccik_real *J = p->J, *a = rowp(p, c);
    const ccik_real s = (ccik_real)sg;
    ccik_real *d = p->d;
    int k;
    if (!a) {
        for (k = 0; k < n; ++k) d[k] = s * J[(size_t)k * n + c];
    } else {
        for (k = 0; k < n; ++k) d[k] = s * vdot(J + (size_t)k * n, a, n);
    }
}

/* In place r <- R^-1 r (first q entries). */
static void solve_R(const qp_t *p, ccik_real *r)
{
    const int n = p->n;
    int i, j;
    for (j = p->q - 1; j >= 0; --j) {
        const ccik_real *col = p->R + (size_t)j * n;
        const ccik_real rj = r[j] / col[j];
        r[j] = rj;
        for (i = 0; i < j; ++i) r[i] -= col[i] * rj;
    }
}

/* In place y <- R^-T y (first q entries). */
static void solve_RT(const qp_t *p, ccik_real *y)
{
    const int n = p->n;
    int i;
    for (i = 0; i < p->q; ++i) {
        const ccik_real *col = p->R + (size_t)i * n;
        y[i] = (y[i] - vdot(col, y, i)) / col[i];
    }
}

/* z = J2 d2 (primal step direction). */
static void compute_z(qp_t *p)
{
    const int n = p->n;
    int i, k;
    for (i = 0; i < n; ++i) p->z[i] = 0;
    for (k = p->q; k < n; ++k)
        if (p->d[k] != 0) vaxpy(p->d[k], p->J + (size_t)k * n, p->z, n);
}

/* Multiplier direction r = R^-1 d1. */
static void compute_r(qp_t *p)
{
    int k;
    for (k = 0; k < p->q; ++k) p->r[k] = p->d[k];
    solve_R(p, p->r);
}

/* ||d2||^2 = n'J2 J2'n: the (squared, H^-1 metric) part of the normal outside the active span. */
static ccik_real tail_sq(const qp_t *p, int from)
{
    ccik_real s = 0;
    int k;
    for (k = from; k < p->n; ++k) s += p->d[k] * p->d[k];
    return s;
}

/*
 * Append the constraint whose d = J'n is in p->d at position q.  A Householder reflection
 * of columns q..n-1 of J maps d2 to alpha*e1, so R gains the column [d1; alpha].  The
 * reflection needs w = J2 v with v = d2 - alpha e1; if z = J2 d2 is at hand (have_z) this is
 * just z - alpha J[:,q].
 */
static void add_col(qp_t *p, int have_z)
{
    const int n = p->n, q = p->q;
    ccik_real *J = p->J, *d = p->d, *w = p->w3, *Rq = p->R + (size_t)q * n;
    const ccik_real dq = d[q], tail = tail_sq(p, q + 1);
    ccik_real alpha = dq;
    int i, k;
    if (tail != 0) {
        const ccik_real sigma = qp_sqrt(dq * dq + tail);
        ccik_real beta, vq;
        const ccik_real *Jq = J + (size_t)q * n;
        alpha = dq >= 0 ? -sigma : sigma; /* no cancellation in v_q = d_q - alpha */
        vq = dq - alpha;
        beta = 1 / (sigma * (sigma + qp_abs(dq)));
        if (have_z) {
            for (i = 0; i < n; ++i) w[i] = p->z[i] - alpha * Jq[i];
        } else {
            for (i = 0; i < n; ++i) w[i] = vq * Jq[i];
            for (k = q + 1; k < n; ++k)
                if (d[k] != 0) vaxpy(d[k], J + (size_t)k * n, w, n);
        }
        vaxpy(-beta * vq, w, J + (size_t)q * n, n);
        for (k = q + 1; k < n; ++k)
            if (d[k] != 0) vaxpy(-beta * d[k], w, J + (size_t)k * n, n);
    }
    for (i = 0; i < q; ++i) Rq[i] = d[i];
    Rq[q] = alpha;
    p->q = q + 1;
}

/* Givens rotation: [c s; -s c] [a; b] = [h; 0], h >= 0, overflow-safe. */
static void givens(ccik_real a, ccik_real b, ccik_real *c, ccik_real *s, ccik_real *h)
{
    const ccik_real aa = qp_abs(a), ab = qp_abs(b);
    const ccik_real m = aa > ab ? aa : ab;
    const ccik_real am = a / m, bm = b / m;
    const ccik_real hm = qp_sqrt(am * am + bm * bm);
    *c = am / hm;
    *s = bm / hm;
    *h = m * hm;
}

/* Remove the constraint at position l (>= qeq) and re-triangularize R with Givens rotations,
 * applying the same rotations to the columns of J. */
static void drop_col(qp_t *p, int l)
{
    const int n = p->n, q = p->q;
    ccik_real *R = p->R, *J = p->J;
    int i, j, jj;
    p->st[p->act[l]] = 0;
    for (j = l; j < q - 1; ++j) {
        const ccik_real *src = R + (size_t)(j + 1) * n;
        ccik_real *dst = R + (size_t)j * n;
        p->act[j] = p->act[j + 1];
        p->u[j] = p->u[j + 1];
        for (i = 0; i <= j + 1; ++i) dst[i] = src[i];
    }
    for (j = l; j < q - 1; ++j) {
        ccik_real *Rj = R + (size_t)j * n;
        ccik_real c, s, h;
        ccik_real *Ja, *Jb;
        if (Rj[j + 1] == 0) continue;
        givens(Rj[j], Rj[j + 1], &c, &s, &h);
        Rj[j] = h;
        Rj[j + 1] = 0;
        for (jj = j + 1; jj < q - 1; ++jj) {
            ccik_real *Rc = R + (size_t)jj * n;
            const ccik_real t1 = Rc[j], t2 = Rc[j + 1];
            Rc[j] = c * t1 + s * t2;
            Rc[j + 1] = c * t2 - s * t1;
        }
        Ja = J + (size_t)j * n;
        Jb = Ja + n;
        for (i = 0; i < n; ++i) {
            const ccik_real t1 = Ja[i], t2 = Jb[i];
            Ja[i] = c * t1 + s * t2;
            Jb[i] = c * t2 - s * t1;
        }
    }
    p->q = q - 1;
}

/*
 * Solve the KKT system of the active set for a correction:
 *     H dx - N du = -rd,   N' dx = rp
 * => dx = J1 R^-T rp - J2 J2' rd,  du = R^-1 (R^-T rp + J1' rd).
 * rd may be NULL (zero); rp (q entries) is overwritten.  Uses w3 and d as scratch.
 */
static void kkt_correct(qp_t *p, const ccik_real *rd, ccik_real *rp, ccik_real *dx, ccik_real *du)
{
    const int n = p->n, q = p->q;
    const ccik_real *J = p->J;
    ccik_real *w = p->w3, *v = p->d;
    int k;
    for (k = 0; k < n; ++k) w[k] = rd ? vdot(J + (size_t)k * n, rd, n) : 0;
    solve_RT(p, rp);
    for (k = 0; k < q; ++k) du[k] = rp[k] + w[k];
    solve_R(p, du);
    for (k = 0; k < q; ++k) v[k] = rp[k];
    for (k = q; k < n; ++k) v[k] = -w[k];
    for (k = 0; k < n; ++k) dx[k] = 0;
    for (k = 0; k < n; ++k)
        if (v[k] != 0) vaxpy(v[k], J + (size_t)k * n, dx, n);
}

/* x, u <- exact minimizer / multipliers on the current active set (from scratch). */
static void recompute(qp_t *p, ccik_real *x)
{
    int k;
    for (k = 0; k < p->q; ++k) p->w2[k] = row_rhs(p, p->act[k], p->st[p->act[k]]);
    kkt_correct(p, p->g, p->w2, x, p->u); /* the correction from (0, 0) is (x, u) itself */
}

/* One step of iterative refinement of (x, u) on the final active set. */
static void refine(qp_t *p, ccik_real *x)
{
    const int n = p->n, q = p->q;
    const ccik_real *H = p->H;
    ccik_real *rd = p->w1, *rp = p->w2, *dx = p->z, *du = p->r;
    int i, j, k;
    for (i = 0; i < n; ++i) rd[i] = p->g ? p->g[i] : 0;
    for (i = 0; i < n; ++i) { /* rd = H x + g from the lower triangle */
        const ccik_real *Hi = H + (size_t)i * n;
        ccik_real s = Hi[i] * x[i];
        for (j = 0; j < i; ++j) {
            s += Hi[j] * x[j];
            rd[j] += Hi[j] * x[i];
        }
        rd[i] += s;
    }
    for (k = 0; k < q; ++k) {
        const int c = p->act[k], sg = p->st[c];
        const ccik_real *a = rowp(p, c);
        const ccik_real us = p->u[k] * (ccik_real)sg;
        if (a) vaxpy(-us, a, rd, n);
        else rd[c] -= us;
        rp[k] = row_rhs(p, c, sg) - (ccik_real)sg * row_dot(p, c, x);
    }
    kkt_correct(p, rd, rp, dx, du);
    for (i = 0; i < n; ++i) x[i] += dx[i];
    for (k = 0; k < q; ++k) p->u[k] += du[k];
}

/* Drop the most negative inequality multiplier below -thr; returns 1 if one was dropped. */
static int drop_negative(qp_t *p, ccik_real thr)
{
    int k, l = -1;
    ccik_real m = -thr;
    for (k = p->qeq; k < p->q; ++k)
        if (p->u[k] < m) {
            m = p->u[k];
            l = k;
        }
    if (l < 0) return 0;
    drop_col(p, l);
    return 1;
}

/* Most violated inactive inequality (violation / row norm); -1 if none beyond tolerance. */
static int scan(const qp_t *p, const ccik_real *x, int *sg_out)
{
    const int n = p->n, off = p->n + p->meq;
    const ccik_real tol = p->tolp;
    ccik_real best = 0, e, v, bnd, ci;
    int i, j, pick = -1, sg = 0;
    for (i = 0; i < n; ++i) {
        if (p->st[i]) continue;
        if (p->lb) {
            bnd = p->lb[i];
            e = bnd - x[i];
            if (e > best && e > tol * (1 + qp_abs(bnd))) {
                best = e;
                pick = i;
                sg = 1;
            }
        }
        if (p->ub) {
            bnd = p->ub[i];
            e = x[i] - bnd;
            if (e > best && e > tol * (1 + qp_abs(bnd))) {
                best = e;
                pick = i;
                sg = -1;
            }
        }
    }
    for (j = 0; j < p->mi; ++j) {
        ci = p->cinv[j];
        if (ci == 0 || p->st[off + j]) continue;
        v = vdot(p->C + (size_t)j * n, x, n);
        if (p->clo) {
            bnd = p->clo[j];
            e = (bnd - v) * ci;
            if (e > best && e > tol * (1 + qp_abs(bnd) * ci)) {
                best = e;
                pick = off + j;
                sg = 1;
            }
        }
        if (p->chi) {
            bnd = p->chi[j];
            e = (v - bnd) * ci;
            if (e > best && e > tol * (1 + qp_abs(bnd) * ci)) {
                best = e;
                pick = off + j;
                sg = -1;
            }
        }
    }
    *sg_out = sg;
    return pick;
}

/* Add equality constraint c with a full primal step (no multiplier sign constraints yet). */
static int add_equality(qp_t *p, int c, ccik_real *x, int max_iter)
{
    const int n = p->n;
    const ccik_real *a = rowp(p, c);
    const ccik_real bval = row_rhs(p, c, 1);
    ccik_real s = row_dot(p, c, x) - bval, dd, zn, t;
    int sg = 1, k;
    if (s > 0) { /* choose the sign that makes the constraint violated: n'x >= b form */
        sg = -1;
        s = -s;
    }
    compute_d(p, c, sg);
    zn = tail_sq(p, p->q);
    dd = zn + vdot(p->d, p->d, p->q);
    if (zn <= p->tdep2 * dd) { /* dependent on the equalities already active */
        const ccik_real nrm = a ? qp_sqrt(vdot(a, a, n)) : 1;
        if (-s <= p->tolp * (nrm + qp_abs(bval))) {
            p->st[c] = QP_SKIP;
            p->ndep++;
            return CCIK_QP_SOLVED;
        }
        return CCIK_QP_INFEASIBLE;
    }
    if (p->iter >= max_iter) return CCIK_QP_MAX_ITER;
    p->iter++;
    compute_r(p);
    compute_z(p);
    t = -s / zn;
    vaxpy(t, p->z, x, n);
    for (k = 0; k < p->q; ++k) p->u[k] -= t * p->r[k];
    p->act[p->q] = c;
    p->st[c] = sg;
    p->u[p->q] = t;
    add_col(p, 1);
    p->qeq = p->q;
    return CCIK_QP_SOLVED;
}

/* Try to put inequality c (side sg) in the working set without a step (warm start). */
static void warm_add(qp_t *p, int c, int sg)
{
    ccik_real zn, dd;
    if (p->st[c]) return;
    compute_d(p, c, sg);
    zn = tail_sq(p, p->q);
    dd = zn + vdot(p->d, p->d, p->q);
    if (zn <= p->tdep2 * dd) return; /* dependent: leave it out */
    p->act[p->q] = c;
    p->st[c] = sg;
    add_col(p, 0);
}

/*
 * Main dual active-set loop.  Returns SOLVED when no inactive constraint is violated.
 * (pend_*) report a constraint being added when the step limit hits, so the reported
 * multipliers still satisfy stationarity.
 */
static int gi_loop(qp_t *p, ccik_real *x, int max_iter, int *pend_c, int *pend_sg, ccik_real *pend_u)
{
    const int n = p->n;
    int k, l, c, sg;
    ccik_real t1, t2, up, zn, dd, s, ratio;
    for (;;) {
        c = scan(p, x, &sg);
        if (c < 0) return CCIK_QP_SOLVED;
        up = 0;
        for (;;) {
            if (p->iter >= max_iter) {
                *pend_c = c;
                *pend_sg = sg;
                *pend_u = up;
                return CCIK_QP_MAX_ITER;
            }
            p->iter++;
            compute_d(p, c, sg);
            compute_r(p);
            zn = tail_sq(p, p->q);
            dd = zn + vdot(p->d, p->d, p->q);
            /* Partial step length: largest t keeping inequality multipliers >= 0. */
            t1 = p->inf;
            l = -1;
            for (k = p->qeq; k < p->q; ++k)
                if (p->r[k] > 0) {
                    ratio = p->u[k] / p->r[k];
                    if (ratio < t1) {
                        t1 = ratio;
                        l = k;
                    }
                }
            if (zn <= p->tdep2 * dd) {
                /* n_c lies in the span of the active normals: only the duals can move. */
                if (l < 0) return CCIK_QP_INFEASIBLE; /* Farkas: no x satisfies all of them */
                for (k = 0; k < p->q; ++k) p->u[k] -= t1 * p->r[k];
                up += t1;
                drop_col(p, l);
                continue;
            }
            s = (ccik_real)sg * row_dot(p, c, x) - row_rhs(p, c, sg);
            t2 = -s / zn; /* full step: makes constraint c active */
            if (t2 < 0) t2 = 0;
            compute_z(p);
            if (t1 < t2) {
                vaxpy(t1, p->z, x, n);
                for (k = 0; k < p->q; ++k) p->u[k] -= t1 * p->r[k];
                up += t1;
                drop_col(p, l);
                continue;
            }
            vaxpy(t2, p->z, x, n);
            for (k = 0; k < p->q; ++k) p->u[k] -= t2 * p->r[k];
            p->act[p->q] = c;
            p->st[c] = sg;
            p->u[p->q] = up + t2;
            add_col(p, 1);
            break;
        }
    }
}

size_t ccik_qp_work_size(int n, int m_eq, int m_in)
{
    if (n < 0) n = 0;
    if (m_eq < 0) m_eq = 0;
    if (m_in < 0) m_in = 0;
    return CCIK_QP_WORK_SIZE(n, m_eq, m_in);
}

size_t ccik_qp_iwork_size(int n, int m_eq, int m_in)
{
    if (n < 0) n = 0;
    if (m_eq < 0) m_eq = 0;
    if (m_in < 0) m_in = 0;
    return CCIK_QP_IWORK_SIZE(n, m_eq, m_in);
}

int ccik_qp_default_max_iter(int n, int m_eq, int m_in)
{
    /* Typical solves take about (number of active constraints) steps; this leaves a wide
     * margin for drops while still bounding the run time. */
    return 50 + 10 * (n + m_eq + m_in);
}

int ccik_qp_solve(int n, int m_eq, int m_in,
                  const ccik_real *H, const ccik_real *g,
                  const ccik_real *lb, const ccik_real *ub,
                  const ccik_real *A_eq, const ccik_real *b_eq,
                  const ccik_real *C, const ccik_real *c_lo, const ccik_real *c_hi,
                  ccik_real *x, ccik_qp_info *info,
                  ccik_real *work, int *iwork, int max_iter)
{
    return ccik_qp_solve_ex(n, m_eq, m_in, H, g, lb, ub, A_eq, b_eq, C, c_lo, c_hi, x, info,
                            work, iwork, max_iter, 0, 0, 0);
}

static int finish(qp_t *p, int status, ccik_qp_info *info, ccik_real *x, ccik_real *y, int *active,
                  int iterated)
{
    const int n = p->n, nc = p->n + p->meq + p->mi;
    int k;
    if (!iterated) {
        if (x)
            for (k = 0; k < n; ++k) x[k] = 0;
        if (y)
            for (k = 0; k < nc; ++k) y[k] = 0;
    } else {
        if (y) {
            for (k = 0; k < nc; ++k) y[k] = 0;
            for (k = 0; k < p->q; ++k) {
                const int c = p->act[k];
                y[c] = -(ccik_real)p->st[c] * p->u[k];
            }
        }
        if (active) {
            for (k = 0; k < n + p->mi; ++k) {
                const int c = k < n ? k : k + p->meq;
                const int s = p->st[c];
                int fixed;
                if (k < n) fixed = p->lb && p->ub && p->lb[k] == p->ub[k];
                else fixed = p->clo && p->chi && p->clo[k - n] == p->chi[k - n];
                active[k] = fixed ? CCIK_QP_FIXED : (s == 1 ? CCIK_QP_AT_LOWER : s == -1 ? CCIK_QP_AT_UPPER : 0);
            }
        }
    }
    if (info) {
        info->status = status;
        info->iter = p->iter;
        info->n_active = p->q;
        info->n_dep_eq = p->ndep;
    }
    return status;
}

int ccik_qp_solve_ex(int n, int m_eq, int m_in,
                     const ccik_real *H, const ccik_real *g,
                     const ccik_real *lb, const ccik_real *ub,
                     const ccik_real *A_eq, const ccik_real *b_eq,
                     const ccik_real *C, const ccik_real *c_lo, const ccik_real *c_hi,
                     ccik_real *x, ccik_qp_info *info,
                     ccik_real *work, int *iwork, int max_iter,
                     ccik_real *y, int *active, int warm)
{
    qp_t P;
    qp_t *p = &P;
    int i, j, k, status, nc, round;
    size_t nn;

    P.n = n > 0 ? n : 0;
    P.meq = m_eq > 0 ? m_eq : 0;
    P.mi = m_in > 0 ? m_in : 0;
    P.q = P.qeq = P.iter = P.ndep = 0;
    if (n < 1 || m_eq < 0 || m_in < 0 || !H || !x || !work || !iwork || (m_eq > 0 && !A_eq) ||
        (m_in > 0 && !C)) {
        if (info) {
            info->status = CCIK_QP_BAD_INPUT;
            info->iter = info->n_active = info->n_dep_eq = 0;
        }
        if (x && n > 0)
            for (k = 0; k < n; ++k) x[k] = 0;
        return CCIK_QP_BAD_INPUT;
    }
    nn = (size_t)n * (size_t)n;
    nc = n + m_eq + m_in;
    P.H = H;
    P.g = g;
    P.lb = lb;
    P.ub = ub;
    P.A = A_eq;
    P.b = b_eq;
    P.C = C;
    P.clo = c_lo;
    P.chi = c_hi;
    P.J = work;
    P.R = work + nn;
    P.d = P.R + nn;
    P.z = P.d + n;
    P.r = P.z + n;
    P.u = P.r + n;
    P.w1 = P.u + n;
    P.w2 = P.w1 + n;
    P.w3 = P.w2 + n;
    P.cinv = P.w3 + n;
    P.act = iwork;
    P.st = iwork + n;
    P.tolp = (ccik_real)CCIK_QP_TOL_PRIMAL;
    P.tdep2 = (ccik_real)CCIK_QP_TOL_DEP * (ccik_real)CCIK_QP_TOL_DEP;
    P.inf = (ccik_real)INFINITY;
    if (max_iter <= 0) max_iter = ccik_qp_default_max_iter(n, m_eq, m_in);

    /* ---- input validation: NaN anywhere, Inf only in bounds ---- */
    for (i = 0; i < n; ++i)
        for (j = 0; j <= i; ++j)
            if (!qp_isfinite(H[(size_t)i * n + j])) return finish(p, CCIK_QP_BAD_INPUT, info, x, y, active, 0);
    for (i = 0; i < n; ++i)
        if ((g && !qp_isfinite(g[i])) || (lb && qp_isnan(lb[i])) || (ub && qp_isnan(ub[i])))
            return finish(p, CCIK_QP_BAD_INPUT, info, x, y, active, 0);
    for (k = 0; k < m_eq * n; ++k)
        if (!qp_isfinite(A_eq[k])) return finish(p, CCIK_QP_BAD_INPUT, info, x, y, active, 0);
    for (k = 0; k < m_in * n; ++k)
        if (!qp_isfinite(C[k])) return finish(p, CCIK_QP_BAD_INPUT, info, x, y, active, 0);
    for (j = 0; j < m_eq; ++j)
        if (b_eq && !qp_isfinite(b_eq[j])) return finish(p, CCIK_QP_BAD_INPUT, info, x, y, active, 0);
    for (j = 0; j < m_in; ++j)
        if ((c_lo && qp_isnan(c_lo[j])) || (c_hi && qp_isnan(c_hi[j])))
            return finish(p, CCIK_QP_BAD_INPUT, info, x, y, active, 0);

    /* ---- trivially infeasible bounds ---- */
    for (i = 0; i < n; ++i) {
        const ccik_real l = lb ? lb[i] : -P.inf, h = ub ? ub[i] : P.inf;
        if (l > h || l == P.inf || h == -P.inf) return finish(p, CCIK_QP_INFEASIBLE, info, x, y, active, 0);
    }
    for (j = 0; j < m_in; ++j) {
        const ccik_real l = c_lo ? c_lo[j] : -P.inf, h = c_hi ? c_hi[j] : P.inf;
        const ccik_real *row = C + (size_t)j * n;
        ccik_real nrm;
        if (l > h || l == P.inf || h == -P.inf) return finish(p, CCIK_QP_INFEASIBLE, info, x, y, active, 0);
        nrm = qp_sqrt(vdot(row, row, n));
        if (nrm == 0) { /* 0 in [l, h] or infeasible; never enters the working set */
            if (l > 0 || h < 0) return finish(p, CCIK_QP_INFEASIBLE, info, x, y, active, 0);
            P.cinv[j] = 0;
        } else {
            P.cinv[j] = (l == -P.inf && h == P.inf) ? 0 : 1 / nrm;
        }
    }

    /* ---- Cholesky H = L L' (L row-major lower, in R's storage); J = L^-T ---- */
    {
        ccik_real *L = P.R, *dinv = P.d;
        const ccik_real ctol = (ccik_real)n * QP_EPS;
        for (j = 0; j < n; ++j) {
            const ccik_real *Lj = L + (size_t)j * n;
            const ccik_real hjj = H[(size_t)j * n + j];
            ccik_real s = hjj - vdot(Lj, Lj, j), ljj;
            if (!(s > ctol * qp_abs(hjj))) return finish(p, CCIK_QP_NOT_CONVEX, info, x, y, active, 0);
            ljj = qp_sqrt(s);
            L[(size_t)j * n + j] = ljj;
            dinv[j] = 1 / ljj;
            for (i = j + 1; i < n; ++i) {
                ccik_real *Li = L + (size_t)i * n;
                Li[j] = (H[(size_t)i * n + j] - vdot(Li, Lj, j)) * dinv[j];
            }
        }
        /* Column k of J = row k of L^-1 (lower triangular). */
        for (k = 0; k < n; ++k) {
            ccik_real *Jk = P.J + (size_t)k * n;
            const ccik_real *Lk = L + (size_t)k * n;
            for (j = 0; j < k; ++j) {
                ccik_real s = 0;
                for (i = j; i < k; ++i) s += Lk[i] * P.J[(size_t)i * n + j];
                Jk[j] = -s * dinv[k];
            }
            Jk[k] = dinv[k];
            for (j = k + 1; j < n; ++j) Jk[j] = 0;
        }
    }
    for (k = 0; k < nc; ++k) P.st[k] = 0;

    /* ---- unconstrained minimizer x = -J J' g ---- */
    for (i = 0; i < n; ++i) x[i] = 0;
    if (g) {
        for (k = 0; k < n; ++k) {
            const ccik_real *Jk = P.J + (size_t)k * n;
            const ccik_real wk = vdot(Jk, g, k + 1); /* J upper triangular */
            vaxpy(-wk, Jk, x, k + 1);
        }
    }

    /* ---- equalities: fixed bounds, A_eq rows, fixed general rows ---- */
    if (lb && ub)
        for (i = 0; i < n; ++i)
            if (lb[i] == ub[i]) {
                status = add_equality(p, i, x, max_iter);
                if (status) return finish(p, status, info, x, y, active, 1);
            }
    for (j = 0; j < m_eq; ++j) {
        status = add_equality(p, n + j, x, max_iter);
        if (status) return finish(p, status, info, x, y, active, 1);
    }
    if (c_lo && c_hi)
        for (j = 0; j < m_in; ++j)
            if (c_lo[j] == c_hi[j]) {
                status = add_equality(p, n + m_eq + j, x, max_iter);
                if (status) return finish(p, status, info, x, y, active, 1);
            }

    /* ---- warm start: load the given working set, then restore dual feasibility ---- */
    if (warm && active) {
        const int q0 = P.q;
        for (k = 0; k < n + m_in; ++k) {
            const int c = k < n ? k : k + m_eq;
            const int a = active[k];
            ccik_real lo, hi;
            if (a != CCIK_QP_AT_LOWER && a != CCIK_QP_AT_UPPER) continue;
            if (P.q >= n) break;
            if (k < n) {
                lo = lb ? lb[k] : -P.inf;
                hi = ub ? ub[k] : P.inf;
            } else {
                if (P.cinv[k - n] == 0) continue;
                lo = c_lo ? c_lo[k - n] : -P.inf;
                hi = c_hi ? c_hi[k - n] : P.inf;
            }
            if (a == CCIK_QP_AT_LOWER && lo != -P.inf) warm_add(p, c, 1);
            else if (a == CCIK_QP_AT_UPPER && hi != P.inf) warm_add(p, c, -1);
        }
        if (P.q > q0) {
            recompute(p, x);
            while (drop_negative(p, 0)) recompute(p, x);
        }
    }

    /* ---- dual active-set iterations, then refinement and a final check ---- */
    for (round = 0;; ++round) {
        int pc = -1, psg = 0;
        ccik_real pu = 0;
        status = gi_loop(p, x, max_iter, &pc, &psg, &pu);
        if (status == CCIK_QP_MAX_ITER && pc >= 0) {
            finish(p, status, info, x, y, active, 1);
            if (y) y[pc] -= (ccik_real)psg * pu;
            return status;
        }
        if (status) return finish(p, status, info, x, y, active, 1);
        refine(p, x);
        if (round >= 2) break;
        {
            ccik_real umax = 0;
            int dropped = 0, sg;
            for (k = P.qeq; k < P.q; ++k)
                if (qp_abs(P.u[k]) > umax) umax = qp_abs(P.u[k]);
            while (drop_negative(p, (ccik_real)QP_TOL_DUAL * (1 + umax))) {
                recompute(p, x);
                dropped = 1;
            }
            if (!dropped && scan(p, x, &sg) < 0) break;
        }
    }
    for (k = P.qeq; k < P.q; ++k)
        if (P.u[k] < 0) P.u[k] = 0; /* rounding-level negatives */
    return finish(p, CCIK_QP_SOLVED, info, x, y, active, 1);
}

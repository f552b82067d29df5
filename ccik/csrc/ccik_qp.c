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
/* A multiplier more negative than this (relative to 1 + max|u|) after refinement means the
 * active set is not optimal after all: the constraint is dropped and the method resumed.
 * Smaller negatives are rounding and are clamped to zero. */
#define QP_TOL_DUAL (QP_IS_FLOAT ? 1e-5 : 1e-12)
/* Relative refinement correction above which another refinement pass is made. */
#define QP_TOL_REFINE (QP_IS_FLOAT ? 1e-5 : 1e-12)
/* Multiplier-direction entries below this times max|r| are treated as zero in the ratio test. */
#define QP_TOL_R (QP_IS_FLOAT ? 1e-5 : 1e-11)
/* Relative tolerance of the data-only test deciding whether a linearly dependent constraint is
 * consistent with (implied by) the active set or contradicts it. */
#define QP_TOL_GAP (QP_IS_FLOAT ? 1e-4 : 1e-9)
#define QP_EPS (QP_IS_FLOAT ? (ccik_real)FLT_EPSILON : (ccik_real)DBL_EPSILON)

#define QP_SKIP 2    /* st[] of an equality skipped as dependent on the other equalities */
#define QP_IMPLIED 3 /* st[] of an inequality implied by the active set (until the next drop) */

static ccik_real qp_sqrt(ccik_real v)
{
    if (QP_IS_FLOAT) return (ccik_real)sqrtf((float)v);
    if (QP_IS_LONG) return (ccik_real)sqrtl((long double)v);
    return (ccik_real)sqrt((double)v);
}

static ccik_real qp_abs(ccik_real v) { return v < 0 ? -v : v; }

static int qp_isnan(ccik_real v) { return v != v; }

typedef struct {
    int n, meq, mi;
    const ccik_real *H, *g, *lb, *ub, *A, *b, *C, *clo, *chi;
    ccik_real *J, *R, *rdi, *d, *z, *r, *u, *cinv, *w1, *w2, *w3; /* rdi: 1 / diag(R) */
    int *act; /* constraint index at each active position; equalities first */
    int *st;  /* per constraint: 0 inactive, +-1 active with that sign, QP_SKIP, QP_IMPLIED */
    int q, qeq, iter, ndep, nimp;
    ccik_real tolp, tdep2, inf;
} ccik_qp_ws_;

/* Short-vector kernels, unrolled by hand: plain -O2 does not vectorize loops of unknown
 * length, and for n ~ 10 loop overhead and the dependency chain dominate. */
static ccik_real qp_vdot(const ccik_real *restrict a, const ccik_real *restrict b, int n)
{
    ccik_real s0 = 0, s1 = 0, s2 = 0, s3 = 0;
    int i = 0;
    for (; i + 4 <= n; i += 4) {
        s0 += a[i] * b[i];
        s1 += a[i + 1] * b[i + 1];
        s2 += a[i + 2] * b[i + 2];
        s3 += a[i + 3] * b[i + 3];
    }
    for (; i < n; ++i) s0 += a[i] * b[i];
    return (s0 + s1) + (s2 + s3);
}

static void qp_vaxpy(ccik_real alpha, const ccik_real *restrict a, ccik_real *restrict y, int n)
{
    int i = 0;
    for (; i + 4 <= n; i += 4) {
        y[i] += alpha * a[i];
        y[i + 1] += alpha * a[i + 1];
        y[i + 2] += alpha * a[i + 2];
        y[i + 3] += alpha * a[i + 3];
    }
    for (; i < n; ++i) y[i] += alpha * a[i];
}

/* y = alpha * a (an assignment rather than zero-fill + axpy: zero-fill loops become memset
 * calls, which cost more than they save at this size). */
static void qp_vset(ccik_real alpha, const ccik_real *restrict a, ccik_real *restrict y, int n)
{
    int i = 0;
    for (; i + 4 <= n; i += 4) {
        y[i] = alpha * a[i];
        y[i + 1] = alpha * a[i + 1];
        y[i + 2] = alpha * a[i + 2];
        y[i + 3] = alpha * a[i + 3];
    }
    for (; i < n; ++i) y[i] = alpha * a[i];
}

/* Column-major matrix kernels over columns k0..k1-1 (columns of length n), two columns per
 * pass so each pass over y / v / w serves two columns. */

/* y += sum_k c[k] A[:,k] */
static void qp_gemv(const ccik_real *restrict A, int n, int k0, int k1, const ccik_real *restrict c,
                    ccik_real *restrict y)
{
    int i, k = k0;
    for (; k + 1 < k1; k += 2) {
        const ccik_real *a0 = A + (ptrdiff_t)k * n, *a1 = a0 + n;
        const ccik_real c0 = c[k], c1 = c[k + 1];
        for (i = 0; i + 4 <= n; i += 4) { /* unrolled so that -O2 pairs the lanes (SLP) */
            y[i] += c0 * a0[i] + c1 * a1[i];
            y[i + 1] += c0 * a0[i + 1] + c1 * a1[i + 1];
            y[i + 2] += c0 * a0[i + 2] + c1 * a1[i + 2];
            y[i + 3] += c0 * a0[i + 3] + c1 * a1[i + 3];
        }
        for (; i < n; ++i) y[i] += c0 * a0[i] + c1 * a1[i];
    }
    if (k < k1) qp_vaxpy(c[k], A + (ptrdiff_t)k * n, y, n);
}

/* c[k] = A[:,k]' v */
static void qp_gemtv(const ccik_real *restrict A, int n, int k0, int k1, const ccik_real *restrict v,
                     ccik_real *restrict c)
{
    int i, k = k0;
    for (; k + 1 < k1; k += 2) {
        const ccik_real *a0 = A + (ptrdiff_t)k * n, *a1 = a0 + n;
        ccik_real s0 = 0, s1 = 0, t0 = 0, t1 = 0;
        for (i = 0; i + 2 <= n; i += 2) {
            s0 += a0[i] * v[i];
            t0 += a0[i + 1] * v[i + 1];
            s1 += a1[i] * v[i];
            t1 += a1[i + 1] * v[i + 1];
        }
        for (; i < n; ++i) {
            s0 += a0[i] * v[i];
            s1 += a1[i] * v[i];
        }
        c[k] = s0 + t0;
        c[k + 1] = s1 + t1;
    }
    if (k < k1) c[k] = qp_vdot(A + (ptrdiff_t)k * n, v, n);
}

/* A[:,k] += c[k] w (rank-1 update) */
static void qp_ger(ccik_real *restrict A, int n, int k0, int k1, const ccik_real *restrict c,
                   const ccik_real *restrict w)
{
    int i, k = k0;
    for (; k + 1 < k1; k += 2) {
        ccik_real *a0 = A + (ptrdiff_t)k * n, *a1 = a0 + n;
        const ccik_real c0 = c[k], c1 = c[k + 1];
        for (i = 0; i + 4 <= n; i += 4) {
            a0[i] += c0 * w[i];
            a0[i + 1] += c0 * w[i + 1];
            a0[i + 2] += c0 * w[i + 2];
            a0[i + 3] += c0 * w[i + 3];
            a1[i] += c1 * w[i];
            a1[i + 1] += c1 * w[i + 1];
            a1[i + 2] += c1 * w[i + 2];
            a1[i + 3] += c1 * w[i + 3];
        }
        for (; i < n; ++i) {
            a0[i] += c0 * w[i];
            a1[i] += c1 * w[i];
        }
    }
    if (k < k1) qp_vaxpy(c[k], w, A + (ptrdiff_t)k * n, n);
}

/* In place Cholesky of the lower triangle of the row-major n x n matrix L (= L L'); dinv gets
 * 1 / diag(L).  Returns 0 if a pivot is not safely positive (s <= n eps H_jj). */
static int qp_chol(ccik_real *L, int n, ccik_real *dinv)
{
    const ccik_real ctol = (ccik_real)n * QP_EPS;
    int i, j, k;
    /* Plain inner loops: the dot products are 0..n-1 long, too short for the unrolled kernel. */
    for (j = 0; j < n; ++j) {
        ccik_real *Lj = L + (ptrdiff_t)j * n;
        const ccik_real hjj = Lj[j];
        ccik_real s = hjj;
        for (k = 0; k < j; ++k) s -= Lj[k] * Lj[k];
        if (!(s > ctol * qp_abs(hjj))) return 0;
        Lj[j] = qp_sqrt(s);
        dinv[j] = 1 / Lj[j];
        for (i = j + 1; i < n; ++i) {
            ccik_real *Li = L + (ptrdiff_t)i * n;
            ccik_real t = Li[j];
            for (k = 0; k < j; ++k) t -= Li[k] * Lj[k];
            Li[j] = t * dinv[j];
        }
    }
    return 1;
}

/* y = H x from the lower triangle of H (row-major). */
static void qp_symv(const ccik_real *H, int n, const ccik_real *x, ccik_real *y)
{
    int i, j;
    for (i = 0; i < n; ++i) { /* y[i] is assigned here and completed by the rows below */
        const ccik_real *Hi = H + (ptrdiff_t)i * n;
        ccik_real s = Hi[i] * x[i];
        for (j = 0; j < i; ++j) {
            s += Hi[j] * x[j];
            y[j] += Hi[j] * x[i];
        }
        y[i] = s;
    }
}

/* Row of constraint c, or NULL for a bound (normal e_c). */
static const ccik_real *qp_rowp(const ccik_qp_ws_ *p, int c)
{
    if (c < p->n) return 0;
    if (c < p->n + p->meq) return p->A + (size_t)(c - p->n) * (size_t)p->n;
    return p->C + (size_t)(c - p->n - p->meq) * (size_t)p->n;
}

static ccik_real qp_row_dot(const ccik_qp_ws_ *p, int c, const ccik_real *x)
{
    const ccik_real *a = qp_rowp(p, c);
    return a ? qp_vdot(a, x, p->n) : x[c];
}

/* Right-hand side b of sgn*row'x >= b (only called for sides that exist). */
static ccik_real qp_row_rhs(const ccik_qp_ws_ *p, int c, int sg)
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
static void qp_compute_d(ccik_qp_ws_ *p, int c, int sg)
{
    const int n = p->n;
    const ccik_real *J = p->J, *a = qp_rowp(p, c);
    const ccik_real s = (ccik_real)sg;
    ccik_real *d = p->d;
    int k;
    if (!a) {
        for (k = 0; k < n; ++k) d[k] = s * J[(ptrdiff_t)k * n + c];
    } else {
        qp_gemtv(J, n, 0, n, a, d);
        if (sg < 0)
            for (k = 0; k < n; ++k) d[k] = -d[k];
    }
}

/* In place r <- R^-1 r (first q entries). */
static void qp_solve_R(const ccik_qp_ws_ *p, ccik_real *r)
{
    const int n = p->n;
    int i, j;
    for (j = p->q - 1; j >= 0; --j) {
        const ccik_real *col = p->R + (ptrdiff_t)j * n;
        const ccik_real rj = r[j] * p->rdi[j];
        r[j] = rj;
        for (i = 0; i < j; ++i) r[i] -= col[i] * rj;
    }
}

/* In place y <- R^-T y (first q entries). */
static void qp_solve_RT(const ccik_qp_ws_ *p, ccik_real *y)
{
    const int n = p->n;
    int i;
    for (i = 0; i < p->q; ++i) {
        const ccik_real *col = p->R + (ptrdiff_t)i * n;
        y[i] = (y[i] - qp_vdot(col, y, i)) * p->rdi[i];
    }
}

/* z = J2 d2 (primal step direction). */
static void qp_compute_z(ccik_qp_ws_ *p)
{
    const int n = p->n;
    qp_vset(p->d[p->q], p->J + (ptrdiff_t)p->q * n, p->z, n); /* q < n here */
    qp_gemv(p->J, n, p->q + 1, n, p->d, p->z);
}

/* Multiplier direction r = R^-1 d1. */
static void qp_compute_r(ccik_qp_ws_ *p)
{
    int k;
    for (k = 0; k < p->q; ++k) p->r[k] = p->d[k];
    qp_solve_R(p, p->r);
}

/* ||d2||^2 = n'J2 J2'n: the (squared, H^-1 metric) part of the normal outside the active span. */
static ccik_real qp_tail_sq(const ccik_qp_ws_ *p, int from)
{
    ccik_real s = 0;
    int k;
    for (k = from; k < p->n; ++k) s += p->d[k] * p->d[k];
    return s;
}

/*
 * Append the constraint whose d = J'n is in p->d at position q.  A Householder reflection
 * P of columns q..n-1 of J maps d2 to alpha*e1, so R gains the column [d1; alpha].  The update
 * J2 <- J2 P needs w = J2 v with v = d2 - alpha e1.  Afterwards z = J2 d2 (the primal step
 * direction of the old factorization) equals alpha * J[:,q], so a full step needs no separate
 * z product.  zn = ||d2||^2 > 0 (computed by the caller).  Returns alpha.
 */
static ccik_real qp_add_col(ccik_qp_ws_ *p, ccik_real zn)
{
    const int n = p->n, q = p->q;
    ccik_real *J = p->J, *d = p->d, *w = p->w3, *Rq = p->R + (ptrdiff_t)q * n;
    const ccik_real dq = d[q];
    ccik_real alpha = dq;
    int i, k;
    if (q < n - 1) { /* (for q = n-1 the reflection would only flip the sign of J[:,q]) */
        const ccik_real sigma = qp_sqrt(zn);
        const ccik_real *Jq = J + (ptrdiff_t)q * n;
        ccik_real *c = p->z; /* free here: full steps use z = alpha J[:,q] instead */
        ccik_real beta, vq;
        alpha = dq >= 0 ? -sigma : sigma; /* no cancellation in v_q = d_q - alpha */
        vq = dq - alpha;
        beta = 1 / (sigma * (sigma + qp_abs(dq)));
        qp_vset(vq, Jq, w, n);
        qp_gemv(J, n, q + 1, n, d, w);
        c[q] = -beta * vq;
        for (k = q + 1; k < n; ++k) c[k] = -beta * d[k];
        qp_ger(J, n, q, n, c, w);
    }
    for (i = 0; i < q; ++i) Rq[i] = d[i];
    Rq[q] = alpha;
    p->rdi[q] = 1 / alpha;
    p->q = q + 1;
    return alpha;
}

/* Givens rotation: [c s; -s c] [a; b] = [h; 0], h >= 0, overflow-safe. */
static void qp_givens(ccik_real a, ccik_real b, ccik_real *c, ccik_real *s, ccik_real *h)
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
static void qp_drop_col(ccik_qp_ws_ *p, int l)
{
    const int n = p->n, q = p->q;
    ccik_real *R = p->R, *J = p->J;
    int i, j, jj;
    p->st[p->act[l]] = 0;
    if (p->nimp) { /* the implication may rely on the dropped constraint */
        const int nc = p->n + p->meq + p->mi;
        for (i = 0; i < nc; ++i)
            if (p->st[i] == QP_IMPLIED) p->st[i] = 0;
        p->nimp = 0;
    }
    for (j = l; j < q - 1; ++j) {
        const ccik_real *src = R + (ptrdiff_t)(j + 1) * n;
        ccik_real *dst = R + (ptrdiff_t)j * n;
        p->act[j] = p->act[j + 1];
        p->u[j] = p->u[j + 1];
        for (i = 0; i <= j + 1; ++i) dst[i] = src[i];
    }
    for (j = l; j < q - 1; ++j) {
        ccik_real *Rj = R + (ptrdiff_t)j * n;
        ccik_real c, s, h;
        ccik_real *Ja, *Jb;
        if (Rj[j + 1] == 0) continue;
        qp_givens(Rj[j], Rj[j + 1], &c, &s, &h);
        Rj[j] = h;
        Rj[j + 1] = 0;
        for (jj = j + 1; jj < q - 1; ++jj) {
            ccik_real *Rc = R + (ptrdiff_t)jj * n;
            const ccik_real t1 = Rc[j], t2 = Rc[j + 1];
            Rc[j] = c * t1 + s * t2;
            Rc[j + 1] = c * t2 - s * t1;
        }
        Ja = J + (ptrdiff_t)j * n;
        Jb = Ja + n;
        for (i = 0; i < n; ++i) {
            const ccik_real t1 = Ja[i], t2 = Jb[i];
            Ja[i] = c * t1 + s * t2;
            Jb[i] = c * t2 - s * t1;
        }
    }
    for (j = l; j < q - 1; ++j) p->rdi[j] = 1 / R[(ptrdiff_t)j * n + j];
    p->q = q - 1;
}

/*
 * Solve the KKT system of the active set for a correction:
 *     H dx - N du = -rd,   N' dx = rp
 * => dx = J1 R^-T rp - J2 J2' rd,  du = R^-1 (R^-T rp + J1' rd).
 * rd may be NULL (zero); rp (q entries) is overwritten.  Uses w3 and d as scratch.
 */
static void qp_kkt_correct(ccik_qp_ws_ *p, const ccik_real *rd, ccik_real *rp, ccik_real *dx, ccik_real *du)
{
    const int n = p->n, q = p->q;
    const ccik_real *J = p->J;
    ccik_real *w = p->w3, *v = p->d;
    int k;
    if (rd) qp_gemtv(J, n, 0, n, rd, w);
    else
        for (k = 0; k < n; ++k) w[k] = 0;
    qp_solve_RT(p, rp);
    for (k = 0; k < q; ++k) du[k] = rp[k] + w[k];
    qp_solve_R(p, du);
    for (k = 0; k < q; ++k) v[k] = rp[k];
    for (k = q; k < n; ++k) v[k] = -w[k];
    qp_vset(v[0], J, dx, n);
    qp_gemv(J, n, 1, n, v, dx);
}

/* x, u <- exact minimizer / multipliers on the current active set (from scratch). */
static void qp_recompute(ccik_qp_ws_ *p, ccik_real *x)
{
    int k;
    for (k = 0; k < p->q; ++k) p->w2[k] = qp_row_rhs(p, p->act[k], p->st[p->act[k]]);
    qp_kkt_correct(p, p->g, p->w2, x, p->u); /* the correction from (0, 0) is (x, u) itself */
}

/* One step of iterative refinement of (x, u) on the final active set; returns the relative
 * size of the correction. */
static ccik_real qp_refine(ccik_qp_ws_ *p, ccik_real *x)
{
    const int n = p->n, q = p->q;
    ccik_real *rd = p->w1, *rp = p->w2, *dx = p->z, *du = p->r;
    int i, k;
    qp_symv(p->H, n, x, rd); /* rd = H x + g - N u */
    if (p->g)
        for (i = 0; i < n; ++i) rd[i] += p->g[i];
    for (k = 0; k < q; ++k) {
        const int c = p->act[k], sg = p->st[c];
        const ccik_real *a = qp_rowp(p, c);
        const ccik_real us = p->u[k] * (ccik_real)sg;
        if (a) qp_vaxpy(-us, a, rd, n);
        else rd[c] -= us;
        rp[k] = qp_row_rhs(p, c, sg) - (ccik_real)sg * qp_row_dot(p, c, x);
    }
    qp_kkt_correct(p, rd, rp, dx, du);
    {
        ccik_real xm = 0, dm = 0;
        for (i = 0; i < n; ++i) {
            x[i] += dx[i];
            if (qp_abs(x[i]) > xm) xm = qp_abs(x[i]);
            if (qp_abs(dx[i]) > dm) dm = qp_abs(dx[i]);
        }
        for (k = 0; k < q; ++k) p->u[k] += du[k];
        return dm / (1 + xm);
    }
}

/* Drop the most negative inequality multiplier below -thr; returns 1 if one was dropped. */
static int qp_drop_negative(ccik_qp_ws_ *p, ccik_real thr)
{
    int k, l = -1;
    ccik_real m = -thr;
    for (k = p->qeq; k < p->q; ++k)
        if (p->u[k] < m) {
            m = p->u[k];
            l = k;
        }
    if (l < 0) return 0;
    qp_drop_col(p, l);
    return 1;
}

/* Most violated inactive inequality (violation / row norm); -1 if none beyond tolerance. */
static int qp_scan(const ccik_qp_ws_ *p, const ccik_real *x, int *sg_out)
{
    const int n = p->n, mi = p->mi, off = p->n + p->meq;
    const ccik_real tol = p->tolp;
    const ccik_real *lb = p->lb, *ub = p->ub, *clo = p->clo, *chi = p->chi, *cinv = p->cinv;
    const int *st = p->st;
    ccik_real best = 0, e, v, bnd, ci;
    int i, j, pick = -1, sg = 0;
    /* The cheap test e > best (best >= 0) rejects satisfied constraints before the
     * tolerance is formed. */
    if (lb)
        for (i = 0; i < n; ++i) {
            e = lb[i] - x[i];
            if (e > best && !st[i] && e > tol * (1 + qp_abs(lb[i]))) {
                best = e;
                pick = i;
                sg = 1;
            }
        }
    if (ub)
        for (i = 0; i < n; ++i) {
            e = x[i] - ub[i];
            if (e > best && !st[i] && e > tol * (1 + qp_abs(ub[i]))) {
                best = e;
                pick = i;
                sg = -1;
            }
        }
    for (j = 0; j < mi; ++j) {
        ci = cinv[j];
        if (ci == 0 || st[off + j]) continue;
        v = qp_vdot(p->C + (ptrdiff_t)j * n, x, n);
        if (clo) {
            bnd = clo[j];
            e = (bnd - v) * ci;
            if (e > best && e > tol * (1 + qp_abs(bnd) * ci)) {
                best = e;
                pick = off + j;
                sg = 1;
            }
        }
        if (chi) {
            bnd = chi[j];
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

/*
 * For a constraint sg*row_c'x >= bc whose normal is dependent on the active set,
 * n_c = sum_k r_k n_k (r = R^-1 d1 in p->r), every x satisfying the active set has
 * n_c'x = sum_k r_k b_k when all active constraints hold with equality.  Returns
 * bc - sum_k r_k b_k and, in *scale, the tolerance below which it counts as zero.  This uses
 * only data, not the (possibly rounded) iterate.
 */
static ccik_real qp_dep_gap(const ccik_qp_ws_ *p, ccik_real bc, ccik_real *scale)
{
    ccik_real s = bc, sc = qp_abs(bc), t, rmax = 0, rmin = p->inf, tol;
    int k;
    for (k = 0; k < p->q; ++k) {
        t = p->r[k] * qp_row_rhs(p, p->act[k], p->st[p->act[k]]);
        s -= t;
        sc += qp_abs(t);
        t = qp_abs(p->R[(ptrdiff_t)k * p->n + k]);
        if (t > rmax) rmax = t;
        if (t < rmin) rmin = t;
    }
    /* r carries the rounding of R^-1: widen the tolerance with a cheap estimate of cond(R). */
    tol = (ccik_real)QP_TOL_GAP;
    if (p->q > 0 && 100 * QP_EPS * (rmax / rmin) > tol) tol = 100 * QP_EPS * (rmax / rmin);
    *scale = sc * tol;
    return s;
}

/* Add equality constraint c with a full primal step (no multiplier sign constraints yet). */
static int qp_add_equality(ccik_qp_ws_ *p, int c, ccik_real *x, int max_iter)
{
    const int n = p->n;
    const ccik_real bval = qp_row_rhs(p, c, 1);
    ccik_real s = qp_row_dot(p, c, x) - bval, dd, zn, t;
    int sg = 1, k;
    if (s > 0) { /* choose the sign that makes the constraint violated: n'x >= b form */
        sg = -1;
        s = -s;
    }
    qp_compute_d(p, c, sg);
    zn = qp_tail_sq(p, p->q);
    dd = zn + qp_vdot(p->d, p->d, p->q);
    if (zn <= p->tdep2 * dd) { /* dependent on the equalities already active */
        ccik_real scale, gap;
        qp_compute_r(p);
        gap = qp_dep_gap(p, (ccik_real)sg * bval, &scale);
        if (qp_abs(gap) <= scale) {
            p->st[c] = QP_SKIP;
            p->ndep++;
            return CCIK_QP_SOLVED;
        }
        return CCIK_QP_INFEASIBLE;
    }
    if (p->iter >= max_iter) return CCIK_QP_MAX_ITER;
    p->iter++;
    qp_compute_r(p);
    t = -s / zn;
    for (k = 0; k < p->q; ++k) p->u[k] -= t * p->r[k];
    p->act[p->q] = c;
    p->st[c] = sg;
    p->u[p->q] = t;
    t *= qp_add_col(p, zn); /* x += t z with z = alpha J[:,q] */
    qp_vaxpy(t, p->J + (ptrdiff_t)(p->q - 1) * n, x, n);
    p->qeq = p->q;
    return CCIK_QP_SOLVED;
}

/* Try to put inequality c (side sg) in the working set without a step (warm start). */
static void qp_warm_add(ccik_qp_ws_ *p, int c, int sg)
{
    ccik_real zn, dd;
    if (p->st[c]) return;
    qp_compute_d(p, c, sg);
    zn = qp_tail_sq(p, p->q);
    dd = zn + qp_vdot(p->d, p->d, p->q);
    if (zn <= p->tdep2 * dd) return; /* dependent: leave it out */
    p->act[p->q] = c;
    p->st[c] = sg;
    qp_add_col(p, zn);
}

/*
 * Main dual active-set loop.  Returns SOLVED when no inactive constraint is violated.
 * (pend_*) report a constraint being added when the step limit hits, so the reported
 * multipliers still satisfy stationarity.
 */
static int qp_gi_loop(ccik_qp_ws_ *p, ccik_real *x, int max_iter, int *pend_c, int *pend_sg, ccik_real *pend_u)
{
    const int n = p->n;
    int k, l, c, sg;
    ccik_real t1, t2, up, zn, dd, s, ratio, rmin;
    for (;;) {
        c = qp_scan(p, x, &sg);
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
            qp_compute_d(p, c, sg);
            qp_compute_r(p);
            zn = qp_tail_sq(p, p->q);
            dd = zn + qp_vdot(p->d, p->d, p->q);
            /* Partial step length: largest t keeping inequality multipliers >= 0.  Entries
             * of r at rounding level (relative to max|r|) count as zero: a tiny positive r_k
             * would otherwise produce an absurd dual step. */
            rmin = 0;
            for (k = 0; k < p->q; ++k)
                if (qp_abs(p->r[k]) > rmin) rmin = qp_abs(p->r[k]);
            rmin *= (ccik_real)QP_TOL_R;
            t1 = p->inf;
            l = -1;
            for (k = p->qeq; k < p->q; ++k)
                if (p->r[k] > rmin) {
                    ratio = (p->u[k] > 0 ? p->u[k] : 0) / p->r[k];
                    if (ratio < t1) {
                        t1 = ratio;
                        l = k;
                    }
                }
            if (zn <= p->tdep2 * dd) {
                /* n_c = sum_k r_k n_k lies in the span of the active normals. */
                ccik_real scale, gap = qp_dep_gap(p, qp_row_rhs(p, c, sg), &scale);
                if (gap <= scale) {
                    /* The data say c holds (with equality) wherever the active set does: its
                     * violation is rounding in x.  Hand c's multiplier to the active set
                     * (keeps stationarity) and skip c until the active set shrinks. */
                    for (k = 0; k < p->q; ++k) p->u[k] += up * p->r[k];
                    p->st[c] = QP_IMPLIED;
                    p->nimp++;
                    /* A violation well above rounding means x has drifted off the active
                     * set (ill-conditioned steps): restart from the exact x, u on it. */
                    s = (ccik_real)sg * qp_row_dot(p, c, x) - qp_row_rhs(p, c, sg);
                    if (-s > 4 * p->tolp + scale) qp_recompute(p, x);
                    break;
                }
                /* Truly violated: only the duals can move (Farkas: if no multiplier can
                 * decrease, no x satisfies c and the active set together). */
                if (l < 0) return CCIK_QP_INFEASIBLE;
                for (k = 0; k < p->q; ++k) p->u[k] -= t1 * p->r[k];
                up += t1;
                qp_drop_col(p, l);
                continue;
            }
            s = (ccik_real)sg * qp_row_dot(p, c, x) - qp_row_rhs(p, c, sg);
            t2 = -s / zn; /* full step: makes constraint c active */
            if (t2 < 0) t2 = 0;
            if (t1 < t2) {
                qp_compute_z(p);
                qp_vaxpy(t1, p->z, x, n);
                for (k = 0; k < p->q; ++k) p->u[k] -= t1 * p->r[k];
                up += t1;
                qp_drop_col(p, l);
                continue;
            }
            for (k = 0; k < p->q; ++k) p->u[k] -= t2 * p->r[k];
            p->act[p->q] = c;
            p->st[c] = sg;
            p->u[p->q] = up + t2;
            t2 *= qp_add_col(p, zn); /* full step x += t2 z, z = alpha J[:,q] */
            qp_vaxpy(t2, p->J + (ptrdiff_t)(p->q - 1) * n, x, n);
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

/*
 * Warm-start shortcut.  If the given working set is the optimal active set, the solution is
 * the minimizer with those bounds fixed and those rows (and all equalities) held with
 * equality: an equality-constrained QP in the free variables only, solved directly here
 * (Cholesky of H_FF, Householder QR of the constraint rows in the H_FF^-1 metric).  That costs
 * a fraction of the dual iterations, which would rebuild the same active set one constraint at
 * a time on the full factorization.  The result is accepted only if it passes every
 * optimality test (stationarity residual, primal feasibility of all constraints, signs of
 * all multipliers); otherwise 0 is returned and the dual method runs from scratch.
 */
static int qp_direct(ccik_qp_ws_ *p, ccik_real *x, ccik_real *y, int *active)
{
    const int n = p->n, meq = p->meq, mi = p->mi, off = p->n + p->meq, nc = p->n + p->meq + p->mi;
    const ccik_real *H = p->H, *g = p->g, *lb = p->lb, *ub = p->ub, *clo = p->clo, *chi = p->chi;
    const ccik_real inf = p->inf, tol = p->tolp;
    int *fi = p->act, *st = p->st, *wi = p->st + nc;
    ccik_real *L = p->J, *Y = p->R, *dinv = p->rdi, *h = p->w2, *sv = p->w3;
    ccik_real *lam = p->u, *bw = p->r, *tau = p->d, *rdg = p->z, *tmp = p->w1;
    ccik_real sc, res, ymax, s, t;
    int i, j, k, a, pass, nf = 0, mw = 0;

    /* ---- classify: fixed / bound-active variables take their bound, the rest are free ---- */
    for (i = 0; i < n; ++i) {
        int sd = 0;
        a = active[i];
        if (lb && ub && lb[i] == ub[i]) sd = 2;
        else if (a == CCIK_QP_AT_LOWER && lb && lb[i] != -inf) sd = 1;
        else if (a == CCIK_QP_AT_UPPER && ub && ub[i] != inf) sd = -1;
        st[i] = sd;
        if (sd) x[i] = sd == -1 ? ub[i] : lb[i];
        else {
            x[i] = 0;
            fi[nf++] = i;
        }
    }
    for (j = 0; j < meq; ++j) {
        st[n + j] = 2;
        wi[mw++] = n + j;
    }
    for (j = 0; j < mi; ++j) {
        const ccik_real lo = clo ? clo[j] : -inf, hi = chi ? chi[j] : inf;
        int sd = 0;
        a = active[n + j];
        if (lo == hi) sd = 2;
        else if (p->cinv[j] != 0 && a == CCIK_QP_AT_LOWER && lo != -inf) sd = 1;
        else if (p->cinv[j] != 0 && a == CCIK_QP_AT_UPPER && hi != inf) sd = -1;
        st[off + j] = sd;
        if (sd) wi[mw++] = off + j;
    }
    if (mw > nf) return 0;

    /* ---- reduced problem: Cholesky of H_FF, QR of Y = L^-1 A_wF' ---- */
    for (a = 0; a < nf; ++a) {
        const ccik_real *Hr = H + (ptrdiff_t)fi[a] * n;
        for (k = 0; k <= a; ++k) L[(ptrdiff_t)a * nf + k] = Hr[fi[k]];
    }
    if (!qp_chol(L, nf, dinv)) return 0;
    for (j = 0; j < mw; ++j) {
        const ccik_real *row = qp_rowp(p, wi[j]);
        ccik_real *col = Y + (ptrdiff_t)j * nf;
        for (a = 0; a < nf; ++a) col[a] = (row[fi[a]] - qp_vdot(L + (ptrdiff_t)a * nf, col, a)) * dinv[a];
    }
    for (j = 0; j < mw; ++j) {
        ccik_real *col = Y + (ptrdiff_t)j * nf;
        const ccik_real full = qp_vdot(col, col, nf), tail = qp_vdot(col + j, col + j, nf - j);
        ccik_real sig, alpha;
        if (!(tail > p->tdep2 * full)) return 0; /* dependent rows: leave it to the GI */
        sig = qp_sqrt(tail);
        alpha = col[j] >= 0 ? -sig : sig;
        tau[j] = 1 / (sig * (sig + qp_abs(col[j])));
        col[j] -= alpha; /* Householder vector v = col[j..] */
        rdg[j] = alpha;
        for (k = j + 1; k < mw; ++k) {
            ccik_real *ck = Y + (ptrdiff_t)k * nf;
            s = tau[j] * qp_vdot(col + j, ck + j, nf - j);
            qp_vaxpy(-s, col + j, ck + j, nf - j);
        }
    }

    /* ---- solve, and refine once or twice if the stationarity residual is not tiny.  Each
     * pass solves  H_FF dx - A_wF' dlam = -rd_F,  A_wF dx = rp  for the current residuals
     * (the first pass starts from x_F = 0, lam = 0):
     *   h = Q' L^-1 rd_F,  t = R^-T rp,  dlam = R^-1 (t + h_1),  dx = L^-T Q [t; -h_2]. ---- */
    for (j = 0; j < mw; ++j) lam[j] = 0;
    for (pass = 0;; ++pass) {
        qp_symv(H, n, x, sv); /* sv = H x + g - A_w' lam */
        sc = 0;
        for (i = 0; i < n; ++i) {
            if (qp_abs(sv[i]) > sc) sc = qp_abs(sv[i]);
            if (g) {
                sv[i] += g[i];
                if (qp_abs(g[i]) > sc) sc = qp_abs(g[i]);
            }
        }
        for (j = 0; j < mw; ++j)
            if (lam[j] != 0) qp_vaxpy(-lam[j], qp_rowp(p, wi[j]), sv, n);
        res = ymax = 0;
        for (i = 0; i < n; ++i) {
            if (st[i]) {
                if (qp_abs(sv[i]) > ymax) ymax = qp_abs(sv[i]);
            } else if (qp_abs(sv[i]) > res) {
                res = qp_abs(sv[i]);
            }
        }
        for (j = 0; j < mw; ++j)
            if (qp_abs(lam[j]) > ymax) ymax = qp_abs(lam[j]);
        if (pass > 0 && (res <= 64 * QP_EPS * (1 + sc + ymax) || pass == 3)) break;
        for (a = 0; a < nf; ++a) /* h = L^-1 rd_F */
            h[a] = (sv[fi[a]] - qp_vdot(L + (ptrdiff_t)a * nf, h, a)) * dinv[a];
        for (j = 0; j < mw; ++j) { /* h <- Q' h */
            const ccik_real *col = Y + (ptrdiff_t)j * nf;
            s = tau[j] * qp_vdot(col + j, h + j, nf - j);
            qp_vaxpy(-s, col + j, h + j, nf - j);
        }
        for (j = 0; j < mw; ++j) { /* t = R^-T rp, rp = b - a'x */
            const int c = wi[j];
            const ccik_real *col = Y + (ptrdiff_t)j * nf;
            const ccik_real *row = qp_rowp(p, c);
            ccik_real b = qp_row_rhs(p, c, st[c] == -1 ? -1 : 1);
            if (st[c] == -1) b = -b;
            bw[j] = (b - qp_vdot(row, x, n) - qp_vdot(col, bw, j)) / rdg[j];
        }
        for (j = 0; j < mw; ++j) tmp[j] = bw[j] + h[j];
        for (j = mw - 1; j >= 0; --j) { /* dlam = R^-1 (t + h_1) */
            const ccik_real *col = Y + (ptrdiff_t)j * nf;
            tmp[j] /= rdg[j];
            qp_vaxpy(-tmp[j], col, tmp, j);
            lam[j] += tmp[j];
        }
        for (a = mw; a < nf; ++a) bw[a] = -h[a]; /* v = Q [t; -h_2] (in bw) */
        for (j = mw - 1; j >= 0; --j) {
            const ccik_real *col = Y + (ptrdiff_t)j * nf;
            s = tau[j] * qp_vdot(col + j, bw + j, nf - j);
            qp_vaxpy(-s, col + j, bw + j, nf - j);
        }
        for (a = nf - 1; a >= 0; --a) { /* dx_F = L^-T v */
            t = bw[a] * dinv[a];
            qp_vaxpy(-t, L + (ptrdiff_t)a * nf, bw, a);
            x[fi[a]] += t;
        }
    }

    /* ---- optimality tests ---- */
    if (res > (ccik_real)QP_TOL_REFINE * (1 + sc + ymax)) return 0; /* too inaccurate: use the GI */
    ymax = (ccik_real)QP_TOL_DUAL * (1 + ymax);
    for (i = 0; i < n; ++i) { /* y_i = -sv_i: <= 0 at a lower bound, >= 0 at an upper bound */
        if ((st[i] == 1 && -sv[i] > ymax) || (st[i] == -1 && sv[i] > ymax)) return 0;
        if (!st[i]) {
            const ccik_real e1 = lb ? lb[i] - x[i] : -inf, e2 = ub ? x[i] - ub[i] : -inf;
            if ((e1 > 0 && e1 > tol * (1 + qp_abs(lb[i]))) || (e2 > 0 && e2 > tol * (1 + qp_abs(ub[i]))))
                return 0;
        }
    }
    for (j = 0; j < mw; ++j) { /* y_c = -lam_j */
        const int c = wi[j];
        if ((st[c] == 1 && lam[j] < -ymax) || (st[c] == -1 && lam[j] > ymax)) return 0;
    }
    for (j = 0; j < mi; ++j) {
        const ccik_real ci = p->cinv[j];
        ccik_real v, e;
        if (ci == 0 || st[off + j]) continue;
        v = qp_vdot(p->C + (ptrdiff_t)j * n, x, n);
        if (clo && (e = (clo[j] - v) * ci) > 0 && e > tol * (1 + qp_abs(clo[j]) * ci)) return 0;
        if (chi && (e = (v - chi[j]) * ci) > 0 && e > tol * (1 + qp_abs(chi[j]) * ci)) return 0;
    }

    /* ---- accepted: outputs (multiplier signs cleaned of rounding-level violations) ---- */
    if (y) {
        for (k = 0; k < nc; ++k) y[k] = 0;
        for (i = 0; i < n; ++i)
            if (st[i]) {
                t = -sv[i];
                if ((st[i] == 1 && t > 0) || (st[i] == -1 && t < 0)) t = 0;
                y[i] = t;
            }
        for (j = 0; j < mw; ++j) {
            const int c = wi[j];
            t = -lam[j];
            if ((st[c] == 1 && t > 0) || (st[c] == -1 && t < 0)) t = 0;
            y[c] = t;
        }
    }
    for (k = 0; k < n + mi; ++k) {
        const int sd = st[k < n ? k : k + meq];
        active[k] = sd == 2 ? CCIK_QP_FIXED : sd == 1 ? CCIK_QP_AT_LOWER : sd == -1 ? CCIK_QP_AT_UPPER : 0;
    }
    p->q = n - nf + mw;
    return 1;
}

static int qp_finish(ccik_qp_ws_ *p, int status, ccik_qp_info *info, ccik_real *x, ccik_real *y, int *active,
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
    ccik_qp_ws_ P;
    ccik_qp_ws_ *p = &P;
    int i, j, k, status, nc, round, reverified = 0;
    size_t nn;

    P.n = n > 0 ? n : 0;
    P.meq = m_eq > 0 ? m_eq : 0;
    P.mi = m_in > 0 ? m_in : 0;
    P.q = P.qeq = P.iter = P.ndep = P.nimp = 0;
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
    P.rdi = P.R + nn;
    P.d = P.rdi + n;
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

    /* ---- input validation: NaN anywhere, Inf only in bounds ----
     * v * 0 is 0 for finite v and NaN for +-Inf or NaN, so one test per array suffices. */
    {
        ccik_real acc = 0;
        int bad = 0;
        for (i = 0; i < n; ++i)
            for (j = 0; j <= i; ++j) acc += H[(ptrdiff_t)i * n + j] * 0;
        for (i = 0; i < n; ++i) {
            if (g) acc += g[i] * 0;
            if (lb) bad |= qp_isnan(lb[i]);
            if (ub) bad |= qp_isnan(ub[i]);
        }
        for (k = 0; k < m_eq * n; ++k) acc += A_eq[k] * 0;
        for (k = 0; k < m_in * n; ++k) acc += C[k] * 0;
        for (j = 0; j < m_eq; ++j)
            if (b_eq) acc += b_eq[j] * 0;
        for (j = 0; j < m_in; ++j) {
            if (c_lo) bad |= qp_isnan(c_lo[j]);
            if (c_hi) bad |= qp_isnan(c_hi[j]);
        }
        if (bad || acc != 0) return qp_finish(p, CCIK_QP_BAD_INPUT, info, x, y, active, 0);
    }

    /* ---- trivially infeasible bounds ---- */
    for (i = 0; i < n; ++i) {
        const ccik_real l = lb ? lb[i] : -P.inf, h = ub ? ub[i] : P.inf;
        if (l > h || l == P.inf || h == -P.inf) return qp_finish(p, CCIK_QP_INFEASIBLE, info, x, y, active, 0);
    }
    for (j = 0; j < m_in; ++j) {
        const ccik_real l = c_lo ? c_lo[j] : -P.inf, h = c_hi ? c_hi[j] : P.inf;
        const ccik_real *row = C + (ptrdiff_t)j * n;
        ccik_real nrm;
        if (l > h || l == P.inf || h == -P.inf) return qp_finish(p, CCIK_QP_INFEASIBLE, info, x, y, active, 0);
        nrm = qp_sqrt(qp_vdot(row, row, n));
        if (nrm == 0) { /* 0 in [l, h] or infeasible; never enters the working set */
            if (l > 0 || h < 0) return qp_finish(p, CCIK_QP_INFEASIBLE, info, x, y, active, 0);
            P.cinv[j] = 0;
        } else {
            P.cinv[j] = (l == -P.inf && h == P.inf) ? 0 : 1 / nrm;
        }
    }

    /* ---- warm start shortcut: solve directly on the given working set ---- */
    if (warm && active && qp_direct(p, x, y, active)) {
        if (info) {
            info->status = CCIK_QP_SOLVED;
            info->iter = 0;
            info->n_active = P.q;
            info->n_dep_eq = 0;
        }
        return CCIK_QP_SOLVED;
    }

    /* ---- Cholesky H = L L' (L row-major lower, in R's storage); J = L^-T ---- */
    {
        ccik_real *L = P.R, *dinv = P.d;
        for (i = 0; i < n; ++i)
            for (j = 0; j <= i; ++j) L[(ptrdiff_t)i * n + j] = H[(ptrdiff_t)i * n + j];
        if (!qp_chol(L, n, dinv)) return qp_finish(p, CCIK_QP_NOT_CONVEX, info, x, y, active, 0);
        /* J = L^-T in column-major storage is M = L^-1 in row-major storage.  From L M = I,
         * row k of M is (e_k - sum_{i<k} L[k][i] M_i) / L[k][k]: contiguous row operations. */
        for (k = 0; k < n * n; ++k) P.J[k] = 0;
        for (k = 0; k < n; ++k) {
            ccik_real *Mk = P.J + (ptrdiff_t)k * n;
            const ccik_real *Lk = L + (ptrdiff_t)k * n;
            for (i = 0; i < k; ++i) {
                const ccik_real *Mi = P.J + (ptrdiff_t)i * n;
                const ccik_real c = -Lk[i];
                for (j = 0; j <= i; ++j) Mk[j] += c * Mi[j];
            }
            for (j = 0; j < k; ++j) Mk[j] *= dinv[k];
            Mk[k] = dinv[k];
        }
    }
    for (k = 0; k < nc; ++k) P.st[k] = 0;

    /* ---- unconstrained minimizer x = -J J' g ---- */
    if (g) {
        for (k = n - 1; k >= 0; --k) {
            const ccik_real *Jk = P.J + (ptrdiff_t)k * n;
            const ccik_real wk = qp_vdot(Jk, g, k + 1); /* J upper triangular */
            if (k == n - 1) qp_vset(-wk, Jk, x, n);
            else qp_vaxpy(-wk, Jk, x, k + 1);
        }
    } else {
        for (i = 0; i < n; ++i) x[i] = 0;
    }

    /* ---- equalities: fixed bounds, A_eq rows, fixed general rows ---- */
    if (lb && ub)
        for (i = 0; i < n; ++i)
            if (lb[i] == ub[i]) {
                status = qp_add_equality(p, i, x, max_iter);
                if (status) return qp_finish(p, status, info, x, y, active, 1);
            }
    for (j = 0; j < m_eq; ++j) {
        status = qp_add_equality(p, n + j, x, max_iter);
        if (status) return qp_finish(p, status, info, x, y, active, 1);
    }
    if (c_lo && c_hi)
        for (j = 0; j < m_in; ++j)
            if (c_lo[j] == c_hi[j]) {
                status = qp_add_equality(p, n + m_eq + j, x, max_iter);
                if (status) return qp_finish(p, status, info, x, y, active, 1);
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
            if (a == CCIK_QP_AT_LOWER && lo != -P.inf) qp_warm_add(p, c, 1);
            else if (a == CCIK_QP_AT_UPPER && hi != P.inf) qp_warm_add(p, c, -1);
        }
        if (P.q > q0) {
            qp_recompute(p, x);
            while (qp_drop_negative(p, 0)) qp_recompute(p, x);
        }
    }

    /* ---- dual active-set iterations, then refinement and a final check ----
     * Refinement can move x by the rounding accumulated in the iterates; if that uncovers a
     * violated constraint or a negative multiplier the method simply resumes (each resumption
     * takes a step, so max_iter still bounds the work). */
    for (round = 0;; ++round) {
        int pc = -1, psg = 0, dropped = 0, sg;
        ccik_real pu = 0, umax = 0;
        status = qp_gi_loop(p, x, max_iter, &pc, &psg, &pu);
        if (status == CCIK_QP_MAX_ITER && pc >= 0) {
            qp_finish(p, status, info, x, y, active, 1);
            if (y) y[pc] -= (ccik_real)psg * pu;
            return status;
        }
        if (status) return qp_finish(p, status, info, x, y, active, 1);
        /* A large first correction (ill-conditioned active set) warrants another pass. */
        if (qp_refine(p, x) > (ccik_real)QP_TOL_REFINE && qp_refine(p, x) > (ccik_real)QP_TOL_REFINE) qp_refine(p, x);
        /* Negative multipliers: drop and resume, but only in the first rounds.  A degenerate
         * constraint whose multiplier is zero up to rounding could otherwise be dropped and
         * re-added forever; later rounds clamp such values to zero instead. */
        if (round < 3) {
            for (k = P.qeq; k < P.q; ++k)
                if (qp_abs(P.u[k]) > umax) umax = qp_abs(P.u[k]);
            while (qp_drop_negative(p, (ccik_real)QP_TOL_DUAL * (1 + umax))) {
                qp_recompute(p, x);
                dropped = 1;
                P.iter++;
            }
        }
        if (P.nimp && !reverified) {
            /* Re-verify, once, the constraints skipped as implied, now at the refined x.  If
             * the dual loop marks one implied again its residual violation is rounding at
             * the conditioning of the problem, and it is accepted as such. */
            for (k = 0; k < nc; ++k)
                if (P.st[k] == QP_IMPLIED) P.st[k] = 0;
            P.nimp = 0;
            reverified = 1;
        }
        if (!dropped && qp_scan(p, x, &sg) < 0) break;
        if (P.iter >= max_iter) return qp_finish(p, CCIK_QP_MAX_ITER, info, x, y, active, 1);
    }
    for (k = P.qeq; k < P.q; ++k)
        if (P.u[k] < 0) P.u[k] = 0; /* rounding-level negatives */
    return qp_finish(p, CCIK_QP_SOLVED, info, x, y, active, 1);
}

#undef QP_IS_FLOAT
#undef QP_IS_LONG
#undef QP_TOL_DUAL
#undef QP_TOL_REFINE
#undef QP_TOL_R
#undef QP_TOL_GAP
#undef QP_EPS
#undef QP_SKIP
#undef QP_IMPLIED

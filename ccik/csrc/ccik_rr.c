/*
 * ccik_rr.c -- the resolved-rate controller's QP step (see ccik_rr.h and
 * ccik/control/formulation.py, which states the same problem in the same order).
 */
#include <float.h>
#include <math.h>
#include <stddef.h>

#include "ccik_rr.h"
#include "ccik_so3.h"

#define RR_FLOAT_ (sizeof(ccik_real) == sizeof(float))
/* Each QP is solved cold (Goldfarb–Idnani from the unconstrained minimum): a warm start's direct
 * solve on the previous active set can pass the tolerance test off the optimum on an
 * ill-conditioned tendon-arm step (σ_min(H) ~ 1e-8). */
/* [m]: a start further off a limit than this is "outside" (status recovering): 1e-9 m as in
 * Python; in float also 8 rounding units of the value compared (a tendon sum 3 L0 = 0.12 m is
 * only known to ~1e-8 m in float, and every step would report "recovering"). */
#define RR_OUTSIDE_TOL(x) (RR_FLOAT_ ? (ccik_real)1e-9 + (ccik_real)(8 * FLT_EPSILON) * rr_abs(x) : (ccik_real)1e-9)
#define RR_REG ((ccik_real)1e-12)        /* relative Tikhonov term of a normalised QP without damping */
#define RR_SAT ((ccik_real)10)           /* task-velocity saturation margin (formulation.SATURATION_MARGIN) */

static ccik_real rr_sqrt(ccik_real x) { return RR_FLOAT_ ? (ccik_real)sqrtf((float)x) : (ccik_real)sqrt((double)x); }
static int rr_finite(ccik_real x) { return x - x == 0; }
static ccik_real rr_max(ccik_real a, ccik_real b) { return a > b ? a : b; } /* np.maximum without NaN */
static ccik_real rr_min(ccik_real a, ccik_real b) { return a < b ? a : b; }
static ccik_real rr_clip(ccik_real x, ccik_real lo, ccik_real hi) { return rr_min(rr_max(x, lo), hi); }
static ccik_real rr_abs(ccik_real x) { return x < 0 ? -x : x; }

/* The commanded task velocity v = v_ff + K e of one block (position b = 0, orientation b = 1),
 * saturated (formulation.saturation_factor): |dt v| is at most RR_SAT times the largest block
 * displacement a step in the box [lo, hi] can make, sum_j |J_b[:, j]| max(|lo_j|, |hi_j|). A
 * larger command saturates the step anyway; the clip keeps a reference 1e50 m away from
 * overflowing the QP data. Computed with the inputs normalised by their largest entry. */
static void rr_task_velocity(const ccik_real *vf, const ccik_real *e, ccik_real K, const ccik_real *J, int n,
                             const ccik_real *lo, const ccik_real *hi, ccik_real dt, ccik_real *v)
{
    ccik_real sig = 0, w[3], w2 = 0, D = 0, nw;
    int r, j;
    for (r = 0; r < 3; ++r) sig = rr_max(sig, rr_max(rr_abs(vf[r]), rr_abs(e[r])));
    if (!(sig > (ccik_real)1e-30) || !rr_finite(sig)) { /* tiny, zero, or non-finite: no saturation */
        for (r = 0; r < 3; ++r) v[r] = vf[r] + K * e[r];
        return;
    }
    sig = 1 / sig;
    for (r = 0; r < 3; ++r) {
        w[r] = vf[r] * sig + K * (e[r] * sig);
        w2 += w[r] * w[r];
    }
    nw = rr_sqrt(w2);
    for (j = 0; j < n; ++j) {
        ccik_real c2 = 0;
        for (r = 0; r < 3; ++r) c2 += J[r * n + j] * J[r * n + j];
        D += rr_sqrt(c2) * rr_max(rr_abs(lo[j]), rr_abs(hi[j]));
    }
    D *= RR_SAT;
    if (dt * nw > D * sig) /* saturated: |dt v| = dt |w| / sig > D */
        for (r = 0; r < 3; ++r) v[r] = w[r] * (D / (dt * nw));
    else
        for (r = 0; r < 3; ++r) v[r] = w[r] / sig;
}

size_t ccik_rr_work_size(int n, int k, int m)
{
    if (n < 0) n = 0;
    if (k < 0) k = 0;
    if (m < 0) m = 0;
    return CCIK_RR_WORK_SIZE(n, k, m);
}

size_t ccik_rr_iwork_size(int n, int k, int m)
{
    if (n < 0) n = 0;
    if (k < 0) k = 0;
    if (m < 0) m = 0;
    return CCIK_RR_IWORK_SIZE(n, k, m);
}

/* The work layout (reals), shared by step and hold. */
typedef struct {
    ccik_real *H, *A, *Cs, *g, *lo, *hi, *ls, *us, *u1, *u2, *dq0, *knots, *vals, *tmp, *Z, *clo, *chi, *beq,
        *a, *M, *tsum, *qp;
} rr_ws;

static void rr_carve(const ccik_rr_problem *pb, ccik_real *w, rr_ws *p)
{
    const size_t n = (size_t)pb->n, k = (size_t)pb->n_groups, m = (size_t)pb->m_rows;
    p->H = w; w += n * n;
    p->A = w; w += (k + 6) * n;
    p->Cs = w; w += m * n;
    p->g = w; w += n;
    p->lo = w; w += n;
    p->hi = w; w += n;
    p->ls = w; w += n;
    p->us = w; w += n;
    p->u1 = w; w += n;
    p->u2 = w; w += n;
    p->dq0 = w; w += n;
    p->knots = w; w += 2 * n;
    p->vals = w; w += 2 * n;
    p->tmp = w; w += n;
    p->Z = w; w += 6 * n; /* 19 n since g */
    p->clo = w; w += m;
    p->chi = w; w += m;
    p->beq = w; w += k + 6;
    p->a = w; w += 6;
    p->M = w; w += 36 + 16;
    p->tsum = w; w += k;
    p->qp = w;
}

/* Box on dq (LimitSet.delta_bounds), sum targets t [m] (LimitSet.sum_targets, into tsum and beq) and
 * user-row bounds (LimitSet.row_bounds); returns 1 if q is outside a limit by > RR_OUTSIDE_TOL. */
static int rr_limits(const ccik_rr_problem *pb, rr_ws *p, const ccik_real *q)
{
    const int n = pb->n;
    int i, j, r, outside = 0;
    for (i = 0; i < n; ++i) {
        p->lo[i] = rr_clip(pb->q_lo[i] - q[i], pb->rate_lo[i], pb->rate_hi[i]);
        p->hi[i] = rr_clip(pb->q_hi[i] - q[i], pb->rate_lo[i], pb->rate_hi[i]);
        if (q[i] < pb->q_lo[i] - RR_OUTSIDE_TOL(q[i]) || q[i] > pb->q_hi[i] + RR_OUTSIDE_TOL(q[i])) outside = 1;
    }
    for (j = 0; j < pb->n_groups; ++j) {
        ccik_real sq = 0, slo = 0, shi = 0, d;
        for (r = pb->group_ptr[j]; r < pb->group_ptr[j + 1]; ++r) {
            const int a = pb->group_idx[r];
            sq += q[a];
            slo += p->lo[a];
            shi += p->hi[a];
        }
        d = pb->group_rhs[j] - sq;
        if (d > RR_OUTSIDE_TOL(sq) || d < -RR_OUTSIDE_TOL(sq)) outside = 1;
        p->tsum[j] = p->beq[j] = rr_clip(d, slo, shi);
    }
    /* User rows; a side beyond the row's reach over the box moves to it (limits.row_bounds):
     * a state off a row moves back at the rate limits. */
    for (r = 0; r < pb->m_rows; ++r) {
        ccik_real cq = 0, reach_lo = 0, reach_hi = 0;
        for (i = 0; i < n; ++i) {
            const ccik_real c = pb->C[(ptrdiff_t)r * n + i];
            cq += c * q[i];
            if (c == 0) continue;
            reach_lo += c > 0 ? c * p->lo[i] : c * p->hi[i];
            reach_hi += c > 0 ? c * p->hi[i] : c * p->lo[i];
        }
        if (cq < pb->c_lo[r] - RR_OUTSIDE_TOL(cq) || cq > pb->c_hi[r] + RR_OUTSIDE_TOL(cq)) outside = 1;
        p->clo[r] = rr_min(pb->c_lo[r] - cq, reach_hi);
        p->chi[r] = rr_max(pb->c_hi[r] - cq, reach_lo);
    }
    return outside;
}

/* Euclidean projection of x onto {lo <= y <= hi, sum_{G_j} y = t_j} (ccik.control.limits.project):
 * per group, y(nu) = clip(x - nu, lo, hi) with nu found exactly from the breakpoints. */
static void rr_project(const ccik_rr_problem *pb, rr_ws *p, const ccik_real *x, ccik_real *out)
{
    const int n = pb->n;
    int i, j, r, c, m, nk;
    for (i = 0; i < n; ++i) out[i] = rr_clip(x[i], p->lo[i], p->hi[i]);
    for (j = 0; j < pb->n_groups; ++j) {
        const int *G = pb->group_idx + pb->group_ptr[j];
        const int gs = pb->group_ptr[j + 1] - pb->group_ptr[j];
        const ccik_real t = p->tsum[j];
        ccik_real f0 = 0, nu, res, tmp;
        for (r = 0; r < gs; ++r) f0 += out[G[r]];
        if (f0 == t) continue;
        m = 0;
        for (r = 0; r < gs; ++r) {
            p->knots[m++] = x[G[r]] - p->hi[G[r]];
            p->knots[m++] = x[G[r]] - p->lo[G[r]];
        }
        for (i = 1; i < m; ++i) /* insertion sort, then unique */
            for (c = i; c > 0 && p->knots[c - 1] > p->knots[c]; --c) {
                tmp = p->knots[c];
                p->knots[c] = p->knots[c - 1];
                p->knots[c - 1] = tmp;
            }
        nk = 1;
        for (i = 1; i < m; ++i)
            if (p->knots[i] != p->knots[nk - 1]) p->knots[nk++] = p->knots[i];
        for (i = 0; i < nk; ++i) {
            ccik_real s = 0;
            for (r = 0; r < gs; ++r) s += rr_clip(x[G[r]] - p->knots[i], p->lo[G[r]], p->hi[G[r]]);
            p->vals[i] = s;
        }
        if (t >= p->vals[0]) {
            nu = p->knots[0];
        } else if (t <= p->vals[nk - 1]) {
            nu = p->knots[nk - 1];
        } else {
            for (c = 1; c < nk && !(p->vals[c] < t); ++c) {
            }
            nu = p->knots[c - 1] +
                 (p->vals[c - 1] - t) * (p->knots[c] - p->knots[c - 1]) / (p->vals[c - 1] - p->vals[c]);
        }
        res = t;
        for (r = 0; r < gs; ++r) {
            out[G[r]] = rr_clip(x[G[r]] - nu, p->lo[G[r]], p->hi[G[r]]);
            res -= out[G[r]];
        }
        for (r = 0; r < gs; ++r) /* the last rounding residual onto a free coordinate */
            if (out[G[r]] + res > p->lo[G[r]] && out[G[r]] + res < p->hi[G[r]]) {
                out[G[r]] += res;
                break;
            }
    }
}

void ccik_rr_hold(const ccik_rr_problem *pb, ccik_real *work, const ccik_real *q, ccik_real *dq, int *flags)
{
    rr_ws P;
    int i;
    rr_carve(pb, work, &P);
    *flags = rr_limits(pb, &P, q) ? CCIK_RR_OUTSIDE : 0;
    for (i = 0; i < pb->n; ++i) P.dq0[i] = 0;
    rr_project(pb, &P, P.dq0, dq);
}

/* Divide a row (and its right-hand sides) by its 2-norm, so that ccik_qp's relative
 * tolerances see O(1) rows whatever the scale of s and J. */
static void rr_normalise_row(ccik_real *row, int n, ccik_real *b0, ccik_real *b1)
{
    ccik_real s = 0;
    int i;
    for (i = 0; i < n; ++i) s += row[i] * row[i];
    s = rr_sqrt(s);
    if (!(s > 0) || !rr_finite(s)) return;
    for (i = 0; i < n; ++i) row[i] /= s;
    if (b0) *b0 /= s;
    if (b1) *b1 /= s;
}

/* The posture stage's task rows made orthonormal to the sum rows (disjoint supports, already
 * orthonormal) and to each other, in place, right-hand sides alongside (modified Gram–Schmidt:
 * the same feasible set while the sums hold); a row left with norm below RR_DEP_TOL is implied by
 * the others and dropped. Nearly dependent rows (σ_min ~ 2e-9 on a tendon arm) otherwise made the
 * stage-2 optimum 1e-6 m uncertain in the redundant directions. Returns the rows kept. */
#define RR_DEP_TOL ((ccik_real)1e-6)
static int rr_orthonormal_task_rows(ccik_real *A, ccik_real *beq, int n, int k, int m)
{
    int r, l, i, kept = 0;
    for (r = 0; r < m; ++r) {
        ccik_real *row = A + (ptrdiff_t)(k + r) * n, b = beq[k + r], nrm = 0;
        for (l = 0; l < k + kept; ++l) {
            const ccik_real *base = A + (ptrdiff_t)l * n;
            ccik_real c = 0;
            for (i = 0; i < n; ++i) c += row[i] * base[i];
            for (i = 0; i < n; ++i) row[i] -= c * base[i];
            b -= c * beq[l];
        }
        for (i = 0; i < n; ++i) nrm += row[i] * row[i];
        nrm = rr_sqrt(nrm);
        if (!(nrm > RR_DEP_TOL) || !rr_finite(nrm)) continue;
        {
            ccik_real *dst = A + (ptrdiff_t)(k + kept) * n;
            for (i = 0; i < n; ++i) dst[i] = row[i] / nrm;
            beq[k + kept] = b / nrm;
        }
        ++kept;
    }
    return kept;
}

/* Null-space projector term of the NULLSPACE variant: H += mu s_i s_j N_ij, g += mu s o N (q - q_rest),
 * N = I - J_t^T (J_t J_t^T + eps I)^-1 J_t (unweighted, unscaled J_t). */
static int rr_nullspace(const ccik_rr_problem *pb, rr_ws *p, const ccik_real *q, const ccik_real *J, int m)
{
    const int n = pb->n;
    const ccik_real mu = pb->rest_weight, *s = pb->scale;
    ccik_real *M = p->M, *Z = p->Z, *d = p->tmp, tr = 0;
    int i, j, r, c;
    for (r = 0; r < m; ++r)
        for (c = 0; c <= r; ++c) {
            ccik_real v = 0;
            for (j = 0; j < n; ++j) v += J[r * n + j] * J[c * n + j];
            M[r * 6 + c] = v;
        }
    for (r = 0; r < m; ++r) tr += M[r * 6 + r];
    for (r = 0; r < m; ++r) M[r * 6 + r] += (ccik_real)1e-12 * tr + (ccik_real)1e-300;
    for (c = 0; c < m; ++c) { /* Cholesky, lower */
        ccik_real v = M[c * 6 + c];
        for (j = 0; j < c; ++j) v -= M[c * 6 + j] * M[c * 6 + j];
        if (!(v > 0)) return 0;
        M[c * 6 + c] = rr_sqrt(v);
        for (r = c + 1; r < m; ++r) {
            ccik_real t = M[r * 6 + c];
            for (j = 0; j < c; ++j) t -= M[r * 6 + j] * M[c * 6 + j];
            M[r * 6 + c] = t / M[c * 6 + c];
        }
    }
    for (j = 0; j < n; ++j) { /* Z[:, j] = (J J^T)^-1 J[:, j] */
        for (r = 0; r < m; ++r) {
            ccik_real t = J[r * n + j];
            for (c = 0; c < r; ++c) t -= M[r * 6 + c] * Z[c * n + j];
            Z[r * n + j] = t / M[r * 6 + r];
        }
        for (r = m - 1; r >= 0; --r) {
            ccik_real t = Z[r * n + j];
            for (c = r + 1; c < m; ++c) t -= M[c * 6 + r] * Z[c * n + j];
            Z[r * n + j] = t / M[r * 6 + r];
        }
    }
    for (i = 0; i < n; ++i) d[i] = pb->posture_gain * pb->dt * (q[i] - pb->q_rest[i]);
    for (i = 0; i < n; ++i) {
        ccik_real nd = d[i];
        for (j = 0; j < n; ++j) {
            ccik_real jz = 0;
            for (r = 0; r < m; ++r) jz += J[r * n + i] * Z[r * n + j];
            nd -= jz * d[j];
            if (j <= i) p->H[i * n + j] += mu * s[i] * s[j] * ((i == j ? 1 : 0) - jz);
        }
        p->g[i] += mu * s[i] * nd;
    }
    return 1;
}

/* The task error e (err), the commanded velocity v* (saturated) and the task rows Js (stored
 * below the sum rows in A), a = sqrt(w) dt v*. */
static void rr_task(const ccik_rr_problem *pb, rr_ws *p, const ccik_real *T, const ccik_real *J, const ccik_real *ref,
                    int has_orientation, ccik_real *err)
{
    const int n = pb->n, k = pb->n_groups, m = has_orientation ? 6 : 3;
    const ccik_real *s = pb->scale;
    ccik_real e[6], vt[6], Rt[9], Mr[9];
    int i, j, r;
    for (i = 0; i < 3; ++i) e[i] = ref[i] - T[4 * i + 3];
    for (i = 3; i < 6; ++i) e[i] = 0;
    if (has_orientation) {
        for (i = 0; i < 3; ++i)
            for (j = 0; j < 3; ++j) Rt[3 * i + j] = T[4 * j + i];
        for (i = 0; i < 3; ++i)
            for (j = 0; j < 3; ++j)
                Mr[3 * i + j] = (ref[6 + 3 * i] * Rt[j] + ref[6 + 3 * i + 1] * Rt[3 + j]) + ref[6 + 3 * i + 2] * Rt[6 + j];
        (void)ccik_so3_log(Mr, e + 3);
    }
    for (i = 0; i < 6; ++i) err[i] = e[i];
    rr_task_velocity(ref + 3, e, pb->gain, J, n, p->lo, p->hi, pb->dt, vt);
    if (has_orientation) rr_task_velocity(ref + 15, e + 3, pb->orientation_gain, J + 3 * n, n, p->lo, p->hi, pb->dt, vt + 3);
    for (r = 0; r < m; ++r) {
        const ccik_real sw = rr_sqrt(r < 3 ? pb->position_weight : pb->orientation_weight);
        ccik_real *row = p->A + (ptrdiff_t)(k + r) * n;
        p->a[r] = sw * pb->dt * vt[r];
        for (j = 0; j < n; ++j) row[j] = sw * J[r * n + j] * s[j];
    }
}

/* Sum rows and user rows in scaled variables (normalised), and the scaled box. */
static void rr_scaled_rows(const ccik_rr_problem *pb, rr_ws *p)
{
    const int n = pb->n, k = pb->n_groups, mr = pb->m_rows;
    const ccik_real *s = pb->scale;
    int i, j, r;
    for (j = 0; j < k; ++j) {
        ccik_real *row = p->A + (ptrdiff_t)j * n;
        for (i = 0; i < n; ++i) row[i] = 0;
        for (r = pb->group_ptr[j]; r < pb->group_ptr[j + 1]; ++r) row[pb->group_idx[r]] = s[pb->group_idx[r]];
        rr_normalise_row(row, n, p->beq + j, NULL);
    }
    for (r = 0; r < mr; ++r) {
        for (i = 0; i < n; ++i) p->Cs[(ptrdiff_t)r * n + i] = pb->C[(ptrdiff_t)r * n + i] * s[i];
        rr_normalise_row(p->Cs + (ptrdiff_t)r * n, n, p->clo + r, p->chi + r);
    }
    for (i = 0; i < n; ++i) {
        p->ls[i] = p->lo[i] / s[i];
        p->us[i] = p->hi[i] / s[i];
    }
}

/* Stage 1's cost (task): H = Js^T Js + lambda diag(s^2) [+ the single-QP posture variants],
 * normalised by its largest diagonal entry. Returns 0, or the step's ccik_rr_status when the
 * data are not finite (BAD_INPUT) or the cost is degenerate (QP_ERROR). */
static int rr_stage1_cost(const ccik_rr_problem *pb, rr_ws *p, const ccik_real *q, const ccik_real *J, int m)
{
    const int n = pb->n, k = pb->n_groups, mr = pb->m_rows;
    const ccik_real *s = pb->scale, lam = pb->damping, mu = pb->rest_weight;
    ccik_real dmax = 0, c, reg;
    int i, j, r, finite = 1;
    for (i = 0; i < n; ++i) {
        ccik_real gi = 0;
        for (j = 0; j <= i; ++j) {
            ccik_real h = 0;
            for (r = 0; r < m; ++r) h += p->A[(ptrdiff_t)(k + r) * n + i] * p->A[(ptrdiff_t)(k + r) * n + j];
            p->H[i * n + j] = h;
        }
        p->H[i * n + i] += lam * s[i] * s[i];
        for (r = 0; r < m; ++r) gi += p->A[(ptrdiff_t)(k + r) * n + i] * p->a[r];
        p->g[i] = -gi;
        if (pb->secondary == CCIK_RR_WEIGHTED) {
            p->H[i * n + i] += mu * s[i] * s[i];
            p->g[i] += mu * s[i] * (q[i] - pb->q_rest[i]);
        }
    }
    if (pb->secondary == CCIK_RR_NULLSPACE && mu > 0 && !rr_nullspace(pb, p, q, J, m)) finite = 0;
    for (i = 0; i < n; ++i) dmax = rr_max(dmax, p->H[i * n + i]);
    for (i = 0; i < n && finite; ++i) {
        if (!rr_finite(p->g[i]) || p->ls[i] != p->ls[i] || p->us[i] != p->us[i]) finite = 0;
        for (j = 0; j <= i; ++j)
            if (!rr_finite(p->H[i * n + j])) finite = 0;
    }
    for (j = 0; j < k; ++j)
        if (!rr_finite(p->beq[j])) finite = 0;
    for (r = 0; r < m; ++r)
        if (!rr_finite(p->a[r])) finite = 0;
    for (r = 0; r < mr; ++r)
        if (p->clo[r] != p->clo[r] || p->chi[r] != p->chi[r]) finite = 0;
    if (!finite || !(dmax > 0) || !rr_finite(dmax)) return finite ? CCIK_RR_QP_ERROR : CCIK_RR_BAD_INPUT;
    c = 1 / dmax;
    reg = (pb->secondary == CCIK_RR_WEIGHTED ? lam + mu : lam) > 0 ? 0 : RR_REG;
    /* In float, ccik_qp's Cholesky needs cond(H) below ~1e5: a floor of 1e-5 (relative) on the
     * diagonal, which shortens the float step in poorly conditioned directions (ccik_controller.h). */
    if (RR_FLOAT_) reg = rr_max(reg, (ccik_real)1e-5);
    for (i = 0; i < n; ++i) {
        for (j = 0; j <= i; ++j) p->H[i * n + j] *= c;
        p->H[i * n + i] += reg;
        p->g[i] *= c;
    }
    return 0;
}

/* Stage 2 (posture, lexicographic): the task motion Js u1 held as m equality rows. Writes the
 * step into dq0 when solved, else sets CCIK_RR_POSTURE_SKIPPED. */
static void rr_posture(const ccik_rr_problem *pb, rr_ws *p, const ccik_real *q, int m, int *qiw, int *act2,
                       int *flags, int *iterations)
{
    const int n = pb->n, k = pb->n_groups, mr = pb->m_rows;
    const ccik_real *s = pb->scale, lam = pb->damping, mu = pb->rest_weight;
    ccik_qp_info info;
    ccik_real dmax = 0, c;
    int i, j, r, m2, st2;
    for (i = 0; i < n; ++i) dmax = rr_max(dmax, (mu + lam) * s[i] * s[i]);
    c = 1 / dmax;
    for (i = 0; i < n; ++i) {
        for (j = 0; j < i; ++j) p->H[i * n + j] = 0;
        p->H[i * n + i] = c * (mu + lam) * s[i] * s[i];
        p->g[i] = c * mu * s[i] * pb->posture_gain * pb->dt * (q[i] - pb->q_rest[i]);
    }
    for (r = 0; r < m; ++r) {
        ccik_real *row = p->A + (ptrdiff_t)(k + r) * n, b = 0;
        for (j = 0; j < n; ++j) b += row[j] * p->u1[j];
        p->beq[k + r] = b;
        rr_normalise_row(row, n, p->beq + k + r, NULL);
    }
    m2 = rr_orthonormal_task_rows(p->A, p->beq, n, k, m);
    st2 = ccik_qp_solve_ex(n, k + m2, mr, p->H, p->g, p->ls, p->us, p->A, p->beq, mr ? p->Cs : NULL, mr ? p->clo : NULL,
                           mr ? p->chi : NULL, p->u2, &info, p->qp, qiw, pb->max_iter, NULL, act2, 0);
    *iterations += info.iter;
    if (st2 == CCIK_QP_SOLVED)
        for (i = 0; i < n; ++i) p->dq0[i] = s[i] * p->u2[i];
    else
        *flags |= CCIK_RR_POSTURE_SKIPPED;
}

int ccik_rr_step(const ccik_rr_problem *pb, ccik_real *work, int *iwork, const ccik_real *q,
                 const ccik_real *T, const ccik_real *J, const ccik_real *ref, int has_orientation,
                 ccik_real *dq, ccik_real *err, int *flags, int *iterations)
{
    const int n = pb->n, k = pb->n_groups, mr = pb->m_rows, m = has_orientation ? 6 : 3;
    const ccik_real *s = pb->scale;
    int *act1 = iwork + 4, *act2 = iwork + 4 + n + mr; /* iwork[0..3]: reserved */
    int *qiw = iwork + 4 + 2 * (n + mr);
    ccik_qp_info info;
    rr_ws P;
    int i, st1, status;

    rr_carve(pb, work, &P);
    *flags = rr_limits(pb, &P, q) ? CCIK_RR_OUTSIDE : 0;
    *iterations = 0;
    rr_task(pb, &P, T, J, ref, has_orientation, err);
    rr_scaled_rows(pb, &P);
    status = rr_stage1_cost(pb, &P, q, J, m);
    if (status != 0) {
        for (i = 0; i < n; ++i) P.dq0[i] = 0;
        rr_project(pb, &P, P.dq0, dq);
        return status;
    }
    st1 = ccik_qp_solve_ex(n, k, mr, P.H, P.g, P.ls, P.us, k ? P.A : NULL, k ? P.beq : NULL, mr ? P.Cs : NULL,
                           mr ? P.clo : NULL, mr ? P.chi : NULL, P.u1, &info, P.qp, qiw, pb->max_iter, NULL,
                           act1, 0);
    *iterations += info.iter;
    for (i = 0; i < n; ++i) P.dq0[i] = (st1 == CCIK_QP_SOLVED || st1 == CCIK_QP_MAX_ITER) ? s[i] * P.u1[i] : 0;
    if (st1 == CCIK_QP_SOLVED && pb->secondary == CCIK_RR_LEXICOGRAPHIC && pb->rest_weight > 0)
        rr_posture(pb, &P, q, m, qiw, act2, flags, iterations);
    status = st1 == CCIK_QP_SOLVED ? CCIK_RR_SOLVED : st1 == CCIK_QP_MAX_ITER ? CCIK_RR_MAX_ITER
           : st1 == CCIK_QP_INFEASIBLE ? CCIK_RR_INFEASIBLE : st1 == CCIK_QP_BAD_INPUT ? CCIK_RR_BAD_INPUT
           : CCIK_RR_QP_ERROR;
    for (i = 0; i < n; ++i)
        if (!rr_finite(P.dq0[i])) P.dq0[i] = 0;
    rr_project(pb, &P, P.dq0, dq);
    return status;
}

/*
 * ccik_stages.c -- the generic lexicographic stage driver (ccik_stages.h states the step).
 * Robot- and task-independent: everything specific comes through ccik_stages_problem.
 * Static names are prefixed st_/ST_ (undefined at the end) so that the file can be concatenated
 * with ccik_qp.c and the generated function into one translation unit.
 */
#include "ccik_stages.h"
#include "ccik_qp.h"

#include <math.h>
#include <string.h>

#define ST_REG 1e-12    /* ccik.control.qp.REG */
#define ST_DEP_TOL 1e-6 /* ccik.control.qp.DEP_TOL */
#define ST_IMPLIED 1e-9 /* relative slack by which a row must be implied by the box to be left out */

static const ccik_real st_shorten[5] = {0.5, 0.25, 0.125, 0.0625, 0.0}; /* stages.SHORTEN */

static int st_finite(ccik_real x) { return x - x == 0; }
static ccik_real st_clip(ccik_real x, ccik_real lo, ccik_real hi)
{
    x = x > lo ? x : lo; /* np.maximum then np.minimum */
    return x < hi ? x : hi;
}

typedef struct {
    int m_c, m_eq_max, n_out;
    ccik_real *out[64];
    ccik_real *P, *c, *l, *u, *Araw, *braw, *A, *b, *G, *rl, *rh, *x, *dqs, *dqk, *qn, *lo_now, *extra,
        *hn, *knots, *vals, *Qe, *te, *qpw;
    int *qpiw, *act, *rowmap, *act_qp;
} st_ws;

static int st_sizes(const ccik_stages_problem *pb, int *m_eq_max)
{
    int k, m = pb->m_eq;
    for (k = 0; k < pb->n_stages; ++k) m += pb->m_stage[k];
    *m_eq_max = m;
    return pb->m_u + pb->m_h;
}

static size_t st_out_size(const ccik_stages_problem *pb, int m_c)
{
    size_t n = (size_t)pb->n, s = 0;
    int k;
    for (k = 0; k < pb->n_stages; ++k) s += n * n + n + (size_t)pb->m_stage[k] * n;
    return s + (size_t)pb->n_e + 2 * n + (size_t)pb->m_eq + (size_t)m_c * n + 2 * (size_t)m_c + (size_t)pb->m_h + 2;
}

size_t ccik_stages_work_size(const ccik_stages_problem *pb)
{
    int me, mc = st_sizes(pb, &me);
    size_t n = (size_t)pb->n;
    return st_out_size(pb, mc) + n * n + 4 * n + 2 * (size_t)me * (n + 1) + (size_t)mc * (n + 3) + 4 * n +
           2 * (size_t)pb->m_h + 4 * n + (size_t)mc * (n + 1) + CCIK_QP_WORK_SIZE(pb->n, me, mc) + 8;
}

size_t ccik_stages_iwork_size(const ccik_stages_problem *pb)
{
    int me, mc = st_sizes(pb, &me);
    return CCIK_QP_IWORK_SIZE(pb->n, me, mc) + (size_t)(pb->n_stages + 1) * ((size_t)pb->n + (size_t)mc) +
           (size_t)mc + 8;
}

static int st_carve(const ccik_stages_problem *pb, ccik_real *w, int *iw, st_ws *p)
{
    const int n = pb->n;
    int k, i = 0;
    p->m_c = st_sizes(pb, &p->m_eq_max);
    p->n_out = 3 * pb->n_stages + 9;
    if (p->n_out > 64) return -1;
    for (k = 0; k < pb->n_stages; ++k) {
        p->out[i++] = w, w += n * n;
        p->out[i++] = w, w += n;
        p->out[i++] = w, w += pb->m_stage[k] * n;
    }
    p->out[i++] = w, w += pb->n_e;
    p->out[i++] = w, w += n;
    p->out[i++] = w, w += n;
    p->out[i++] = w, w += pb->m_eq;
    p->out[i++] = w, w += p->m_c * n;
    p->out[i++] = w, w += p->m_c;
    p->out[i++] = w, w += p->m_c;
    p->out[i++] = w, w += pb->m_h;
    p->out[i++] = w, w += 2;
    p->P = w, w += n * n;
    p->c = w, w += n;
    p->l = w, w += n;
    p->u = w, w += n;
    p->x = w, w += n;
    p->Araw = w, w += p->m_eq_max * n;
    p->braw = w, w += p->m_eq_max;
    p->A = w, w += p->m_eq_max * n;
    p->b = w, w += p->m_eq_max;
    p->G = w, w += p->m_c * n;
    p->rl = w, w += p->m_c;
    p->rh = w, w += p->m_c;
    p->lo_now = w, w += p->m_c;
    p->dqs = w, w += n;
    p->dqk = w, w += n;
    p->qn = w, w += n;
    w += n;
    p->extra = w, w += pb->m_h;
    p->hn = w, w += pb->m_h;
    p->knots = w, w += 2 * n;
    p->vals = w, w += 2 * n;
    p->Qe = w, w += (size_t)p->m_c * (size_t)n;
    p->te = w, w += p->m_c;
    p->qpw = w;
    p->qpiw = iw;
    p->act = iw + CCIK_QP_IWORK_SIZE(n, p->m_eq_max, p->m_c);
    p->act_qp = p->act + (size_t)pb->n_stages * (size_t)(n + p->m_c);
    p->rowmap = p->act_qp + n + p->m_c;
    return 0;
}

/* Euclidean projection of x onto {lo <= y <= hi, S y = t} (S: 0/1 rows, disjoint supports), as
 * ccik.control.limits.project: per row, y(nu) = clip(x - nu, lo, hi), nu exact from the breakpoints. */
static void st_project(const ccik_stages_problem *pb, st_ws *p, const ccik_real *x, const ccik_real *lo,
                       const ccik_real *hi, const ccik_real *t_sum, ccik_real *out)
{
    const int n = pb->n;
    int i, j, c, m, nk, first, last, gs;
    for (i = 0; i < n; ++i) out[i] = st_clip(x[i], lo[i], hi[i]);
    for (j = 0; j < pb->m_eq; ++j) {
        const ccik_real *row = pb->S + (size_t)j * (size_t)n, t = t_sum[j];
        ccik_real f0 = 0, nu, res, tmp;
        gs = 0;
        for (i = 0; i < n; ++i)
            if (row[i] != 0) f0 += out[i], ++gs;
        if (gs == 0 || f0 == t) continue;
        m = 0;
        for (i = 0; i < n; ++i)
            if (row[i] != 0) {
                p->knots[m++] = x[i] - hi[i];
                p->knots[m++] = x[i] - lo[i];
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
        for (c = 0; c < nk; ++c) {
            ccik_real s = 0;
            for (i = 0; i < n; ++i)
                if (row[i] != 0) s += st_clip(x[i] - p->knots[c], lo[i], hi[i]);
            p->vals[c] = s;
        }
        first = 0, last = nk - 1;
        if (t >= p->vals[first]) {
            nu = p->knots[first];
        } else if (t <= p->vals[last]) {
            nu = p->knots[last];
        } else {
            for (c = 1; c < nk && !(p->vals[c] < t); ++c) {
            }
            nu = p->knots[c - 1] +
                 (p->vals[c - 1] - t) * (p->knots[c] - p->knots[c - 1]) / (p->vals[c - 1] - p->vals[c]);
        }
        res = t;
        for (i = 0; i < n; ++i)
            if (row[i] != 0) {
                out[i] = st_clip(x[i] - nu, lo[i], hi[i]);
                res -= out[i];
            }
        for (i = 0; i < n; ++i) /* the last rounding residual onto a free coordinate */
            if (row[i] != 0 && out[i] + res > lo[i] && out[i] + res < hi[i]) {
                out[i] += res;
                break;
            }
    }
}

/* Row i of M (m x n, column-major) times diag(s), normalised; returns the norm used (1 if the
 * row is zero or not finite), as qp.scaled_problem's rows(). */
static ccik_real st_row(const ccik_real *M, int ld, int colmajor, int i, int n, const ccik_real *s, ccik_real *dst)
{
    ccik_real nrm = 0;
    int j;
    for (j = 0; j < n; ++j) {
        dst[j] = (colmajor ? M[(size_t)i + (size_t)j * (size_t)ld] : M[(size_t)i * (size_t)n + (size_t)j]) * s[j];
        nrm += dst[j] * dst[j];
    }
    nrm = sqrt(nrm);
    if (!(nrm > 0 && st_finite(nrm))) nrm = 1;
    for (j = 0; j < n; ++j) dst[j] /= nrm;
    return nrm;
}

/* The rows of C scaled and normalised into p->G, p->rl, p->rh (lower bounds lo_c), without the
 * rows the box implies; returns how many were kept (p->rowmap: their indices in C). */
static int st_rows(const ccik_stages_problem *pb, st_ws *p, const ccik_real *lo_c)
{
    const int n = pb->n, ns = pb->n_stages, mc = p->m_c;
    const ccik_real *s = pb->scale, *lb = p->out[3 * ns + 1], *ub = p->out[3 * ns + 2];
    const ccik_real *C = p->out[3 * ns + 4], *chi = p->out[3 * ns + 6];
    int i, j, r;
    /* Rows that every point of the box satisfies strictly are left out of the QPs: the feasible
     * set, hence the (unique) optimum, is the same, and such a row is inactive there. Obstacle
     * rows far from the backbone are of this kind; they would cost every QP iteration a scan.
     * The reach of each row over the box first, in p->rl / p->rh, which the kept rows then
     * overwrite in order (index r <= i). */
    for (i = 0; i < mc; ++i) {
        const ccik_real *row = C + (size_t)i * (size_t)n;
        ccik_real lo = 0, hi = 0;
        for (j = 0; j < n; ++j) {
            ccik_real a, b;
            if (row[j] == 0) continue;
            a = row[j] * lb[j], b = row[j] * ub[j];
            lo += a < b ? a : b, hi += a < b ? b : a;
        }
        p->rl[i] = lo, p->rh[i] = hi;
    }
    for (i = 0, r = 0; i < mc; ++i) {
        const ccik_real reach_lo = p->rl[i], reach_hi = p->rh[i];
        ccik_real nrm, lo = lo_c[i];
        /* a configuration-dependent row asking for more than the box can give (a start inside the
         * margin: −γ h > 0, e.g. an obstacle at the fixed base) asks for its reach instead */
        if (i >= pb->m_u && lo > reach_hi && st_finite(reach_hi)) lo = reach_hi;
        if (st_finite(reach_lo) && st_finite(reach_hi) &&
            (!(lo > -(ccik_real)INFINITY) || reach_lo > lo + ST_IMPLIED * (fabs(lo) + fabs(reach_lo))) &&
            (!(chi[i] < (ccik_real)INFINITY) || reach_hi < chi[i] - ST_IMPLIED * (fabs(chi[i]) + fabs(reach_hi))))
            continue;
        nrm = st_row(C, 0, 0, i, n, s, p->G + (size_t)r * (size_t)n);
        p->rl[r] = lo / nrm, p->rh[r] = chi[i] / nrm, p->rowmap[r++] = i;
    }
    return r;
}

/* Modified Gram-Schmidt step (qp._orthonormal_rows): the row at Q + m n (right-hand side v)
 * without its parts along the m1 rows of B (right-hand sides tb), then along the m rows of Q
 * (tq), normalised; kept as row m of Q (tq[m] set) unless less than ST_DEP_TOL is left (implied
 * by the others). Returns the new count of rows in Q. */
static int st_orthonormal_append(int n, ccik_real *row, ccik_real v, const ccik_real *B, const ccik_real *tb, int m1,
                                 ccik_real *Q, ccik_real *tq, int m)
{
    ccik_real nrm = 0;
    int b, j;
    for (b = 0; b < m1 + m; ++b) {
        const ccik_real *base = b < m1 ? B + (size_t)b * (size_t)n : Q + (size_t)(b - m1) * (size_t)n;
        ccik_real cc = 0;
        for (j = 0; j < n; ++j) cc += row[j] * base[j];
        for (j = 0; j < n; ++j) row[j] -= cc * base[j];
        v -= cc * (b < m1 ? tb[b] : tq[b - m1]);
    }
    for (j = 0; j < n; ++j) nrm += row[j] * row[j];
    nrm = sqrt(nrm);
    if (!(nrm > ST_DEP_TOL && st_finite(nrm))) return m;
    for (j = 0; j < n; ++j) row[j] /= nrm;
    tq[m] = v / nrm;
    return m + 1;
}

/* An orthonormal basis (p->Qe, right-hand sides p->te) of the kept rows whose bounds are equal
 * (equalities such as a tendon arm's consistency rows), as qp.scaled_problem's: an equality row
 * implied by them (a stage's task row at a straight tendon arm: the tip's axial motion) is then
 * dropped instead of making the QP's active set dependent. Returns its size. */
static int st_equal_rows_basis(int n, int mq, st_ws *p)
{
    int r, j, m = 0;
    for (r = 0; r < mq; ++r) {
        ccik_real *row = p->Qe + (size_t)m * (size_t)n;
        if (!(p->rl[r] == p->rh[r]) || !st_finite(p->rl[r])) continue;
        for (j = 0; j < n; ++j) row[j] = p->G[(size_t)r * (size_t)n + (size_t)j];
        m = st_orthonormal_append(n, row, p->rl[r], NULL, NULL, 0, p->Qe, p->te, m);
    }
    return m;
}

/* Every stage in order with the box, the sums, the rows (lower bounds lo_c) and the earlier
 * stages' task rows; returns stage 0's status, the last solved stage's dq in p->dqs. */
static int st_solve_stages(const ccik_stages_problem *pb, st_ws *p, const ccik_real *lo_c, int *iters, int *solved)
{
    const int n = pb->n, ns = pb->n_stages, mc = p->m_c;
    const ccik_real *s = pb->scale;
    const ccik_real *lb = p->out[3 * ns + 1], *ub = p->out[3 * ns + 2], *beq = p->out[3 * ns + 3];
    int k, i, j, r, mq, nqe, ma = pb->m_eq, status0 = CCIK_STAGES_ERROR;
    ccik_qp_info info;
    *iters = 0, *solved = 0;
    memcpy(p->Araw, pb->S, sizeof(ccik_real) * (size_t)pb->m_eq * (size_t)n);
    memcpy(p->braw, beq, sizeof(ccik_real) * (size_t)pb->m_eq);
    for (i = 0; i < n; ++i) p->l[i] = lb[i] / s[i], p->u[i] = ub[i] / s[i];
    mq = st_rows(pb, p, lo_c);
    nqe = st_equal_rows_basis(n, mq, p);
    for (k = 0; k < ns; ++k) {
        const ccik_real *H = p->out[3 * k], *g = p->out[3 * k + 1], *J = p->out[3 * k + 2];
        const int mk = pb->m_stage[k];
        int me = 0, st, *act = p->act + (size_t)k * (size_t)(n + mc);
        ccik_real d = -(ccik_real)INFINITY;
        for (i = 0; i < n; ++i)
            for (j = 0; j < n; ++j) p->P[i * n + j] = H[i + j * n] * (s[i] * s[j]);
        for (i = 0; i < n; ++i) d = p->P[i * n + i] > d ? p->P[i * n + i] : d;
        if (!(d > 0 && st_finite(d))) break;
        for (i = 0; i < n * n; ++i) p->P[i] /= d;
        if (!(pb->tikhonov > 0))
            for (i = 0; i < n; ++i) p->P[i * n + i] += ST_REG;
        for (i = 0; i < n; ++i) p->c[i] = g[i] * s[i] / d;
        /* equality rows scaled, normalised, then orthonormalised in order (qp._orthonormal_rows) */
        for (r = 0; r < ma; ++r) { /* the span of the rows with equal bounds first */
            ccik_real *row = p->A + (size_t)me * (size_t)n, nrm = st_row(p->Araw, 0, 0, r, n, s, row);
            me = st_orthonormal_append(n, row, p->braw[r] / nrm, p->Qe, p->te, nqe, p->A, p->b, me);
        }
        memset(p->act_qp, 0, sizeof(int) * (size_t)(n + mq));
        st = ccik_qp_solve_ex(n, me, mq, p->P, p->c, p->l, p->u, me ? p->A : NULL, me ? p->b : NULL,
                              mq ? p->G : NULL, mq ? p->rl : NULL, mq ? p->rh : NULL, p->x, &info, p->qpw,
                              p->qpiw, pb->max_iter, NULL, p->act_qp, 0);
        memset(act, 0, sizeof(int) * (size_t)(n + mc));
        memcpy(act, p->act_qp, sizeof(int) * (size_t)n);
        for (r = 0; r < mq; ++r) act[n + p->rowmap[r]] = p->act_qp[n + r];
        *iters += info.iter;
        if (st == CCIK_QP_SOLVED)
            for (i = 0; i < n; ++i)
                if (!st_finite(p->x[i])) st = -1;
        if (st != CCIK_QP_SOLVED) {
            if (k == 0)
                status0 = st == CCIK_QP_MAX_ITER     ? CCIK_STAGES_MAX_ITER
                          : st == CCIK_QP_INFEASIBLE ? CCIK_STAGES_INFEASIBLE
                                                     : CCIK_STAGES_ERROR;
            break;
        }
        if (k == 0) status0 = CCIK_STAGES_SOLVED;
        for (i = 0; i < n; ++i) p->dqs[i] = p->x[i] * s[i];
        *solved = k + 1;
        for (r = 0; r < mk; ++r) { /* this stage's task rows kept: J_k dq = J_k dq_k* */
            ccik_real v = 0;
            for (j = 0; j < n; ++j) {
                p->Araw[(size_t)ma * (size_t)n + (size_t)j] = J[(size_t)r + (size_t)j * (size_t)mk];
                v += J[(size_t)r + (size_t)j * (size_t)mk] * p->dqs[j];
            }
            p->braw[ma++] = v;
        }
    }
    return status0;
}

int ccik_stages_margins(const ccik_stages_problem *pb, const ccik_real *q, const ccik_real *p_lim, ccik_real *h)
{
    return pb->m_h ? pb->margin(q, p_lim, h) : 0;
}

/* h(q + a dq) into p->hn; 0 if finite and computed */
static int st_margin_at(const ccik_stages_problem *pb, st_ws *p, const ccik_real *q, ccik_real a,
                        const ccik_real *dq, const ccik_real *p_lim)
{
    int i;
    for (i = 0; i < pb->n; ++i) p->qn[i] = q[i] + a * dq[i];
    return pb->margin(p->qn, p_lim, p->hn);
}

static ccik_real st_min(const ccik_real *x, int m)
{
    ccik_real v = (ccik_real)INFINITY;
    int i;
    for (i = 0; i < m; ++i) v = x[i] < v || x[i] != x[i] ? x[i] : v;
    return v;
}

/* 1 if H, g, J of every stage and e are finite; else 0 and *status MODEL_ERROR (H or J: the
 * model at q) or ERROR (g or e: the targets). */
static int st_check_data(const ccik_stages_problem *pb, const st_ws *p, int *status)
{
    const int n = pb->n, ns = pb->n_stages;
    int model_ok = 1, data_ok = 1, k;
    size_t j, nn = (size_t)n * (size_t)n;
    for (k = 0; k < ns; ++k) {
        const size_t mk = (size_t)pb->m_stage[k] * (size_t)n;
        for (j = 0; model_ok && j < nn; ++j) model_ok = st_finite(p->out[3 * k][j]);
        for (j = 0; model_ok && j < mk; ++j) model_ok = st_finite(p->out[3 * k + 2][j]);
        for (j = 0; data_ok && j < (size_t)n; ++j) data_ok = st_finite(p->out[3 * k + 1][j]);
    }
    for (j = 0; data_ok && j < (size_t)pb->n_e; ++j) data_ok = st_finite(p->out[3 * ns][j]);
    model_ok = model_ok && st_finite(p->out[3 * ns + 8][1]); /* the model's own check */
    *status = model_ok ? CCIK_STAGES_ERROR : CCIK_STAGES_MODEL_ERROR;
    return model_ok && data_ok;
}

int ccik_stages_step(const ccik_stages_problem *pb, const ccik_real *q, const ccik_real *p_task,
                     const ccik_real *p_lim, ccik_real dt, ccik_real *dq, ccik_real *e, int *active,
                     ccik_stages_info *info, ccik_real *work, int *iwork)
{
    st_ws P;
    const int n = pb->n, ns = pb->n_stages, mh = pb->m_h, mu = pb->m_u;
    int i, k, round, resolves = 0, ok = 1, status = CCIK_STAGES_MODEL_ERROR, solved = 0, iters = 0, has_margin = 0;
    int n_act = ns * (n + pb->m_u + pb->m_h);
    ccik_real margin = (ccik_real)NAN, alpha = 1;
    const ccik_real *lb, *ub, *tsum, *C, *clo, *h;
    if (st_carve(pb, work, iwork, &P) != 0) return CCIK_STAGES_ERROR;
    lb = P.out[3 * ns + 1], ub = P.out[3 * ns + 2], tsum = P.out[3 * ns + 3], C = P.out[3 * ns + 4];
    clo = P.out[3 * ns + 5], h = P.out[3 * ns + 7];
    for (i = 0; i < n; ++i) dq[i] = 0;
    if (pb->eval(q, p_task, p_lim, dt, P.out) != 0) ok = 0;
    if (ok) ok = st_check_data(pb, &P, &status);
    if (e) memcpy(e, P.out[3 * ns], sizeof(ccik_real) * (size_t)pb->n_e);
    if (active) memset(active, 0, sizeof(int) * (size_t)n_act);
    if (ok) {
        for (i = 0; i < mh; ++i) P.extra[i] = 0;
        for (round = 0; round <= pb->tighten_rounds; ++round) {
            int st, it, solved_k, bad = 0;
            resolves = round;
            for (i = 0; i < P.m_c; ++i) P.lo_now[i] = clo[i] + (i >= mu ? P.extra[i - mu] : 0);
            st = st_solve_stages(pb, &P, P.lo_now, &it, &solved_k);
            iters += it;
            if (st != CCIK_STAGES_SOLVED) {
                if (status != CCIK_STAGES_SOLVED) { /* the first solve: no step */
                    status = st, solved = solved_k;
                    if (active) memcpy(active, P.act, sizeof(int) * (size_t)n_act);
                }
                break; /* a tightened re-solve failed: shorten the last solved step below */
            }
            status = st, solved = solved_k;
            if (active) memcpy(active, P.act, sizeof(int) * (size_t)n_act);
            st_project(pb, &P, P.dqs, lb, ub, tsum, dq);
            if (!mh) break;
            if (st_margin_at(pb, &P, q, 1, dq, p_lim) != 0) break;
            for (i = 0; i < mh; ++i) bad |= !(P.hn[i] >= (h[i] < 0 ? h[i] : 0));
            if (!bad) {
                has_margin = 1, margin = st_min(P.hn, mh);
                break;
            }
            /* curvature ate into these rows: ask the linearised row for the deficit again (1.5x,
             * beyond the current step's value), then re-solve every stage */
            for (i = 0; i < mh; ++i) {
                ccik_real need = h[i] < 0 ? h[i] : 0, now = 0, want;
                int j;
                if (P.hn[i] >= need) continue;
                for (j = 0; j < n; ++j) now += C[(size_t)(mu + i) * (size_t)n + (size_t)j] * dq[j];
                want = now + 1.5 * (need - P.hn[i]) + 1e-9;
                if (want - clo[mu + i] > P.extra[i]) P.extra[i] = want - clo[mu + i];
            }
        }
        if (status == CCIK_STAGES_SOLVED && mh && !has_margin) {
            /* re-solves did not restore the margins: shorten the step */
            for (k = 0; k < 5; ++k) {
                int good = 1;
                alpha = st_shorten[k];
                if (st_margin_at(pb, &P, q, alpha, dq, p_lim) != 0) good = 0;
                for (i = 0; good && i < mh; ++i) good = P.hn[i] >= (h[i] < 0 ? h[i] : 0);
                if (good) {
                    has_margin = 1, margin = st_min(P.hn, mh);
                    break;
                }
            }
            for (i = 0; i < n; ++i) dq[i] *= alpha;
            if (alpha == 0) {
                for (i = 0; i < n; ++i) P.dqk[i] = 0;
                st_project(pb, &P, P.dqk, lb, ub, tsum, dq);
                st_margin_at(pb, &P, q, 1, dq, p_lim);
                has_margin = 1, margin = st_min(P.hn, mh);
            }
        }
    }
    if (status != CCIK_STAGES_SOLVED) {
        for (i = 0; i < n; ++i) P.dqk[i] = 0;
        st_project(pb, &P, P.dqk, lb, ub, tsum, dq); /* lb, ub, b_eq: copies of the limit parameters */
        if (mh) {
            st_margin_at(pb, &P, q, 1, dq, p_lim);
            has_margin = 1, margin = st_min(P.hn, mh);
        }
    }
    if (info) {
        info->status = status, info->iterations = iters, info->solved = solved;
        info->has_margin = has_margin, info->resolves = resolves, info->margin = margin, info->alpha = alpha;
        info->outside = ok ? P.out[3 * ns + 8][0] : (ccik_real)NAN;
    }
    return status;
}

#undef ST_REG
#undef ST_DEP_TOL
#undef ST_IMPLIED

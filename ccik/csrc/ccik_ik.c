/* ccik_ik.c -- see ccik_ik.h.  Mirrors ccik/ik/lm.py and ccik/ik/residual.py line by line. */
#include "ccik_ik.h"
#include "ccik_so3.h"

#include <math.h>
#include <string.h>

/* ccik_ik.c computes in ccik_real (double or float, like ccik_qp). The math calls go through
 * these wrappers: sizeof is a constant, so a float build never calls double libm. */
#define IK_IS_FLOAT (sizeof(ccik_real) == sizeof(float))
static ccik_real ik_sqrt(ccik_real x) { return IK_IS_FLOAT ? (ccik_real)sqrtf((float)x) : (ccik_real)sqrt((double)x); }
static ccik_real ik_fabs(ccik_real x) { return IK_IS_FLOAT ? (ccik_real)fabsf((float)x) : (ccik_real)fabs((double)x); }
static ccik_real ik_sin(ccik_real x) { return IK_IS_FLOAT ? (ccik_real)sinf((float)x) : (ccik_real)sin((double)x); }
static ccik_real ik_cos(ccik_real x) { return IK_IS_FLOAT ? (ccik_real)cosf((float)x) : (ccik_real)cos((double)x); }
static ccik_real ik_hypot(ccik_real x, ccik_real y)
{
    return IK_IS_FLOAT ? (ccik_real)hypotf((float)x, (float)y) : (ccik_real)hypot((double)x, (double)y);
}
static ccik_real ik_atan2(ccik_real y, ccik_real x)
{
    return IK_IS_FLOAT ? (ccik_real)atan2f((float)y, (float)x) : (ccik_real)atan2((double)y, (double)x);
}

#define IK_NAN ((ccik_real)NAN) /* NAN is a float constant: no implicit promotion */
#define IK_ACCEPT_RATIO ((ccik_real)1e-4)
#define IK_LAMBDA_DOWN ((ccik_real)(1.0 / 3.0))
#define IK_LAMBDA_MIN_REL ((ccik_real)1e-7)
#define IK_LAMBDA_MAX_REL ((ccik_real)1e16)
#define IK_DIRECT_TRIES 6          /* working-set guesses of the direct step */
#define IK_PRIMAL_ITER 40          /* then at most this many solves of its primal active-set method */
/* m: rounding-level bound violation accepted (the step is clipped); float rounds q (~0.2 m) to ~1e-8 m */
#define IK_DIRECT_TOL_PRIMAL (IK_IS_FLOAT ? (ccik_real)1e-7 : (ccik_real)1e-15)

#define IK_ORTHONORMAL_TOL (IK_IS_FLOAT ? (ccik_real)1e-5 : (ccik_real)1e-9) /* float: 1e-5; double: |R^T R - I| of a pose target: a rotation to rounding (ccik.ik.PoseTarget
                                       re-orthonormalises rotations off by up to 0.05 before they get here) */

size_t ccik_ik_work_size(int n, int m_eq) { return CCIK_IK_WORK_SIZE(n, m_eq); }
size_t ccik_ik_iwork_size(int n, int m_eq) { return CCIK_IK_IWORK_SIZE(n, m_eq); }

static ccik_real ik_dot(const ccik_real *a, const ccik_real *b, int n);

static int ik_finite(ccik_real x) { return x - x == (ccik_real)0.0; }

static int ik_positive(ccik_real x) { return ik_finite(x) && x > (ccik_real)0.0; }

static int ik_non_negative(ccik_real x) { return ik_finite(x) && x >= (ccik_real)0.0; }

/* 1 if the target and options can be solved for (the rules of ccik/ik/targets.py and solve.py:
 * finite entries, a rotation with det +1 to 1e-9, a non-zero direction, a positive weight,
 * positive tolerances), with *tt the target to use (z normalised); else 0. */
static int ik_check_input(const ccik_ik_target *t, const ccik_ik_options *opt, ccik_ik_target *tt) {
    int i, j, k;
    ccik_real norm;
    *tt = *t;
    for (i = 0; i < 3; ++i)
        if (!ik_finite(t->p[i])) return 0;
    if (t->kind == CCIK_IK_POSE) {
        const ccik_real *R = t->R;
        for (i = 0; i < 9; ++i)
            if (!ik_finite(R[i])) return 0;
        for (i = 0; i < 3; ++i)
            for (j = 0; j < 3; ++j) {
                ccik_real s = (ccik_real)0.0;
                for (k = 0; k < 3; ++k) s += R[k * 3 + i] * R[k * 3 + j];
                if (!(ik_fabs(s - (i == j ? (ccik_real)1.0 : (ccik_real)0.0)) <= IK_ORTHONORMAL_TOL)) return 0;
            }
        if (!(R[0] * (R[4] * R[8] - R[5] * R[7]) - R[1] * (R[3] * R[8] - R[5] * R[6]) +
              R[2] * (R[3] * R[7] - R[4] * R[6]) > (ccik_real)0.0))
            return 0;
    }
    if (t->kind == CCIK_IK_POINTING) {
        norm = ik_sqrt(ik_dot(t->z, t->z, 3));
        if (!ik_positive(norm)) return 0;
        if (norm != (ccik_real)1.0)
            for (i = 0; i < 3; ++i) tt->z[i] = t->z[i] / norm;
    }
    if (t->kind != CCIK_IK_POSITION && !ik_positive(t->weight)) return 0;
    return opt->max_iter >= 1 && opt->posture_max_iter >= 0 && ik_positive(opt->tol_position) &&
           ik_positive(opt->tol_orientation) && ik_non_negative(opt->posture_weight) &&
           ik_non_negative(opt->step_tol) && ik_non_negative(opt->posture_tol) && ik_positive(opt->polish_tol) &&
           ik_positive(opt->lambda0);
}

/* x clipped to [lo, hi]; a non-finite x is replaced by a finite bound first, so the result is
 * within the limits whenever they are consistent. */
static ccik_real ik_clip(ccik_real x, ccik_real lo, ccik_real hi) {
    if (!ik_finite(x)) x = ik_finite(lo) ? lo : (ik_finite(hi) ? hi : (ccik_real)0.0);
    return x < lo ? lo : (x > hi ? hi : x);
}

static ccik_real ik_dot(const ccik_real *a, const ccik_real *b, int n) {
    ccik_real s = (ccik_real)0.0;
    int i;
    for (i = 0; i < n; ++i) s += a[i] * b[i];
    return s;
}

static void ik_skew(const ccik_real v[3], ccik_real S[9]) {
    S[0] = (ccik_real)0.0;   S[1] = -v[2]; S[2] = v[1];
    S[3] = v[2];  S[4] = (ccik_real)0.0;   S[5] = -v[0];
    S[6] = -v[1]; S[7] = v[0];  S[8] = (ccik_real)0.0;
}

/* M = J_l^-1(phi) = I - 1/2 [phi]x + alpha [phi]x^2 */
static void ik_inv_left_jacobian(const ccik_real phi[3], ccik_real theta, ccik_real M[9]) {
    ccik_real P[9], P2[9], alpha, sn;
    int i, j, k;
    if (theta < (ccik_real)1e-4) {
        alpha = (ccik_real)1.0 / (ccik_real)12.0 + theta * theta / (ccik_real)720.0;
    } else {
        sn = ik_sin(theta);
        alpha = (ccik_real)1.0 / (theta * theta) - ((ccik_real)1.0 + ik_cos(theta)) / ((ccik_real)2.0 * theta * (sn > (ccik_real)1e-6 ? sn : (ccik_real)1e-6));
    }
    ik_skew(phi, P);
    for (i = 0; i < 3; ++i)
        for (j = 0; j < 3; ++j) {
            ccik_real s = (ccik_real)0.0;
            for (k = 0; k < 3; ++k) s += P[i * 3 + k] * P[k * 3 + j];
            P2[i * 3 + j] = s;
        }
    for (i = 0; i < 9; ++i) M[i] = -(ccik_real)0.5 * P[i] + alpha * P2[i];
    M[0] += (ccik_real)1.0; M[4] += (ccik_real)1.0; M[8] += (ccik_real)1.0;
}

/* Residual r (m rows), its Jacobian Jr (m x n, row-major), and the errors. Returns m. */
static int ik_residual(const ccik_ik_target *t, int n, const ccik_real *T, const ccik_real *J,
                    ccik_real *r, ccik_real *Jr, ccik_real *pe, ccik_real *oe) {
    ccik_real ep[3], R[9], M[9], phi[3], theta;
    int i, j, k;
    for (i = 0; i < 3; ++i) ep[i] = T[i * 4 + 3] - t->p[i];
    *pe = ik_hypot(ik_hypot(ep[0], ep[1]), ep[2]); /* no overflow for huge targets */
    for (i = 0; i < 3; ++i) r[i] = ep[i];
    memcpy(Jr, J, sizeof(ccik_real) * 3 * (size_t)n);
    if (t->kind == CCIK_IK_POSITION) {
        *oe = IK_NAN;
        return 3;
    }
    for (i = 0; i < 3; ++i)
        for (j = 0; j < 3; ++j) R[i * 3 + j] = T[i * 4 + j];
    if (t->kind == CCIK_IK_POSE) {
        ccik_real Re[9];
        for (i = 0; i < 3; ++i)
            for (j = 0; j < 3; ++j) {
                ccik_real s = (ccik_real)0.0;
                for (k = 0; k < 3; ++k) s += R[i * 3 + k] * t->R[j * 3 + k];
                Re[i * 3 + j] = s;
            }
        theta = ccik_so3_log(Re, phi);
        for (i = 0; i < 3; ++i) r[3 + i] = t->weight * phi[i];
        ik_inv_left_jacobian(phi, theta, M);
        *oe = theta;
    } else { /* POINTING */
        ccik_real z[3], cr[3], zz;
        for (i = 0; i < 3; ++i) z[i] = R[i * 3 + 2];
        for (i = 0; i < 3; ++i) r[3 + i] = t->weight * (z[i] - t->z[i]);
        ik_skew(z, M);
        for (i = 0; i < 9; ++i) M[i] = -M[i];
        cr[0] = z[1] * t->z[2] - z[2] * t->z[1];
        cr[1] = z[2] * t->z[0] - z[0] * t->z[2];
        cr[2] = z[0] * t->z[1] - z[1] * t->z[0];
        zz = z[0] * t->z[0] + z[1] * t->z[1] + z[2] * t->z[2];
        *oe = ik_atan2(ik_sqrt(cr[0] * cr[0] + cr[1] * cr[1] + cr[2] * cr[2]), zz);
    }
    for (i = 0; i < 3; ++i)
        for (j = 0; j < n; ++j) {
            ccik_real s = (ccik_real)0.0;
            for (k = 0; k < 3; ++k) s += M[i * 3 + k] * J[(ptrdiff_t)(3 + k) * n + j];
            Jr[(ptrdiff_t)(3 + i) * n + j] = t->weight * s;
        }
    return 6;
}

/* Remove the rounding-level residual of A q = b left by clipping (as qp.repair_equalities): row
 * by row, shift the row's variables strictly inside their bounds.  Exact in one sweep for rows
 * on disjoint supports (a standard robot's sums); rows that share variables (consistency rows of
 * sections with m > 3 actuators, routed tendons) are swept again while a sweep still changes q
 * (IK_REPAIR_SWEEPS at most: the residuals are rounding-level, each sweep shrinks them). */
#define IK_REPAIR_SWEEPS 4
static void ik_repair_equalities(const ccik_ik_problem *pb, ccik_real *q) {
    int k, i, sweep, changed = 1, sweeps = 1, n = pb->n;
    for (i = 0; i < n && sweeps == 1; ++i) { /* a variable in two rows: the rows are coupled */
        int rows = 0;
        for (k = 0; k < pb->m_eq; ++k) rows += pb->A_eq[(ptrdiff_t)k * n + i] != (ccik_real)0.0;
        if (rows > 1) sweeps = IK_REPAIR_SWEEPS;
    }
    for (sweep = 0; sweep < sweeps && changed; ++sweep) {
        changed = 0;
        for (k = 0; k < pb->m_eq; ++k) {
            const ccik_real *a = pb->A_eq + (ptrdiff_t)k * n;
            ccik_real res = ik_dot(a, q, n) - pb->b_eq[k], ares = ik_fabs(res), aa = (ccik_real)0.0;
            if (res == (ccik_real)0.0) continue;
            for (i = 0; i < n; ++i)
                if (a[i] != (ccik_real)0.0 && q[i] - pb->lb[i] > ares && pb->ub[i] - q[i] > ares) aa += a[i] * a[i];
            if (aa > (ccik_real)0.0) {
                ccik_real f = res / aa;
                for (i = 0; i < n; ++i)
                    if (a[i] != (ccik_real)0.0 && q[i] - pb->lb[i] > ares && pb->ub[i] - q[i] > ares) q[i] -= f * a[i];
                changed = 1;
            }
        }
    }
}

/* The LM step QP without equality rows,
 *
 *     min 1/2 x^T (Jr^T Jr + c I) x + g^T x   s.t.  lo <= x <= hi   (lo <= 0 <= hi, c > 0),
 *
 * on a working set `active` (n ccik_qp_active values): bounds in the set hold x_i at lo_i /
 * hi_i and the free variables F solve their reduced system by Woodbury's identity,
 * x_F = (b_F - Jf^T M^-1 Jf b_F) / c with the m x m M = c I + Jf Jf^T (m = 3 or 6 residual rows;
 * one small Cholesky, unrolled for m = 3).  Writes x (n) and u = Jr x (m, in w + 36).  Returns 0
 * if M is not numerically positive definite.  w: scratch of 7n + 48 ccik_reals; idx: n ints. */
static int ik_reduced_solve(int n, int m, const ccik_real *Jr, ccik_real c, const ccik_real *g, const ccik_real *lo,
                            const ccik_real *hi, const int *active, ccik_real *x, ccik_real *w, int *idx) {
    ccik_real *L = w, *u = w + 36, *y = u + 6, *b = y + 6, *Jf = b + n;
    int i, j, k, nf = 0;
    for (i = 0; i < n; ++i) {
        if (active[i] == CCIK_QP_INACTIVE) {
            idx[nf++] = i;
            x[i] = (ccik_real)0.0;
        } else {
            x[i] = active[i] == CCIK_QP_AT_UPPER ? hi[i] : lo[i];
        }
    }
    for (k = 0; k < m; ++k) { /* u = J x (x_F = 0 here, so J_W x_W); Jf = J's free columns */
        const ccik_real *Jk = Jr + (ptrdiff_t)k * n;
        ccik_real s = (ccik_real)0.0;
        if (nf < n)
            for (i = 0; i < n; ++i) s += Jk[i] * x[i];
        u[k] = s;
        for (j = 0; j < nf; ++j) Jf[k * nf + j] = Jk[idx[j]];
    }
    for (j = 0; j < nf; ++j) { /* b_F = -g_F - (J^T J)_FW x_W (the c I part has no FW block) */
        ccik_real s = -g[idx[j]];
        if (nf < n)
            for (k = 0; k < m; ++k) s -= Jf[k * nf + j] * u[k];
        b[j] = s;
    }
    if (m == 3) { /* position targets: the computation below, unrolled */
        const ccik_real *J0 = Jf, *J1 = Jf + nf, *J2 = Jf + 2 * nf;
        ccik_real m00 = c, m10 = (ccik_real)0.0, m20 = (ccik_real)0.0, m11 = c, m21 = (ccik_real)0.0, m22 = c, f0 = (ccik_real)0.0, f1 = (ccik_real)0.0, f2 = (ccik_real)0.0;
        ccik_real e0, e1, e2, l10, l20, l21, y0, y1, y2, inv_c = (ccik_real)1.0 / c;
        for (i = 0; i < nf; ++i) {
            m00 += J0[i] * J0[i]; m10 += J1[i] * J0[i]; m20 += J2[i] * J0[i];
            m11 += J1[i] * J1[i]; m21 += J2[i] * J1[i]; m22 += J2[i] * J2[i];
            f0 += J0[i] * b[i];   f1 += J1[i] * b[i];   f2 += J2[i] * b[i];
        }
        /* M = L D L^T (no square roots); e_k = 1 / D_k */
        if (!(m00 > (ccik_real)0.0)) return 0;
        e0 = (ccik_real)1.0 / m00;
        l10 = m10 * e0;
        l20 = m20 * e0;
        m11 -= l10 * m10;
        if (!(m11 > (ccik_real)0.0)) return 0;
        e1 = (ccik_real)1.0 / m11;
        l21 = (m21 - l20 * m10) * e1;
        m22 -= l20 * m20 + l21 * l21 * m11;
        if (!(m22 > (ccik_real)0.0)) return 0;
        e2 = (ccik_real)1.0 / m22;
        f1 -= l10 * f0;
        f2 -= l20 * f0 + l21 * f1;
        y2 = f2 * e2;
        y1 = f1 * e1 - l21 * y2;
        y0 = f0 * e0 - l10 * y1 - l20 * y2;
        for (j = 0; j < nf; ++j) x[idx[j]] = (b[j] - J0[j] * y0 - J1[j] * y1 - J2[j] * y2) * inv_c;
    } else {
        for (j = 0; j < m; ++j) { /* M = c I + Jf Jf^T = L L^T (lower, stride 6); y = L^-1 Jf b */
            ccik_real sy = (ccik_real)0.0;
            for (k = 0; k <= j; ++k) {
                ccik_real s = k == j ? c : (ccik_real)0.0;
                for (i = 0; i < nf; ++i) s += Jf[j * nf + i] * Jf[k * nf + i];
                for (i = 0; i < k; ++i) s -= L[j * 6 + i] * L[k * 6 + i];
                if (k < j) {
                    L[j * 6 + k] = s / L[k * 6 + k];
                } else {
                    if (!(s > (ccik_real)0.0)) return 0;
                    L[j * 6 + j] = ik_sqrt(s);
                }
            }
            for (i = 0; i < nf; ++i) sy += Jf[j * nf + i] * b[i];
            for (k = 0; k < j; ++k) sy -= L[j * 6 + k] * y[k];
            y[j] = sy / L[j * 6 + j];
        }
        for (j = m - 1; j >= 0; --j) { /* y = L^-T y = M^-1 Jf b */
            ccik_real s = y[j];
            for (k = j + 1; k < m; ++k) s -= L[k * 6 + j] * y[k];
            y[j] = s / L[j * 6 + j];
        }
        for (j = 0; j < nf; ++j) {
            ccik_real s = b[j];
            for (k = 0; k < m; ++k) s -= Jf[k * nf + j] * y[k];
            x[idx[j]] = s / c;
        }
    }
    for (k = 0; k < m; ++k) { /* u = J x, for the multipliers (H x + g)_i = (J^T u)_i + c x_i + g_i */
        const ccik_real *Jk = Jr + (ptrdiff_t)k * n;
        ccik_real s = (ccik_real)0.0;
        for (i = 0; i < n; ++i) s += Jk[i] * x[i];
        u[k] = s;
    }
    return 1;
}

/* (H x + g)_i for the x of the last ik_reduced_solve (u = Jr x in w + 36). */
static ccik_real ik_multiplier(int n, int m, const ccik_real *Jr, ccik_real c, const ccik_real *g, const ccik_real *x,
                            const ccik_real *w, int i) {
    const ccik_real *u = w + 36;
    ccik_real s = g[i] + c * x[i];
    int k;
    for (k = 0; k < m; ++k) s += Jr[k * n + i] * u[k];
    return s;
}

/* The step QP above, solved without ccik_qp (returns 1, x the optimum) or not (returns 0: the
 * caller runs the full QP).  `active` is the working-set guess on entry (the previous
 * iteration's active set) and the optimum's active set on success.
 *   1. Up to IK_DIRECT_TRIES guesses: solve on the set, accept if x satisfies the KKT
 *      conditions (lo <= x <= hi, every active bound's multiplier of the right sign); else
 *      add the violated bounds, drop the wrong-sign ones and retry.  LM iterates mostly keep
 *      their active set, so the first guess usually passes.
 *   2. Otherwise a primal active-set method from x = 0 (feasible: lo <= 0 <= hi), as
 *      qp.step_qp: solve on the working set, step to the solution or to the first bound in the
 *      way (which joins the set); at the solution drop the bound whose multiplier is most
 *      wrong, or stop when there is none.  At most IK_PRIMAL_ITER solves.
 * Either way an accepted x satisfies the KKT conditions (to the tolerances of qp.step_qp); the
 * QP is strictly convex, so it is the unique optimum, what ccik_qp_solve returns to rounding.
 * w: scratch of 8n + 48 ccik_reals; idx: n ints. */
static int ik_direct_step(int n, int m, const ccik_real *Jr, ccik_real c, const ccik_real *g, const ccik_real *lo,
                          const ccik_real *hi, int *active, ccik_real *x, ccik_real *w, int *idx) {
    ccik_real *xc = w + 7 * n + 48;
    int i, t;
    ccik_real tol_d = (ccik_real)0.0;
    for (i = 0; i < n; ++i) if (ik_fabs(g[i]) > tol_d) tol_d = ik_fabs(g[i]);
    tol_d = (ccik_real)1e-13 * ((ccik_real)1.0 + tol_d); /* the optimality tolerance of qp.step_qp (the numpy path) */
    for (i = 0; i < n; ++i)
        if (lo[i] >= hi[i]) active[i] = CCIK_QP_FIXED;
    for (t = 0; t < IK_DIRECT_TRIES; ++t) {
        int changed = 0;
        if (!ik_reduced_solve(n, m, Jr, c, g, lo, hi, active, x, w, idx)) return 0;
        for (i = 0; i < n; ++i) {
            if (active[i] == CCIK_QP_INACTIVE) {
                if (!(x[i] >= lo[i] - IK_DIRECT_TOL_PRIMAL)) { active[i] = CCIK_QP_AT_LOWER; changed = 1; }
                else if (!(x[i] <= hi[i] + IK_DIRECT_TOL_PRIMAL)) { active[i] = CCIK_QP_AT_UPPER; changed = 1; }
            } else if (active[i] != CCIK_QP_FIXED) {
                ccik_real s = ik_multiplier(n, m, Jr, c, g, x, w, i);
                /* KKT: at a lower bound (H x + g)_i >= 0, at an upper bound <= 0 (to rounding:
                 * a bound that is just active with a zero multiplier must not flip-flop) */
                if (active[i] == CCIK_QP_AT_LOWER ? !(s >= -tol_d) : !(s <= tol_d)) {
                    active[i] = CCIK_QP_INACTIVE;
                    changed = 1;
                }
            }
        }
        if (!changed) return 1;
    }
    /* 2. primal active set from x = 0: xc is the current (feasible) point */
    for (i = 0; i < n; ++i) {
        if (active[i] != CCIK_QP_FIXED) active[i] = CCIK_QP_INACTIVE;
        xc[i] = active[i] == CCIK_QP_FIXED ? lo[i] : (ccik_real)0.0;
    }
    for (t = 0; t < IK_PRIMAL_ITER; ++t) {
        ccik_real alpha = (ccik_real)1.0, worst = tol_d;
        int block = -1, drop = -1;
        if (!ik_reduced_solve(n, m, Jr, c, g, lo, hi, active, x, w, idx)) return 0;
        for (i = 0; i < n; ++i) { /* ratio test on the free variables */
            ccik_real p;
            if (active[i] != CCIK_QP_INACTIVE) continue;
            p = x[i] - xc[i];
            if (p < (ccik_real)0.0 && x[i] < lo[i]) {
                ccik_real a = (lo[i] - xc[i]) / p;
                if (a < alpha) { alpha = a; block = i; }
            } else if (p > (ccik_real)0.0 && x[i] > hi[i]) {
                ccik_real a = (hi[i] - xc[i]) / p;
                if (a < alpha) { alpha = a; block = i; }
            }
        }
        if (block >= 0) {
            for (i = 0; i < n; ++i)
                if (active[i] == CCIK_QP_INACTIVE) xc[i] += alpha * (x[i] - xc[i]);
            active[block] = x[block] < lo[block] ? CCIK_QP_AT_LOWER : CCIK_QP_AT_UPPER;
            xc[block] = active[block] == CCIK_QP_AT_LOWER ? lo[block] : hi[block];
            continue;
        }
        for (i = 0; i < n; ++i) { /* at the working-set optimum: the most wrong multiplier */
            ccik_real s, v;
            xc[i] = x[i];
            if (active[i] != CCIK_QP_AT_LOWER && active[i] != CCIK_QP_AT_UPPER) continue;
            s = ik_multiplier(n, m, Jr, c, g, x, w, i);
            v = active[i] == CCIK_QP_AT_LOWER ? -s : s;
            if (v > worst) { worst = v; drop = i; }
        }
        if (drop < 0) return 1;
        active[drop] = CCIK_QP_INACTIVE;
    }
    return 0;
}

static int ik_finish(ccik_ik_info *info, int status, int it, ccik_real pe, ccik_real oe, ccik_real cost) {
    if (info) {
        info->status = status;
        info->iterations = it;
        info->position_error = pe;
        info->orientation_error = oe;
        info->cost = cost;
    }
    return status;
}

/* One LM run's scratch, pointers into the caller's work and iwork (CCIK_IK_WORK_SIZE and
 * CCIK_IK_IWORK_SIZE), and its state: FK at q (T, J), the residual r (m rows) and its Jacobian Jr
 * (m x n), the trial point's (qn, Tn, Jn, rn, Jrn, drn), the step QP's H, g, dq, bounds lo/hi and
 * equality right-hand side zeq, dr = q - q_rest, the errors pe [m] and oe [rad], the posture
 * weight rho, the cost, and the damping lam (raised by the factor nu, within lam_min / lam_max). */
typedef struct {
    int n, meq, m, qmax;
    ccik_real *T, *J, *Tn, *Jn, *r, *rn, *Jr, *Jrn, *H, *g, *dq, *qn, *lo, *hi, *dr, *drn, *zeq, *qpw, *dsw;
    int *active, *qpiw;
    ccik_real pe, oe, rho, cost, lam, nu, lam_min, lam_max;
} ik_state;

static void ik_layout(ik_state *st, int n, int meq, ccik_real *work, int *iwork) {
    st->n = n;
    st->meq = meq;
    st->T = work;            st->J = st->T + 16;      st->Tn = st->J + 6 * n;   st->Jn = st->Tn + 16;
    st->r = st->Jn + 6 * n;  st->rn = st->r + 6;      st->Jr = st->rn + 6;      st->Jrn = st->Jr + 6 * n;
    st->H = st->Jrn + 6 * n; st->g = st->H + n * n;   st->dq = st->g + n;       st->qn = st->dq + n;
    st->lo = st->qn + n;     st->hi = st->lo + n;     st->dr = st->hi + n;      st->drn = st->dr + n;
    st->zeq = st->drn + n;   st->qpw = st->zeq + meq + 4;   st->dsw = st->qpw + CCIK_QP_WORK_SIZE(n, meq, 0);
    st->active = iwork;      st->qpiw = iwork + n;
    st->qmax = ccik_qp_default_max_iter(n, meq, 0);
}

/* q0 projected onto the limits, min 1/2 |q - q0|^2, into q (clipped, its equality rows repaired).
 * Without sum rows, for finite q0 and consistent bounds, that is the clip (no QP needed);
 * otherwise the QP decides (and reports infeasible limits or bad input). Returns CCIK_QP_SOLVED,
 * or the QP's failure with q = q0 clipped. */
static int ik_project_start(ik_state *st, const ccik_ik_problem *pb, const ccik_real *q0, ccik_real *q) {
    int i, rc, n = st->n;
    ccik_qp_info qi;
    rc = st->meq == 0 ? CCIK_QP_SOLVED : CCIK_QP_BAD_INPUT;
    for (i = 0; i < n && rc == CCIK_QP_SOLVED; ++i)
        if (!(q0[i] - q0[i] == (ccik_real)0.0 && pb->lb[i] <= pb->ub[i])) rc = CCIK_QP_BAD_INPUT;
    if (rc == CCIK_QP_SOLVED) {
        memcpy(q, q0, sizeof(ccik_real) * (size_t)n);
    } else {
        for (i = 0; i < n * n; ++i) st->H[i] = (ccik_real)0.0;
        for (i = 0; i < n; ++i) { st->H[i * n + i] = (ccik_real)1.0; st->g[i] = -q0[i]; }
        rc = ccik_qp_solve(n, st->meq, 0, st->H, st->g, pb->lb, pb->ub, pb->A_eq, pb->b_eq, NULL, NULL, NULL, q, &qi,
                           st->qpw, st->qpiw, st->qmax);
    }
    if (rc != CCIK_QP_SOLVED) {
        for (i = 0; i < n; ++i) q[i] = ik_clip(q0[i], pb->lb[i], pb->ub[i]);
        return rc;
    }
    for (i = 0; i < n; ++i) q[i] = ik_clip(q[i], pb->lb[i], pb->ub[i]);
    ik_repair_equalities(pb, q);
    return CCIK_QP_SOLVED;
}

/* The run's start at q, whose FK is in T, J: the residual and errors, the posture weight (rho0 > 0:
 * phase 0, with the posture term; else phase 1, the task alone), the cost, the damping from
 * max diag(Jr^T Jr), and the direct step's first working set (the bounds q starts on).
 * Returns the phase. */
static int ik_start(ik_state *st, const ccik_ik_problem *pb, const ccik_ik_target *t, const ccik_ik_options *opt,
                    const ccik_real *q, ccik_real rho0) {
    int i, k, phase, n = st->n;
    ccik_real scale;
    st->m = ik_residual(t, n, st->T, st->J, st->r, st->Jr, &st->pe, &st->oe);
    st->rho = rho0;
    phase = st->rho > (ccik_real)0.0 ? 0 : 1;
    if (phase == 1) st->rho = (ccik_real)0.0;
    for (i = 0; i < n; ++i) st->dr[i] = q[i] - pb->q_rest[i];
    st->cost = (ccik_real)0.5 * ik_dot(st->r, st->r, st->m) + (ccik_real)0.5 * st->rho * ik_dot(st->dr, st->dr, n);
    scale = (ccik_real)0.0; /* max diag(Jr^T Jr) */
    for (i = 0; i < n; ++i) {
        ccik_real s = (ccik_real)0.0;
        for (k = 0; k < st->m; ++k) s += st->Jr[k * n + i] * st->Jr[k * n + i];
        if (s > scale) scale = s;
    }
    if (scale < (ccik_real)1e-12) scale = (ccik_real)1e-12;
    st->lam = opt->lambda0 * scale;
    st->nu = (ccik_real)2.0;
    st->lam_min = IK_LAMBDA_MIN_REL * scale;
    st->lam_max = IK_LAMBDA_MAX_REL * scale;
    for (i = 0; i < n; ++i)
        st->active[i] = q[i] <= pb->lb[i] ? CCIK_QP_AT_LOWER
                                          : (q[i] >= pb->ub[i] ? CCIK_QP_AT_UPPER : CCIK_QP_INACTIVE);
    return phase;
}

/* H <- Jr^T Jr (full, symmetric) */
static void ik_jtj(ik_state *st) {
    int i, j, k, n = st->n;
    for (i = 0; i < n; ++i)
        for (j = 0; j <= i; ++j) {
            ccik_real s = (ccik_real)0.0;
            for (k = 0; k < st->m; ++k) s += st->Jr[k * n + i] * st->Jr[k * n + j];
            st->H[i * n + j] = s;
            st->H[j * n + i] = s;
        }
}

/* The LM step dq at q: g = Jr^T r + rho dr, the bounds lo/hi of dq, and A dq = b - A q (~0, it
 * removes rounding drift of the sums). Without sum rows, first the direct step on the previous
 * active set (ik_direct_step: the same optimum, certified by the KKT conditions, at a fraction
 * of the cost). Otherwise, or if it does not certify, the full QP with H = Jr^T Jr + (lam + rho) I,
 * cold-started (a warm start from the previous active set would save a few QP steps, but
 * ccik_qp_solve_ex's warm start can return a non-optimal point when a warm-started bound should
 * be released); it also gives the active set for the next direct step. Returns CCIK_QP_SOLVED or
 * the QP's failure. */
static int ik_step(ik_state *st, const ccik_ik_problem *pb, const ccik_real *q) {
    int i, k, n = st->n, meq = st->meq;
    ccik_qp_info qi;
    for (i = 0; i < n; ++i) {
        st->g[i] = st->rho * st->dr[i];
        st->lo[i] = pb->lb[i] - q[i];
        st->hi[i] = pb->ub[i] - q[i];
    }
    for (k = 0; k < st->m; ++k) /* g = Jr^T r + rho dr, row by row (the same sums, vectorisable) */
        for (i = 0; i < n; ++i) st->g[i] += st->Jr[k * n + i] * st->r[k];
    for (k = 0; k < meq; ++k)
        st->zeq[k] = pb->b_eq[k] - ik_dot(pb->A_eq + (ptrdiff_t)k * n, q, n);
    if (meq == 0 && ik_direct_step(n, st->m, st->Jr, st->lam + st->rho, st->g, st->lo, st->hi, st->active, st->dq,
                                   st->dsw, st->qpiw))
        return CCIK_QP_SOLVED;
    ik_jtj(st);
    for (i = 0; i < n; ++i) st->H[i * n + i] += st->lam + st->rho;
    return ccik_qp_solve_ex(n, meq, 0, st->H, st->g, st->lo, st->hi, pb->A_eq, st->zeq, NULL, NULL, NULL, st->dq, &qi,
                            st->qpw, st->qpiw, st->qmax, NULL, st->active, 0);
}

/* Try q + dq (clipped, its equality rows repaired). Accepted when the cost falls by more than
 * IK_ACCEPT_RATIO of the decrease the linear model predicts: q, r, Jr, dr, the errors and the
 * cost move to the trial point and the damping falls (by at most IK_LAMBDA_DOWN, not below
 * lam_min). Returns 1 if accepted, else 0 (q and the state unchanged). */
static int ik_trial(ik_state *st, const ccik_ik_problem *pb, const ccik_ik_target *t, ccik_real *q) {
    int i, k, n = st->n, m = st->m;
    ccik_real pred, Jdq_sq = (ccik_real)0.0, ratio, cost_new, pen, oen, f;
    for (k = 0; k < m; ++k) {
        ccik_real s = (ccik_real)0.0;
        for (i = 0; i < n; ++i) s += st->Jr[k * n + i] * st->dq[i];
        Jdq_sq += s * s;
    }
    pred = -(ik_dot(st->g, st->dq, n) + (ccik_real)0.5 * Jdq_sq + (ccik_real)0.5 * st->rho * ik_dot(st->dq, st->dq, n));
    for (i = 0; i < n; ++i) {
        ccik_real v = q[i] + st->dq[i];
        v = v > pb->lb[i] ? v : pb->lb[i];
        st->qn[i] = v < pb->ub[i] ? v : pb->ub[i];
    }
    ik_repair_equalities(pb, st->qn);
    if (pb->fkj(st->qn, pb->geometry, st->Tn, st->Jn) != 0) return 0;
    ik_residual(t, n, st->Tn, st->Jn, st->rn, st->Jrn, &pen, &oen);
    for (i = 0; i < n; ++i) st->drn[i] = st->qn[i] - pb->q_rest[i];
    cost_new = (ccik_real)0.5 * ik_dot(st->rn, st->rn, m) + (ccik_real)0.5 * st->rho * ik_dot(st->drn, st->drn, n);
    if (!(pred > (ccik_real)0.0)) return 0;
    ratio = (st->cost - cost_new) / pred;
    if (!(ratio > IK_ACCEPT_RATIO)) return 0;
    f = (ccik_real)2.0 * ratio - (ccik_real)1.0;
    memcpy(q, st->qn, sizeof(ccik_real) * (size_t)n);
    memcpy(st->r, st->rn, sizeof(ccik_real) * (size_t)m);
    memcpy(st->Jr, st->Jrn, sizeof(ccik_real) * (size_t)(m * n));
    memcpy(st->dr, st->drn, sizeof(ccik_real) * (size_t)n);
    st->pe = pen;
    st->oe = oen;
    st->cost = cost_new;
    f = (ccik_real)1.0 - f * f * f;
    st->lam *= f > IK_LAMBDA_DOWN ? f : IK_LAMBDA_DOWN;
    if (st->lam < st->lam_min) st->lam = st->lam_min;
    st->nu = (ccik_real)2.0;
    return 1;
}

static int ik_run(const ccik_ik_problem *pb, const ccik_ik_target *t, const ccik_ik_options *opt,
                  const ccik_real *q0, ccik_real *q, ccik_ik_info *info, ccik_real *work, int *iwork, ccik_real rho0) {
    int i, it = 0, phase, status = CCIK_IK_MAX_ITER, rc;
    ik_state st;
    ccik_ik_target checked;

    if (!pb || !t || !opt || !q0 || !q || !work || !iwork || !pb->lb || !pb->ub || !pb->q_rest || !pb->fkj ||
        pb->n < 1 || pb->m_eq < 0 || (pb->m_eq > 0 && (!pb->A_eq || !pb->b_eq)) ||
        t->kind < CCIK_IK_POSITION || t->kind > CCIK_IK_POINTING)
        return ik_finish(info, CCIK_IK_BAD_INPUT, 0, IK_NAN, IK_NAN, IK_NAN);
    ik_layout(&st, pb->n, pb->m_eq, work, iwork);
    rc = ik_project_start(&st, pb, q0, q);
    if (rc != CCIK_QP_SOLVED)
        return ik_finish(info, rc == CCIK_QP_BAD_INPUT ? CCIK_IK_BAD_INPUT : CCIK_IK_INFEASIBLE_LIMITS, 0, IK_NAN,
                         IK_NAN, IK_NAN);
    /* checked after the projection, so that q holds a point within the limits here too */
    if (!ik_check_input(t, opt, &checked)) return ik_finish(info, CCIK_IK_BAD_INPUT, 0, IK_NAN, IK_NAN, IK_NAN);
    t = &checked;
    if (pb->fkj(q, pb->geometry, st.T, st.J)) return ik_finish(info, CCIK_IK_SINGULAR_START, 0, IK_NAN, IK_NAN, IK_NAN);
    phase = ik_start(&st, pb, t, opt, q, rho0);

    while (it < opt->max_iter) {
        ccik_real step;
        ++it;
        if (ik_step(&st, pb, q) != CCIK_QP_SOLVED) { status = CCIK_IK_QP_FAILED; break; }
        step = (ccik_real)0.0;
        for (i = 0; i < st.n; ++i) if (ik_fabs(st.dq[i]) > step) step = ik_fabs(st.dq[i]);
        if (step <= (phase == 0 ? opt->posture_tol : opt->step_tol) || (phase == 0 && it > opt->posture_max_iter)) {
            if (phase == 0) { /* the posture phase ends: the task alone from here */
                phase = 1;
                st.rho = (ccik_real)0.0;
                st.cost = (ccik_real)0.5 * ik_dot(st.r, st.r, st.m);
                continue;
            }
            status = CCIK_IK_STALLED;
            break;
        }
        if (ik_trial(&st, pb, t, q)) {
            if (phase == 1 && st.pe <= opt->polish_tol * opt->tol_position &&
                !(st.oe > opt->polish_tol * opt->tol_orientation)) {
                status = CCIK_IK_CONVERGED;
                break;
            }
        } else {
            st.lam *= st.nu;
            st.nu *= (ccik_real)2.0;
            if (st.lam > st.lam_max) { status = CCIK_IK_STALLED; break; }
        }
    }
    if (st.pe <= opt->tol_position && !(st.oe > opt->tol_orientation)) status = CCIK_IK_CONVERGED;
    return ik_finish(info, status, it, st.pe, st.oe, (ccik_real)0.5 * ik_dot(st.r, st.r, st.m));
}

/* Lexicographic: the posture term may only choose among solutions of the task.  A run with the
 * posture phase that ends without convergence is followed by a task-only run (rho = 0) from the
 * same start, and the run with the smaller task cost is returned (a converged one first).  So a
 * start that the task-only solver brings to the target also succeeds with the posture term,
 * and the extra run costs only on failing starts. */
int ccik_ik_solve(const ccik_ik_problem *pb, const ccik_ik_target *t, const ccik_ik_options *opt,
                  const ccik_real *q0, ccik_real *q, ccik_ik_info *info, ccik_real *work, int *iwork) {
    ccik_ik_info first, second;
    ccik_real *saved;
    int n, status;
    status = ik_run(pb, t, opt, q0, q, &first, work, iwork, opt ? opt->posture_weight : (ccik_real)0.0);
    if (!(status == CCIK_IK_MAX_ITER || status == CCIK_IK_STALLED || status == CCIK_IK_QP_FAILED) ||
        !(opt->posture_weight > (ccik_real)0.0)) {
        if (info) *info = first;
        return status;
    }
    n = pb->n;
    saved = work + CCIK_IK_WORK_SIZE(n, pb->m_eq) - (size_t)n; /* beyond ik_run's scratch */
    memcpy(saved, q, sizeof(ccik_real) * (size_t)n);
    status = ik_run(pb, t, opt, q0, q, &second, work, iwork, (ccik_real)0.0);
    second.iterations += first.iterations;
    if (status != CCIK_IK_CONVERGED && !(second.cost < first.cost)) {
        memcpy(q, saved, sizeof(ccik_real) * (size_t)n);
        first.iterations = second.iterations;
        second = first;
    }
    if (info) *info = second;
    return second.status;
}

/* ccik_ik.c -- see ccik_ik.h.  Mirrors ccik/ik/lm.py and ccik/ik/residual.py line by line. */
#include "ccik_ik.h"

#include <math.h>
#include <string.h>

#define IK_ACCEPT_RATIO 1e-4
#define IK_LAMBDA_DOWN (1.0 / 3.0)
#define IK_LAMBDA_MIN_REL 1e-7
#define IK_LAMBDA_MAX_REL 1e16
#define IK_NEAR_PI 1e-3

size_t ccik_ik_work_size(int n, int m_eq) { return CCIK_IK_WORK_SIZE(n, m_eq); }
size_t ccik_ik_iwork_size(int n, int m_eq) { return CCIK_IK_IWORK_SIZE(n, m_eq); }

static double ik_dot(const double *a, const double *b, int n) {
    double s = 0.0;
    int i;
    for (i = 0; i < n; ++i) s += a[i] * b[i];
    return s;
}

static void ik_skew(const double v[3], double S[9]) {
    S[0] = 0.0;   S[1] = -v[2]; S[2] = v[1];
    S[3] = v[2];  S[4] = 0.0;   S[5] = -v[0];
    S[6] = -v[1]; S[7] = v[0];  S[8] = 0.0;
}

/* Rotation vector phi and angle of Re (row-major), as residual.log_so3. */
static double ik_log_so3(const double Re[9], double phi[3]) {
    double c = 0.5 * (Re[0] + Re[4] + Re[8] - 1.0);
    double v[3], s, theta, factor;
    int i;
    v[0] = 0.5 * (Re[7] - Re[5]);
    v[1] = 0.5 * (Re[2] - Re[6]);
    v[2] = 0.5 * (Re[3] - Re[1]);
    s = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    theta = atan2(s, c);
    if (c < 0.0 && s < IK_NEAR_PI) {
        double B[9], a[3], d;
        int k = 0;
        for (i = 0; i < 9; ++i) B[i] = 0.5 * (Re[i] + Re[(i % 3) * 3 + i / 3]);
        B[0] -= c; B[4] -= c; B[8] -= c;
        if (B[4] > B[0]) k = 1;
        if (B[8] > B[k * 4]) k = 2;
        d = B[k * 4] * (1.0 - c);
        d = sqrt(d > 1e-300 ? d : 1e-300);
        for (i = 0; i < 3; ++i) a[i] = B[i * 3 + k] / d;
        if (a[0] * v[0] + a[1] * v[1] + a[2] * v[2] < 0.0)
            for (i = 0; i < 3; ++i) a[i] = -a[i];
        for (i = 0; i < 3; ++i) phi[i] = theta * a[i];
        return theta;
    }
    factor = s < 1e-8 ? 1.0 + theta * theta / 6.0 : theta / s;
    for (i = 0; i < 3; ++i) phi[i] = factor * v[i];
    return theta;
}

/* M = J_l^-1(phi) = I - 1/2 [phi]x + alpha [phi]x^2 */
static void ik_inv_left_jacobian(const double phi[3], double theta, double M[9]) {
    double P[9], P2[9], alpha, sn;
    int i, j, k;
    if (theta < 1e-4) {
        alpha = 1.0 / 12.0 + theta * theta / 720.0;
    } else {
        sn = sin(theta);
        alpha = 1.0 / (theta * theta) - (1.0 + cos(theta)) / (2.0 * theta * (sn > 1e-6 ? sn : 1e-6));
    }
    ik_skew(phi, P);
    for (i = 0; i < 3; ++i)
        for (j = 0; j < 3; ++j) {
            double s = 0.0;
            for (k = 0; k < 3; ++k) s += P[i * 3 + k] * P[k * 3 + j];
            P2[i * 3 + j] = s;
        }
    for (i = 0; i < 9; ++i) M[i] = -0.5 * P[i] + alpha * P2[i];
    M[0] += 1.0; M[4] += 1.0; M[8] += 1.0;
}

/* Residual r (m rows), its Jacobian Jr (m x n, row-major), and the errors. Returns m. */
static int ik_residual(const ccik_ik_target *t, int n, const double *T, const double *J,
                    double *r, double *Jr, double *pe, double *oe) {
    double ep[3], R[9], M[9], phi[3], theta;
    int i, j, k;
    for (i = 0; i < 3; ++i) ep[i] = T[i * 4 + 3] - t->p[i];
    *pe = sqrt(ep[0] * ep[0] + ep[1] * ep[1] + ep[2] * ep[2]);
    for (i = 0; i < 3; ++i) r[i] = ep[i];
    memcpy(Jr, J, sizeof(double) * 3 * (size_t)n);
    if (t->kind == CCIK_IK_POSITION) {
        *oe = NAN;
        return 3;
    }
    for (i = 0; i < 3; ++i)
        for (j = 0; j < 3; ++j) R[i * 3 + j] = T[i * 4 + j];
    if (t->kind == CCIK_IK_POSE) {
        double Re[9];
        for (i = 0; i < 3; ++i)
            for (j = 0; j < 3; ++j) {
                double s = 0.0;
                for (k = 0; k < 3; ++k) s += R[i * 3 + k] * t->R[j * 3 + k];
                Re[i * 3 + j] = s;
            }
        theta = ik_log_so3(Re, phi);
        for (i = 0; i < 3; ++i) r[3 + i] = t->weight * phi[i];
        ik_inv_left_jacobian(phi, theta, M);
        *oe = theta;
    } else { /* POINTING */
        double z[3], cr[3], zz;
        for (i = 0; i < 3; ++i) z[i] = R[i * 3 + 2];
        for (i = 0; i < 3; ++i) r[3 + i] = t->weight * (z[i] - t->z[i]);
        ik_skew(z, M);
        for (i = 0; i < 9; ++i) M[i] = -M[i];
        cr[0] = z[1] * t->z[2] - z[2] * t->z[1];
        cr[1] = z[2] * t->z[0] - z[0] * t->z[2];
        cr[2] = z[0] * t->z[1] - z[1] * t->z[0];
        zz = z[0] * t->z[0] + z[1] * t->z[1] + z[2] * t->z[2];
        *oe = atan2(sqrt(cr[0] * cr[0] + cr[1] * cr[1] + cr[2] * cr[2]), zz);
    }
    for (i = 0; i < 3; ++i)
        for (j = 0; j < n; ++j) {
            double s = 0.0;
            for (k = 0; k < 3; ++k) s += M[i * 3 + k] * J[(size_t)(3 + k) * n + j];
            Jr[(size_t)(3 + i) * n + j] = t->weight * s;
        }
    return 6;
}

/* Remove the rounding-level residual of A q = b left by clipping (as qp.repair_equalities). */
static void ik_repair_equalities(const ccik_ik_problem *pb, double *q) {
    int k, i, n = pb->n;
    for (k = 0; k < pb->m_eq; ++k) {
        const double *a = pb->A_eq + (size_t)k * n;
        double res = ik_dot(a, q, n) - pb->b_eq[k], ares = fabs(res), aa = 0.0;
        if (res == 0.0) continue;
        for (i = 0; i < n; ++i)
            if (a[i] != 0.0 && q[i] - pb->lb[i] > ares && pb->ub[i] - q[i] > ares) aa += a[i] * a[i];
        if (aa > 0.0) {
            double f = res / aa;
            for (i = 0; i < n; ++i)
                if (a[i] != 0.0 && q[i] - pb->lb[i] > ares && pb->ub[i] - q[i] > ares) q[i] -= f * a[i];
        }
    }
}

static int ik_finish(ccik_ik_info *info, int status, int it, double pe, double oe, double cost) {
    if (info) {
        info->status = status;
        info->iterations = it;
        info->position_error = pe;
        info->orientation_error = oe;
        info->cost = cost;
    }
    return status;
}

int ccik_ik_solve(const ccik_ik_problem *pb, const ccik_ik_target *t, const ccik_ik_options *opt,
                  const double *q0, double *q, ccik_ik_info *info, double *work, int *iwork) {
    int n, meq, m, mn, i, j, k, it = 0, phase, status = CCIK_IK_MAX_ITER, rc, qmax;
    double *T, *J, *Tn, *Jn, *r, *rn, *Jr, *Jrn, *H, *g, *dq, *qn, *lo, *hi, *dr, *drn, *zeq, *qpw;
    int *active, *qpiw;
    double pe, oe, pen, oen, rho, cost, scale, lam, nu, lam_min, lam_max;
    ccik_qp_info qi;

    if (!pb || !t || !opt || !q0 || !q || !work || !iwork || !pb->lb || !pb->ub || !pb->q_rest || !pb->fkj ||
        pb->n < 1 || pb->m_eq < 0 || (pb->m_eq > 0 && (!pb->A_eq || !pb->b_eq)) || opt->max_iter < 0 ||
        t->kind < CCIK_IK_POSITION || t->kind > CCIK_IK_POINTING)
        return ik_finish(info, CCIK_IK_BAD_INPUT, 0, NAN, NAN, NAN);
    n = pb->n;
    meq = pb->m_eq;
    T = work;           J = T + 16;        Tn = J + 6 * n;     Jn = Tn + 16;
    r = Jn + 6 * n;     rn = r + 6;        Jr = rn + 6;        Jrn = Jr + 6 * n;
    H = Jrn + 6 * n;    g = H + n * n;     dq = g + n;         qn = dq + n;
    lo = qn + n;        hi = lo + n;       dr = hi + n;        drn = dr + n;
    zeq = drn + n;      qpw = zeq + meq + 4;
    active = iwork;     qpiw = iwork + n;
    qmax = ccik_qp_default_max_iter(n, meq, 0);

    /* Project q0 onto the limits: min 1/2 |q - q0|^2. */
    for (i = 0; i < n * n; ++i) H[i] = 0.0;
    for (i = 0; i < n; ++i) { H[i * n + i] = 1.0; g[i] = -q0[i]; }
    rc = ccik_qp_solve(n, meq, 0, H, g, pb->lb, pb->ub, pb->A_eq, pb->b_eq, NULL, NULL, NULL, q, &qi, qpw, qpiw, qmax);
    if (rc != CCIK_QP_SOLVED) {
        for (i = 0; i < n; ++i) q[i] = q0[i] < pb->lb[i] ? pb->lb[i] : (q0[i] > pb->ub[i] ? pb->ub[i] : q0[i]);
        return ik_finish(info, rc == CCIK_QP_BAD_INPUT ? CCIK_IK_BAD_INPUT : CCIK_IK_INFEASIBLE_LIMITS, 0, NAN, NAN, NAN);
    }
    for (i = 0; i < n; ++i) q[i] = q[i] < pb->lb[i] ? pb->lb[i] : (q[i] > pb->ub[i] ? pb->ub[i] : q[i]);
    ik_repair_equalities(pb, q);
    if (pb->fkj(q, pb->geometry, T, J)) return ik_finish(info, CCIK_IK_SINGULAR_START, 0, NAN, NAN, NAN);
    m = ik_residual(t, n, T, J, r, Jr, &pe, &oe);
    mn = m * n;
    rho = opt->posture_weight;
    phase = rho > 0.0 ? 0 : 1;
    if (phase == 1) rho = 0.0;
    for (i = 0; i < n; ++i) dr[i] = q[i] - pb->q_rest[i];
    cost = 0.5 * ik_dot(r, r, m) + 0.5 * rho * ik_dot(dr, dr, n);
    /* H <- Jr^T Jr (full, symmetric) */
#define JTJ()                                                              \
    for (i = 0; i < n; ++i)                                                \
        for (j = 0; j <= i; ++j) {                                         \
            double s_ = 0.0;                                               \
            for (k = 0; k < m; ++k) s_ += Jr[k * n + i] * Jr[k * n + j];   \
            H[i * n + j] = s_;                                             \
            H[j * n + i] = s_;                                             \
        }
    JTJ();
    scale = 0.0;
    for (i = 0; i < n; ++i) if (H[i * n + i] > scale) scale = H[i * n + i];
    if (scale < 1e-12) scale = 1e-12;
    lam = opt->lambda0 * scale;
    nu = 2.0;
    lam_min = IK_LAMBDA_MIN_REL * scale;
    lam_max = IK_LAMBDA_MAX_REL * scale;
    (void)active;

    while (it < opt->max_iter) {
        double step, pred, Jdq_sq, ratio, cost_new;
        int accepted = 0;
        ++it;
        /* H = Jr^T Jr + (lam + rho) I is rebuilt from Jr each time (H is overwritten by nothing
         * else, but the diagonal shift changes). */
        JTJ();
        for (i = 0; i < n; ++i) {
            H[i * n + i] += lam + rho;
            g[i] = rho * dr[i];
            for (k = 0; k < m; ++k) g[i] += Jr[k * n + i] * r[k];
            lo[i] = pb->lb[i] - q[i];
            hi[i] = pb->ub[i] - q[i];
        }
        for (k = 0; k < meq; ++k) /* A dq = b - A q: ~0, removes rounding drift of the sums */
            zeq[k] = pb->b_eq[k] - ik_dot(pb->A_eq + (size_t)k * n, q, n);
        /* Cold start: a warm start from the previous active set would save a few QP steps, but
         * ccik_qp_solve_ex's warm start can return a non-optimal point when a warm-started
         * bound should be released (reported; reproducer in the IK notes). */
        rc = ccik_qp_solve(n, meq, 0, H, g, lo, hi, pb->A_eq, zeq, NULL, NULL, NULL, dq, &qi, qpw, qpiw, qmax);
        if (rc != CCIK_QP_SOLVED) { status = CCIK_IK_QP_FAILED; break; }
        step = 0.0;
        for (i = 0; i < n; ++i) if (fabs(dq[i]) > step) step = fabs(dq[i]);
        if (step <= (phase == 0 ? opt->posture_tol : opt->step_tol) || (phase == 0 && it > opt->posture_max_iter)) {
            if (phase == 0) {
                phase = 1;
                rho = 0.0;
                cost = 0.5 * ik_dot(r, r, m);
                continue;
            }
            status = CCIK_IK_STALLED;
            break;
        }
        Jdq_sq = 0.0;
        for (k = 0; k < m; ++k) {
            double s = 0.0;
            for (i = 0; i < n; ++i) s += Jr[k * n + i] * dq[i];
            Jdq_sq += s * s;
        }
        pred = -(ik_dot(g, dq, n) + 0.5 * Jdq_sq + 0.5 * rho * ik_dot(dq, dq, n));
        for (i = 0; i < n; ++i) {
            double v = q[i] + dq[i];
            v = v > pb->lb[i] ? v : pb->lb[i];
            qn[i] = v < pb->ub[i] ? v : pb->ub[i];
        }
        ik_repair_equalities(pb, qn);
        if (pb->fkj(qn, pb->geometry, Tn, Jn) == 0) {
            ik_residual(t, n, Tn, Jn, rn, Jrn, &pen, &oen);
            for (i = 0; i < n; ++i) drn[i] = qn[i] - pb->q_rest[i];
            cost_new = 0.5 * ik_dot(rn, rn, m) + 0.5 * rho * ik_dot(drn, drn, n);
            if (pred > 0.0) {
                ratio = (cost - cost_new) / pred;
                if (ratio > IK_ACCEPT_RATIO) {
                    double f = 2.0 * ratio - 1.0;
                    accepted = 1;
                    memcpy(q, qn, sizeof(double) * (size_t)n);
                    memcpy(r, rn, sizeof(double) * (size_t)m);
                    memcpy(Jr, Jrn, sizeof(double) * (size_t)mn);
                    memcpy(dr, drn, sizeof(double) * (size_t)n);
                    pe = pen;
                    oe = oen;
                    cost = cost_new;
                    f = 1.0 - f * f * f;
                    lam *= f > IK_LAMBDA_DOWN ? f : IK_LAMBDA_DOWN;
                    if (lam < lam_min) lam = lam_min;
                    nu = 2.0;
                    if (phase == 1 && pe <= opt->polish_tol * opt->tol_position &&
                        !(oe > opt->polish_tol * opt->tol_orientation)) {
                        status = CCIK_IK_CONVERGED;
                        break;
                    }
                }
            }
        }
        if (!accepted) {
            lam *= nu;
            nu *= 2.0;
            if (lam > lam_max) { status = CCIK_IK_STALLED; break; }
        }
    }
#undef JTJ
    if (pe <= opt->tol_position && !(oe > opt->tol_orientation)) status = CCIK_IK_CONVERGED;
    return ik_finish(info, status, it, pe, oe, 0.5 * ik_dot(r, r, m));
}

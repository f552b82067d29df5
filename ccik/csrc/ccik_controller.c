/*
 * ccik_controller.c -- the QP resolved-rate controller step (see ccik_controller.h).
 * Mirrors ccik/control/formulation.py (build_qp), limits.py (delta_bounds, sum_targets,
 * project) and reference.py (so3_log) operation by operation.
 */
#include <math.h>
#include <stddef.h>

#include "ccik_controller.h"

#define NQ CCIK_NQ
#define IS_FLOAT_ (sizeof(ccik_real) == sizeof(float))

static ccik_real r_sqrt(ccik_real x) { return IS_FLOAT_ ? (ccik_real)sqrtf((float)x) : (ccik_real)sqrt((double)x); }
static ccik_real r_atan2(ccik_real y, ccik_real x)
{
    return IS_FLOAT_ ? (ccik_real)atan2f((float)y, (float)x) : (ccik_real)atan2((double)y, (double)x);
}
static int r_finite(ccik_real x) { return x - x == 0; }
static ccik_real r_max(ccik_real a, ccik_real b) { return a > b ? a : b; } /* like np.maximum w/o NaN */
static ccik_real r_min(ccik_real a, ccik_real b) { return a < b ? a : b; }

static int config_ok(const ccik_controller_config *k);

void ccik_controller_set_rate_limits(ccik_controller_config *cfg)
{
    int i;
    for (i = 0; i < NQ; ++i) {
        ccik_real lo = -(ccik_real)INFINITY, hi = (ccik_real)INFINITY;
        if (r_finite(ccik_length_rate[i])) {
            lo = r_max(lo, -(ccik_length_rate[i] * cfg->dt));
            hi = r_min(hi, ccik_length_rate[i] * cfg->dt);
        }
        if (ccik_length_per_pressure[i] > 0 && r_finite(ccik_pressure_rate[i])) {
            ccik_real step = ccik_pressure_rate[i] * cfg->dt;
            lo = r_max(lo, -ccik_length_per_pressure[i] * step);
            hi = r_min(hi, ccik_length_per_pressure[i] * step);
        }
        cfg->rate_lo[i] = lo;
        cfg->rate_hi[i] = hi;
    }
}

int ccik_controller_init(ccik_controller *c, ccik_real dt)
{
    int i;
    if (c == NULL || !(dt > 0) || !r_finite(dt)) return CCIK_CTRL_BAD_INPUT;
    c->cfg.dt = dt;
    c->cfg.gain = CCIK_CTRL_DEFAULT_GAIN_DT / dt;
    c->cfg.orientation_gain = CCIK_CTRL_DEFAULT_ORIENTATION_GAIN_DT / dt;
    c->cfg.position_weight = CCIK_CTRL_DEFAULT_POSITION_WEIGHT;
    c->cfg.orientation_weight = CCIK_CTRL_DEFAULT_ORIENTATION_WEIGHT;
    c->cfg.damping = CCIK_CTRL_DEFAULT_DAMPING;
    c->cfg.rest_weight = CCIK_CTRL_DEFAULT_REST_WEIGHT;
    c->cfg.max_iter = 0;
    for (i = 0; i < NQ; ++i) {
        c->cfg.q_rest[i] = ccik_rest_lengths[i];
        c->cfg.q_lo[i] = ccik_length_min[i];
        c->cfg.q_hi[i] = ccik_length_max[i];
        c->active[i] = CCIK_QP_INACTIVE;
    }
    ccik_controller_set_rate_limits(&c->cfg);
    c->warm = 0;
    /* a dt so small that K_p = K_p dt / dt overflows */
    return config_ok(&c->cfg) ? CCIK_CTRL_SOLVED : CCIK_CTRL_BAD_INPUT;
}

static int config_ok(const ccik_controller_config *k)
{
    int i;
    if (!(k->dt > 0) || !r_finite(k->dt)) return 0;
    if (!(k->gain >= 0) || !(k->orientation_gain >= 0) || !(k->position_weight > 0) ||
        !(k->orientation_weight > 0) || !(k->damping >= 0) || !(k->rest_weight >= 0))
        return 0;
    if (!r_finite(k->gain + k->orientation_gain + k->position_weight + k->orientation_weight + k->damping +
                  k->rest_weight) || !(k->damping + k->rest_weight > 0))
        return 0;
    for (i = 0; i < NQ; ++i) {
        if (!r_finite(k->q_rest[i]) || k->q_lo[i] != k->q_lo[i] || k->q_hi[i] != k->q_hi[i] ||
            !(k->q_lo[i] <= k->q_hi[i]) || !(k->rate_lo[i] <= 0) || !(k->rate_hi[i] >= 0))
            return 0;
    }
    return 1;
}

/* R^T R = I to 1e-6 and det R > 0, the rule of ccik.control.Reference. */
static int is_rotation(const ccik_real R[9])
{
    int i, j, k;
    for (i = 0; i < 3; ++i)
        for (j = 0; j < 3; ++j) {
            ccik_real s = 0;
            for (k = 0; k < 3; ++k) s += R[k * 3 + i] * R[k * 3 + j];
            s -= (i == j) ? 1 : 0;
            if (!(s <= (ccik_real)1e-6 && s >= -(ccik_real)1e-6)) return 0;
        }
    return R[0] * (R[4] * R[8] - R[5] * R[7]) - R[1] * (R[3] * R[8] - R[5] * R[6]) +
           R[2] * (R[3] * R[7] - R[4] * R[6]) > 0;
}

static int reference_ok(const ccik_reference *r)
{
    int i;
    for (i = 0; i < 3; ++i)
        if (!r_finite(r->position[i]) || !r_finite(r->velocity[i])) return 0;
    if (!r->has_orientation) return 1;
    for (i = 0; i < 9; ++i)
        if (!r_finite(r->orientation[i])) return 0;
    for (i = 0; i < 3; ++i)
        if (!r_finite(r->angular_velocity[i])) return 0;
    return is_rotation(r->orientation);
}

/* Rotation vector w with exp([w]x) = M, |w| in [0, pi] (ccik.control.reference.so3_log). */
static void so3_log(const ccik_real M[9], ccik_real w[3])
{
    ccik_real s[3], c, sn, th, B[9], a[3], na, f;
    int i, k;
    s[0] = (ccik_real)0.5 * (M[7] - M[5]);
    s[1] = (ccik_real)0.5 * (M[2] - M[6]);
    s[2] = (ccik_real)0.5 * (M[3] - M[1]);
    c = (ccik_real)0.5 * (M[0] + M[4] + M[8] - (ccik_real)1.0);
    sn = r_sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2]);
    th = r_atan2(sn, c);
    if (c > (ccik_real)-0.99) {
        f = sn > (ccik_real)1e-300 ? th / sn : (ccik_real)1;
        for (i = 0; i < 3; ++i) w[i] = s[i] * f;
        return;
    }
    for (i = 0; i < 3; ++i)
        for (k = 0; k < 3; ++k) B[3 * i + k] = (ccik_real)0.5 * (M[3 * i + k] + M[3 * k + i]) - (i == k ? c : 0);
    k = 0;
    for (i = 1; i < 3; ++i)
        if (B[4 * i] > B[4 * k]) k = i;
    f = r_sqrt(r_max(B[4 * k], (ccik_real)1e-300));
    for (i = 0; i < 3; ++i) a[i] = B[3 * i + k] / f;
    if (a[0] * s[0] + a[1] * s[1] + a[2] * s[2] < 0)
        for (i = 0; i < 3; ++i) a[i] = -a[i];
    na = r_sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
    for (i = 0; i < 3; ++i) w[i] = th * a[i] / na;
}

static ccik_real clip(ccik_real x, ccik_real lo, ccik_real hi) { return r_min(r_max(x, lo), hi); }

static ccik_real group_sum(const ccik_real *x, const ccik_real *lo, const ccik_real *hi, ccik_real nu)
{
    return (clip(x[0] - nu, lo[0], hi[0]) + clip(x[1] - nu, lo[1], hi[1])) + clip(x[2] - nu, lo[2], hi[2]);
}

/* Projection of the 3 entries x of one section onto {lo <= y <= hi, sum y = t}, written to out
 * (ccik.control.limits.project, one group): exact breakpoint search, no iteration. */
static void project_group(const ccik_real *x, const ccik_real *lo, const ccik_real *hi, ccik_real t, ccik_real *out)
{
    ccik_real knots[6], vals[6], nu, r, y[3], tmp;
    int m = 0, i, j, n;
    if (group_sum(x, lo, hi, 0) == t) return; /* `out` already holds clip(x) */
    for (i = 0; i < 3; ++i) {
        knots[m++] = x[i] - hi[i];
        knots[m++] = x[i] - lo[i];
    }
    for (i = 1; i < m; ++i) /* insertion sort, then unique */
        for (j = i; j > 0 && knots[j - 1] > knots[j]; --j) {
            tmp = knots[j];
            knots[j] = knots[j - 1];
            knots[j - 1] = tmp;
        }
    n = 1;
    for (i = 1; i < m; ++i)
        if (knots[i] != knots[n - 1]) knots[n++] = knots[i];
    for (i = 0; i < n; ++i) vals[i] = group_sum(x, lo, hi, knots[i]);
    if (t >= vals[0]) {
        nu = knots[0];
    } else if (t <= vals[n - 1]) {
        nu = knots[n - 1];
    } else {
        for (j = 1; j < n && !(vals[j] < t); ++j) {
        }
        nu = knots[j - 1] + (vals[j - 1] - t) * (knots[j] - knots[j - 1]) / (vals[j - 1] - vals[j]);
    }
    for (i = 0; i < 3; ++i) y[i] = clip(x[i] - nu, lo[i], hi[i]);
    r = t - ((y[0] + y[1]) + y[2]);
    for (i = 0; i < 3; ++i)
        if (y[i] + r > lo[i] && y[i] + r < hi[i]) {
            y[i] += r;
            break;
        }
    for (i = 0; i < 3; ++i) out[i] = y[i];
}

int ccik_controller_step(ccik_controller *c, const ccik_real q[CCIK_NQ], const ccik_reference *ref,
                         ccik_real q_next[CCIK_NQ], ccik_controller_result *res)
{
    ccik_controller_result local;
    ccik_controller_config *k;
    ccik_real T[16], J[6 * NQ], WJ[6 * NQ], v[6], w6[6], e[6], Rt[9], M[9], t_sum[CCIK_N_SECTIONS];
    ccik_real dq0[NQ];
    ccik_qp_info info;
    int i, j, r, rows, rc, status, m_eq = 0, model_ok;

    if (c == NULL || q == NULL || ref == NULL || q_next == NULL) return CCIK_CTRL_BAD_INPUT;
    k = &c->cfg;
    for (i = 0; i < NQ; ++i)
        if (!(q[i] > 0) || !r_finite(q[i])) return CCIK_CTRL_BAD_INPUT;
    if (!reference_ok(ref) || !config_ok(k)) return CCIK_CTRL_BAD_INPUT;
    if (res == NULL) res = &local;

    /* Box on dq (LimitSet.delta_bounds) and sum targets (LimitSet.sum_targets). */
    for (i = 0; i < NQ; ++i) {
        c->lo[i] = r_min(r_max(k->q_lo[i] - q[i], k->rate_lo[i]), k->rate_hi[i]);
        c->hi[i] = r_min(r_max(k->q_hi[i] - q[i], k->rate_lo[i]), k->rate_hi[i]);
    }
    for (j = 0; j < CCIK_N_SECTIONS; ++j) {
        const int b = 3 * j;
        t_sum[j] = 0;
        if (!ccik_inextensible[j]) continue;
        t_sum[j] = clip((ccik_real)3.0 * ccik_rest_lengths[b] - ((q[b] + q[b + 1]) + q[b + 2]),
                        (c->lo[b] + c->lo[b + 1]) + c->lo[b + 2], (c->hi[b] + c->hi[b + 1]) + c->hi[b + 2]);
        for (i = 0; i < NQ; ++i) c->A_eq[m_eq * NQ + i] = (i >= b && i < b + 3) ? (ccik_real)1 : (ccik_real)0;
        c->b_eq[m_eq++] = t_sum[j];
    }

    rc = ccik_fk_jacobian(q, T, J);
    model_ok = rc == 0;
    rows = ref->has_orientation ? 6 : 3;
    res->iterations = 0;
    res->qp_status = CCIK_QP_BAD_INPUT;
    if (model_ok) {
        /* Task error and desired velocity (formulation.task_error, build_qp). */
        for (i = 0; i < 3; ++i) e[i] = ref->position[i] - T[4 * i + 3];
        for (i = 0; i < 3; ++i) {
            v[i] = ref->velocity[i] + k->gain * e[i];
            w6[i] = k->position_weight;
        }
        if (ref->has_orientation) {
            for (i = 0; i < 3; ++i) /* Rt = R^T */
                for (j = 0; j < 3; ++j) Rt[3 * i + j] = T[4 * j + i];
            for (i = 0; i < 3; ++i) /* M = R_ref R^T */
                for (j = 0; j < 3; ++j)
                    M[3 * i + j] = (ref->orientation[3 * i] * Rt[j] + ref->orientation[3 * i + 1] * Rt[3 + j]) +
                                   ref->orientation[3 * i + 2] * Rt[6 + j];
            so3_log(M, e + 3);
            for (i = 0; i < 3; ++i) {
                v[3 + i] = ref->angular_velocity[i] + k->orientation_gain * e[3 + i];
                w6[3 + i] = k->orientation_weight;
            }
        }
        /* H = J_t^T W J_t + (lambda + mu) I (lower triangle), g = -dt J_t^T W v + mu (q - q_rest). */
        for (r = 0; r < rows; ++r)
            for (i = 0; i < NQ; ++i) WJ[r * NQ + i] = w6[r] * J[r * NQ + i];
        for (i = 0; i < NQ; ++i) {
            ccik_real gi = 0;
            for (j = 0; j <= i; ++j) {
                ccik_real h = 0;
                for (r = 0; r < rows; ++r) h += J[r * NQ + i] * WJ[r * NQ + j];
                c->H[i * NQ + j] = h;
            }
            c->H[i * NQ + i] += k->damping + k->rest_weight;
            for (r = 0; r < rows; ++r) gi += WJ[r * NQ + i] * v[r];
            c->g[i] = -k->dt * gi + k->rest_weight * (q[i] - k->q_rest[i]);
        }
        res->qp_status = ccik_qp_solve_ex(NQ, m_eq, 0, c->H, c->g, c->lo, c->hi, m_eq ? c->A_eq : NULL,
                                          m_eq ? c->b_eq : NULL, NULL, NULL, NULL, dq0, &info, c->work,
                                          c->iwork, k->max_iter, NULL, c->active, c->warm);
        res->iterations = info.iter;
        c->warm = res->qp_status == CCIK_QP_SOLVED;
    }
    if (!model_ok) {
        status = CCIK_CTRL_MODEL_ERROR;
        for (i = 0; i < 6; ++i) e[i] = (ccik_real)NAN;
    } else if (res->qp_status == CCIK_QP_SOLVED) {
        status = CCIK_CTRL_SOLVED;
    } else if (res->qp_status == CCIK_QP_MAX_ITER) {
        status = CCIK_CTRL_MAX_ITER;
    } else {
        status = res->qp_status == CCIK_QP_INFEASIBLE ? CCIK_CTRL_INFEASIBLE : CCIK_CTRL_QP_ERROR;
    }
    if (status != CCIK_CTRL_SOLVED && status != CCIK_CTRL_MAX_ITER)
        for (i = 0; i < NQ; ++i) dq0[i] = 0; /* hold; the projection moves an outside start back */
    for (i = 0; i < NQ; ++i) {
        if (!r_finite(dq0[i])) dq0[i] = 0;
        res->dq[i] = clip(dq0[i], c->lo[i], c->hi[i]);
    }
    for (j = 0; j < CCIK_N_SECTIONS; ++j)
        if (ccik_inextensible[j]) project_group(dq0 + 3 * j, c->lo + 3 * j, c->hi + 3 * j, t_sum[j], res->dq + 3 * j);
    for (i = 0; i < NQ; ++i) q_next[i] = q[i] + res->dq[i];
    ccik_pressures_from_lengths(q_next, res->pressures);
    for (i = 0; i < 6; ++i) res->error[i] = i < rows ? e[i] : (ccik_real)NAN;
    res->position_error = r_sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]);
    res->orientation_error = rows == 6 ? r_sqrt(e[3] * e[3] + e[4] * e[4] + e[5] * e[5]) : (ccik_real)NAN;
    res->status = status;
    return status;
}

size_t ccik_controller_sizeof(void) { return sizeof(ccik_controller); }

/*
 * ccik_controller.c -- the QP resolved-rate controller step (see ccik_controller.h): the
 * generated FK and Jacobian, then ccik_rr_step (ccik_rr.c), the step the Python controller runs.
 */
#include <math.h>
#include <stddef.h>

#include "ccik_controller.h"

/* The robot-independent step, ccik_rr_step, is in ccik_rr.c: a folder builds with
 * `cc -I. *.c -lm` (every .c file is compiled once, none includes another). */

#define NQ CCIK_NQ
#define IS_FLOAT_ (sizeof(ccik_real) == sizeof(float))

static ccik_real r_sqrt(ccik_real x) { return IS_FLOAT_ ? (ccik_real)sqrtf((float)x) : (ccik_real)sqrt((double)x); }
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
        if (ccik_length_per_pressure[i] != 0 && r_finite(ccik_pressure_rate[i])) {
            /* |dl| <= |gain| dp_max dt: a contracting muscle (gain < 0) has the same box */
            ccik_real g = ccik_length_per_pressure[i] > 0 ? ccik_length_per_pressure[i] : -ccik_length_per_pressure[i];
            ccik_real step = ccik_pressure_rate[i] * cfg->dt;
            lo = r_max(lo, -g * step);
            hi = r_min(hi, g * step);
        }
        cfg->rate_lo[i] = lo;
        cfg->rate_hi[i] = hi;
    }
    for (i = 0; i < NQ; ++i) { /* ResolvedRateController.scale: the same rule */
        ccik_real half = r_min(cfg->rate_hi[i], -cfg->rate_lo[i]), span = cfg->q_hi[i] - cfg->q_lo[i], sc;
        ccik_real cap = r_finite(span) ? span : (ccik_real)1;
        sc = r_finite(half) ? half : cap;
        if (!(sc > 0)) sc = 1;
        cap = r_max(cap, (ccik_real)1e-9);
        cfg->scale[i] = r_min(r_max(sc, (ccik_real)1e-9), cap);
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
    c->cfg.secondary = CCIK_RR_LEXICOGRAPHIC;
    c->cfg.posture_gain = CCIK_CTRL_DEFAULT_POSTURE_GAIN;
    for (i = 0; i < NQ; ++i) {
        c->cfg.q_rest[i] = ccik_rest_lengths[i];
        c->cfg.q_lo[i] = ccik_length_min[i];
        c->cfg.q_hi[i] = ccik_length_max[i];
    }
    ccik_controller_set_rate_limits(&c->cfg);
    c->n_groups = 0;
    c->group_ptr[0] = 0;
    for (i = 0; i < CCIK_N_SECTIONS && CCIK_N_SUM_GROUPS > 0; ++i) { /* general rows: none of these */
        int k;
        if (!ccik_inextensible[i]) continue;
        for (k = 0; k < 3; ++k) c->group_idx[c->group_ptr[c->n_groups] + k] = 3 * i + k;
        c->group_rhs[c->n_groups] = (ccik_real)3.0 * ccik_rest_lengths[3 * i];
        c->group_ptr[c->n_groups + 1] = c->group_ptr[c->n_groups] + 3;
        c->n_groups++;
    }
    for (i = 0; i < (int)CCIK_CONTROLLER_IWORK_SIZE; ++i) c->iwork[i] = 0;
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
            !(k->q_lo[i] <= k->q_hi[i]) || !(k->rate_lo[i] <= 0) || !(k->rate_hi[i] >= 0) ||
            !(k->scale[i] > 0) || !r_finite(k->scale[i]))
            return 0;
    }
    if (k->secondary < CCIK_RR_LEXICOGRAPHIC || k->secondary > CCIK_RR_WEIGHTED) return 0;
    if (!(k->posture_gain >= 0) || !(k->posture_gain * k->dt <= (ccik_real)1.000001)) return 0;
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
            if (!(s <= (ccik_real)0.05 && s >= -(ccik_real)0.05)) return 0; /* ROTATION_TOL, as solve_ik */
        }
    return R[0] * (R[4] * R[8] - R[5] * R[7]) - R[1] * (R[3] * R[8] - R[5] * R[6]) +
           R[2] * (R[3] * R[7] - R[4] * R[6]) > 0;
}

/* The nearest rotation (orthogonal polar factor) of R (row-major, a rotation to within 0.05):
 * Newton-Schulz, R <- R (3I - R^T R) / 2, quadratic: 0.05 -> ~1e-20 in 5 steps (as Python's
 * nearest_rotation, which re-orthonormalises Godage's slightly non-orthogonal poses). */
static void orthonormalise(ccik_real R[9])
{
    int it, i, j, k;
    for (it = 0; it < 6; ++it) {
        ccik_real M[9], N[9];
        for (i = 0; i < 3; ++i)
            for (j = 0; j < 3; ++j) {
                ccik_real v = 0;
                for (k = 0; k < 3; ++k) v += R[k * 3 + i] * R[k * 3 + j];
                M[i * 3 + j] = ((i == j) ? 3 : 0) - v;
            }
        for (i = 0; i < 3; ++i)
            for (j = 0; j < 3; ++j) {
                ccik_real v = 0;
                for (k = 0; k < 3; ++k) v += R[i * 3 + k] * M[k * 3 + j];
                N[i * 3 + j] = (ccik_real)0.5 * v;
            }
        for (i = 0; i < 9; ++i) R[i] = N[i];
    }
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

int ccik_controller_step(ccik_controller *c, const ccik_real q[CCIK_NQ], const ccik_reference *ref,
                         ccik_real q_next[CCIK_NQ], ccik_controller_result *res)
{
    ccik_controller_result local;
    ccik_controller_config *k;
    ccik_rr_problem pb;
    ccik_real T[16], J[6 * NQ], r18[18], e[6];
    int i, rc, st, status, rows;

    if (c == NULL || q == NULL || ref == NULL || q_next == NULL) return CCIK_CTRL_BAD_INPUT;
    k = &c->cfg;
    for (i = 0; i < NQ; ++i)
        if (!(q[i] > 0) || !r_finite(q[i])) return CCIK_CTRL_BAD_INPUT;
    if (!reference_ok(ref) || !config_ok(k)) return CCIK_CTRL_BAD_INPUT;
    if (res == NULL) res = &local;
    pb.n = NQ;
    pb.n_groups = c->n_groups;
    pb.group_ptr = c->group_ptr;
    pb.group_idx = c->group_idx;
    pb.group_rhs = c->group_rhs;
#if CCIK_N_EQ_ROWS > 0
    pb.m_rows = CCIK_N_EQ_ROWS; /* the robot's equality rows, lower = upper */
    pb.C = ccik_eq_rows;
    pb.c_lo = pb.c_hi = ccik_eq_rhs;
#else
    pb.m_rows = 0;
    pb.C = pb.c_lo = pb.c_hi = NULL;
#endif
    pb.dt = k->dt;
    pb.gain = k->gain;
    pb.orientation_gain = k->orientation_gain;
    pb.position_weight = k->position_weight;
    pb.orientation_weight = k->orientation_weight;
    pb.damping = k->damping;
    pb.rest_weight = k->rest_weight;
    pb.q_rest = k->q_rest;
    pb.q_lo = k->q_lo;
    pb.q_hi = k->q_hi;
    pb.rate_lo = k->rate_lo;
    pb.rate_hi = k->rate_hi;
    pb.scale = k->scale;
    pb.max_iter = k->max_iter;
    pb.secondary = k->secondary;
    pb.posture_gain = k->posture_gain;
    rows = ref->has_orientation ? 6 : 3;
    for (i = 0; i < 3; ++i) {
        r18[i] = ref->position[i];
        r18[3 + i] = ref->velocity[i];
        r18[15 + i] = ref->has_orientation ? ref->angular_velocity[i] : 0;
    }
    for (i = 0; i < 9; ++i) r18[6 + i] = ref->has_orientation ? ref->orientation[i] : (i % 4 == 0);
    if (ref->has_orientation) orthonormalise(r18 + 6);
    res->iterations = 0;
    res->flags = 0;
    rc = ccik_fk_jacobian(q, T, J);
    if (rc != 0) {
        ccik_rr_hold(&pb, c->work, q, res->dq, &res->flags);
        for (i = 0; i < 6; ++i) e[i] = (ccik_real)NAN;
        st = CCIK_RR_QP_ERROR;
        status = CCIK_CTRL_MODEL_ERROR;
    } else {
        st = ccik_rr_step(&pb, c->work, c->iwork, q, T, J, r18, ref->has_orientation, res->dq, e, &res->flags,
                          &res->iterations);
        status = st == CCIK_RR_SOLVED ? CCIK_CTRL_SOLVED : st == CCIK_RR_MAX_ITER ? CCIK_CTRL_MAX_ITER
               : st == CCIK_RR_INFEASIBLE ? CCIK_CTRL_INFEASIBLE : CCIK_CTRL_QP_ERROR;
        if (status == CCIK_CTRL_SOLVED && (res->flags & CCIK_RR_OUTSIDE)) status = CCIK_CTRL_RECOVERING;
    }
    res->qp_status = st;
    for (i = 0; i < NQ; ++i) q_next[i] = q[i] + res->dq[i];
    ccik_pressures_from_lengths(q_next, res->pressures);
    for (i = 0; i < 6; ++i) res->error[i] = i < rows ? e[i] : (ccik_real)NAN;
    res->position_error = r_sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]);
    res->orientation_error = rows == 6 ? r_sqrt(e[3] * e[3] + e[4] * e[4] + e[5] * e[5]) : (ccik_real)NAN;
    res->status = status;
    return status;
}

size_t ccik_controller_sizeof(void) { return sizeof(ccik_controller); }

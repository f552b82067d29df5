/*
 * ccik_batch.c -- batch inverse kinematics: ccik_ik_solve over many targets in one C call.
 *
 * For each target k (0 <= k < n_targets) this runs exactly the restart loop of ccik/ik/solve.py:
 * the first start is q0[k] (or q_rest[k]); start j >= 1 is starts[j-1] (the caller draws them from
 * numpy.random.default_rng(seed), the same for every target, as solve_ik does for each call); run j
 * uses the orientation weight weights[j]; runs are ranked by the cost at the nominal weight; the loop
 * stops at the first converged run, or at a run whose status is INFEASIBLE_LIMITS or BAD_INPUT.
 * The per-run solver is passed in (normally &ccik_ik_solve of the library that also serves single
 * calls), so a batch is bit for bit the same as one call per target.
 *
 * UNITS: SI (m, rad, s).  Arrays are row-major.  No allocation: the caller gives `work` and `iwork`
 * of ccik_ik_work_size / ccik_ik_iwork_size; concurrent calls with separate workspaces are safe.
 *
 * WALL TIME: like solve_ik, no new start after time_limit seconds per target (POSIX
 * clock_gettime(CLOCK_MONOTONIC)); the work per target is bounded by n_starts * opt->max_iter
 * iterations in any case.
 */
#define _POSIX_C_SOURCE 199309L
#include "ccik_batch.h"

#include <math.h>
#include <string.h>
#include <time.h>

static double now_s(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* The same formula as _nominal_cost in ccik/ik/solve.py. */
static double nominal_cost(int kind, double pe, double oe, double weight) {
    double rot;
    if (kind == CCIK_IK_POSITION) return 0.5 * pe * pe;
    rot = kind == CCIK_IK_POSE ? oe : 2.0 * sin(0.5 * oe);
    return 0.5 * (pe * pe + pow(weight * rot, 2.0));
}

/* Solves targets [begin, end) of `tg` into `out`.  `qrun` is n doubles of scratch.  Returns the
 * number of converged targets. */
long ccik_batch_ik_solve(ccik_ik_solve_fn solve, const ccik_ik_problem *pb, const ccik_batch_targets *tg,
                         const ccik_ik_options *opt, long begin, long end, const ccik_batch_results *out,
                         double *work, int *iwork, double *qrun) {
    ccik_ik_problem local = *pb;
    ccik_ik_target target;
    ccik_ik_info info;
    const int n = pb->n;
    const int timed = tg->time_limit > 0.0 && isfinite(tg->time_limit);
    long k, converged = 0;
    memset(&target, 0, sizeof target);
    target.kind = tg->kind;
    for (k = begin; k < end; ++k) {
        double *qk = out->q + k * n;
        const double *first = tg->q0 ? tg->q0 + k * tg->q0_stride : tg->q_rest + k * tg->q_rest_stride;
        double best_cost = NAN, best_pe = NAN, best_oe = NAN, deadline = 0.0;
        int j, best_status = -1, iterations = 0, attempts = 0, singular = 0, limited = 0;
        local.q_rest = tg->q_rest + k * tg->q_rest_stride;
        memcpy(target.p, tg->p + 3 * k, 3 * sizeof(double));
        memset(target.R, 0, sizeof target.R);
        if (tg->R) memcpy(target.R, tg->R + 9 * k, 9 * sizeof(double));
        else target.R[0] = target.R[4] = target.R[8] = 1.0;
        memset(target.z, 0, sizeof target.z);
        if (tg->z) memcpy(target.z, tg->z + 3 * k, 3 * sizeof(double));
        if (timed) deadline = now_s() + tg->time_limit;
        for (j = 0; j < tg->n_starts; ++j) {
            const double *start = j == 0 ? first : tg->starts + (size_t)(j - 1) * n;
            double cost;
            int st, stop;
            if (j > 0 && timed && now_s() > deadline) { limited = 1; break; }
            target.weight = tg->weights[j];
            st = solve(&local, &target, opt, start, qrun, &info, work, iwork);
            cost = nominal_cost(tg->kind, info.position_error, info.orientation_error, tg->nominal_weight);
            attempts = j + 1;
            iterations += info.iterations;
            if (st == CCIK_IK_SINGULAR_START) ++singular;
            stop = st == CCIK_IK_INFEASIBLE_LIMITS || st == CCIK_IK_BAD_INPUT || st == CCIK_IK_CONVERGED;
            if (stop || best_status < 0 || (!isnan(cost) && (isnan(best_cost) || cost < best_cost))) {
                best_status = st; best_cost = cost;
                best_pe = info.position_error; best_oe = info.orientation_error;
                memcpy(qk, qrun, (size_t)n * sizeof(double));
            }
            if (stop) break;
        }
        out->status[k] = best_status;
        out->iterations[k] = iterations;
        out->attempts[k] = attempts;
        out->singular[k] = singular;
        out->time_limited[k] = limited;
        out->position_error[k] = best_pe;
        out->orientation_error[k] = best_oe;
        if (best_status == CCIK_IK_CONVERGED) ++converged;
    }
    return converged;
}

/*
 * ccik_rr.h -- the generated C controller's QP step (ccik_controller_step, ccik_controller.c,
 * evaluates the generated FK and Jacobian, then calls ccik_rr_step with the robot's tables),
 * robot-independent, float or double. It is the default ccik.control.ResolvedRateController's
 * two stages (tip, then posture; ccik/control/assemble.py states them for Python) written for
 * firmware; ccik's tests keep the two within 1e-9 m per step.
 *
 * The step, with n actuators, s the per-actuator scale (u = dq / s), m = 3 (position) or 6
 * (pose) task rows, Js = diag(sqrt w) J_t diag(s), a = sqrt(w) o (dt v*):
 *   box     lo = clip(q_lo - q, rate_lo, rate_hi), hi = clip(q_hi - q, rate_lo, rate_hi)
 *   sums    sum_{i in G_j} dq_i = t_j = clip(b_j - sum q, sum lo, sum hi)   (disjoint groups)
 *   rows    c_lo - C q <= C dq <= c_hi - C q                                 (user rows)
 *   task    (stage 1)  min 1/2 |Js u - a|^2 + 1/2 lambda |s o u|^2            over the limits
 *   posture (stage 2, secondary = LEXICOGRAPHIC, mu > 0), a = K_r dt
 *                      min 1/2 mu |s o u + a (q - q_rest)|^2 + 1/2 lambda |s o u|^2
 *                      s.t. Js u = Js u1 (the task motion of stage 1 kept exactly) and the limits
 *   (NULLSPACE: one QP, stage 1 plus 1/2 mu |N (dq + a (q - q_rest))|^2, N = I - J_t^+ J_t;
 *    WEIGHTED: one QP, stage 1 plus 1/2 mu |q + dq - q_rest|^2 -- biased wherever q is far from q_rest.)
 * Each QP's cost is divided by its largest diagonal entry (and gets 1e-12 on the diagonal if it
 * has no Tikhonov term: lambda = 0 in stage 1), then goes to ccik_qp_solve_ex (exact dual active set, KKT-checked), solved
 * cold. dq = s o u, then the exact Euclidean
 * projection onto the box and the sums (rounding only, for an exact solve).
 *
 * RETURN (ccik_rr_status): SOLVED, MAX_ITER (stage 1 hit max_iter: its iterate, projected),
 * INFEASIBLE / QP_ERROR (stage 1 failed: dq = projection of 0, i.e. hold or move back),
 * BAD_INPUT (non-finite data after the model: the same fallback; e.g. a reference 1e154 m away).
 * A failed stage 2 keeps stage 1's step (flag CCIK_RR_POSTURE_SKIPPED).
 * flags (out): CCIK_RR_OUTSIDE when q violated a length bound, a sum or a user row by more than
 * 1e-9 m (the step then moves back at the rate limits), CCIK_RR_POSTURE_SKIPPED.
 *
 * MEMORY. No allocation, no globals: work (ccik_rr_work_size reals) and iwork (ccik_rr_iwork_size
 * ints, zeroed before the first step: the QPs' working storage) belong to one
 * controller; concurrent steps need separate work/iwork.
 */
#ifndef CCIK_RR_H
#define CCIK_RR_H

#include <stddef.h>

#include "ccik_real.h"
#include "ccik_qp.h"

#ifdef __cplusplus
extern "C" {
#endif

enum ccik_rr_status {
    CCIK_RR_SOLVED = 0,
    CCIK_RR_MAX_ITER = 1,
    CCIK_RR_INFEASIBLE = 2,
    CCIK_RR_QP_ERROR = 3,
    CCIK_RR_BAD_INPUT = 5
};
enum ccik_rr_flags { CCIK_RR_OUTSIDE = 1, CCIK_RR_POSTURE_SKIPPED = 2 };
enum ccik_rr_secondary { CCIK_RR_LEXICOGRAPHIC = 0, CCIK_RR_NULLSPACE = 1, CCIK_RR_WEIGHTED = 2 };

typedef struct {
    int n;                       /* actuators */
    int n_groups;                /* sum rows (inextensible sections) */
    const int *group_ptr;        /* n_groups + 1 offsets into group_idx */
    const int *group_idx;        /* actuator indices of each group (disjoint supports) */
    const ccik_real *group_rhs;  /* b_j [m]: sum over the group of q+ */
    int m_rows;                  /* user rows c_lo <= C q+ <= c_hi (C: m_rows x n, row-major) */
    const ccik_real *C, *c_lo, *c_hi;
    ccik_real dt, gain, orientation_gain, position_weight, orientation_weight, damping, rest_weight;
    const ccik_real *q_rest, *q_lo, *q_hi, *rate_lo, *rate_hi, *scale; /* n each */
    int max_iter;                /* per QP; <= 0: ccik_qp_default_max_iter */
    int secondary;               /* ccik_rr_secondary */
    ccik_real posture_gain;      /* K_r [1/s]: the posture asks for dq = -K_r dt (q - q_rest) per step */
} ccik_rr_problem;

/* Workspace sizes for n actuators, k sum rows, m user rows. */
#define CCIK_RR_WORK_SIZE(n, k, m)                                                                  \
    ((size_t)(n) * (size_t)(n) + (size_t)((k) + 6) * (size_t)(n) + (size_t)(m) * (size_t)(n) +     \
     (size_t)20 * (size_t)(n) + (size_t)2 * (size_t)(m) + (size_t)2 * (size_t)(k) + (size_t)64 +                 \
     CCIK_QP_WORK_SIZE(n, (k) + 6, m))
#define CCIK_RR_IWORK_SIZE(n, k, m) \
    ((size_t)4 + (size_t)2 * ((size_t)(n) + (size_t)(m)) + CCIK_QP_IWORK_SIZE(n, (k) + 6, m))
size_t ccik_rr_work_size(int n, int k, int m);
size_t ccik_rr_iwork_size(int n, int k, int m);

/* One step. q (n) [m]; T (16, row-major tip pose) and J (6 x n) at q; ref: p_ref (3), v_ff (3),
 * R_ref (9, row-major), w_ff (3) -- the last two read only if has_orientation.
 * Out: dq (n) [m], err (6: e_p, e_o; e_o = 0 for a position task), flags, iterations (both
 * stages' active-set steps). Returns a ccik_rr_status. No pointer may alias another. */
int ccik_rr_step(const ccik_rr_problem *pb, ccik_real *work, int *iwork, const ccik_real *q,
                 const ccik_real *T, const ccik_real *J, const ccik_real *ref, int has_orientation,
                 ccik_real *dq, ccik_real *err, int *flags, int *iterations);

/* The fallback step: dq = projection of 0 onto the box and sums at q (hold, or move back
 * towards the limits at the rate limits). Used by callers when the model fails. */
void ccik_rr_hold(const ccik_rr_problem *pb, ccik_real *work, const ccik_real *q, ccik_real *dq, int *flags);

#ifdef __cplusplus
}
#endif

#endif /* CCIK_RR_H */

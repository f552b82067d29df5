/*
 * ccik_stages.h -- the generic lexicographic stage driver over assembled stage data
 * (ccik/control/assemble.py), in C: the step of a controller built with tasks and limits.
 *
 * The stage data come from ONE function `eval` (CasADi-generated C of the Assembly Function):
 *   (q, task parameters, limit parameters, dt) ->
 *       per stage k: H_k (n x n), g_k (n), J_k (m_k x n);
 *       then e (n_e), lb (n), ub (n), b_eq (m_eq), C (m_c x n), c_lo (m_c), c_hi (m_c), h (m_h),
 *       outside (2): how far q lies beyond a length bound, a sum or a user row [m] (<= 0 inside),
 *       then the model's check (not finite where the model is singular at q: MODEL_ERROR)
 *   (dense, column-major as CasADi writes them, except C: row-major (the function writes C')
 *   ; m_c = m_u + m_h: user rows, then the rows of the
 *   configuration-dependent limits), and `margin`: (q, limit parameters) -> h (m_h).
 *
 * One step (ccik_stages_step), as ccik/control/stages.py states it:
 *   1. evaluate; non-finite H, J or the model check (the model at q): status MODEL_ERROR;
 *      non-finite g or e (the targets): status ERROR (dq = projection of 0 in both).
 *   2. stage k: min 1/2 dq'H_k dq + g_k'dq over lb <= dq <= ub, S dq = b_eq, the earlier
 *      stages' task rows J_m dq = J_m dq_m* (m < k), c_lo <= C dq <= c_hi; each stage's QP is
 *      the scaled problem of ccik.control.qp.scaled_problem (u = dq / s, cost divided by its
 *      largest diagonal entry, rows of unit norm, equality rows orthonormalised in order with
 *      dependent ones dropped), solved by ccik_qp_solve_ex (cold); a configuration-dependent
 *      row whose lower bound exceeds its reach over the box asks for its reach instead (a start
 *      inside a margin moves out as fast as the box allows). A failed stage k > 0 keeps
 *      the stages before it; a failed stage 0 is the step's status.
 *   3. dq = the Euclidean projection of the solution onto the box and the sums.
 *   4. with m_h > 0: h(q + dq) >= min(0, h(q)) on every row, or the violated rows' lower bounds
 *      are tightened (by 1.5 x the deficit beyond the row's current value) and every stage is
 *      re-solved, at most tighten_rounds times; then the step is shortened (alpha = 1/2, 1/4,
 *      1/8, 1/16, 0: the box and the sums are convex and hold for every alpha).
 *
 * MEMORY. No allocation and no globals: work (ccik_stages_work_size reals) and iwork
 * (ccik_stages_iwork_size ints) belong to one caller; concurrent steps need their own.
 */
#ifndef CCIK_STAGES_H
#define CCIK_STAGES_H

#include <stddef.h>

#include "ccik_real.h"

#ifdef __cplusplus
extern "C" {
#endif

enum ccik_stages_status {
    CCIK_STAGES_SOLVED = 0,
    CCIK_STAGES_MAX_ITER = 1,   /* stage 0 hit its iteration limit: dq = projection of 0 */
    CCIK_STAGES_INFEASIBLE = 2, /* stage 0 infeasible: dq = projection of 0 */
    CCIK_STAGES_ERROR = 3,      /* stage 0 not solved otherwise (non-finite targets, not convex) */
    CCIK_STAGES_MODEL_ERROR = 4 /* the model gave non-finite data at q */
};

typedef struct {
    int n;              /* actuators (decision variables dq [m]) */
    int n_stages;       /* lexicographic stages */
    const int *m_stage; /* task rows of each stage (rows of J_k) */
    int n_e;            /* size of the stacked task errors e */
    int m_eq;           /* sum rows S (0/1 entries, disjoint supports) */
    int m_u;            /* user rows (first rows of C) */
    int m_h;            /* configuration-dependent rows (last rows of C) */
    const ccik_real *S; /* m_eq x n, row-major */
    const ccik_real *scale; /* n: u = dq / scale */
    ccik_real tikhonov; /* the cost's multiple of I (damping); <= 0: 1e-12 added to the scaled QP */
    int tighten_rounds; /* re-solves with tightened rows before the step is shortened */
    int max_iter;       /* per QP; <= 0: ccik_qp's default */
    /* the assembled function: writes its outputs (layout above) to out[0..3 n_stages + 9);
     * returns 0 on success */
    int (*eval)(const ccik_real *q, const ccik_real *p_task, const ccik_real *p_lim, ccik_real dt,
                ccik_real *const *out);
    /* the margins h(q; p_lim) (m_h); returns 0 on success */
    int (*margin)(const ccik_real *q, const ccik_real *p_lim, ccik_real *h);
} ccik_stages_problem;

typedef struct {
    int status;      /* ccik_stages_status */
    int iterations;  /* QP iterations, all stages and re-solves */
    int solved;      /* stages solved and applied */
    int has_margin;  /* m_h > 0: margin below is set */
    int resolves;    /* re-solves with tightened rows */
    ccik_real margin; /* min_j h_j(q + dq) [m] */
    ccik_real alpha;  /* fraction of the solved step commanded (1: the full step) */
    ccik_real outside; /* the function's output `outside` at q [m] (NaN when it was not finite) */
} ccik_stages_info;

size_t ccik_stages_work_size(const ccik_stages_problem *pb);
size_t ccik_stages_iwork_size(const ccik_stages_problem *pb);

/*
 * One step from q [m]. Outputs: dq (n) [m], e (n_e) the task errors at q (may be NULL),
 * active (n_stages x (n + m_u + m_h), may be NULL) each solved stage's active set as ccik_qp
 * reports it (bounds, then the rows of C), info. Returns info->status. Never reads beyond the
 * sizes in pb; non-finite q gives MODEL_ERROR (callers check q first).
 */
int ccik_stages_step(const ccik_stages_problem *pb, const ccik_real *q, const ccik_real *p_task,
                     const ccik_real *p_lim, ccik_real dt, ccik_real *dq, ccik_real *e, int *active,
                     ccik_stages_info *info, ccik_real *work, int *iwork);

/* h(q; p_lim) into h (m_h); returns 0 on success. */
int ccik_stages_margins(const ccik_stages_problem *pb, const ccik_real *q, const ccik_real *p_lim, ccik_real *h);

#ifdef __cplusplus
}
#endif

#endif /* CCIK_STAGES_H */

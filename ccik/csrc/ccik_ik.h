/*
 * ccik_ik.h -- inverse kinematics of a continuum robot: one Levenberg-Marquardt run in C.
 *
 * Solves, for a tip target (position, pose or position + pointing direction),
 *
 *     minimise  1/2 |r(q)|^2 + 1/2 rho |q - q_rest|^2   s.t.  lb <= q <= ub,  A_eq q = b_eq
 *
 * with the exact model Jacobian (from a caller-supplied FK + Jacobian function) and one dense
 * box + equality QP per iteration (ccik_qp.c, Goldfarb-Idnani; without sum rows a structured
 * direct solve, see BOUNDS ON WORK), so every iterate is within the limits.  Then the posture
 * term is switched off (rho = 0) and a few steps remove its bias from the task error.  The
 * posture term never costs accuracy: when that run does not converge, a task-only run (rho = 0)
 * from the same start follows, and the one with the smaller task error is returned.  This is the same algorithm, step for step, as ccik/ik/lm.py (the numpy
 * fallback); ccik's tests check that the two agree.
 *
 * UNITS AND FRAMES.  SI: q and lengths in m, positions in m, angles in rad.  Targets, the tip
 * pose T and the Jacobian are in the robot's base frame.  The Jacobian J (6 x n, row-major) has
 * rows 0-2 dp/dq and rows 3-5 omega with dR/dt = [omega]x R.
 *
 * RESIDUALS (w = target weight [m/rad]):
 *   POSITION  r = p - p*                                   (3 rows)
 *   POSE      r = (p - p*, w log(R R*^T))                  (6 rows; exact d log via J_l^-1)
 *   POINTING  r = (p - p*, w (z - z*)), z = R[:, 2]        (6 rows, rank 5)
 *
 * MEMORY.  No allocation and no global mutable state: all scratch lives in the caller's
 * `work` (ccik_ik_work_size(n, m_eq) ccik_reals, or CCIK_IK_WORK_SIZE for static arrays) and
 * `iwork` (CCIK_IK_IWORK_SIZE ints).  Concurrent calls with separate workspaces are safe.
 *
 * BOUNDS ON WORK.  At most opt->max_iter iterations (2 max_iter when the task-only run follows), each one FK + Jacobian evaluation and one
 * QP (itself bounded by ccik_qp_default_max_iter steps), plus one projection QP at the start
 * (a clip when m_eq = 0).  Without sum rows (m_eq = 0) the step QP is solved in ccik_ik.c itself, exploiting H = Jr^T Jr +
 * c I with Jr of only m = 3 or 6 rows (Woodbury: one m x m factorisation per working set):
 * first on the previous iteration's active set (at most 6 guesses), then, if needed, by a
 * primal active-set method (at most 40 solves), each result accepted only when the KKT
 * conditions certify it as the QP's unique optimum; ccik_qp runs only if both fail (rarely:
 * `ccik bench codegen` times the generated-C solve).
 * There is no clock in C99; callers that need a wall-time limit bound max_iter (the Python
 * wrapper checks its deadline between restarts).
 */
#ifndef CCIK_IK_H
#define CCIK_IK_H

#include <stddef.h>

#include "ccik_qp.h"

#ifdef __cplusplus
extern "C" {
#endif

/* FK + Jacobian: q (n), geometry -> T (16, row-major 4x4) and J (6n, row-major 6 x n).
 * Returns 0 on success, nonzero where the model is not defined or not finite (for example the
 * Jones model's singular straight configuration).  This is the signature of ccik_fk_jacobian in
 * ccik's compiled kernels (ccik/compiled.py). */
typedef int (*ccik_fkj_fn)(const ccik_real *q, const ccik_real *geometry, ccik_real *T, ccik_real *J);

enum ccik_ik_kind { CCIK_IK_POSITION = 0, CCIK_IK_POSE = 1, CCIK_IK_POINTING = 2 };

enum ccik_ik_status {
    CCIK_IK_CONVERGED = 0,         /* task errors within tol_position / tol_orientation */
    CCIK_IK_MAX_ITER = 1,          /* max_iter reached, errors above tolerance */
    CCIK_IK_STALLED = 2,           /* no further progress: a local minimum (target unreachable?) */
    CCIK_IK_SINGULAR_START = 3,    /* fkj failed at the (projected) start point */
    CCIK_IK_INFEASIBLE_LIMITS = 4, /* the limits admit no q (lb > ub or inconsistent A_eq) */
    CCIK_IK_QP_FAILED = 5,         /* a step QP did not solve (should not happen) */
    CCIK_IK_BAD_INPUT = 6          /* NULL pointer, n < 1, a non-finite q0, target or option, a
                                    * pose rotation not orthonormal with det +1 (to 1e-9), a zero
                                    * pointing direction, weight <= 0 (pose, pointing), max_iter < 1,
                                    * posture_max_iter < 0, tolerances or lambda0 <= 0; q then
                                    * holds the start point projected onto the limits */
};

typedef struct {
    int n;                   /* actuators */
    int m_eq;                /* rows of A_eq (0: none) */
    const ccik_real *lb, *ub;   /* n: limits [m] (length limits intersected with pressure limits) */
    const ccik_real *A_eq;      /* m_eq x n row-major (NULL if m_eq == 0) */
    const ccik_real *b_eq;      /* m_eq */
    const ccik_real *q_rest;    /* n: posture the redundancy resolution pulls towards [m] */
    const ccik_real *geometry;  /* passed through to fkj */
    ccik_fkj_fn fkj;
} ccik_ik_problem;

typedef struct {
    int kind;                /* ccik_ik_kind */
    ccik_real p[3];             /* target position [m] */
    ccik_real R[9];             /* POSE: target rotation, row-major */
    ccik_real z[3];             /* POINTING: direction of the tip z axis (normalised here) */
    ccik_real weight;           /* orientation weight w [m/rad] */
} ccik_ik_target;

typedef struct {
    int max_iter;            /* iterations (default in Python: 100) */
    ccik_real tol_position;     /* m: success threshold (1e-6) */
    ccik_real tol_orientation;  /* rad (1e-6) */
    ccik_real posture_weight;   /* rho (1e-2); 0 disables the posture phase */
    ccik_real step_tol;         /* m: |dq|_inf that ends the polish phase (1e-10) */
    ccik_real posture_tol;      /* m: |dq|_inf that ends the posture phase (1e-8) */
    ccik_real polish_tol;       /* polish also ends when errors <= polish_tol * tol (1e-3) */
    ccik_real lambda0;          /* initial damping relative to max diag(Jr^T Jr) (1e-3) */
    int posture_max_iter;    /* the posture phase ends after at most this many iterations (15) */
} ccik_ik_options;

typedef struct {
    int status;              /* ccik_ik_status, same as the return value */
    int iterations;          /* LM iterations (QP solves after the projection) */
    ccik_real position_error;   /* m, |p - p*| at q */
    ccik_real orientation_error;/* rad, geodesic (pose) or angle between z axes (pointing); NaN for position */
    ccik_real cost;             /* 1/2 |r|^2 at q */
} ccik_ik_info;

#define CCIK_IK_WORK_SIZE(n, m_eq) \
    ((size_t)(n) * (size_t)(n) + (size_t)40 * (size_t)(n) + (size_t)(m_eq) + (size_t)96 + \
     CCIK_QP_WORK_SIZE(n, m_eq, 0))
#define CCIK_IK_IWORK_SIZE(n, m_eq) ((size_t)(n) + CCIK_QP_IWORK_SIZE(n, m_eq, 0))

size_t ccik_ik_work_size(int n, int m_eq);
size_t ccik_ik_iwork_size(int n, int m_eq);

/* One LM run from q0 (n; projected onto the limits first).  Writes q (n, always within the
 * limits: at worst q0's projection) and info (may be NULL).  Returns a ccik_ik_status. */
int ccik_ik_solve(const ccik_ik_problem *pb, const ccik_ik_target *target, const ccik_ik_options *opt,
                  const ccik_real *q0, ccik_real *q, ccik_ik_info *info, ccik_real *work, int *iwork);

#ifdef __cplusplus
}
#endif

#endif /* CCIK_IK_H */
